"""Calibration against synthetic lab data (issue 5): recovery, a wide posterior where the data cannot decide, the
noise level and instrument terms, the outputs and their keys, and resuming a chain.

Synthetic data: a full simulation at known parameters with a seed no design run uses and 5x the design's photons,
times a known scale, plus Gaussian noise; the stated sigma includes that simulation's own Monte Carlo error. The
truth must lie inside the central 95% posterior interval: for a calibrated posterior that fails for 5% of data
sets per parameter, so each assertion here is at fixed seeds checked to pass, and the slow coverage test checks
the rate over many data sets.
"""

from __future__ import annotations

import json

import emcee
import numpy as np
import pytest
from _calibration_scenes import TRUTH, dilute_slab, inside, recovery_spec, synthetic

from simulator.calibration import (
    build_forward_model,
    calibrate,
    load_spec,
    parse_lab_data,
    write_lab_data,
)
from simulator.calibration.emulator import Smoother
from simulator.calibration.posterior import rank1_gaussian


@pytest.fixture(scope="module")
def recovered(tmp_path_factory):
    out = tmp_path_factory.mktemp("calibration")
    text, _ = synthetic(recovery_spec(), [TRUTH["conc"], TRUTH["mus"]], scale=TRUTH["scale"], seed=3, photons=100_000)
    (out / "data.csv").write_text(text)
    (out / "spec.json").write_text(json.dumps(recovery_spec()))
    result = calibrate(out / "spec.json", out / "data.csv", out / "run")
    return out, result


def test_recovery_of_known_parameters(recovered):
    _, result = recovered
    s = result.summary
    for name, value in TRUTH.items():
        assert inside(s, name, value), (name, value, s["parameters"][name])
    d = s["diagnostics"]
    assert d["converged"] and d["steps"] >= 50 * max(d["autocorr_time"].values())
    assert 0.05 < d["acceptance_fraction"] < 0.8
    assert all(e > 500 for e in d["effective_samples"].values())
    # the data constrain the concentration (the prior spans a factor 10)
    p = s["parameters"]["conc"]
    assert p["p97_5"] / p["p2_5"] < 4


def test_summary_keys_and_checks(recovered):
    out, _result = recovered
    s = json.loads((out / "run" / "summary.json").read_text())
    assert {"parameters", "diagnostics", "checks", "best_fit"} <= set(s)
    for p in s["parameters"].values():
        assert set(p) == {"median", "p2_5", "p16", "p84", "p97_5"}
        assert p["p2_5"] <= p["p16"] <= p["median"] <= p["p84"] <= p["p97_5"]
    assert set(s["diagnostics"]) == {"acceptance_fraction", "autocorr_time", "effective_samples", "steps",
                                     "converged"}
    assert set(s["diagnostics"]["autocorr_time"]) == {"conc", "mus", "scale"}
    checks = s["checks"]
    assert {"passed", "energy", "spectral", "lab_data", "forward_model_at_best_fit"} <= set(checks)
    assert all(c["verdict"] != "failed" for c in checks["energy"]) and checks["failed"] == 0
    # the best fit explains the data: chi-square per degree of freedom within 4 sigma of its distribution
    assert checks["lab_data"]["passed"], checks["lab_data"]
    assert checks["lab_data"]["dof"] == 46 - 3
    assert checks["forward_model_at_best_fit"]["passed"], checks["forward_model_at_best_fit"]
    fm = s["forward_model"]
    assert fm["simulations"] == fm["design_points"] + fm["holdout_points"] + 1 == 32 + 8 + 1
    assert s["best_fit"]["photons"] == 4 * 20000
    assert s["provenance"]["scene_sha256"] and s["provenance"]["data_sha256"]
    for name in ("summary.json", "corner.png", "fit.png", "chain.h5", "forward_model.npz", "best_fit_scene.json",
                 "best_fit_result.json"):
        assert (out / "run" / name).stat().st_size > 0, name
    # the chain is emcee's HDF5 backend
    backend = emcee.backends.HDFBackend(str(out / "run" / "chain.h5"), read_only=True)
    assert backend.iteration == s["diagnostics"]["steps"]
    assert backend.shape == (32, 3)


