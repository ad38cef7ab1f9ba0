"""Scenes of the validation-check tests and benches (issue 15): small, fully specified, each with its source.

* :func:`cascade_cube`: the issue's two-dye cascade in a clear index-matched 1 cm cube (dye D: absorbance 0.5 at the
  450 nm pencil beam, QY 0.9, emission 530 +- 15 nm; dye A: peak absorbance 1.0 per cm at 560 nm over 500-600 nm,
  QY 0.5, emission 650 +- 20 nm; unlimited fluorescence events; grid 400-800 by 2; detectors on the six faces).
* :func:`egfp_molar_cuvette`: the issue's EGFP at 1 M in water in a 1 x 1 x 4.5 cm cuvette with 0.125 cm glass
  walls, 488 nm pencil on -x, detectors on -x, +x and +y (EGFP from the spectra database, FPbase).
* :func:`dilute_cube`: a dilute dye (A = 0.05 along the beam) in a clear index-matched cube with walls; the scene of
  the mutation tests, where every check is assessable.
"""

from __future__ import annotations

import numpy as np

GRID_400_800 = {"start_nm": 400.0, "stop_nm": 800.0, "step_nm": 2.0}
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


def gauss(centre: float, sigma: float, peak: float = 1.0, lo: float = 380.0, hi: float = 820.0):
    """A Gaussian tabulated every nm: (wavelengths, values)."""
    w = np.arange(lo, hi + 0.5, 1.0)
    return w.tolist(), (peak * np.exp(-0.5 * ((w - centre) / sigma) ** 2)).tolist()


def dye(name: str, conc: float, eps: tuple[float, float, float], em: tuple[float, float], qy: float) -> dict:
    """A fluorophore with Gaussian extinction ``eps = (centre, sd, peak M^-1 cm^-1)`` and emission ``(centre, sd)``."""
    wx, ex = gauss(eps[0], eps[1], eps[2])
    wm, m = gauss(*em)
    return {"name": name, "concentration_M": conc, "quantum_yield": qy,
            "extinction": {"wavelength_nm": wx, "per_M_per_cm": ex},
            "emission": {"wavelength_nm": wm, "relative": m}}


def cascade_cube(photons: int, seed: int = 1) -> dict:
    """Issue 15, scene 1. Dye D: Gaussian extinction at 450 nm (sd 20 nm), peak 1e4 M^-1 cm^-1 at c = 5e-5 M: decadic
    absorbance 0.5 per cm at the beam; dye A: Gaussian at 560 nm (sd 20 nm, so it absorbs over 500-600 nm), peak
    1e4 at 1e-4 M: absorbance 1.0 per cm at 560 nm."""
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.33, "n_outside": 1.33},
        "medium": {"fluorophores": [dye("D", 5e-5, (450.0, 20.0, 1e4), (530.0, 15.0), 0.9),
                                    dye("A", 1e-4, (560.0, 20.0, 1e4), (650.0, 20.0), 0.5)]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "detectors": [{"name": f, "face": f} for f in FACES],
        "spectral_grid": dict(GRID_400_800),
        "photons": int(photons), "seed": int(seed),
    }


def egfp_molar_cuvette(photons: int, seed: int = 1, walls: bool = True) -> dict:
    """Issue 15, scene 2: EGFP (database) at 1 M in water, 1 x 1 x 4.5 cm, glass walls 0.125 cm (n 1.5) in air."""
    geometry = {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 4.5], "n_outside": 1.0}
    if walls:
        geometry.update(wall_thickness_cm=0.125, n_wall=1.5)
    return {
        "geometry": geometry,
        "medium": {"solvent": "water", "fluorophores": [{"dye": "egfp", "concentration_M": 1.0}]},
        "source": {"kind": "pencil", "wavelength_nm": 488.0},
        "detectors": [{"name": "front", "face": "-x"}, {"name": "back", "face": "+x"}, {"name": "side", "face": "+y"}],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 1.0},
        "photons": int(photons), "seed": int(seed),
    }


def dilute_cube(photons: int, seed: int = 1) -> dict:
    """A = 0.05 along the 1 cm beam (eps 1e4 at 450 nm, c = 5e-6 M), emission 560 +- 20 nm, QY 0.8, in a clear cube
    of water-like index 1.33 with glass walls (n 1.5) in air: Fresnel reflection and wall refraction present,
    reabsorption negligible (extinction at 560 nm is 2e-3 of the peak)."""
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.33, "n_outside": 1.0,
                     "wall_thickness_cm": 0.125, "n_wall": 1.5},
        "medium": {"fluorophores": [dye("dye", 5e-6, (450.0, 30.0, 1e4), (560.0, 20.0), 0.8)]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "detectors": [{"name": "side", "face": "+y"}, {"name": "back", "face": "+x"}, {"name": "front", "face": "-x"}],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 2.0},
        "photons": int(photons), "seed": int(seed),
    }
