"""Issue 15: checks that a correct simulation passes at any photon count, and that still catch errors.

What is tested
--------------
* The issue's scenes (:mod:`check_scenes`): the two-dye cascade cube and the 1 M EGFP cuvette with glass walls,
  at 2e5 and 2e6 photons (2e7 under ``slow``), pass or are ``not_assessable`` with the reason the issue names
  (cascades, light guided by the walls); no assessable check fails. The references are the issue's: independent
  Monte Carlo codes and closed forms confirmed these simulations within 4 sigma, so a failed check there is a
  false failure.
* The better expectation (straight-path model) against the first-order estimate it replaces: on the cascade cube's
  side faces dye D's detected centroid shift (issue: 16.3 deg angle, -5.3 nm here) is closer to the new expected
  value than to the first-order one, by a margin far beyond the Monte Carlo error.
* Mutations (a lowering broken by monkeypatching ``simulator.api.lower_scene``, or a result post-processed) fail
  the matching check at 2e5 photons: emission sampled from the wrong spectrum (spectral agreement), the quantum
  yield applied twice (the two-sided QY check), the Stokes energy dropped (expected Stokes loss, or the energy
  ledger where it no longer closes), a ledger category lost (ledger closure).
* Verdict counts: ``assessable`` + ``not_assessable`` cover every check, ``passed`` is False exactly when an
  assessable check failed; results stored before CHECKS_VERSION 2 still load (verdicts from ``passed``).
"""

from __future__ import annotations

import numpy as np
import pytest
from check_scenes import cascade_cube, dilute_cube, egfp_molar_cuvette

from simulator import api, simulate
from simulator.checks import CHECKS_VERSION, Checks, run_checks
from simulator.lower import lower_scene
from simulator.result import SimulationResult
from simulator.scene import Scene

STOKES_EXPECTED = "Stokes loss = emission events x mean energy lost"
SIDE_FACES = ("-y", "+y", "-z", "+z")


def _no_false_failure(c: Checks) -> None:
    failed = [e.name for e in c.energy if e.verdict == "failed"]
    failed += [(s.detector, s.fluorophore, s.threshold) for s in c.spectral if s.verdict == "failed"]
    assert not failed and c.passed and c.failed == 0, failed
    assert c.assessable > 0 and c.version == CHECKS_VERSION
    for s in c.spectral:
        assert s.model, s
        if s.verdict == "not_assessable":
            assert s.reason, s


def _entry(c: Checks, detector: str, fluorophore: str):
    (s,) = [s for s in c.spectral if s.detector == detector and s.fluorophore == fluorophore]
    return s


# ------------------------------------------------------------------------------------------- the issue's scenes
@pytest.mark.parametrize("photons", [200_000, 2_000_000])
def test_cascade_cube_passes(photons):
    r = simulate(cascade_cube(photons, seed=3))
    c = r.checks
    _no_false_failure(c)
    for face in ("-x", "+x", *SIDE_FACES):
        d = _entry(c, face, "D")
        assert d.verdict == "passed", d
        # dye A is excited only by D's fluorescence (cascades): its emission sites are not on the beam
        a = _entry(c, face, "A")
        assert a.verdict == "not_assessable" and "cascades" in a.reason, a
    assert c.not_assessable >= 6


def test_cascade_cube_better_expectation_than_first_order():
    """Side faces, dye D: the straight-path expectation (oblique rays included) against the first-order estimate
    (perpendicular distance from the mean excitation point) of CHECKS_VERSION 1, which the issue found 2.7 deg
    too small in angle."""
    c = simulate(cascade_cube(2_000_000, seed=4)).checks
    for face in SIDE_FACES:
        d = _entry(c, face, "D")
        new = abs(d.centroid_shift_nm - d.expected_centroid_shift_nm)
        old = abs(d.centroid_shift_nm - d.first_order_centroid_shift_nm)
        print(f"\n{face}: measured {d.centroid_shift_nm:.3f} +- {d.centroid_shift_nm_stderr:.3f} nm, straight path "
              f"{d.expected_centroid_shift_nm:.3f} (model +- {d.model_centroid_uncertainty_nm:.3f}), first order "
              f"{d.first_order_centroid_shift_nm:.3f}; angle {d.spectral_angle_deg:.2f} deg, expected "
              f"{d.expected_spectral_angle_deg:.2f}")
        assert new <= 4 * d.centroid_shift_nm_stderr + d.model_centroid_uncertainty_nm
        assert old > 10 * d.centroid_shift_nm_stderr and old > 3 * new
        assert abs(d.spectral_angle_deg - d.expected_spectral_angle_deg) < 1.0


@pytest.mark.parametrize("photons", [200_000, 2_000_000])
def test_egfp_molar_cuvette_passes_or_is_not_assessable(photons):
    c = simulate(egfp_molar_cuvette(photons)).checks
    _no_false_failure(c)
    # unlimited fluorescence events and EGFP reabsorbing its emission: cascades, not assessable
    for s in c.spectral:
        assert s.verdict == "not_assessable" and "cascades" in s.reason, s
    # the energy books are assessed: ledgers, detectors, Stokes bound, QY both ways
    assert sum(e.verdict == "passed" for e in c.energy) >= 8