def test_emulator_error_is_measured_and_small(recovered):
    _, result = recovered
    fm = result.summary["forward_model"]
    h = fm["holdout"]
    assert h["points"] == 8 and fm["holdout_photons"] == 4 * fm["photons"]
    # the propagated Monte Carlo variance is right within a factor 3 in sd; no extra relative error was needed
    assert 1.0 <= fm["error_inflation"]["shape_per_bin"] < 3.0 and 1.0 <= fm["error_inflation"]["level"] < 3.0
    assert fm["relative_error"] == {"shape_per_bin": 0.0, "level": 0.0}
    # band totals: the worst hold-out point within 4 sigma of the (inflated) Monte Carlo noise
    assert h["band_total_relative_error_max"] < 4 * fm["error_inflation"]["level"] * h["band_total_relative_noise_rms"]
    # the design spans the prior box widened by 10% of its width on each side (log10 c: 1 decade, mu_s: 1 decade)
    np.testing.assert_allclose(fm["design_box"]["low"], [np.log10(3e-6) - 0.1, np.log10(5.0) - 0.1])


def test_resume_reuses_simulations_and_chain(recovered):
    out, first = recovered
    spec = recovery_spec(sampler={"seed": 1, "max_steps": first.summary["diagnostics"]["steps"] + 200,
                                  "tau_rtol": 1e-9})
    again = calibrate(spec, out / "data.csv", out / "run")
    s = again.summary
    assert s["forward_model"]["simulations_this_run"] == 1  # only the best fit
    assert s["sampler"]["resumed_from_step"] == first.summary["diagnostics"]["steps"]
    assert s["diagnostics"]["steps"] == first.summary["diagnostics"]["steps"] + 200
    assert not s["diagnostics"]["converged"]  # tau cannot be stable to 1e-9: the step cap stops it


def test_concentration_scale_degeneracy_gives_a_wide_posterior(tmp_path):
    """Dilute limit (absorbance <= 0.05): the fluorescence grows linearly with concentration and its shape does
    not change, so with an unknown scale the data cannot tell the concentration; the posterior must fill the prior
    (in log10 c: 1 decade) instead of claiming a precision. With the scale known, the same data pin it down."""
    spec = {"scene": dilute_slab(), "observable": {"detector": "top", "signal": "fluorescence",
                                                   "range_nm": [480.0, 620.0]},
            "parameters": [{"name": "conc", "path": "medium.fluorophores.0.concentration_M",
                            "prior": {"kind": "log_uniform", "low": 1e-7, "high": 1e-6}}],
            "instrument": {"scale": "free"}, "sampler": {"seed": 2},
            "forward_model": {"design_points": 16, "holdout_points": 4, "photons": 200_000}}
    text, _ = synthetic(spec, [3e-7], scale=1e6, seed=5, photons=1_000_000, signal="fluorescence", lo=480, hi=620,
                        rel=0.02, floor=0.02)
    data = parse_lab_data(text)
    model = load_spec(spec)
    from simulator.calibration.labdata import select
    from simulator.calibration.run import _window

    g = model.scene.spectral_grid
    sel = select(data, detector="top", grid_lo_nm=g.start_nm, grid_hi_nm=g.stop_nm, range_nm=(480, 620),
                 shift_margin_nm=0, n_parameters=2)
    bundle = build_forward_model(model, data, _window(model, sel, 0.0))
    free = calibrate(spec, data, forward_model=bundle).summary
    c = free["parameters"]["conc"]
    width = np.log10(c["p97_5"] / c["p2_5"])
    assert width > 0.8, c  # the prior's 95% interval spans 0.95 decades
    assert free["diagnostics"]["converged"]
    known = dict(spec, instrument={"scale": "fixed", "scale_value": 1e6})
    fixed = calibrate(known, data, forward_model=bundle).summary
    c = fixed["parameters"]["conc"]
    assert np.log10(c["p97_5"] / c["p2_5"]) < 0.1, c
    assert c["p2_5"] <= 3e-7 <= c["p97_5"]


def test_noise_level_shift_and_background(tmp_path):
    """Data without sigma (the noise level is sampled), shifted by 1.5 nm, on a background: all recovered."""
    spec = recovery_spec(instrument={"scale": "free", "background": "free", "wavelength_shift": "free",
                                     "shift_prior": {"kind": "uniform", "low": -3.0, "high": 3.0}},
                         observable={"detector": "top", "signal": "total", "range_nm": [464.0, 636.0]})
    spec["parameters"] = spec["parameters"][:1]
    spec["scene"]["medium"]["scattering_per_cm"] = TRUTH["mus"]
    text, noise = synthetic(spec, [TRUTH["conc"]], scale=TRUTH["scale"], seed=4, photons=100_000, rel=0.0,
                            floor=0.01, shift_nm=1.5, background=50.0, with_sigma=False)
    s = calibrate(spec, parse_lab_data(text)).summary
    for name, value in (("conc", TRUTH["conc"]), ("scale", TRUTH["scale"]), ("wavelength_shift_nm", 1.5),
                        ("background", 50.0), ("noise_sigma", noise)):
        assert inside(s, name, value), (name, value, s["parameters"][name])
    assert s["diagnostics"]["converged"]


