"""The validation checks attached to every result (``result.checks``, :mod:`simulator.checks`).

What is tested
--------------
* Correct scenes pass: the fluorescein example, a clear index-matched cuvette with a dilute dye, a scattering slab
  without fluorophores. Every check states its threshold.
* The energy checks are not vacuous: copies of a real result with one ledger / detector / fluorophore value made
  wrong (by more than the stated tolerance) fail exactly that check, and ``checks.passed`` becomes False; values
  inside the tolerance still pass.
* Spectral agreement: in a dilute case the detected fluorescence matches the dye's emission within the stated
  Monte Carlo uncertainty; a wrong reference spectrum (the emission shifted by 30 nm) fails.
* Inner filter: at high concentration with overlapping absorption and emission, the detected spectrum is red
  shifted, significantly, by about the first-order estimate the checks compute.
* The bootstrap standard error of the centroid shift is calibrated against the spread over independent seeds.
* Too few detected fluorescence photons give a note, not a failed check.

Statistical assertions are tied to the standard errors the checks report (4 sigma, fixed seeds), except the
seed-to-seed calibration, whose bound comes from the chi-square distribution of a sample sd.

Setting of the synthetic scenes: a clear (non-scattering) cuvette, index-matched everywhere (no Fresnel
reflection), a pencil beam at 450 nm along +x through the centre, a dye with Gaussian extinction and emission.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from simulator import simulate
from simulator.checks import MIN_COUNTS, N_SIGMA, Checks, run_checks
from simulator.lower import lower_scene
from simulator.result import SimulationResult
from simulator.scene import Scene

STOKES_EXPECTED = "Stokes loss = emission events x mean energy lost"

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "fluorescein_cuvette.json"
GRID = {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 2.0}
STEP = GRID["step_nm"]
LAMBDA_X = 450.0


# ---------------------------------------------------------------------------- scene helpers
def _gauss(centre: float, sigma: float, peak: float = 1.0) -> tuple[list[float], list[float]]:
    w = np.arange(400.0, 700.0 + 0.5, 1.0)
    return w.tolist(), (peak * np.exp(-0.5 * ((w - centre) / sigma) ** 2)).tolist()


def _cuvette(*, size=(1.0, 1.0, 1.0), conc: float, eps_peak: float = 1.0e4, ext=(450.0, 30.0), em=(560.0, 20.0),
             qy: float = 1.0, detectors=None, photons: int = 100_000, seed: int = 1, n: float = 1.33,
             walls: bool = True) -> dict:
    """Clear cuvette, index-matched (medium, walls and outside all of index ``n``), Gaussian dye spectra."""
    wx, ex = _gauss(*ext, peak=eps_peak)
    wm, m = _gauss(*em)
    geometry = {"kind": "cuvette", "inner_size_cm": list(size), "n_medium": n, "n_outside": n}
    if walls:
        geometry.update(wall_thickness_cm=0.125, n_wall=n)
    return {
        "geometry": geometry,
        "medium": {"fluorophores": [{
            "name": "dye", "concentration_M": conc, "quantum_yield": qy,
            "extinction": {"wavelength_nm": wx, "per_M_per_cm": ex},
            "emission": {"wavelength_nm": wm, "relative": m},
        }]},
        "source": {"kind": "pencil", "wavelength_nm": LAMBDA_X},
        "detectors": detectors if detectors is not None else [{"name": "side", "face": "+y"},
                                                              {"name": "transmitted", "face": "+x"}],
        "spectral_grid": GRID,
        "photons": photons,
        "seed": seed,
    }


def _dilute_thin(photons: int, seed: int = 1) -> dict:
    """A ~ 0.01 along the 1 cm beam path (eps 1e4 at 450 nm, c = 1e-6 M); the cuvette is 0.2 cm thin in y so the
    +y face collects ~40% of the fluorescence (a 1 cm cube would give 1/6, needing ~3x the photons). Extinction
    at the emission band (560 +- 20 nm) is < 0.2% of the peak: reabsorption is negligible."""
    return _cuvette(size=(1.0, 0.2, 1.0), conc=1.0e-6, photons=photons, seed=seed)


def _slab() -> dict:
    return {
        "geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.4},
        "medium": {"absorption_per_cm": 1.0, "scattering_per_cm": 100.0, "anisotropy": 0.9},
        "source": {"kind": "pencil", "wavelength_nm": 633.0},
        "detectors": [{"name": "top", "face": "top"}, {"name": "bottom", "face": "bottom"}],
        "spectral_grid": {"start_nm": 600.0, "stop_nm": 700.0, "step_nm": 1.0},
        "photons": 50_000,
        "seed": 5,
    }


def _example_scene(photons: int = 200_000) -> Scene:
    s = Scene.model_validate_json(EXAMPLE.read_text())
    return Scene.model_validate({**s.model_dump(), "photons": photons})


def _check(checks: Checks, name: str):
    found = [c for c in checks.energy if c.name == name]
    assert len(found) == 1, (name, [c.name for c in checks.energy])
    return found[0]


def _entry(checks: Checks, detector: str, fluorophore: str = "dye"):
    found = [s for s in checks.spectral if s.detector == detector and s.fluorophore == fluorophore]
    assert len(found) == 1, (detector, fluorophore, [(s.detector, s.fluorophore) for s in checks.spectral])
    return found[0]


def _failed(checks: Checks) -> set[str]:
    return {c.name for c in checks.energy if not c.passed}


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def example():
    scene = _example_scene()
    return scene, simulate(scene)


@pytest.fixture(scope="module")
def dilute_cube():
    scene = Scene.model_validate(_cuvette(conc=5.0e-6, photons=100_000, seed=2))  # A = 0.05 along the beam
    return scene, simulate(scene)


@pytest.fixture(scope="module")
def slab():
    scene = Scene.model_validate(_slab())
    return scene, simulate(scene)


@pytest.fixture(scope="module")
def dilute_thin():
    scene = Scene.model_validate(_dilute_thin(300_000))
    return scene, simulate(scene)


# ---------------------------------------------------------------------------- 1. correct scenes pass
@pytest.mark.parametrize("which", ["example", "dilute_cube", "slab"])
def test_correct_scenes_pass(which, request):
    scene, r = request.getfixturevalue(which)
    c = r.checks
    assert isinstance(c, Checks)
    assert c.passed, c.model_dump()
    assert all(e.verdict != "failed" for e in c.energy), [e for e in c.energy if e.verdict == "failed"]
    assert all(s.passed for s in c.spectral), [s for s in c.spectral if not s.passed]
    # every energy check is present (2 ledgers, one per detector, Stokes >= 0; with fluorophores the expected Stokes
    # loss and two per fluorophore)
    nf = len(scene.medium.fluorophores)
    assert len(c.energy) == 2 + len(scene.detectors) + 1 + (1 + 2 * nf if nf else 0)
    assert c.assessable == sum(e.verdict != "not_assessable" for e in c.energy) + len(c.spectral)
    for e in c.energy:
        assert e.threshold and math.isfinite(e.value) and e.stderr >= 0
    if which == "slab":
        assert c.spectral == [] and c.notes == []  # no fluorophore: nothing to compare
    else:
        # the detectors tested here all see >= MIN_COUNTS fluorescence photons: one entry per detector and dye
        assert {(s.detector, s.fluorophore) for s in c.spectral} == {
            (d.name, f.name) for d in scene.detectors for f in scene.medium.fluorophores}
    for s in c.spectral:
        # the threshold text states the rule and the numeric tolerances it applied
        assert "sigma" in s.threshold and "centroid" in s.threshold and "angle" in s.threshold
        tol_nm = float(re.search(r"\(= ([0-9.e+-]+) nm\)", s.threshold).group(1))
        tol = N_SIGMA * s.centroid_shift_nm_stderr + s.model_centroid_uncertainty_nm
        assert tol_nm == pytest.approx(tol, rel=2e-3)
        assert s.model and s.verdict == "passed"
        assert re.search(r"\(= [0-9.e+-]+ deg\)", s.threshold)
        assert s.counts >= MIN_COUNTS
    # the checks read only the scene and the result: checking a stored (JSON round-tripped) result again gives
    # the same checks (the bootstrap is seeded by the scene's seed)
    stored = SimulationResult.model_validate_json(r.model_dump_json())
    assert stored.checks == c
    assert run_checks(scene, stored) == c


def test_detector_energy_value_is_the_ledger_fraction(example, slab):
    """The detected-energy value is the fraction of the launched energy: for a whole-face detector on the face
    opposite the entry it is the T_unscattered + T_diffuse energy (bins are tallied at the bin centre, and the
    488 / 633 nm lines are bin centres, so the two agree to rounding)."""
    for (_scene, r), det, parts in ((example, "transmitted", ("T_unscattered", "T_diffuse")),
                                    (slab, "bottom", ("T_unscattered", "T_diffuse")),
                                    (slab, "top", ("R_specular", "R_diffuse"))):
        value = _check(r.checks, f"detector '{det}': detected energy <= emitted energy").value
        assert value == pytest.approx(sum(r.energy_ledger[k] for k in parts), abs=1e-9), (det, value)


def test_detector_check_passes_for_a_line_off_the_bin_centre():
    """A correct scene: a clear, non-absorbing, index-matched cuvette passes all the light (T_unscattered = 1, energy
    ledger exactly 1) to a whole-face detector on +x. The line (450.9 nm) is not a bin centre (450 nm bin,
    449-451 nm): the detected energy must still be the launched energy, not 450.9 / 450 of it."""
    scene = Scene.model_validate({
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.33, "n_outside": 1.33},
        "source": {"kind": "pencil", "wavelength_nm": 450.9},
        "detectors": [{"name": "transmitted", "face": "+x"}],
        "spectral_grid": GRID, "photons": 10_000, "seed": 1,
    })
    r = simulate(scene)
    assert r.ledger["T_unscattered"] == 1.0 and r.energy_ledger["T_unscattered"] == pytest.approx(1.0, abs=1e-12)
    chk = _check(r.checks, "detector 'transmitted': detected energy <= emitted energy")
    assert chk.value == pytest.approx(r.energy_ledger["T_unscattered"], abs=1e-9), chk
    assert chk.passed and r.checks.passed, chk


# ---------------------------------------------------------------------------- 2. energy checks fail
def test_ledger_checks_fail_when_the_ledger_does_not_close(example):
    scene, r = example
    assert run_checks(scene, r).passed

    bad = r.model_copy(deep=True)
    bad.ledger["absorbed"] += 1e-6
    c = run_checks(scene, bad)
    assert _failed(c) == {"photon ledger closes"} and not c.passed
    assert _check(c, "photon ledger closes").value == pytest.approx(1 + 1e-6, abs=1e-12)

    bad = r.model_copy(deep=True)
    bad.energy_ledger["absorbed"] += 1e-6
    c = run_checks(scene, bad)
    assert _failed(c) == {"energy ledger closes"} and not c.passed

    # below the stated tolerance (1e-9: rounding) the ledgers still close
    ok = r.model_copy(deep=True)
    ok.ledger["absorbed"] += 1e-11
    ok.energy_ledger["absorbed"] -= 1e-11
    assert run_checks(scene, ok).passed

    # the sub-category fluorescence_escaped is not part of the sum
    ok = r.model_copy(deep=True)
    ok.ledger["fluorescence_escaped"] += 0.1
    ok.energy_ledger["fluorescence_escaped"] += 0.1
    assert run_checks(scene, ok).passed


def test_detector_check_fails_when_more_energy_is_detected_than_emitted(example):
    scene, r = example
    name = "detector 'transmitted': detected energy <= emitted energy"
    orig = _check(r.checks, name)
    assert orig.value < 1 and orig.stderr > 0
    for excess_sigma, should_pass in ((20.0, False), (2.0, True)):
        bad = r.model_copy(deep=True)
        k = (1.0 + excess_sigma * orig.stderr) / orig.value
        det = bad.detectors["transmitted"]
        # scale the whole spectrum (elastic and fluorescence alike), so every photon keeps its energy
        det.photons_per_nm = [k * v for v in det.photons_per_nm]
        det.fluorescence_photons_per_nm = [k * v for v in det.fluorescence_photons_per_nm]
        c = run_checks(scene, bad)
        chk = _check(c, name)
        assert chk.value == pytest.approx(1.0 + excess_sigma * orig.stderr, rel=1e-9)
        assert chk.stderr == pytest.approx(orig.stderr, rel=1e-12)
        assert chk.passed is should_pass, (excess_sigma, chk)
        assert c.passed is should_pass
        assert _failed(c) == (set() if should_pass else {name})  # the other detector is unaffected


def test_negative_stokes_loss_fails(example):
    scene, r = example
    se = r.energy_ledger_stderr["stokes_loss"]
    assert se > 0
    for sigma, should_pass in ((-10.0, False), (-3.0, True)):
        bad = r.model_copy(deep=True)
        old = bad.energy_ledger["stokes_loss"]
        bad.energy_ledger["stokes_loss"] = sigma * se
        bad.energy_ledger["absorbed"] += old - sigma * se  # keep the energy ledger closed: only Stokes is wrong
        c = run_checks(scene, bad)
        assert _check(c, "energy ledger closes").passed
        chk = _check(c, "Stokes loss is non-negative")
        assert chk.value == pytest.approx(sigma * se) and chk.stderr == pytest.approx(se)
        assert chk.passed is should_pass
        assert c.passed is (should_pass and STOKES_EXPECTED not in _failed(c))
        # the expected-Stokes check (where assessable) fails too: the loss no longer matches the emissions
        assert _failed(c) - {STOKES_EXPECTED} == (set() if should_pass else {"Stokes loss is non-negative"})


def test_fluorophore_emitting_more_than_its_quantum_yield_allows_fails(example):
    scene, r = example
    f = scene.medium.fluorophores[0]
    name = f"fluorophore '{f.name}': emitted <= quantum yield x absorbed"
    t = r.fluorophores[f.name]
    err = math.hypot(t.emitted_stderr, f.quantum_yield * t.absorbed_stderr)
    assert err > 0
    for sigma, should_pass in ((10.0, False), (3.0, True)):
        bad = r.model_copy(deep=True)
        bad.fluorophores[f.name].emitted = f.quantum_yield * t.absorbed + sigma * err
        c = run_checks(scene, bad)
        chk = _check(c, name)
        assert chk.value == pytest.approx(sigma * err) and chk.stderr == pytest.approx(err)
        assert chk.passed is should_pass
        assert c.passed is should_pass
        assert _failed(c) - {STOKES_EXPECTED} == (set() if should_pass else {name})


# ---------------------------------------------------------------------------- 3. spectral agreement
def test_dilute_spectrum_agrees_with_the_emission(dilute_thin):
    scene, r = dilute_thin
    s = _entry(r.checks, "side")
    print(f"\ndilute: counts {s.counts}, centroid shift {s.centroid_shift_nm:.3f} +- {s.centroid_shift_nm_stderr:.3f}"
          f" nm (expected {s.expected_centroid_shift_nm:.4f}), peak shift {s.peak_shift_nm:g} +- "
          f"{s.peak_shift_nm_stderr:.2f} nm, angle {s.spectral_angle_deg:.2f} +- {s.spectral_angle_deg_stderr:.2f} deg"
          f" (noise floor {s.spectral_angle_noise_floor_deg:.2f})")
    assert s.counts >= 2000
    # no reabsorption to speak of: the expected inner-filter shift is far below a bin
    assert abs(s.expected_centroid_shift_nm) < 0.05
    assert abs(s.centroid_shift_nm) <= 4 * s.centroid_shift_nm_stderr + 0.5 * STEP
    assert abs(s.peak_shift_nm) <= 4 * s.peak_shift_nm_stderr + 0.5 * STEP
    # Monte Carlo noise alone: the angle is about the noise floor at these counts (two-sided)
    assert abs(s.spectral_angle_deg - s.spectral_angle_noise_floor_deg) <= 4 * s.spectral_angle_deg_stderr
    # the noise floor of a multinomial sample of the emission: angle ~ sqrt(sum p (1-p) / N) / |p| radians
    e = np.diff(np.concatenate(([0.0], lower_scene(scene).emission_cdf[0])))
    floor = math.degrees(math.sqrt((1 - (e * e).sum()) / s.counts) / math.sqrt((e * e).sum()))
    assert s.spectral_angle_noise_floor_deg == pytest.approx(floor, rel=0.1)
    assert s.passed and r.checks.passed


def test_wrong_reference_spectrum_fails(dilute_thin):
    scene, r = dilute_thin
    # the same scene, but the dye's emission (560 nm) is said to be at 590 nm
    wm, m = _gauss(590.0, 20.0)
    wrong = scene.model_dump()
    wrong["medium"]["fluorophores"][0]["emission"] = {"wavelength_nm": wm, "relative": m}
    wrong = Scene.model_validate(wrong)
    c = run_checks(wrong, r)
    # the energy books are still right, except that the Stokes loss no longer matches the (wrong) emission energies
    assert all(e.verdict != "failed" for e in c.energy if e.name != STOKES_EXPECTED)
    for det in ("side", "transmitted"):
        s = _entry(c, det)
        good = _entry(r.checks, det)
        assert good.passed
        print(f"\nwrong reference, {det}: centroid shift {s.centroid_shift_nm:.2f} +- "
              f"{s.centroid_shift_nm_stderr:.2f} nm, angle {s.spectral_angle_deg:.1f} deg; {s.threshold}")
        # the detected spectrum is 30 nm bluer than the (wrong) reference
        assert abs(s.centroid_shift_nm - (good.centroid_shift_nm - 30.0)) < 1e-3  # Gaussian tails cut at 700 nm
        assert abs(s.centroid_shift_nm + 30.0) <= 4 * s.centroid_shift_nm_stderr + 0.5 * STEP
        assert abs(s.peak_shift_nm + 30.0) <= 4 * s.peak_shift_nm_stderr + 0.5 * STEP
        assert s.spectral_angle_deg > 30.0
        assert not s.passed
    assert not c.passed


# ---------------------------------------------------------------------------- 4. inner filter
def test_inner_filter_red_shift():
    """Extinction and emission Gaussians 30 nm apart (peaks 500 and 530 nm, sd 25 nm): peak decadic absorbance
    6 / cm, so A = 3 at the extinction peak over the 0.5 cm from the beam axis to the +y face. Excitation at 450 nm
    (eps = e^-2 of the peak: A = 0.81 along the beam) is absorbed throughout the cuvette.

    The checks' expected shift is first-order: the emission filtered by Beer-Lambert exp(-mu_a L) along the
    straight distance L from the mean excitation point on the beam axis to the detector's face, scattering
    ignored. The simulation also has oblique paths to the face (longer: more red shift) and cascades (QY = 1:
    reabsorbed light is re-emitted nearer the face with the unfiltered spectrum: less red shift), so only
    agreement in size is asserted: measured / expected within a factor of 3 (the check's own tolerance is half
    the expected shift + 4 sigma + half a bin, and it passes too).
    """
    scene = Scene.model_validate(_cuvette(conc=6.0e-5, eps_peak=1.0e5, ext=(500.0, 25.0), em=(530.0, 25.0),
                                          qy=1.0, detectors=[{"name": "side", "face": "+y"}], photons=300_000,
                                          seed=4))
    r = simulate(scene)
    s = _entry(r.checks, "side")
    print(f"\ninner filter: counts {s.counts}, measured centroid shift {s.centroid_shift_nm:.2f} +- "
          f"{s.centroid_shift_nm_stderr:.2f} nm, first-order estimate {s.first_order_centroid_shift_nm:.2f} nm, ratio "
          f"{s.centroid_shift_nm / s.first_order_centroid_shift_nm:.3f}; peak shift {s.peak_shift_nm:g} +- "
          f"{s.peak_shift_nm_stderr:.2f} nm")
    assert s.centroid_shift_nm > 4 * s.centroid_shift_nm_stderr  # red shift, significant
    assert s.peak_shift_nm > 4 * s.peak_shift_nm_stderr
    assert s.first_order_centroid_shift_nm > 0
    # independent first-order estimate: L = 0.5 cm (beam axis at y = 0, face at y = 0.5)
    lam = scene.spectral_grid.centres_nm
    e = np.diff(np.concatenate(([0.0], lower_scene(scene).emission_cdf[0])))
    mu_a = math.log(10) * 6.0e-5 * 1.0e5 * np.exp(-0.5 * ((lam - 500.0) / 25.0) ** 2)
    fe = e * np.exp(-mu_a * 0.5)
    mine = (lam * fe).sum() / fe.sum() - (lam * e).sum() / e.sum()
    assert s.first_order_centroid_shift_nm == pytest.approx(mine, rel=1e-3)
    assert 1 / 3 <= s.centroid_shift_nm / s.first_order_centroid_shift_nm <= 3
    # QY = 1 with strong self-absorption: the dye's emissions are largely cascades, which the straight-path model
    # (emission from the excitation sites) does not follow: not assessable, and the verdict does not fail
    assert s.verdict == "not_assessable" and "cascades" in s.reason
    assert r.checks.passed


# ---------------------------------------------------------------------------- 5. bootstrap calibration
def test_centroid_stderr_is_calibrated_across_seeds():
    """Over 20 seeds the sample sd of the centroid shift, relative to the true sd, is sqrt(chi2_19 / 19): its
    0.5% and 99.5% quantiles are 0.600 and 1.425, so if the reported (bootstrap) standard error is right the ratio
    sd / mean(stderr) lies in [0.6, 1.45] with > 99% probability (the mean stderr itself varies by ~1%)."""
    lo, hi = math.sqrt(stats.chi2.ppf(0.005, 19) / 19), math.sqrt(stats.chi2.ppf(0.995, 19) / 19)
    assert 0.6 <= lo and hi <= 1.45
    shifts, errs, counts = [], [], []
    for seed in range(1, 21):
        r = simulate(_dilute_thin(50_000, seed=seed))
        s = _entry(r.checks, "side")
        shifts.append(s.centroid_shift_nm)
        errs.append(s.centroid_shift_nm_stderr)
        counts.append(s.counts)
    shifts, errs = np.array(shifts), np.array(errs)
    ratio = shifts.std(ddof=1) / errs.mean()
    print(f"\ncalibration: {np.mean(counts):.0f} counts per run, sd of centroid shift {shifts.std(ddof=1):.3f} nm, "
          f"mean stderr {errs.mean():.3f} nm, ratio {ratio:.3f}; mean shift {shifts.mean():.3f} nm")
    assert 0.6 <= ratio <= 1.45
    # and the shift is unbiased: the mean over seeds is within 4 standard errors of the mean of 0
    assert abs(shifts.mean()) <= 4 * shifts.std(ddof=1) / math.sqrt(shifts.size)


# ---------------------------------------------------------------------------- 6. too few photons
def test_too_few_fluorescence_photons_is_a_note_not_a_failure():
    scene = Scene.model_validate(_cuvette(conc=5.0e-6, photons=20_000, seed=3, detectors=[
        {"name": "side", "face": "+y"},
        {"name": "pinhole", "face": "+y", "aperture_radius_cm": 0.05, "acceptance_half_angle_deg": 5.0},
    ]))
    r = simulate(scene)
    c = r.checks
    assert c.passed
    assert all(e.passed for e in c.energy)
    assert [s.detector for s in c.spectral] == ["side"]
    assert len(c.notes) == 1 and "'pinhole'" in c.notes[0] and f"fewer than {MIN_COUNTS}" in c.notes[0]
    assert sum(r.detectors["pinhole"].fluorescence_photons_per_nm) * STEP * scene.photons < MIN_COUNTS


def test_min_counts_boundary(dilute_thin):
    """29 detected fluorescence photons are not assessed; 30 are (whatever the outcome)."""
    scene, r = dilute_thin
    n = r.provenance.photons
    counts = np.rint(np.asarray(r.detectors["side"].fluorescence_photons_per_nm) * n * STEP).astype(np.int64)
    rng = np.random.default_rng(0)
    for k in (MIN_COUNTS - 1, MIN_COUNTS):
        sub = rng.multivariate_hypergeometric(counts, k)
        bad = r.model_copy(deep=True)
        bad.detectors["side"].fluorescence_photons_per_nm = (sub / n / STEP).tolist()
        c = run_checks(scene, bad)
        assessed = [s for s in c.spectral if s.detector == "side"]
        noted = [x for x in c.notes if "'side'" in x]
        if k < MIN_COUNTS:
            assert not assessed and len(noted) == 1 and f"{k} fluorescence photons" in noted[0]
            assert c.passed
        else:
            assert len(assessed) == 1 and assessed[0].counts == k and not noted


def test_stokes_check_allows_emission_bluer_than_the_source():
    """A 301 nm line in a one-bin grid centred on 300 nm, with emission over 275-325 nm: fluorescence is tallied at
    the bin centre (bluer than the line), so the Stokes loss is legitimately negative (found by the hypothesis
    suite); the check allows the most such emission could gain, and passes."""
    from simulator import simulate

    scene = {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.33},
             "medium": {"fluorophores": [{"name": "d", "concentration_M": 1e-4, "quantum_yield": 1.0,
                                          "extinction": {"wavelength_nm": [250.0, 350.0], "per_M_per_cm": [1e4, 1e4]},
                                          "emission": {"wavelength_nm": [275.0, 300.0, 325.0],
                                                       "relative": [0.0, 1.0, 0.0]}}]},
             "source": {"kind": "pencil", "wavelength_nm": 301.0},
             "spectral_grid": {"start_nm": 300.0, "stop_nm": 300.0, "step_nm": 50.0}}
    r = simulate(scene, photons=5000, seed=1)
    assert r.energy_ledger["stokes_loss"] < 0
    check = next(c for c in r.checks.energy if c.name == "Stokes loss is non-negative")
    assert check.passed and "bluer than the absorbed light" in check.threshold
    assert r.checks.passed
