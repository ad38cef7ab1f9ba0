"""Small, fast scenes and specs for the calibration tests (inline Gaussian dye spectra, no database), the known
truth of the recovery spec and its synthetic measurement (used by tests/calibration and tests/service)."""

from __future__ import annotations

import copy

import numpy as np

from simulator.calibration import load_spec
from simulator.calibration.emulator import simulate_spectrum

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


TRUTH = {"conc": 8e-6, "mus": 15.0, "scale": 1e4}


def synthetic(spec: dict, values: list[float], *, scale: float, seed: int, photons: int, signal: str = "total",
              rel: float = 0.03, floor: float = 0.01, shift_nm: float = 0.0, background: float = 0.0,
              lo: float = 460.0, hi: float = 640.0, with_sigma: bool = True) -> tuple[str, float]:
    """CSV text of a synthetic measurement, and the noise sd's floor (data units)."""
    model = load_spec(spec)
    scene = model.scene_at(values)
    sp = simulate_spectrum(scene, detector=0, signal=signal, bins=slice(None), photons=photons, seed=10**6 + seed)
    grid = scene.spectral_grid.centres_nm
    lam = np.arange(lo, hi + 1e-9, 4.0)
    y = scale * np.interp(lam - shift_nm, grid, sp.value) + background
    var_mc = scale**2 * np.interp(lam - shift_nm, grid, sp.variance)
    base = floor * float(np.max(np.abs(y - background)))
    sd = np.sqrt((rel * (y - background)) ** 2 + base**2)
    rng = np.random.default_rng(seed)
    data = y + rng.normal(0.0, sd)
    lines = ["wavelength_nm,value,sigma" if with_sigma else "wavelength_nm,value"]
    for i, w in enumerate(lam):
        s = np.sqrt(sd[i] ** 2 + var_mc[i])
        lines.append(f"{w:.17g},{data[i]:.17g},{s:.17g}" if with_sigma else f"{w:.17g},{data[i]:.17g}")
    return "\n".join(lines) + "\n", base


def inside(summary: dict, name: str, value: float, lo: str = "p2_5", hi: str = "p97_5") -> bool:
    p = summary["parameters"][name]
    return p[lo] <= value <= p[hi]
