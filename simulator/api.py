"""The Python API: :func:`simulate` a scene, :func:`load_scene` from JSON, :func:`warmup` the kernels."""

from __future__ import annotations

import hashlib
import json
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numba
import numpy as np

from .camera import camera_results
from .checks import run_checks
from .estimators.elastic import WeightedTally, run_elastic
from .estimators.forward import Progress, run_forward
from .estimators.path_fluorescence import run_path_fluorescence
from .instrument import crop_path_estimates, crop_tally, recorded_spectra, run_scene
from .lower import lower_scene
from .result import (
    Provenance,
    SimulationResult,
    Tally,
    detector_spectra,
    fluorophore_tallies,
    ledgers,
    path_detector_spectra,
    work_per_photon,
)
from .planner import plan_scene
from .runners import LocalRunner, Runner, resolve_runner
from .scene import Scene
from .stopping import Stopping, rule_for


def package_version() -> str:
    """Installed version of fluorosim."""
    try:
        return version("fluorosim")
    except PackageNotFoundError:  # running from a source tree
        return "0+unknown"


def load_scene(source: str | Path | dict[str, Any] | Scene) -> Scene:
    """Validate a scene given as a model, a dict, a JSON string or a path to a JSON file."""
    if isinstance(source, Scene):
        return source
    if isinstance(source, dict):
        return Scene.model_validate(source)
    if isinstance(source, Path) or (isinstance(source, str) and not source.lstrip().startswith("{")):
        return Scene.model_validate_json(Path(source).read_text())
    return Scene.model_validate_json(source)


