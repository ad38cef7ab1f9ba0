"""The measured trade of speed against accuracy (issue 7, item 3): error against photons and against seconds.

For each setup and estimator, runs of N = N0 * 4^k photons (paths) at several seeds give the RMS relative error
of the setup's signal against a reference, and the mean wall time; the log-log slope of error against N is
fitted (-0.5 is the Monte Carlo rate). Then each quality preset (simulator/stopping.py) runs adaptively: photons,
seconds, the error it reported and the error it had against the reference.

Setups
------
* MCML slab (van de Hulst's tables, as in tests/simulator/test_slab_adding_doubling.py): the diffuse reflectance,
  reference 0.09739 (exact to its 5 decimals). Forward only (it has no fluorescence), on the analog kernel
  (the planner's choice in a scattering medium) and on the weighted elastic kernel (``elastic_kernel: weighted``).
* The paper's EGFP cuvette (``fluorosim reproduce abdellah2017``'s scene at 0.06 mol/L in Intralipid): the side
  detector's fluorescence, single fluorescence event (so both estimators estimate the same quantity); reference
  a long forward run (``--reference-photons``), whose own error is printed and subtracted in quadrature.
* A dilute fluorescein cuvette (1e-6 M in ethanol, clear, 1 cm, 490 nm): the side detector's fluorescence;
  reference a long path-fluorescence run (``--reference-paths``; that estimator is ~25x faster here, and its
  agreement with the forward one is tested in tests/simulator/test_path_fluorescence.py).

Besides the RMS error, each row reports how often the run's own reported standard error covered its actual
error (|x - ref| <= se; about 68% for a Gaussian estimate, a little less here because the reference has an error
of its own).

Writes ``docs/performance.png`` and prints the markdown tables that docs/performance.md holds.

Usage: python bench/tradeoff.py [--seeds 8] [--steps 4] [--threads 2] [--reference-photons N] [--reference-paths N]
       [--presets quick,standard,reference]
"""

from __future__ import annotations

import argparse
import copy
import math
import time
from pathlib import Path

import numba
import numpy as np

from simulator import simulate, warmup

ROOT = Path(__file__).resolve().parents[1]
VDH_R = 0.09739

MCML = {"geometry": {"kind": "slab", "thickness_cm": 0.02, "n_medium": 1.0},
        "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 90.0, "anisotropy": 0.75},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "R", "face": "top"}],
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}}

FLUORESCEIN = {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 4.0], "wall_thickness_cm": 0.125,
                            "n_wall": 1.5},
               "medium": {"solvent": "ethanol",
                          "fluorophores": [{"dye": "fluorescein_ethanol", "concentration_M": 1e-6}]},
               "source": {"kind": "pencil", "wavelength_nm": 490.0},
               "detectors": [{"name": "side", "face": "+y", "aperture_radius_cm": 0.3}],
               "spectral_grid": {"start_nm": 400, "stop_nm": 800, "step_nm": 1},
               "max_fluorescence_events": 1}


def paper_egfp() -> dict:
    from simulator.reproduce.abdellah2017 import scene_for

    sc = scene_for("egfp", 0.06, photons=1000, seed=1, pixels=None)  # single fluorescence event already
    sc.pop("photons")
    return sc


def r_names(scene: dict) -> list[str]:
    return [d["name"] for d in scene["detectors"]]


def coverage_fraction(xs: list[tuple[float, float]], ref: float) -> float:
    """Share of runs whose reported standard error covers their actual error."""
    return float(np.mean([abs(x - ref) <= se for x, se in xs])) if xs else math.nan


