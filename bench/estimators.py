"""Time each estimator needs to reach 1% relative error on the detected fluorescence (issue 4, item 2).

For each setup (the paper's cuvettes of ``fluorosim reproduce abdellah2017``: EGFP at 460 nm and mCherry at
520 nm, 0.06 mol/L, in 1% Intralipid; and the dilute limit of each), both estimators run a pilot at a
fixed seed; with the pilot's wall time t and relative error e of a detector's band-integrated fluorescence, the
time to 1% is t (e / 0.01)^2 (errors fall as N^-1/2; each estimator's standard error is validated in
tests/). ``--verify`` then runs each estimator at the predicted photon count and prints the error reached.

Usage: python bench/estimators.py [--pilot-forward N] [--pilot-path N] [--threads T] [--verify]
"""

from __future__ import annotations

import argparse
import copy
import time

import numba

from simulator import simulate, warmup


def cuvette(dye: str, concentration_M: float) -> dict:
    """The cuvette of ``fluorosim reproduce abdellah2017`` (1% Intralipid, single fluorescence event)."""
    from simulator.reproduce.abdellah2017 import scene_for

    return scene_for(dye, concentration_M, photons=1000, seed=1, pixels=None)


SETUPS = {
    "EGFP 460 nm, 0.06 M": cuvette("egfp", 0.06),
    "mCherry 520 nm, 0.06 M": cuvette("mcherry", 0.06),
    "EGFP 460 nm, 6e-6 M": cuvette("egfp", 6e-6),
    "mCherry 520 nm, 6e-6 M": cuvette("mcherry", 6e-6),
}


def run(scene: dict, estimator: str, photons: int, threads: int) -> tuple[float, dict]:
    sc = copy.deepcopy(scene)
    sc["estimator"] = estimator
    t0 = time.perf_counter()
    r = simulate(sc, photons=photons, seed=1, threads=threads)
    dt = time.perf_counter() - t0
    rel = {name: (d.fluorescence_total_stderr / d.fluorescence_total if d.fluorescence_total > 0 else float("inf"))
           for name, d in r.detectors.items()}
    return dt, rel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pilot-forward", type=int, default=200_000)
    ap.add_argument("--pilot-path", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=numba.config.NUMBA_NUM_THREADS)
    ap.add_argument("--verify", action="store_true")
    a = ap.parse_args()
    warmup()
    for setup in SETUPS.values():  # compile the path kernel too
        run(setup, "path_fluorescence", 10, a.threads)
        break
    print(f"threads {a.threads}; pilot: forward {a.pilot_forward} photons, path_fluorescence {a.pilot_path} paths")
    print("| setup | detector | estimator | pilot s | pilot rel. error | predicted s to 1% | verified rel. error (s) |")
    print("|---|---|---|---|---|---|---|")
    for label, scene in SETUPS.items():
        for estimator, pilot in (("forward", a.pilot_forward), ("path_fluorescence", a.pilot_path)):
            dt, rel = run(scene, estimator, pilot, a.threads)
            for det, e in rel.items():
                predicted = dt * (e / 0.01) ** 2
                verified = ""
                if a.verify and predicted < 600:
                    n = max(1, int(pilot * (e / 0.01) ** 2))
                    vdt, vrel = run(scene, estimator, n, a.threads)
                    verified = f"{100 * vrel[det]:.2f}% ({vdt:.1f} s, {n} photons)"
                print(f"| {label} | {det} | {estimator} | {dt:.2f} | {100 * e:.2f}% | {predicted:.1f} | {verified} |",
                      flush=True)


if __name__ == "__main__":
    main()