def test_smoother_matches_scipy_rbf():
    from scipy.interpolate import RBFInterpolator

    rng = np.random.default_rng(0)
    u, y, x = rng.random((30, 2)), rng.random((30, 3)), rng.random((5, 2))
    for kernel, degree in (("thin_plate_spline", 1), ("cubic", 1), ("quintic", 2), ("linear", 0)):
        for s in (0.0, 1e-3):
            ref = RBFInterpolator(u, y, kernel=kernel, degree=degree, smoothing=s)(x)
            w = Smoother(u, kernel, degree, s).weights(x)
            np.testing.assert_allclose(w @ y, ref, rtol=1e-8, atol=1e-8)
            np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)


def test_rank_one_likelihood_matches_dense_algebra():
    rng = np.random.default_rng(1)
    r, d, u = rng.normal(size=(3, 7)), rng.uniform(0.5, 2, (3, 7)), rng.normal(size=(3, 7))
    a = np.array([0.0, 0.3, 2.0])
    chi2, logdet = rank1_gaussian(r, d, u, a)
    for k in range(3):
        c = np.diag(d[k]) + a[k] * np.outer(u[k], u[k])
        assert chi2[k] == pytest.approx(r[k] @ np.linalg.solve(c, r[k]), rel=1e-10)
        assert logdet[k] == pytest.approx(np.linalg.slogdet(c)[1], rel=1e-10)


def test_written_data_round_trips(tmp_path):
    write_lab_data(tmp_path / "d.csv", [500.0, 501.0], [1.5, -2.0], [0.1, 0.2], comments=["made here"])
    d = parse_lab_data((tmp_path / "d.csv").read_text())
    assert d.wavelength_nm.tolist() == [500.0, 501.0] and d.value.tolist() == [1.5, -2.0]
    assert d.sigma.tolist() == [0.1, 0.2]


@pytest.mark.slow
def test_coverage_over_many_data_sets():
    """Simulation-based calibration: 20 truths drawn from the prior (concentration, scattering and scale), one
    synthetic data set each. A calibrated posterior covers the truth with its central 68% and 95% intervals at
    those rates on average over the prior (at one fixed truth it need not: where the data leave a ridge the prior
    bounds, intervals over-cover). Binomial bounds: 8..19 of 20 for 68%, >= 16 of 20 for 95% (each side a
    1-in-50-or-rarer failure for a calibrated posterior), per parameter; the counts are printed."""
    spec = recovery_spec()
    model = load_spec(spec)
    first, _ = synthetic(spec, [TRUTH["conc"], TRUTH["mus"]], scale=TRUTH["scale"], seed=100, photons=100_000)
    data = parse_lab_data(first)
    from simulator.calibration.labdata import select
    from simulator.calibration.run import _window

    g = model.scene.spectral_grid
    sel = select(data, detector="top", grid_lo_nm=g.start_nm, grid_hi_nm=g.stop_nm, range_nm=(460, 640),
                 shift_margin_nm=0, n_parameters=3)
    bundle = build_forward_model(model, data, _window(model, sel, 0.0))
    hits68 = dict.fromkeys(TRUTH, 0)
    hits95 = dict.fromkeys(TRUTH, 0)
    n = 20
    rng = np.random.default_rng(20240605)
    for seed in range(100, 100 + n):
        truth = {"conc": 10 ** rng.uniform(np.log10(3e-6), np.log10(3e-5)),
                 "mus": 10 ** rng.uniform(np.log10(5.0), np.log10(50.0)), "scale": 10 ** rng.uniform(3, 5)}
        text, _ = synthetic(spec, [truth["conc"], truth["mus"]], scale=truth["scale"], seed=seed, photons=100_000)
        s = calibrate(recovery_spec(sampler={"seed": seed}), parse_lab_data(text), forward_model=bundle).summary
        for name, value in truth.items():
            hits68[name] += inside(s, name, value, "p16", "p84")
            hits95[name] += inside(s, name, value)
    print(f"coverage over {n} data sets: 68% intervals {hits68}, 95% intervals {hits95}")
    for name in TRUTH:
        assert hits95[name] >= 16, (name, hits68, hits95)
        assert 8 <= hits68[name] <= 19, (name, hits68, hits95)