def signal(result, setup: str) -> tuple[float, float]:
    if setup == "MCML slab":
        d = result.detectors["R"]
        return d.total, d.total_stderr
    d = result.detectors["side_face" if "side_face" in result.detectors else "side"]
    return d.fluorescence_total, d.fluorescence_total_stderr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--threads", type=int, default=numba.config.NUMBA_NUM_THREADS)
    ap.add_argument("--reference-photons", type=int, default=160_000_000)
    ap.add_argument("--reference-paths", type=int, default=8_000_000)
    ap.add_argument("--presets", default="quick,standard,reference")
    a = ap.parse_args()
    warmup()
    # setup: (scene, variants (label, scene changes), first N, reference run (estimator, N) or None)
    setups = {"MCML slab": (MCML, (("forward, analog", {}),
                                   ("forward, weighted elastic", {"elastic_kernel": "weighted"})),
                            10_000, None),
              "paper EGFP cuvette": (paper_egfp(), (("forward", {}),
                                                    ("path_fluorescence", {"estimator": "path_fluorescence"})),
                                     20_000, ("forward", a.reference_photons)),
              "dilute fluorescein cuvette": (FLUORESCEIN, (("forward", {}),
                                                           ("path_fluorescence", {"estimator": "path_fluorescence"})),
                                             50_000, ("path_fluorescence", a.reference_paths))}
    rows, preset_rows, curves = [], [], {}
    for setup, (scene, variants, n0, reference) in setups.items():
        if reference is None:
            ref, ref_se = VDH_R, 5e-6
        else:
            t0 = time.perf_counter()
            r = simulate({**scene, "estimator": reference[0]}, photons=reference[1], seed=999, threads=a.threads)
            ref, ref_se = signal(r, setup)
            print(f"{setup}: reference run ({reference[0]}, {reference[1]:,}) {time.perf_counter() - t0:.0f} s",
                  flush=True)
        print(f"{setup}: reference {ref:.6g} ± {ref_se:.2g} ({100 * ref_se / ref:.3f}%)", flush=True)
        for est, changes in variants:
            sc = {**copy.deepcopy(scene), **changes}
            ns, errs, secs = [], [], []
            for k in range(a.steps):
                n = n0 * 4**k
                e2, ts, xs = [], [], []
                for s in range(a.seeds):
                    t0 = time.perf_counter()
                    r = simulate(sc, photons=n, seed=100 + s, threads=a.threads)
                    ts.append(time.perf_counter() - t0)
                    x, se = signal(r, setup)
                    xs.append((x, se))
                    e2.append(((x - ref) / ref) ** 2)
                rms = math.sqrt(max(np.mean(e2) - (ref_se / ref) ** 2, 0.0))
                cover = coverage_fraction(xs, ref)
                ns.append(n), errs.append(rms), secs.append(float(np.mean(ts)))
                rows.append((setup, est, n, rms, secs[-1], cover))
                print(f"  {est:26s} N {n:>10,}: rms rel. error {100 * rms:.3f}%  {secs[-1]:.2f} s  "
                      f"covered {100 * cover:.0f}%", flush=True)
            ok = [i for i, e in enumerate(errs) if e > 0]
            slope = float(np.polyfit(np.log(np.array(ns)[ok]), np.log(np.array(errs)[ok]), 1)[0]) if len(ok) > 1 \
                else math.nan
            curves[(setup, est)] = (ns, errs, secs, slope)
            for q in a.presets.split(","):
                t0 = time.perf_counter()
                r = simulate({**sc, "quality": q, "target": {"detector": "R" if setup == "MCML slab" else
                                                             "side_face" if "side_face" in r_names(sc) else "side",
                                                             "signal": "total" if setup == "MCML slab"
                                                             else "fluorescence"}},
                             seed=7, threads=a.threads)
                dt = time.perf_counter() - t0
                x, _ = signal(r, setup)
                preset_rows.append((setup, est, q, r.stopping.photons, dt, r.stopping.relative_error,
                                    abs(x - ref) / ref, r.stopping.reason))
                print(f"  {est:17s} {q}: {r.stopping.photons:,} photons, {dt:.1f} s, reported "
                      f"{100 * r.stopping.relative_error:.2f}%, actual {100 * abs(x - ref) / ref:.2f}%", flush=True)
    _plot(curves, ROOT / "docs" / "performance.png")
    print(f"\n{a.seeds} seeds per row, {a.threads} threads")
    print("\n| setup | estimator | photons | RMS rel. error | seconds | reported error covered | slope of error vs N |")
    print("|---|---|---|---|---|---|---|")
    for setup, est, n, rms, sec, cover in rows:
        print(f"| {setup} | {est} | {n:,} | {100 * rms:.3f}% | {sec:.2f} | {100 * cover:.0f}% | "
              f"{curves[(setup, est)][3]:.2f} |")
    print("\n| setup | estimator | preset | photons | seconds | reported error | actual error | stopped |")
    print("|---|---|---|---|---|---|---|---|")
    for setup, est, q, n, dt, rep, act, why in preset_rows:
        print(f"| {setup} | {est} | {q} | {n:,} | {dt:.1f} | {100 * rep:.2f}% | {100 * act:.2f}% | {why} |")


def _plot(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for (setup, est), (ns, errs, secs, slope) in curves.items():
        label = f"{setup}, {est} (slope {slope:.2f})"
        ax1.loglog(ns, np.maximum(errs, 1e-6), "o-", label=label)
        ax2.loglog(secs, np.maximum(errs, 1e-6), "o-", label=label)
    for ax, xl in ((ax1, "photons (paths)"), (ax2, "wall time (s)")):
        ax.set_xlabel(xl)
        ax.set_ylabel("RMS relative error")
        ax.grid(True, which="both", alpha=0.3)
    n = np.array([1e4, 1e8])
    ax1.loglog(n, 0.3 * (n / 1e4) ** -0.5, "k--", lw=0.8, label="N^-1/2")
    ax1.legend(fontsize=7)
    fig.suptitle("fluorosim: error against photons and seconds (bench/tradeoff.py)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
