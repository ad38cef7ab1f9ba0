"""False failures of the validation checks (issue 15) over many seeds of the test scenes, against what the
checks' stated confidence predicts.

Every scene here is simulated correctly (tests/simulator/test_checks_verdicts.py; the issue's references), so
every failed assessable check is a false failure. The prediction: each assessable check fails by chance with at
most the probability of its Monte Carlo tolerance being exceeded when the model is exact (the model uncertainty
only lowers it): two-sided 4 sigma (6.3e-5) for the centroid, the QY lower bound, the expected Stokes loss and the
ledgers (rounding: 0); one-sided 4 sigma (3.2e-5) for the detected-energy, Stokes and QY upper bounds; the angle
bound (bootstrap noise floor mean + 4 sd) taken as one-sided 4 sigma too. A spectral entry fails if either of its
two tests fails: 9.5e-5.

Run: ``python bench/checks_false_failures.py [--seeds 40] [--photons 200000]``; prints the counts per scene and
in all, side by side with the prediction.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "simulator"))

from check_scenes import cascade_cube, dilute_cube, egfp_molar_cuvette

from simulator import simulate

TWO = 2 * stats.norm.sf(4.0)
ONE = stats.norm.sf(4.0)


def _p_false(name: str) -> float:
    if "ledger" in name:
        return 0.0
    if "<=" in name or "non-negative" in name:
        return ONE
    return TWO


def _egfp_single(photons: int, seed: int) -> dict:
    return {**egfp_molar_cuvette(photons, seed), "max_fluorescence_events": 1}


SCENES = {"dilute cube": dilute_cube, "cascade cube": cascade_cube, "EGFP 1 M": egfp_molar_cuvette,
          "EGFP 1 M, one event": _egfp_single}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--photons", type=int, default=200_000)
    args = ap.parse_args()
    t0 = time.perf_counter()
    total_fail, total_pred, total_assessed = 0, 0.0, 0
    print(f"{args.seeds} seeds x {args.photons:,} photons per scene")
    print("scene | assessable checks (all seeds) | not assessable | false failures | predicted (stated confidence)")
    for label, build in SCENES.items():
        fails, pred, assessed, skipped, failed_names = 0, 0.0, 0, 0, []
        for seed in range(1, args.seeds + 1):
            c = simulate(build(args.photons, seed)).checks
            for e in c.energy:
                if e.verdict == "not_assessable":
                    skipped += 1
                    continue
                assessed += 1
                pred += _p_false(e.name)
                if e.verdict == "failed":
                    fails += 1
                    failed_names.append((seed, e.name))
            for s in c.spectral:
                if s.verdict == "not_assessable":
                    skipped += 1
                    continue
                assessed += 1
                pred += TWO + ONE
                if s.verdict == "failed":
                    fails += 1
                    failed_names.append((seed, s.detector, s.fluorophore))
            skipped += sum("not assessed" in x for x in c.notes)
        print(f"{label} | {assessed} | {skipped} | {fails} | {pred:.4f}"
              + (f"  {failed_names}" if failed_names else ""))
        total_fail += fails
        total_pred += pred
        total_assessed += assessed
    print(f"all | {total_assessed} | | {total_fail} | {total_pred:.4f} "
          f"(P(>= 1 false failure) predicted <= {1 - stats.poisson.pmf(0, total_pred):.3f}); "
          f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
