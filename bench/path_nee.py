"""path_fluorescence's time to 1% with and without the light side's NEE, side by side (issue 20).

Runs the path estimator on bench/estimators.py's setups (the paper's cuvettes and their dilute limits, with the
paper's detectors and ``side_cone``), on bench/agreement.py's narrow edge scene (0.05 cm aperture, 5 degree
cone) and, for the speed of scenes without NEE, on the dilute EGFP cuvette without ``side_cone``; alternately in
this tree and in a baseline tree (``--base DIR``: a checkout of main, used through PYTHONPATH), each run in a
fresh process on one thread, ``--repeat`` times (median CPU time counts; the same seed gives the same errors).
The time to 1% of a detector's band-integrated fluorescence is t (e / 0.01)^2, as in bench/estimators.py. The
load average is printed before and after.

Usage: python bench/path_nee.py --base DIR [--paths N] [--repeat R] [--setups I,J,...]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def setups() -> dict[str, dict]:
    sys.path.insert(0, str(HERE))
    from agreement import edge_scenes  # bench scripts, imported where the worker needs them
    from estimators import SETUPS

    out = dict(SETUPS)
    out["edge 3: 0.05 cm aperture, 5 deg cone"] = list(edge_scenes().values())[3]
    # no detector with NEE: the light side runs as before (same random numbers, same result), so only its speed
    no_nee = copy.deepcopy(SETUPS["EGFP 460 nm, 6e-6 M"])
    no_nee["detectors"] = [d for d in no_nee["detectors"] if d["name"] != "side_cone"]
    out["EGFP 460 nm, 6e-6 M, without side_cone (no NEE)"] = no_nee
    return out


def worker(index: int, paths: int) -> None:
    """One timed run (after an untimed warm-up) in this process; prints {detector: [cpu_s, relative error]}."""
    from simulator import simulate

    label, scene = list(setups().items())[index]
    sc = copy.deepcopy(scene)
    sc.update({"estimator": "path_fluorescence", "max_fluorescence_events": 1})
    simulate(sc, photons=200, seed=2, threads=1)  # load the compiled kernel
    t0 = time.process_time()
    r = simulate(sc, photons=paths, seed=1, threads=1)
    dt = time.process_time() - t0
    print(json.dumps({name: [dt, d.fluorescence_total_stderr / d.fluorescence_total if d.fluorescence_total > 0
                             else math.inf] for name, d in r.detectors.items()}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=False, help="baseline tree (a checkout of main)")
    ap.add_argument("--paths", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--setups", default=None)
    ap.add_argument("--worker", type=int, default=None)
    a = ap.parse_args()
    if a.worker is not None:
        worker(a.worker, a.paths)
        return
    if not a.base:
        ap.error("--base DIR is required")
    labels = list(setups())
    chosen = range(len(labels)) if a.setups is None else [int(i) for i in a.setups.split(",")]
    trees = {"main": str(Path(a.base).resolve()), "this": str(HERE.parent)}
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {a.paths} paths, "
          f"{a.repeat} alternating runs each (median CPU s), one thread")
    print("| setup | detector | main: s to 1% | this: s to 1% | main / this | rel. error main | this |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for i in chosen:
        res: dict[str, list[dict]] = {"main": [], "this": []}
        for r in range(a.repeat):
            for tree in (("main", "this") if r % 2 == 0 else ("this", "main")):
                out = subprocess.run([sys.executable, str(HERE / "path_nee.py"), "--worker", str(i), "--paths",
                                      str(a.paths)], cwd=trees[tree], env={**env, "PYTHONPATH": trees[tree]},
                                     capture_output=True, text=True, check=True)
                res[tree].append(json.loads(out.stdout.strip().splitlines()[-1]))
        for det in res["this"][0]:
            t = {k: statistics.median(x[det][0] for x in v) for k, v in res.items()}
            e = {k: v[0][det][1] for k, v in res.items()}
            to1 = {k: t[k] * (e[k] / 0.01) ** 2 for k in t}
            ratio = to1["main"] / to1["this"] if math.isfinite(to1["main"]) and to1["this"] > 0 else math.nan
            print(f"| {labels[i]} | {det} | {to1['main']:.3g} | {to1['this']:.3g} | {ratio:.2f} | "
                  f"{100 * e['main']:.2f}% | {100 * e['this']:.2f}% |", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
