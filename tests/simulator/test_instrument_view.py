"""Viewing optics (issue 14): a detector records only light whose ray, traced back into the liquid, crosses its
field window. Validated against the analytic right-angle inner-filter integral over the window.

Right-angle geometry, clear dye solution, pencil excitation along +x through the centre of the liquid
(x from -L/2 to L/2), absorbance A over L = 1 cm (mu = A ln 10), window |x| <= w/2 on the plane y = 0, detector
on +y with acceptance half-angle theta. With the cuvette index-matched to the ambient (no interface reflects or
refracts) and no absorption at the emission wavelength, the detected fluorescence per launched photon is

    F(A) = QY * C * integral_{-w/2}^{w/2} mu exp(-mu (x + L/2)) dx,   C = integral_0^theta sin(t) dt / 2,

the inner-filter integral of, e.g., Lakowicz, Principles of Fluorescence Spectroscopy, 3rd ed. (2006), sec. 2.12
(Parker & Rees 1962, Analyst 87:83), evaluated here by scipy quadrature. The inner-filter factor is F(A) divided
by its linear (A -> 0) form QY C mu w.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from simulator.api import load_scene, simulate
from simulator.instrument import view_arrays
from simulator.kernels.detectors import in_view

N_SIGMA = 4.0
EPS = 1e5  # M^-1 cm^-1, flat over the excitation band
THETA = 60.0
WINDOW = (0.6, 0.2)  # cm along x and z
DEPTH_Y = 0.2  # cm: a thin cuvette along the viewing axis, so every ray in the cone leaves through +y


def ra_scene(absorbance: float, photons: int) -> dict:
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, DEPTH_Y, 1.0], "n_medium": 1.0, "n_outside": 1.0},
        "medium": {"fluorophores": [{
            "name": "dye", "concentration_M": absorbance / EPS, "quantum_yield": 1.0,
            "extinction": {"wavelength_nm": [440.0, 470.0, 500.0], "per_M_per_cm": [EPS, EPS, EPS]},
            "emission": {"wavelength_nm": [540.0, 550.0, 560.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "pencil", "wavelength_nm": 470.0},
        "detectors": [{"name": "ra", "face": "+y", "acceptance_half_angle_deg": THETA,
                       "view": {"window_cm": list(WINDOW)}}],
        "spectral_grid": {"start_nm": 530.0, "stop_nm": 570.0, "step_nm": 2.0},
        "photons": photons,
        "seed": 21,
    }


def analytic(absorbance: float) -> tuple[float, float]:
    """F(A) and the inner-filter factor by quadrature (module docstring)."""
    mu = absorbance * math.log(10.0)
    w = WINDOW[0]
    absorbed, _ = integrate.quad(lambda x: mu * math.exp(-mu * (x + 0.5)), -w / 2, w / 2)
    collected, _ = integrate.quad(lambda t: 0.5 * math.sin(t), 0.0, math.radians(THETA))
    f = collected * absorbed
    return f, f / (collected * mu * w)


@pytest.mark.parametrize("absorbance, photons", [(0.01, 4_000_000), (0.1, 1_000_000), (0.5, 500_000),
                                                 (1.0, 500_000), (2.0, 500_000), (3.0, 500_000)])
def test_right_angle_inner_filter_factor(absorbance, photons):
    r = simulate(ra_scene(absorbance, photons))
    d = r.detectors["ra"]
    f, iff = analytic(absorbance)
    assert abs(d.fluorescence_total - f) < 0.01 * f + N_SIGMA * d.fluorescence_total_stderr, (d.fluorescence_total, f)
    # the inner-filter factor itself (the same comparison divided by the linear form)
    mu = absorbance * math.log(10.0)
    c = (1 - math.cos(math.radians(THETA))) / 2
    iff_mc = d.fluorescence_total / (c * mu * WINDOW[0])
    assert abs(iff_mc - iff) < 0.01 * iff + N_SIGMA * d.fluorescence_total_stderr / (c * mu * WINDOW[0])
    assert r.checks.passed, r.checks


def test_window_off_the_beam_records_no_fluorescence():
    s = ra_scene(1.0, 200_000)
    s["detectors"][0]["view"] = {"window_cm": [0.6, 0.1], "centre_cm": [0.0, 0.0, 0.3]}
    r = simulate(s)
    assert r.detectors["ra"].fluorescence_total == 0.0
    s["detectors"][0].pop("view")
    assert simulate(s).detectors["ra"].fluorescence_total > 0.0


def _forward_through_wall(q, d_liquid, n_medium, n_wall, n_out, y_inner, t_wall):
    """Propagate a ray from q (in the liquid) along d_liquid across the +y wall by Snell's law; return the exit
    point on the outer face and the direction in the ambient."""
    d = np.asarray(d_liquid, dtype=float) / np.linalg.norm(d_liquid)
    p = np.asarray(q, dtype=float) + d * (y_inner - q[1]) / d[1]
    tang = d[[0, 2]] * n_medium
    for n in (n_wall, n_out):
        dt = tang / n
        dn = math.sqrt(1 - dt @ dt)
        if n == n_wall:
            step = t_wall / dn
            p = p + step * np.array([dt[0], dn, dt[1]])
    return p, np.array([dt[0], dn, dt[1]])


def test_back_trace_through_wall_and_liquid_finds_the_emission_point():
    """Geometry of in_view with refraction: a ray from a point of the liquid, carried forward through a glass wall
    by Snell's law (written out here), is accepted exactly when that point lies in the window."""
    scene = load_scene({
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.125,
                     "n_wall": 1.46, "n_medium": 1.33},
        "source": {"kind": "pencil", "wavelength_nm": 470.0},
        "detectors": [{"name": "ra", "face": "+y", "view": {"window_cm": [0.2, 0.4], "centre_cm": [0.1, -0.1, 0.05]}}],
        "spectral_grid": {"start_nm": 460.0, "stop_nm": 480.0, "step_nm": 1.0},
    })
    v = view_arrays(scene)
    face = scene.face_index("+y")
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(400):
        q = np.array([rng.uniform(-0.1, 0.3), -0.1, rng.uniform(-0.3, 0.4)])
        d = np.array([rng.uniform(-0.5, 0.5), 1.0, rng.uniform(-0.5, 0.5)])
        p, d_out = _forward_through_wall(q, d, 1.33, 1.46, 1.0, 0.5, 0.125)
        inside = abs(q[0] - 0.1) <= 0.1 and abs(q[2] - 0.05) <= 0.2
        got = in_view(p, d_out, face, 0, v["det_view_centre"], v["det_view_half"], v["det_view_optics"])
        if abs(abs(q[0] - 0.1) - 0.1) > 1e-9 and abs(abs(q[2] - 0.05) - 0.2) > 1e-9:
            assert got == inside, (q, d)
        hits += inside
    assert 50 < hits < 350
