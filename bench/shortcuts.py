"""Benchmark: the planner's shortcuts against the full model, as time to a 1% relative error.

For each scene the full model (``shortcuts: false``: the analog kernel, every fluorescence event) and the planned
run are timed at the same photon count, alternately, ``--reps`` times each (the fastest run counts: this machine is
shared); the time to 1% is ``t x (e / 0.01)^2`` from the run's time ``t`` and the relative error ``e`` of its
worst signal (band totals of every detector, or their fluorescence). Prints a markdown table.

    python bench/shortcuts.py [--photons 200000] [--reps 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("FLUOROSIM_DATABASE_URL", "sqlite:////tmp/fluorosim_bench_shortcuts.db")

from simulator import simulate, warmup

POINT = {"spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}, "chunk_photons": 8192}
CUVETTE = {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1, "n_wall": 1.5,
           "n_medium": 1.33}
DYE = {"name": "dye", "concentration_M": 1e-6, "quantum_yield": 0.6,
       "extinction": {"wavelength_nm": [400.0, 488.0, 520.0, 560.0], "per_M_per_cm": [1e4, 5.6e4, 1e4, 0.0]},
       "emission": {"wavelength_nm": [490.0, 510.0, 600.0], "relative": [0.0, 1.0, 0.0]}}

CASES = [
    ("MCML slab (elastic, tau 2, albedo 0.9)", "total", {
        **POINT, "geometry": {"kind": "slab", "thickness_cm": 0.02, "n_medium": 1.0},
        "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 90.0, "anisotropy": 0.75},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "R", "face": "top"}, {"name": "T", "face": "bottom"}]}),
    ("turbid glass cuvette, no dye (mu_s 50, albedo 0.999)", "total", {
        **POINT, "geometry": CUVETTE,
        "medium": {"absorption_per_cm": 0.05, "scattering_per_cm": 50.0, "anisotropy": 0.8},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "side", "face": "+y", "aperture_radius_cm": 0.3},
                      {"name": "through", "face": "+x"}]}),
    ("absorbing slab (tau 20, albedo 0.5)", "total", {
        **POINT, "geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.4},
        "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 10.0, "anisotropy": 0.0},
        "source": {"kind": "pencil", "wavelength_nm": 500.0}, "detectors": [{"name": "R", "face": "top"}]}),
    ("clear glass cuvette, A = 1 (Beer-Lambert)", "total", {
        **POINT, "geometry": CUVETTE, "medium": {"absorption_per_cm": 2.302585},
        "source": {"kind": "beam", "radius_cm": 0.1, "wavelength_nm": 500.0},
        "detectors": [{"name": "through", "face": "+x"}]}),
    ("clear glass cuvette, A = 5 (Beer-Lambert)", "total", {
        **POINT, "geometry": CUVETTE, "medium": {"absorption_per_cm": 11.51293},
        "source": {"kind": "beam", "radius_cm": 0.1, "wavelength_nm": 500.0},
        "detectors": [{"name": "through", "face": "+x"}]}),
    # the planner drops cascades only where their estimated share is below 1/4 of the target error, so the work
    # it saves is at most about that share: expect no measurable gain (the cascades are what it leaves out)
    ("dilute dye cuvette, 1e-9 M, 1% fluorescence target (cascade shortcut)", "fluorescence", {
        "geometry": CUVETTE, "medium": {"scattering_per_cm": 20.0, "anisotropy": 0.7,
                                        "fluorophores": [{**DYE, "concentration_M": 1e-9}]},
        "source": {"kind": "pencil", "wavelength_nm": 488.0},
        "detectors": [{"name": "side", "face": "+y"}, {"name": "front", "face": "-x"}],
        "spectral_grid": {"start_nm": 480, "stop_nm": 600, "step_nm": 5}, "chunk_photons": 8192,
        "target_relative_error": 0.01, "target": {"signal": "fluorescence"}}),
]


def worst_error(result, signal: str) -> float:
    errs = []
    for d in result.detectors.values():
        value, se = (d.total, d.total_stderr) if signal == "total" else (d.fluorescence_total,
                                                                          d.fluorescence_total_stderr)
        errs.append(se / value if value > 0 else float("inf"))
    return max(errs)


def measure(scene: dict, photons: int, threads: int, seed: int):
    t0 = time.perf_counter()
    r = simulate({**scene, "photons": photons}, seed=seed, threads=threads)
    return time.perf_counter() - t0, r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=200_000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    warmup()
    rows = []
    for name, signal, scene in CASES:
        adaptive = "target_relative_error" in scene
        fixed = {k: v for k, v in scene.items() if k != "target_relative_error"}
        # the cascade shortcut needs the target error (here out of reach: the planned run goes to --photons)
        variants = {"full": {**fixed, "shortcuts": False}, "planned": scene if adaptive else fixed}
        if not adaptive:  # elastic scenes: also the weighted kernel forced
            variants["weighted"] = {**fixed, "elastic_kernel": "weighted"}
        best = {}
        for rep in range(args.reps):
            for label, sc in variants.items():
                t, r = measure(sc, args.photons, args.threads, seed=100 + rep)
                if label not in best or t < best[label][0]:
                    best[label] = (t, worst_error(r, signal), r)
        to_1 = {k: (t * (e / 0.01) ** 2, r.provenance.photons / t, e, r) for k, (t, e, r) in best.items()}
        rows.append((name, to_1))
    print(f"photons per run {args.photons}, best of {args.reps}, {args.threads} threads; s to 1% = t (e / 1%)^2\n")
    print("| scene | planner's choice | analog (full model): photons/s, rel. error, s to 1% | weighted elastic: "
          "photons/s, rel. error, s to 1% | planned run: s to 1% | planned vs full |")
    print("|---|---|---|---|---|---|")
    for name, to_1 in rows:
        plan = to_1["planned"][3].plan
        choice = plan.kernel + "".join(f"; {s.split(' (')[0]}" for s in plan.shortcuts if "kernel" not in s)
        cells = []
        for k in ("full", "weighted"):
            if k in to_1:
                t1, rate, e, _ = to_1[k]
                cells.append(f"{rate:.3g}, {100 * e:.3g}%, {t1:.3g}")
            else:
                cells.append("(fluorescent)")
        tp, tf = to_1["planned"][0], to_1["full"][0]
        gain = tf / tp if tp > 0 else float("inf")
        print(f"| {name} | {choice} | {cells[0]} | {cells[1]} | {tp:.3g} | {gain:.3g}x |")


if __name__ == "__main__":
    main()
