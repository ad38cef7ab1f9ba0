"""Emission windows without the excitation line (issue 14): a source line or band outside spectral_grid.

The light is carried on a widened run grid (simulator/instrument.py); the detectors record the scene's own bins,
and the ledgers and energy checks hold all the light.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.api import load_scene, simulate
from simulator.instrument import run_scene
from simulator.lower import lower_scene

N_SIGMA = 4.0


def fluorometer_scene(**source) -> dict:
    """The issue's example: 470 nm excitation, emission recorded over 480-650 nm, a dye in a clear cuvette."""
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1, "n_wall": 1.5,
                     "n_medium": 1.33},
        "medium": {"fluorophores": [{
            "name": "dye", "concentration_M": 2e-6, "quantum_yield": 0.9,
            "extinction": {"wavelength_nm": [430.0, 470.0, 510.0], "per_M_per_cm": [2e4, 7e4, 2e4]},
            "emission": {"wavelength_nm": [500.0, 530.0, 600.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "pencil", "wavelength_nm": 470.0, **source},
        "detectors": [{"name": "side", "face": "+y"}, {"name": "through", "face": "+x", "aperture_radius_cm": 0.05,
                                                       "acceptance_half_angle_deg": 1.0}],
        "spectral_grid": {"start_nm": 480.0, "stop_nm": 650.0, "step_nm": 2.0},
        "photons": 200_000,
        "seed": 11,
    }


def fresnel(n1: float, n2: float) -> float:
    """Normal-incidence Fresnel reflectance (Hecht, Optics, 4th ed., eq. 4.47)."""
    return ((n1 - n2) / (n1 + n2)) ** 2


def test_excitation_line_outside_the_grid_is_valid_and_carried():
    scene = load_scene(fluorometer_scene())
    run, own = run_scene(scene)
    assert run.spectral_grid.start_nm <= 470.0 and own == slice(run.spectral_grid.n_bins - scene.spectral_grid.n_bins,
                                                                 run.spectral_grid.n_bins)
    r = simulate(scene)
    for d in r.detectors.values():
        assert d.wavelength_nm[0] == 480.0 and d.wavelength_nm[-1] == 650.0 and len(d.wavelength_nm) == 86
    # the through detector sees the unscattered 470 nm line: it is outside the grid, so not in its spectrum ...
    through = r.detectors["through"]
    assert through.total == pytest.approx(through.fluorescence_total, abs=1e-12)
    # ... but it is in the ledger: T_unscattered against Beer-Lambert with the four normal-incidence Fresnel
    # transmissions (air/glass, glass/water, water/glass, glass/air), single pass; the walls' multiple
    # reflections add at most R_ag * R_gw ~ 1.6e-5 (the stated bias bound)
    mu = math.log(10) * 7e4 * 2e-6
    t = (1 - fresnel(1.0, 1.5)) ** 2 * (1 - fresnel(1.5, 1.33)) ** 2
    expected = t * math.exp(-mu * 1.0)
    n = r.provenance.photons
    se = math.sqrt(expected * (1 - expected) / n)
    assert abs(r.ledger["T_unscattered"] - expected) < N_SIGMA * se + 2e-4
    assert sum(v for k, v in r.ledger.items() if k != "fluorescence_escaped") == pytest.approx(1.0, abs=1e-12)
    assert r.checks.passed, r.checks
    assert r.detectors["side"].fluorescence_total > 0


def test_recorded_bins_are_those_of_the_widened_grid():
    """The same scene on a grid that holds the line records, on the shared bins, exactly the same counts (same
    photons, same random numbers: the emission distribution is zero on the extra bins)."""
    narrow = simulate(fluorometer_scene())
    wide_scene = fluorometer_scene()
    wide_scene["spectral_grid"] = {"start_nm": 468.0, "stop_nm": 650.0, "step_nm": 2.0}
    wide = simulate(wide_scene)
    k = 6  # 468..478: six bins below 480
    for name in ("side", "through"):
        assert narrow.detectors[name].photons_per_nm == wide.detectors[name].photons_per_nm[k:]
    assert narrow.ledger == wide.ledger
    assert narrow.provenance.scene_sha256 != wide.provenance.scene_sha256


def test_source_band_outside_the_grid():
    r = simulate(fluorometer_scene(bandpass_nm=5.0))
    assert r.checks.passed, r.checks
    assert len(r.detectors["side"].wavelength_nm) == 86
    assert r.detectors["side"].fluorescence_total > 0


def test_lower_scene_refuses_an_off_grid_line_directly():
    with pytest.raises(ValueError, match="run_scene"):
        lower_scene(load_scene(fluorometer_scene()))


def test_medium_spectra_must_cover_the_off_grid_line():
    s = fluorometer_scene()
    s["medium"]["absorption_per_cm"] = {"wavelength_nm": [480.0, 650.0], "values": [0.1, 0.1]}
    with pytest.raises(ValueError, match=r"medium.absorption_per_cm: the spectrum covers 480-650 nm but the "
                                         r"simulation uses 470-"):
        load_scene(s)


def test_scene_without_instrument_fields_is_not_rewritten():
    s = fluorometer_scene()
    s["spectral_grid"] = {"start_nm": 460.0, "stop_nm": 650.0, "step_nm": 2.0}
    scene = load_scene(s)
    run, own = run_scene(scene)
    assert run is scene and own is None
    dumped = scene.model_dump(mode="json")
    assert "bandpass_nm" not in dumped["source"]
    assert all(k not in d for d in dumped["detectors"] for k in ("bandpass_nm", "responsivity", "view"))
    assert np.isfinite(lower_scene(scene).mu_t).all()
