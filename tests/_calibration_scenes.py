"""Small, fast scenes and specs for the calibration tests (inline Gaussian dye spectra, no database)."""

from __future__ import annotations

import copy

import numpy as np

WL = np.arange(400.0, 701.0, 5.0)


def dye(concentration_M: float = 1e-5, quantum_yield: float = 0.8) -> dict:
    return {"name": "dye", "concentration_M": concentration_M, "quantum_yield": quantum_yield,
            "extinction": {"wavelength_nm": WL.tolist(),
                           "per_M_per_cm": (5e4 * np.exp(-0.5 * ((WL - 470) / 20) ** 2)).tolist()},
            "emission": {"wavelength_nm": WL.tolist(),
                         "relative": np.exp(-0.5 * ((WL - 540) / 20) ** 2).tolist()}}


def scattering_slab() -> dict:
    """A 0.5 cm fluorescent, scattering slab seen in reflection (about 10 interactions per photon)."""
    return {"geometry": {"kind": "slab", "thickness_cm": 0.5, "n_medium": 1.33},
            "medium": {"absorption_per_cm": 0.05, "scattering_per_cm": 20.0, "anisotropy": 0.8,
                       "fluorophores": [dye()]},
            "source": {"kind": "pencil", "wavelength_nm": 470.0},
            "detectors": [{"name": "top", "face": "top"}],
            "spectral_grid": {"start_nm": 400, "stop_nm": 700, "step_nm": 4},
            "photons": 20000, "seed": 5}


def dilute_slab() -> dict:
    """A 1 cm weakly scattering slab with a dilute dye (absorbance <= 0.05): fluorescence grows linearly with
    concentration. (The weak scattering lets light guided by total internal reflection out of the slab.)"""
    return {"geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.33},
            "medium": {"scattering_per_cm": 2.0, "fluorophores": [dye(concentration_M=3e-7)]},
            "source": {"kind": "pencil", "wavelength_nm": 470.0},
            "detectors": [{"name": "top", "face": "top"}],
            "spectral_grid": {"start_nm": 400, "stop_nm": 700, "step_nm": 4},
            "photons": 200000, "seed": 11}


def recovery_spec(**overrides) -> dict:
    """Concentration and scattering of the scattering slab, with a free scale, from its total reflected spectrum."""
    spec = {"scene": scattering_slab(),
            "observable": {"detector": "top", "signal": "total", "range_nm": [460.0, 640.0]},
            "parameters": [
                {"name": "conc", "path": "medium.fluorophores.0.concentration_M",
                 "prior": {"kind": "log_uniform", "low": 3e-6, "high": 3e-5}},
                {"name": "mus", "path": "medium.scattering_per_cm",
                 "prior": {"kind": "log_uniform", "low": 5.0, "high": 50.0}}],
            "instrument": {"scale": "free"},
            "sampler": {"seed": 1}}
    spec = copy.deepcopy(spec)
    for key, value in overrides.items():
        spec[key] = value
    return spec
