"""Monochromator bandpasses and detector responsivity (issue 14): what the instrument records.

References: the triangular slit function of a monochromator of bandpass (FWHM) B, T(x) = max(0, 1 - |x|/B) / B
(Lakowicz, Principles of Fluorescence Spectroscopy, 3rd ed., 2006, sec. 2.3); a line through it is a triangle of
FWHM B.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

from simulator.api import load_scene, simulate
from simulator.instrument import recorded_spectra, slit_matrix
from simulator.result import DetectorSpectrum

N_SIGMA = 4.0
DATA = Path(__file__).resolve().parents[2] / "spectra_db" / "data"


def fwhm(x: np.ndarray, y: np.ndarray) -> float:
    """Full width at half maximum by linear interpolation of the two half-maximum crossings."""
    half = 0.5 * y.max()
    above = np.flatnonzero(y >= half)
    i, j = above[0], above[-1]
    left = x[i - 1] + (half - y[i - 1]) * (x[i] - x[i - 1]) / (y[i] - y[i - 1])
    right = x[j] + (y[j] - half) * (x[j + 1] - x[j]) / (y[j] - y[j + 1])
    return float(right - left)


def clear_scene(**extra) -> dict:
    """An index-matched clear cuvette (no interface reflects): every photon leaves through +x unscattered."""
    scene = {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.0, "n_outside": 1.0},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "through", "face": "+x"}],
        "spectral_grid": {"start_nm": 480.0, "stop_nm": 520.0, "step_nm": 1.0},
        "photons": 100_000,
        "seed": 5,
        "shortcuts": False,
    }
    scene.update(extra)
    return scene


def test_slit_function_of_a_line_is_a_triangle_of_the_bandpass():
    centres = np.arange(480.0, 521.0, 1.0)
    for b in (1.0, 2.0, 5.0, 10.0):
        w = slit_matrix(centres, b)
        line = np.zeros(centres.size)
        line[20] = 1.0  # one photon per nm in the 500 nm bin
        rec = w @ line
        expected = np.maximum(0.0, 1.0 - np.abs(centres - 500.0) / b) / b
        np.testing.assert_allclose(rec, expected, rtol=0, atol=1e-15)
        assert fwhm(centres, rec) == pytest.approx(b, abs=1e-12)
        # a whole number of steps: the slit passes all the light (columns sum to 1)
        assert rec.sum() == pytest.approx(1.0, abs=1e-12)


def test_detector_bandpass_on_a_simulated_line():
    r = simulate(clear_scene(detectors=[{"name": "through", "face": "+x", "bandpass_nm": 5.0}]))
    d = r.detectors["through"]
    wl = np.asarray(d.wavelength_nm)
    phi = np.asarray(d.photons_per_nm)
    assert phi[wl != 500.0].max() == 0.0 and phi[wl == 500.0][0] == pytest.approx(1.0)
    rec = np.asarray(d.recorded_photons_per_nm)
    assert fwhm(wl, rec) == pytest.approx(5.0, abs=1e-12)
    np.testing.assert_allclose(rec, np.maximum(0, 1 - np.abs(wl - 500) / 5) / 5, atol=1e-15)
    assert np.asarray(d.recorded_photons_per_nm_stderr).max() == 0.0  # every photon reaches it: no noise


def test_source_bandpass_is_sampled_as_a_triangle():
    """A 5 nm excitation bandpass at 500 nm through a clear index-matched cuvette: the transmitted spectrum is the
    triangle's integral over each 1 nm bin (scipy quadrature), within 4 sigma per bin."""
    scene = clear_scene(source={"kind": "pencil", "wavelength_nm": 500.0, "bandpass_nm": 5.0}, photons=400_000)
    r = simulate(scene)
    d = r.detectors["through"]
    wl = np.asarray(d.wavelength_nm)
    n = r.provenance.photons

    def tri(x):
        return max(0.0, 1.0 - abs(x - 500.0) / 5.0) / 5.0

    p = np.array([integrate.quad(tri, c - 0.5, c + 0.5, points=[500.0])[0] for c in wl])
    counts = np.asarray(d.photons_per_nm) * 1.0  # per nm x 1 nm bins = fraction of photons
    se = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(counts - p) <= N_SIGMA * se + 1e-12), np.c_[wl, counts, p, se]
    # the sampled band: FWHM within 4 sigma of the binned triangle's
    assert fwhm(wl, counts) == pytest.approx(fwhm(wl, p), abs=0.1)
    assert d.total == pytest.approx(1.0, abs=1e-12)


