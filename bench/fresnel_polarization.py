"""The error of s/p-averaged Fresnel reflectance at every bounce (what the kernels use) in the transmittance of a
glass slide or cuvette wall in air, against tracking the two polarizations (closed-form Fresnel equations; Born &
Wolf, Principles of Optics, section 1.5).

A plane slab of index n in air, light incident at angle theta, incoherent multiple reflections between its two
faces. Per polarization sigma (s or p) with single-interface reflectance R_sigma (the same at both faces), the slab
transmits T_sigma = (1 - R_sigma)^2 / (1 - R_sigma^2) = (1 - R_sigma) / (1 + R_sigma); unpolarized light gets
T_true = (T_s + T_p) / 2. Averaging at every bounce gives T_avg = (1 - R) / (1 + R) with R = (R_s + R_p) / 2.
Printed: the relative error T_avg / T_true - 1 (and the single pass through both faces without the multiple
reflections, for comparison). Run: ``python bench/fresnel_polarization.py``.
"""

from __future__ import annotations

import math


def fresnel_sp(n1: float, n2: float, theta_deg: float) -> tuple[float, float]:
    """s and p power reflectances at an interface from n1 into n2, incidence angle theta (degrees)."""
    ci = math.cos(math.radians(theta_deg))
    st = n1 / n2 * math.sin(math.radians(theta_deg))
    if st >= 1.0:
        return 1.0, 1.0
    ct = math.sqrt(1.0 - st * st)
    rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
    rp = (n1 * ct - n2 * ci) / (n1 * ct + n2 * ci)
    return rs * rs, rp * rp


def slab_errors(n: float, theta_deg: float) -> tuple[float, float, float]:
    """(T_true, relative error of T_avg with multiple reflections, relative error of the single pass)."""
    rs, rp = fresnel_sp(1.0, n, theta_deg)
    t_true = 0.5 * ((1 - rs) / (1 + rs) + (1 - rp) / (1 + rp))
    r = 0.5 * (rs + rp)
    t_avg = (1 - r) / (1 + r)
    single_true = 0.5 * ((1 - rs) ** 2 + (1 - rp) ** 2)
    single_avg = (1 - r) ** 2
    return t_true, t_avg / t_true - 1.0, single_avg / single_true - 1.0


def main() -> None:
    angles = (0.0, 30.0, 45.0, 60.0, 70.0, 80.0, 85.0)
    print("relative error of T (s/p averaged at every bounce vs polarization tracked), glass slab in air, "
          "incoherent multiple reflections [single pass in brackets]")
    print("theta (deg) | " + " | ".join(f"n = {n:g}" for n in (1.33, 1.46, 1.5)))
    for a in angles:
        cells = []
        for n in (1.33, 1.46, 1.5):
            _, err, single = slab_errors(n, a)
            cells.append(f"{100 * err:+.2f}% [{100 * single:+.2f}%]")
        print(f"{a:5.0f} | " + " | ".join(cells))


if __name__ == "__main__":
    main()
