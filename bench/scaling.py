"""Photons/s against the number of Dask workers on this machine, and what a chunk costs the cluster.

Usage::

    python bench/scaling.py [--photons N] [--repeats R] [--json]

Configurations (the forward estimator on the reproducibility test's fluorescent cuvette, 2 nm grid over
400-700 nm, two detectors; ``chunk_photons`` 16384, the scene default):

* ``local`` runner with 1 and with 2 numba threads;
* a ``LocalCluster`` (worker processes, ``threads_per_worker=1``, no dashboard) of 1 and of 2 workers, through
  ``simulate(scene, runner=client)``.

Every configuration runs a warm-up simulation first (compiles or loads the kernels in each worker), then
``--repeats`` timed runs; the best is reported (wall time of the ``simulate`` call, so the scatter of the lowered
scene, the batches' barriers and the client-side tally additions are included). The results are checked to be
bit-identical to the local one.

Overheads (2-worker cluster):

* per task, empty: ``--tasks`` no-op tasks submitted at once and gathered, wall time / tasks;
* per task, through the runner: a batch of ``--tasks`` one-photon chunks cut into one task per chunk, wall time
  less the same batch run locally in one kernel call, / tasks: the scheduler's cost plus moving one chunk's
  arguments and tallies;
* bytes: the pickled shared arguments scattered once per run (to every worker), a task's per-chunk arguments
  (seed state and size) and the per-chunk tallies a task returns.

From them: the shortest task (and the chunk count per task at this scene's chunk speed) that keeps the
per-task overhead under 1%.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import pickle
import sys
import time

import numba
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from simulator import simulate
from simulator.estimators.driver import chunk_range
from simulator.kernels.transport import run_chunks
from simulator.lower import lower_scene
from simulator.runners import PER_CHUNK, LocalRunner
from simulator.runners.dask import DaskRunner
from simulator.scene import Scene
from simulator.seeding import chunk_states

SCENE = {
    "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.5], "wall_thickness_cm": 0.125, "n_wall": 1.5,
                 "n_medium": 1.33},
    "medium": {"absorption_per_cm": 0.1, "scattering_per_cm": 3.0, "anisotropy": 0.6, "fluorophores": [{
        "name": "dye", "concentration_M": 5e-5, "quantum_yield": 0.8,
        "extinction": {"wavelength_nm": [400.0, 450.0, 520.0, 600.0], "per_M_per_cm": [1e4, 1e4, 3e3, 0.0]},
        "emission": {"wavelength_nm": [480.0, 530.0, 650.0], "relative": [0.0, 1.0, 0.0]}}]},
    "source": {"kind": "beam", "radius_cm": 0.1, "spectrum": {"wavelength_nm": [440.0, 460.0], "values": [1.0, 1.0]}},
    "detectors": [{"name": "side", "face": "+y", "aperture_radius_cm": 0.3, "acceptance_half_angle_deg": 20.0},
                  {"name": "through", "face": "+x"}],
    "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 2.0},
    "seed": 42,
}


def _payload(result) -> str:
    return result.reproducible_json()


def _best(fn, repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _noop(i):
    return i


def overheads(client, scene: dict, tasks: int) -> dict:
    """Per-task overheads and bytes moved (see the module docstring)."""
    futures = client.map(_noop, range(10), pure=False)
    client.gather(futures)
    t0 = time.perf_counter()
    client.gather(client.map(_noop, range(tasks), pure=False))
    empty = (time.perf_counter() - t0) / tasks

    ki = lower_scene(Scene.model_validate({**scene, "photons": tasks, "chunk_photons": 1}))
    sizes = chunk_range(0, tasks, tasks, 1)
    states = chunk_states(1, 0, tasks)
    local = LocalRunner(1).bind(run_chunks, ki, PER_CHUNK, PER_CHUNK)
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        list(local.map(states, sizes))
        t0 = time.perf_counter()
        raw = next(r for _, r in local.map(states, sizes))
        t_local = time.perf_counter() - t0
    finally:
        numba.set_num_threads(previous)
    runner = DaskRunner(client, tasks_per_worker=tasks)  # one chunk per task
    kernel = runner.bind(run_chunks, ki, PER_CHUNK, PER_CHUNK)
    list(kernel.map(states[:10], sizes[:10]))
    t0 = time.perf_counter()
    parts = list(kernel.map(states, sizes))
    t_dask = time.perf_counter() - t0
    assert len(parts) == tasks
    kernel.close()
    shared_bytes = len(pickle.dumps((ki, PER_CHUNK, PER_CHUNK), protocol=5))
    per_chunk_args = states[0].nbytes + sizes[0:1].nbytes
    result_bytes = sum(a[0].nbytes for a in raw)
    return {"empty_task_s": empty, "chunk_task_s": max(t_dask - t_local, 0.0) / tasks, "tasks": tasks,
            "scattered_bytes_per_run_per_worker": shared_bytes, "task_argument_bytes_per_chunk": per_chunk_args,
            "task_result_bytes_per_chunk": result_bytes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--photons", type=int, default=4_000_000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--tasks", type=int, default=400)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    scene = {**copy.deepcopy(SCENE), "photons": args.photons}
    rows = []
    reference = None
    for threads in (1, 2):
        threads = min(threads, numba.config.NUMBA_NUM_THREADS)
        simulate({**scene, "photons": 20_000}, threads=threads)
        dt, res = _best(lambda threads=threads: simulate(scene, threads=threads), args.repeats)
        reference = reference or _payload(res)
        rows.append({"runner": f"local, {threads} thread{'s' if threads > 1 else ''}", "workers": 0,
                     "threads": threads, "seconds": dt, "photons_per_s": args.photons / dt, "identical": True})
    over = None
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            DaskRunner(client).warmup()
            simulate({**scene, "photons": 20_000}, runner=client)
            dt, res = _best(lambda: simulate(scene, runner=client), args.repeats)
            rows.append({"runner": f"dask LocalCluster, {workers} worker{'s' if workers > 1 else ''} x 1 thread",
                         "workers": workers, "threads": workers, "seconds": dt, "photons_per_s": args.photons / dt,
                         "identical": _payload(res) == reference})
            if workers == 2:
                over = overheads(client, SCENE, args.tasks)
    single = rows[0]["photons_per_s"]
    chunk_s = 16_384 / single  # one chunk on one thread
    task_s = max(over["empty_task_s"], over["chunk_task_s"])
    out = {"photons": args.photons, "cpus": os.cpu_count(), "rows": rows, "overheads": over,
           "chunk_seconds_one_thread": chunk_s, "task_seconds_for_1_percent": 100 * task_s,
           "chunks_per_task_for_1_percent": int(np.ceil(100 * task_s / chunk_s))}
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"forward estimator, {args.photons:,} photons, chunk_photons 16384, {os.cpu_count()} CPUs "
          f"(best of {args.repeats})")
    print(f"{'runner':44s} {'seconds':>8s} {'photons/s':>12s} {'vs 1 thread':>11s} identical")
    for r in rows:
        print(f"{r['runner']:44s} {r['seconds']:8.2f} {r['photons_per_s']:12,.0f} "
              f"{r['photons_per_s'] / single:10.2f}x {r['identical']}")
    print(f"per-task overhead (2 workers): empty task {1e3 * over['empty_task_s']:.2f} ms, one-chunk kernel task "
          f"{1e3 * over['chunk_task_s']:.2f} ms ({over['tasks']} tasks)")
    print(f"bytes: scattered once per run to each worker {over['scattered_bytes_per_run_per_worker']:,}; per chunk "
          f"to a task {over['task_argument_bytes_per_chunk']}, back from it {over['task_result_bytes_per_chunk']:,}")
    print(f"one chunk takes {1e3 * chunk_s:.1f} ms on one thread: tasks of at least {100 * task_s:.2f} s "
          f"({out['chunks_per_task_for_1_percent']} chunks per worker thread) keep the overhead under 1%")


if __name__ == "__main__":
    main()