def _spectrum(wl, phi, se) -> DetectorSpectrum:
    z = [0.0] * len(wl)
    return DetectorSpectrum(wavelength_nm=list(wl), photons_per_nm=list(phi), photons_per_nm_stderr=list(se),
                            fluorescence_photons_per_nm=z, fluorescence_photons_per_nm_stderr=z, total=0.0,
                            total_stderr=0.0, fluorescence_total=0.0, fluorescence_total_stderr=0.0)


def test_responsivity_is_applied_exactly():
    resp = {"wavelength_nm": [400.0, 700.0], "values": [0.5, 2.0]}
    scene = load_scene({**clear_scene(), "detectors": [{"name": "through", "face": "+x", "responsivity": resp}],
                        "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 10.0}})
    wl = scene.spectral_grid.centres_nm
    rng = np.random.default_rng(1)
    phi, se = rng.random(wl.size), 0.1 * rng.random(wl.size)
    out = recorded_spectra(scene, {"through": _spectrum(wl, phi, se)})["through"]
    r = 0.5 + 1.5 * (wl - 400.0) / 300.0
    np.testing.assert_allclose(out.recorded_photons_per_nm, r * phi, rtol=1e-14)
    np.testing.assert_allclose(out.recorded_photons_per_nm_stderr, r * se, rtol=1e-14)


def test_bandpass_and_responsivity_together():
    resp = {"wavelength_nm": [400.0, 700.0], "values": [0.5, 2.0]}
    scene = load_scene({**clear_scene(), "detectors": [{"name": "through", "face": "+x", "responsivity": resp,
                                                        "bandpass_nm": 30.0}],
                        "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 10.0}})
    wl = scene.spectral_grid.centres_nm
    phi = np.zeros(wl.size)
    phi[15] = 3.0  # 550 nm
    out = recorded_spectra(scene, {"through": _spectrum(wl, phi, np.zeros(wl.size))})["through"]
    r550 = 0.5 + 1.5 * 150.0 / 300.0
    expected = r550 * 3.0 * 10.0 * np.maximum(0, 1 - np.abs(wl - 550.0) / 30.0) / 30.0
    np.testing.assert_allclose(out.recorded_photons_per_nm, expected, rtol=1e-14, atol=1e-15)


def test_responsivity_from_the_database_is_the_inverse_correction_curve():
    """``responsivity: "stardom_emission_correction"`` resolves to 1 / (the shipped correction factors), read here
    independently from the shipped CSV (staRdom inst/extdata/CorrectionFiles/mcorrs_4nm.csv)."""
    with open(DATA / "emission_correction_staRdom_mcorrs_4nm.csv") as fh:
        rows = [r for r in csv.reader(line for line in fh if not line.startswith("#"))][1:]
    w = np.array([float(a) for a, _ in rows])
    c = np.array([float(b) for _, b in rows])
    scene = load_scene({**clear_scene(), "detectors": [{"name": "through", "face": "+x",
                                                        "responsivity": "stardom_emission_correction"}],
                        "spectral_grid": {"start_nm": 300.0, "stop_nm": 700.0, "step_nm": 2.0}})
    resp = scene.detectors[0].responsivity
    assert resp.record == "stardom_emission_correction"
    np.testing.assert_array_equal(resp.wavelength_nm, w)
    np.testing.assert_allclose(resp.values, 1.0 / c, rtol=1e-15)
    entry = next(r for r in scene.records_used if r["field"] == "detectors.0.responsivity")
    assert entry["role"] == "emission_correction" and "AGPL" in entry["license"]
    # the dump holds the values: the scene reads back as itself without the database
    again = load_scene(scene.model_dump(mode="json"))
    assert again.detectors[0].responsivity == resp


def test_responsivity_record_must_exist():
    with pytest.raises(ValueError, match="detectors.0.responsivity"):
        load_scene({**clear_scene(), "detectors": [{"name": "through", "face": "+x", "responsivity": "no_such"}]})