def scene_sha256(scene: Scene) -> str:
    """SHA-256 of the scene's canonical JSON (sorted keys, defaults included)."""
    canonical = json.dumps(scene.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _warnings_spectra(scene: Scene) -> list[str]:
    out = []
    used = scene.used_wavelengths_nm()
    lo, hi = float(used.min()), float(used.max())
    for f in scene.medium.fluorophores:
        if f.dye is None and not f.extinction.covers(lo, hi):
            out.append(
                f"fluorophore '{f.name}': extinction given for {f.extinction.wavelength_nm[0]:g}-"
                f"{f.extinction.wavelength_nm[-1]:g} nm, taken as 0 elsewhere in the used {lo:g}-{hi:g} nm"
            )
    for r in scene.records_used:
        if r.get("role") not in ("excitation", "absorption"):
            continue
        lo_r, hi_r = r["range_nm"]
        outside = used[(used < lo_r - 1e-9) | (used > hi_r + 1e-9)]
        if outside.size:
            out.append(
                f"{r['field']}: '{r['id']}' {r['role']} ({r['variant']}) is measured over {lo_r:g}-{hi_r:g} nm; "
                f"taken as 0 at {outside.size} used wavelengths ({outside.min():g}-{outside.max():g} nm)"
            )
    return out


def _warnings(scene: Scene, tally) -> list[str]:
    out = _warnings_spectra(scene)
    trunc = tally.truncated
    if trunc:
        out.append(
            f"{trunc} of {tally.photons} photons were truncated (more than {scene.max_interactions_per_photon} "
            "interactions, trapped by total internal reflection, or travelling parallel to an infinite slab); "
            "they are in ledger['truncated']"
        )
    return out


def _provenance(scene: Scene, photons: int, chunks: int, threads: int, runner: str = "local") -> Provenance:
    return Provenance(
        seed=scene.seed,
        photons=photons,
        chunks=chunks,
        chunk_photons=scene.chunk_photons,
        estimator=scene.estimator,
        version=package_version(),
        numba_version=numba.__version__,
        numpy_version=np.__version__,
        scene_sha256=scene_sha256(scene),
        threads=threads,
        runner=runner,
        records=scene.records_used,
    )


PATH_NOTE = ("estimator 'path_fluorescence' estimates the detected single-event fluorescence only: photons_per_nm "
             "is the fluorescence (elastic light is not estimated), and the ledgers and fluorophore tallies are "
             "empty; run estimator 'forward' for them")


def _stopping(rule, record: dict, elapsed_s: float) -> Stopping:
    return Stopping(target_relative_error=rule.target, signal=rule.description, elapsed_s=elapsed_s,
                    time_budget_s=rule.time_budget_s, **record)


def _simulate_path(scene: Scene, ki, n_threads: int, progress: Progress | None, t0: float,
                   runner: Runner, runner_name: str, user_scene: Scene, own_bins) -> SimulationResult:
    rule = rule_for(scene)
    tally = run_path_fluorescence(scene, ki, photons=rule.cap, seed=scene.seed,
                                  chunk_photons=scene.chunk_photons, threads=n_threads, progress=progress,
                                  rule=rule, runner=runner)
    mean, var, total_var = tally.mean_and_variance()
    paths = tally.adjoint_paths * ki.det_face.shape[0] + tally.light_paths
    result = SimulationResult(
        ledger={}, ledger_stderr={}, energy_ledger={}, energy_ledger_stderr={},
        detectors=path_detector_spectra(mean, var, total_var, [d.name for d in scene.face_detectors],
                                        scene.spectral_grid.centres_nm, scene.spectral_grid.step_nm),
        fluorophores={},
        work={"detector_side_paths_per_detector": float(tally.adjoint_paths),
              "light_side_paths": float(tally.light_paths),
              "collisions_per_path": float(tally.work.sum() / max(paths, 1))},
        warnings=[*_warnings_spectra(scene), PATH_NOTE],
        provenance=_provenance(scene, paths, tally.chunks, n_threads, runner_name),
        elapsed_s=time.perf_counter() - t0,
        stopping=_stopping(rule, tally.stopping, time.perf_counter() - t0),
    )
    result.checks = run_checks(scene, result, ki)
    if own_bins is not None:
        grid = user_scene.spectral_grid
        mean, var = crop_path_estimates(mean, var, own_bins)
        result.detectors = path_detector_spectra(mean, var, total_var, [d.name for d in scene.face_detectors],
                                                 grid.centres_nm, grid.step_nm)
    recorded_spectra(user_scene, result.detectors)
    return result


def simulate(scene: str | Path | dict | Scene, *, photons: int | None = None, seed: int | None = None,
             threads: int | None = None, progress: Progress | None = None, runner: Any = None) -> SimulationResult:
    """Simulate a scene with its estimator (``scene.estimator``: forward photon tracing by default).

    Parameters
    ----------
    scene : Scene, dict, JSON string or path
        The scene; validated by :class:`~simulator.scene.Scene`.
    photons, seed : int, optional
        Override the scene's ``photons`` and ``seed`` (the provenance records the values used).
    threads : int, optional
        Numba threads (default: all) of the local runner. The result is bit-identical for any value.
    progress : callable, optional
        ``progress(photons_done, photons_total)`` after every batch of chunks; it may raise to stop the run.
    runner : "local", distributed.Client, str or Runner, optional
        Where the chunks run (:mod:`simulator.runners`): this process (default), or a Dask cluster given by a
        client or a scheduler address (``"tcp://HOST:PORT"``; needs ``pip install 'fluorosim[dask]'``). The result
        is bit-identical for a seed either way; ``provenance.runner`` records which ran it.

    Returns
    -------
    SimulationResult
        Ledgers, detector spectra with standard errors, provenance.
    """
    scene = load_scene(scene)
    updates = {}
    if photons is not None:
        updates["photons"] = photons
    if seed is not None:
        updates["seed"] = seed
    if updates:
        scene = Scene.model_validate({**scene.model_dump(exclude_unset=True), **updates})
    t0 = time.perf_counter()
    user_scene = scene  # what was asked for: its hash, its grid, its bandpasses and responsivities
    scene, own_bins = run_scene(scene)  # the scene itself unless the source lies outside its grid or is a band
    ki = lower_scene(scene)
    plan, changes = plan_scene(scene, ki)
    if changes:
        scene = Scene.model_validate({**scene.model_dump(exclude_unset=True), **changes})
        ki = lower_scene(scene)
    previous = numba.get_num_threads()
    n_threads = previous if threads is None else int(threads)
    run_on, owned = resolve_runner(runner, n_threads)
    numba.set_num_threads(n_threads)
    try:
        runner_name = run_on.name
        if not isinstance(run_on, LocalRunner):
            n_threads = run_on.threads  # batches are sized by the threads of the whole cluster
        if scene.estimator == "path_fluorescence":
            result = _simulate_path(scene, ki, n_threads, progress, t0, run_on, runner_name, user_scene, own_bins)
            result.provenance.scene_sha256 = scene_sha256(user_scene)
            result.plan = plan
            return result
        rule = rule_for(scene)
        run = run_elastic if plan.kernel == "weighted_elastic" else run_forward
        tally = run(ki, photons=rule.cap, seed=scene.seed, chunk_photons=scene.chunk_photons,
                    threads=n_threads, progress=progress, rule=rule, runner=run_on)
    finally:
        numba.set_num_threads(previous)
        if owned:
            run_on.close()
    centres = scene.spectral_grid.centres_nm
    names = [d.name for d in scene.face_detectors]
    fluorophores = [f.name for f in scene.medium.fluorophores]
    if isinstance(tally, WeightedTally):
        ledger, ledger_se, energy, energy_se = tally.ledgers()
        spectra = tally.detector_spectra(names, centres, scene.spectral_grid.step_nm, fluorophores)
        by_fluorophore = tally.fluorophore_tallies(fluorophores)
        work = tally.work_per_photon()
    else:
        ledger, ledger_se, energy, energy_se = ledgers(tally)
        spectra = detector_spectra(tally, names, centres, scene.spectral_grid.step_nm, fluorophores)
        by_fluorophore = fluorophore_tallies(tally, fluorophores)
        work = work_per_photon(tally)
    result = SimulationResult(
        ledger=ledger,
        ledger_stderr=ledger_se,
        energy_ledger=energy,
        energy_ledger_stderr=energy_se,
        detectors=spectra,
        fluorophores=by_fluorophore,
        work=work,
        warnings=_warnings(scene, tally),
        provenance=_provenance(user_scene, tally.photons, tally.chunks, n_threads, runner_name),
        elapsed_s=time.perf_counter() - t0,
        stopping=_stopping(rule, tally.stopping, time.perf_counter() - t0),
        plan=plan,
    )
    if isinstance(tally, Tally):
        result.cameras = camera_results(scene, ki, tally)
    result.checks = run_checks(scene, result, ki)
    _instrument_output(result, tally, user_scene, own_bins, names, fluorophores)
    return result


def _instrument_output(result: SimulationResult, tally, user_scene: Scene, own_bins, names, fluorophores) -> None:
    """Detector spectra on the scene's own grid (the checks above saw the run grid: simulator/instrument.py) and
    what the instrument records through its bandpasses and responsivities."""
    grid = user_scene.spectral_grid
    if own_bins is not None:
        own = crop_tally(tally, own_bins)
        if isinstance(tally, WeightedTally):
            result.detectors = own.detector_spectra(names, grid.centres_nm, grid.step_nm, fluorophores)
        else:
            result.detectors = detector_spectra(own, names, grid.centres_nm, grid.step_nm, fluorophores)
    recorded_spectra(user_scene, result.detectors)


def warmup() -> float:
    """Compile (or load from the numba cache) the forward kernels, analog and weighted elastic, with a tiny scene;
    returns seconds taken."""
    t0 = time.perf_counter()
    tiny = {
        "geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.4},
        "medium": {"scattering_per_cm": 10.0, "absorption_per_cm": 1.0, "anisotropy": 0.5},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
        "photons": 10,
    }
    simulate({**tiny, "shortcuts": False})
    simulate(tiny)
    return time.perf_counter() - t0
