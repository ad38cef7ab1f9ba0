"""Cost of the validation checks against a 1e6-photon run of the paper's cuvette (issue 15: under 5%).

The scene is the reproduction's main one (simulator/reproduce/abdellah2017.py: EGFP at 0.06 mol/L in the
Intralipid cuvette with glass walls, camera at the quick quality's resolution). Printed side by side, from the same
run: the simulation's wall time (``result.elapsed_s``, which includes the checks once), the checks' time
(``run_checks`` again, median of 5) and their ratio; also for mCherry and for the cascade cube of the tests.

Run: ``python bench/checks_cost.py [--photons 1000000]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "simulator"))

from check_scenes import cascade_cube

from simulator import simulate
from simulator.checks import run_checks
from simulator.lower import lower_scene
from simulator.reproduce.abdellah2017 import QUALITIES, scene_for
from simulator.scene import Scene


def measure(label: str, scene_dict: dict) -> None:
    scene = Scene.model_validate(scene_dict)
    r = simulate(scene)
    ki = lower_scene(scene)
    times = []
    for _ in range(5):
        t = time.perf_counter()
        run_checks(scene, r, ki)
        times.append(time.perf_counter() - t)
    t_lower = time.perf_counter()
    lower_scene(scene)
    t_lower = time.perf_counter() - t_lower
    chk = statistics.median(times)
    print(f"{label} | {r.provenance.photons:,} | {r.elapsed_s:.2f} | {chk:.3f} (+ lowering {t_lower:.3f}) | "
          f"{100 * (chk + t_lower) / r.elapsed_s:.2f}%")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--photons", type=int, default=1_000_000)
    args = ap.parse_args()
    simulate(scene_for("egfp", 0.06, 1000, 1, pixels=None))  # compile / load the kernels first
    print("scene | photons | simulation wall time (s) | checks (s) | checks / simulation")
    px = QUALITIES["quick"].pixels
    measure("paper's cuvette, EGFP 0.06 M (camera)", scene_for("egfp", 0.06, args.photons, 2017, pixels=px))
    measure("paper's cuvette, mCherry 0.06 M (camera)", scene_for("mcherry", 0.06, args.photons, 2024, pixels=px))
    measure("cascade cube (tests)", cascade_cube(args.photons))


if __name__ == "__main__":
    main()