@pytest.mark.parametrize("photons", [200_000, 2_000_000])
def test_egfp_molar_cuvette_single_event(photons):
    """With one fluorescence event per photon the straight-path model applies on the entry face; the light reaching
    the side face passes through the glass walls around the liquid (transmission e^-390 through it: with the walls
    removed the side face receives nothing), which the model can only bracket: not assessable."""
    scene = egfp_molar_cuvette(photons)
    scene["max_fluorescence_events"] = 1
    c = simulate(scene).checks
    _no_false_failure(c)
    front = _entry(c, "front", "egfp")
    assert front.verdict == "passed", front
    side = _entry(c, "side", "egfp")
    assert side.verdict == "not_assessable" and "walls" in side.reason, side
    assert any(x.verdict == "passed" for x in c.energy if x.name == STOKES_EXPECTED)
    no_walls = simulate({**egfp_molar_cuvette(photons, walls=False), "max_fluorescence_events": 1})
    assert no_walls.detectors["side"].fluorescence_total == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("which", ["cascade", "egfp", "egfp_single", "dilute"])
def test_issue_scenes_at_2e7(which):
    scene = {"cascade": cascade_cube, "egfp": egfp_molar_cuvette, "egfp_single": egfp_molar_cuvette,
             "dilute": dilute_cube}[which](20_000_000, seed=5)
    if which == "egfp_single":
        scene["max_fluorescence_events"] = 1
    _no_false_failure(simulate(scene).checks)


# ------------------------------------------------------------------------------------------- mutations
@pytest.fixture(scope="module")
def dilute():
    scene = Scene.model_validate(dilute_cube(200_000, seed=7))
    r = simulate(scene)
    _no_false_failure(r.checks)
    assert all(s.verdict == "passed" for s in r.checks.spectral) and len(r.checks.spectral) == 3
    assert all(e.verdict == "passed" for e in r.checks.energy), r.checks.energy  # every check assessable here
    return scene, r


def _mutated(monkeypatch, scene: Scene, change) -> SimulationResult:
    """Simulate ``scene`` with its lowering changed by ``change(ki)``; the checks are then recomputed from the scene
    (a correct lowering), as a stored result is checked again."""
    def broken(s):
        return change(lower_scene(s))

    monkeypatch.setattr(api, "lower_scene", broken)
    r = simulate(scene)
    monkeypatch.undo()
    return r


def _failed(c: Checks) -> set[str]:
    return {e.name for e in c.energy if e.verdict == "failed"}


def test_mutation_emission_from_the_wrong_spectrum(monkeypatch, dilute):
    scene, _good = dilute
    # emission drawn from the dye's spectrum moved 10 bins (20 nm) to the red
    r = _mutated(monkeypatch, scene, lambda ki: ki._replace(
        emission_cdf=np.concatenate([np.zeros((1, 10)), ki.emission_cdf[:, :-10]], axis=1)))
    c = run_checks(scene, r)
    for s in c.spectral:
        assert s.verdict == "failed", s
    assert not c.passed and c.failed >= 3


def test_mutation_quantum_yield_applied_twice(monkeypatch, dilute):
    scene, _good = dilute
    r = _mutated(monkeypatch, scene, lambda ki: ki._replace(quantum_yield=ki.quantum_yield ** 2))
    c = run_checks(scene, r)
    assert "fluorophore 'dye': emitted >= quantum yield x absorbed that could re-emit" in _failed(c)
    assert not c.passed


def test_mutation_stokes_energy_dropped(dilute):
    scene, good = dilute
    # the emitted photon keeps the absorbed photon's energy: no Stokes loss, the energy escapes instead (the ledger
    # still closes)
    bad = good.model_copy(deep=True)
    bad.energy_ledger["escaped_other"] += bad.energy_ledger["stokes_loss"]
    bad.energy_ledger["stokes_loss"] = 0.0
    c = run_checks(scene, bad)
    assert _failed(c) == {STOKES_EXPECTED} and not c.passed
    # the Stokes energy lost from the books altogether: the energy ledger no longer closes
    bad = good.model_copy(deep=True)
    bad.energy_ledger["stokes_loss"] = 0.0
    assert "energy ledger closes" in _failed(run_checks(scene, bad))


@pytest.mark.parametrize("ledger,key", [("ledger", "absorbed"), ("ledger", "T_unscattered"),
                                        ("energy_ledger", "absorbed"), ("energy_ledger", "stokes_loss")])
def test_mutation_ledger_category_lost(dilute, ledger, key):
    scene, good = dilute
    bad = good.model_copy(deep=True)
    assert getattr(bad, ledger)[key] > 1e-6
    del getattr(bad, ledger)[key]
    c = run_checks(scene, bad)
    assert ("photon ledger closes" if ledger == "ledger" else "energy ledger closes") in _failed(c)
    assert not c.passed


# ------------------------------------------------------------------------------------------- verdicts
def test_verdict_counts_and_stored_results(dilute):
    _scene, r = dilute
    c = r.checks
    n_checks = len(c.energy) + len(c.spectral) + sum("not assessed" in x for x in c.notes)
    assert c.assessable + c.not_assessable == n_checks
    # a result whose spectra are all unassessable says so: assessable counts the energy checks only
    cascade = simulate(egfp_molar_cuvette(50_000)).checks
    assert cascade.assessable == sum(e.verdict != "not_assessable" for e in cascade.energy)
    # results stored by CHECKS_VERSION 1 (no verdicts) still load, with verdicts from their pass flags
    old = r.checks.model_dump()
    for x in old["energy"] + old["spectral"]:
        for k in ("verdict", "model", "model_uncertainty", "reason"):
            x.pop(k, None)
    old["energy"][0]["passed"] = False
    for k in ("assessable", "failed", "not_assessable", "version"):
        old.pop(k)
    loaded = Checks.model_validate(old)
    assert loaded.version == 1 and loaded.energy[0].verdict == "failed" and loaded.energy[1].verdict == "passed"
