"""Throughput of the forward photon-transport kernel: photons/s and interaction events/s.

Usage::

    python bench/throughput.py [--quick] [--json]

Two one-wavelength slabs, each on 1 thread and on all numba threads (``numba.config.NUMBA_NUM_THREADS``):

* ``mcml``: the MCML manual slab (mu_a = 10, mu_s = 90 cm^-1, g = 0.75, d = 0.02 cm, n = 1 in air): about 2.4
  interactions per photon, so the cost is dominated by launching and tallying photons;
* ``scattering``: a thick, highly scattering slab (mu_a = 0.01, mu_s = 100 cm^-1, g = 0.9, d = 1 cm, n = 1.33 in
  air): hundreds of interactions per photon, so the cost is dominated by the hop-drop-spin loop.

Method: the JIT is warmed up first (:func:`simulator.warmup`). Pilot runs (doubling from one chunk per thread)
estimate the rate; each timed run then traces enough photons to last at least ``--seconds`` (2 s; 0.5 s with
``--quick``) AND to give every thread at least ``--chunks-per-thread`` chunks (8; 2 with ``--quick``) of
``chunk_photons`` (16384, the scene default); if a timed run still falls short of ``--seconds``, the photon count
is raised and the configuration timed again. Photon counts are whole multiples of 4 x threads chunks: the forward
estimator calls the kernel in batches of chunks (starting at one chunk per thread, growing to about 0.5 s and at
most 16 chunks per thread), numba splits each batch's ``prange`` statically, so threads wait for each other at the
end of every batch and balance is decided per batch. Each
configuration is timed ``--repeats`` times (3); the best and the median are reported. A run's time is the wall
time of the :func:`simulator.simulate` call (validation and lowering included; well under 1 ms here).
Interaction events/s is ``result.work["interactions_per_photon"] * photons / elapsed``.

Other processes on the machine spoil timings (a second thread that is descheduled stalls the batch barrier), so
each configuration also reports the CPUs used by OTHER processes and stolen by the hypervisor while it ran
(Linux /proc/stat minus this process's own CPU time); a warning is printed when that exceeds 0.1 CPU.

To tell the machine's own parallel scaling from fluorosim's, it also times a trivial compute-bound ``prange``
kernel (a log/sqrt recurrence, no memory traffic; compiled at start, not cached) on 1 and on all threads.

It also times "the first simulation in a fresh process once the numba cache is warm": a subprocess imports
``simulator`` and runs a 1000-photon MCML slab; it is run twice (the first may compile and fill the cache) and
the second is the number reported.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time

import numba
import numpy as np

import simulator
from simulator import samples

CHUNK = 16_384

SCENES = {
    "mcml": {
        "title": "MCML slab (mu_a=10, mu_s=90 /cm, g=0.75, d=0.02 cm, n=1)",
        "scene": samples.mcml_slab(CHUNK),  # the analog kernel (the weighted one: bench/shortcuts.py)
        # per-core photons/s: C MCML, and a minimal numba kernel (measured on this 2-core machine by a colleague)
        "target_c_mcml": 3.7e6,
        "target_numba_minimal": 7.9e6,
    },
    "scattering": {
        "title": "scattering slab (mu_a=0.01, mu_s=100 /cm, g=0.9, d=1 cm, n=1.33)",
        "scene": samples.scattering_slab(CHUNK),  # the analog kernel
        "target_c_mcml": 3.7e4,
        "target_numba_minimal": 7.9e4,
    },
}

FRESH_PROCESS_SCENE = {
    "geometry": {"kind": "slab", "thickness_cm": 0.02, "n_medium": 1.0},
    "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 90.0, "anisotropy": 0.75},
    "source": {"kind": "pencil", "wavelength_nm": 500.0},
    "spectral_grid": {"start_nm": 500.0, "stop_nm": 500.0, "step_nm": 1.0},
    "photons": 1000,
}


def _proc_stat() -> tuple[float, float] | None:
    """(busy, steal) CPU-seconds since boot, all processes (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    user, nice, system, idle, iowait, irq, softirq = fields[:7]
    steal = fields[7] if len(fields) > 7 else 0
    tick = os.sysconf("SC_CLK_TCK")
    return (user + nice + system + irq + softirq) / tick, steal / tick


def _own_busy_s() -> float:
    t = os.times()
    return t.user + t.system


class OtherLoad:
    """Average number of CPUs kept busy by OTHER processes (``cpus``) and stolen by the hypervisor (``steal``)
    over a stretch of wall time; None off Linux."""

    def __enter__(self):
        self.t0, self.stat0, self.own0 = time.perf_counter(), _proc_stat(), _own_busy_s()
        return self

    def __exit__(self, *exc):
        wall = time.perf_counter() - self.t0
        stat1 = _proc_stat()
        if self.stat0 is None or stat1 is None or wall <= 0:
            self.cpus = self.steal = None
        else:
            self.cpus = max(0.0, ((stat1[0] - self.stat0[0]) - (_own_busy_s() - self.own0)) / wall)
            self.steal = (stat1[1] - self.stat0[1]) / wall
        return False


def timed_run(scene: dict, photons: int, threads: int) -> dict:
    """One simulation; its wall time, photons/s and interaction events/s."""
    t0 = time.perf_counter()
    result = simulator.simulate(scene, photons=photons, threads=threads)
    elapsed = time.perf_counter() - t0
    ipp = result.work["interactions_per_photon"]
    return {
        "elapsed_s": elapsed,
        "photons_per_s": photons / elapsed,
        "interactions_per_s": ipp * photons / elapsed,
        "interactions_per_photon": ipp,
        "chunks": result.provenance.chunks,
    }


def plan_photons(scene: dict, threads: int, seconds: float, chunks_per_thread: int) -> int:
    """Photons (whole chunks) for a run of >= ``seconds`` with >= ``chunks_per_thread`` chunks per thread.

    Pilot runs double from one chunk per thread until one lasts a quarter of ``seconds`` (so fixed per-call costs
    do not bias the rate estimate); the plan then aims 25 % above ``seconds``, in whole multiples of 4 x threads
    chunks.
    """
    photons = CHUNK * threads
    while True:
        pilot = timed_run(scene, photons, threads)
        if pilot["elapsed_s"] >= 0.25 * seconds:
            break
        photons *= 2
    want = pilot["photons_per_s"] * seconds * 1.25
    chunks = max(math.ceil(want / CHUNK), chunks_per_thread * threads)
    batch = 4 * threads  # a multiple of the thread count: no thread idles on a short last batch
    chunks = math.ceil(chunks / batch) * batch
    return int(chunks * CHUNK)


def bench_scene(key: str, threads_list: list[int], seconds: float, chunks_per_thread: int, repeats: int) -> list:
    spec = SCENES[key]
    rows = []
    for threads in threads_list:
        photons = plan_photons(spec["scene"], threads, seconds, chunks_per_thread)
        for _attempt in range(3):
            with OtherLoad() as load:
                runs = [timed_run(spec["scene"], photons, threads) for _ in range(repeats)]
            shortest = min(r["elapsed_s"] for r in runs)
            if shortest >= seconds:
                break
            # the plan fell short of the minimum run time: grow it (whole batches) and time again
            batch = 4 * threads * CHUNK
            photons = math.ceil(photons * seconds * 1.15 / shortest / batch) * batch
        pps = [r["photons_per_s"] for r in runs]
        ips = [r["interactions_per_s"] for r in runs]
        rows.append({
            "scene": key,
            "threads": threads,
            "photons_per_run": photons,
            "chunks_per_thread": photons / CHUNK / threads,
            "elapsed_s": [r["elapsed_s"] for r in runs],
            "interactions_per_photon": runs[0]["interactions_per_photon"],
            "photons_per_s_best": max(pps),
            "photons_per_s_median": statistics.median(pps),
            "interactions_per_s_best": max(ips),
            "interactions_per_s_median": statistics.median(ips),
            "other_processes_cpus": load.cpus,
            "steal_cpus": load.steal,
            "target_c_mcml_per_core": spec["target_c_mcml"],
            "target_numba_minimal_per_core": spec["target_numba_minimal"],
        })
    return rows


def paired_speedup(key: str, photons: int, n_all: int, pairs: int) -> dict:
    """Speed-up from interleaved pairs: a 1-thread and an all-thread run of the same photons, back to back.

    On a shared VM the single-core speed drifts by +-15 % over minutes, so best-of-N figures taken minutes apart
    mix that drift into their ratio; the ratio within a pair does not.
    """
    scene = SCENES[key]["scene"]
    ratios = []
    for _ in range(pairs):
        one = timed_run(scene, photons, 1)
        full = timed_run(scene, photons, n_all)
        ratios.append(one["elapsed_s"] / full["elapsed_s"])
    return {"threads": n_all, "photons": photons, "ratios": ratios, "median": statistics.median(ratios),
            "min": min(ratios), "max": max(ratios)}


def reference_speedup(quick: bool) -> dict:
    """Speed-up of a trivial compute-bound prange kernel, all threads vs 1: the machine's own scaling."""
    from numba import njit, prange

    @njit(parallel=True, cache=False)
    def spin(n_items, m):
        out = np.zeros(n_items)
        for c in prange(n_items):
            s = 0.0
            x = 0.5 + c
            for _ in range(m):
                x = x * 1.0000001 + 1e-9
                s += math.log(x) * math.sqrt(x)
            out[c] = s
        return out

    n_all = numba.config.NUMBA_NUM_THREADS
    items = 4 * n_all
    m = 2_000_000 if quick else 10_000_000
    spin(n_all, 10)
    previous = numba.get_num_threads()
    best = {}
    try:
        for threads in sorted({1, n_all}):
            numba.set_num_threads(threads)
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                spin(items, m)
                times.append(time.perf_counter() - t0)
            best[threads] = min(times)
    finally:
        numba.set_num_threads(previous)
    return {"threads": n_all, "seconds_1": best[1], "seconds_all": best[n_all], "speedup": best[1] / best[n_all]}


def fresh_process_times() -> list[float]:
    """Seconds from interpreter start-up code to the end of a small simulation, in two fresh processes."""
    code = (
        "import time; t = time.perf_counter(); import simulator; "
        f"simulator.simulate({FRESH_PROCESS_SCENE!r}); print(time.perf_counter() - t)"
    )
    out = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        out.append(float(proc.stdout.strip().splitlines()[-1]))
    return out


def cpu_name() -> str:
    """CPU model name (Linux /proc/cpuinfo), else what platform reports."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def fmt(x: float) -> str:
    return f"{x:.3g}" if x < 1e3 else f"{x:.3e}".replace("e+0", "e").replace("e+", "e")


def _cpus(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def markdown(report: dict) -> str:
    lines = []
    m = report["machine"]
    lines.append(f"fluorosim {report['version']}, numba {m['numba']}, Python {m['python']}, {m['cpu']}, "
                 f"{m['cpu_count']} CPUs, NUMBA_NUM_THREADS={m['numba_num_threads']}, "
                 f"threading layer {m['threading_layer']}, load average at end {m['loadavg_at_end']}")
    lines.append(f"warm-up (JIT compile or cache load): {report['warmup_s']:.2f} s; "
                 f"settings: >= {report['settings']['seconds']} s and >= {report['settings']['chunks_per_thread']} "
                 f"chunks of {CHUNK} photons per thread per run, best and median of {report['settings']['repeats']}")
    lines.append("")
    lines.append("| scene | threads | photons/run | chunks/thread | interactions/photon | photons/s best | "
                 "photons/s median | interactions/s best | interactions/s median | photons/s per core (best) | "
                 "C MCML target /core | minimal numba /core | best per core / minimal numba | "
                 "CPUs used by other processes / stolen |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in report["rows"]:
        per_core = r["photons_per_s_best"] / r["threads"]
        lines.append(
            f"| {r['scene']} | {r['threads']} | {r['photons_per_run']:,} | {r['chunks_per_thread']:.0f} | "
            f"{r['interactions_per_photon']:.4g} | {fmt(r['photons_per_s_best'])} | "
            f"{fmt(r['photons_per_s_median'])} | {fmt(r['interactions_per_s_best'])} | "
            f"{fmt(r['interactions_per_s_median'])} | {fmt(per_core)} | {fmt(r['target_c_mcml_per_core'])} | "
            f"{fmt(r['target_numba_minimal_per_core'])} | {per_core / r['target_numba_minimal_per_core']:.2f} | "
            f"{_cpus(r['other_processes_cpus'])} / {_cpus(r['steal_cpus'])} |")
    busy = [r for r in report["rows"] if (r["other_processes_cpus"] or 0.0) + (r["steal_cpus"] or 0.0) > 0.1]
    if busy:
        lines.append("")
        lines.append(f"WARNING: other processes kept > 0.1 CPU busy (or the hypervisor stole it) during {len(busy)} "
                     "configuration(s) "
                     "(last column); those timings are not clean; rerun on an idle machine")
    lines.append("")
    lines.append("| scene | speed-up, best photons/s, all threads vs 1 | "
                 "speed-up, interleaved pairs: median (min-max) |")
    lines.append("|---|---:|---:|")
    for key, s in report["speedup"].items():
        p = report["paired_speedup"][key]
        lines.append(f"| {key} | {s['speedup']:.2f}x on {s['threads']} threads | {p['median']:.2f}x "
                     f"({p['min']:.2f}-{p['max']:.2f}, {len(p['ratios'])} pairs of {p['photons']:,} photons) |")
    ref = report["reference_speedup"]
    lines.append(f"| reference: trivial compute-bound prange kernel (the machine's own scaling) | "
                 f"{ref['speedup']:.2f}x on {ref['threads']} threads | |")
    lines.append("")
    f = report["fresh_process_s"]
    lines.append(f"first simulation in a fresh process (import + 1000-photon MCML slab), numba cache warm: "
                 f"{f[1]:.2f} s (the run before it, which may have compiled: {f[0]:.2f} s)")
    lines.append("")
    for key, spec in SCENES.items():
        lines.append(f"- {key}: {spec['title']}")
    lines.append("- targets are photons/s per core on this 2-core machine: C MCML, and a minimal numba kernel "
                 "measured by a colleague")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs (0.5 s, 2 chunks per thread)")
    ap.add_argument("--json", action="store_true", help="print the report as JSON instead of markdown")
    ap.add_argument("--seconds", type=float, default=None, help="minimum seconds per timed run (default 2)")
    ap.add_argument("--chunks-per-thread", type=int, default=None, help="minimum chunks per thread (default 8)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per configuration (default 3)")
    ap.add_argument("--pairs", type=int, default=None, help="interleaved 1/all-thread pairs (default 5; 2 quick)")
    args = ap.parse_args(argv)
    seconds = args.seconds if args.seconds is not None else (0.5 if args.quick else 2.0)
    cpt = args.chunks_per_thread if args.chunks_per_thread is not None else (2 if args.quick else 8)

    warm = simulator.warmup()
    n_all = numba.config.NUMBA_NUM_THREADS
    threads_list = [1] if n_all == 1 else [1, n_all]
    rows = []
    for key in SCENES:
        rows += bench_scene(key, threads_list, seconds, cpt, args.repeats)
    speedup = {}
    for key in SCENES:
        one = next(r for r in rows if r["scene"] == key and r["threads"] == 1)
        full = next(r for r in rows if r["scene"] == key and r["threads"] == n_all)
        speedup[key] = {"threads": n_all, "speedup": full["photons_per_s_best"] / one["photons_per_s_best"]}
    pairs = args.pairs if args.pairs is not None else (2 if args.quick else 5)
    paired = {key: paired_speedup(key, next(r for r in rows if r["scene"] == key and r["threads"] == n_all)[
        "photons_per_run"], n_all, pairs) for key in SCENES}
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = "not yet chosen"
    report = {
        "version": simulator.api.package_version(),
        "machine": {
            "python": platform.python_version(),
            "numba": numba.__version__,
            "cpu": cpu_name(),
            "cpu_count": os.cpu_count(),
            "numba_num_threads": n_all,
            "threading_layer": layer,
            "loadavg_at_end": os.getloadavg() if hasattr(os, "getloadavg") else None,
        },
        "settings": {"seconds": seconds, "chunks_per_thread": cpt, "repeats": args.repeats, "chunk_photons": CHUNK},
        "warmup_s": warm,
        "rows": rows,
        "speedup": speedup,
        "paired_speedup": paired,
        "reference_speedup": reference_speedup(args.quick),
        "fresh_process_s": fresh_process_times(),
    }
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
