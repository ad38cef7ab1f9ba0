"""A calibration benchmark: recover EGFP concentration and scattering from a synthetic spectrum of a scattering
EGFP cuvette, and report the wall time, the full simulations spent and the forward model's measured error.

Usage::

    python bench/calibration.py [--threads T] [--photons N] [--out DIR] [--json]
    python bench/calibration.py --forward-model-study [--threads T]

Scene: ``examples/egfp_scattering_cuvette.json`` (EGFP in an Intralipid-like scatterer, mu_s(lambda) =
at_500nm_per_cm x (lambda / 500 nm)^-2.4, g = 0.7, 1 cm cuvette, 488 nm pencil beam). Observable: everything the
"front" detector (the entry face) records, 470-650 nm: the back-scattered 488 nm line and the EGFP fluorescence,
whose ratio carries the concentration and the scattering. Parameters: ``concentration_M`` (log-uniform 3e-6 to
3e-5 M) and ``scattering_per_cm`` (the power law's at_500nm_per_cm, log-uniform 30 to 300 cm^-1); the instrument
scale is free (3 sampled parameters).

Lab data: a full simulation at the truth (1e-5 M, 100 cm^-1) with 10^6 photons and a seed no design run uses,
times a scale of 1e4, plus Gaussian noise of sd 2% of each value and 0.5% of the fluorescence peak; the stated
sigma also includes that simulation's own Monte Carlo error (so it is honest).

``--forward-model-study`` instead compares forward-model designs at the same cost per point (independent seeds or
common random numbers, 32 or 64 points of 2e5 photons) against reference simulations of 2e6 photons at 4 points
of the prior box that no design uses: the chi-square per bin of emulator minus reference against the emulator's
claimed variance (Monte Carlo only, and with its measured errors) plus the reference's, and the RMS relative
difference in the fluorescence band (500-650 nm) and at the 488 nm line.

Reported: wall time of the calibration (design and hold-out simulations, fitting, sampling to convergence, the
best-fit re-simulation), the number of full simulations, the emulator's measured error (hold-out, and against the
10^6-photon truth simulation), the posterior intervals against the truth and the sampler's diagnostics.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TRUTH = {"concentration_M": 1e-5, "scattering_per_cm": 100.0, "scale": 1e4}


def study(threads: int) -> dict:
    """Forward-model designs against 2e6-photon references (see the module docstring)."""
    from simulator.calibration import build_forward_model, load_spec, parse_lab_data
    from simulator.calibration.emulator import simulate_spectrum
    from simulator.calibration.labdata import select
    from simulator.calibration.posterior import rank1_gaussian
    from simulator.calibration.run import _window

    scene = json.loads((ROOT / "examples" / "egfp_scattering_cuvette.json").read_text())
    lam = np.arange(470.0, 651.0, 1.0)
    data = parse_lab_data("wavelength_nm,value,sigma\n" + "".join(f"{w},1,1\n" for w in lam))
    points = np.array([[-5.3, 1.7], [-4.8, 2.3], [-5.1, 2.05], [-4.65, 1.6]])  # log10 c, log10 mu_s(500)
    refs = []
    for k, z in enumerate(points):
        model = load_spec(_spec(scene, 200_000, None))
        sc = model.scene_at(10.0**z)
        refs.append(simulate_spectrum(sc, detector=1, signal="total", bins=slice(None), photons=2_000_000,
                                      seed=5 * 10**6 + k, threads=threads))
    out = {}
    for seeds, n in (("independent", 32), ("common", 32), ("independent", 64)):
        spec = _spec(scene, 200_000, n)
        spec["forward_model"]["seeds"] = seeds
        model = load_spec(spec)
        g = model.scene.spectral_grid
        sel = select(data, detector="front", grid_lo_nm=g.start_nm, grid_hi_nm=g.stop_nm, range_nm=(470, 650),
                     shift_margin_nm=0, n_parameters=3)
        w = _window(model, sel, 0.0)
        t0 = time.perf_counter()
        b = build_forward_model(model, data, w, threads=threads)
        build = time.perf_counter() - t0
        em = b.emulator
        wl = em.wavelength_nm
        fl, line = (wl >= 500) & (wl <= 650), np.argmin(np.abs(wl - 488))
        rows = []
        for z, ref in zip(points, refs, strict=True):
            rv, rvar = ref.value[w], ref.variance[w]
            m0, v0, l0 = em.predict(z[None, :], with_error=False)
            m1, v1, l1 = em.predict(z[None, :])
            c0, _ = rank1_gaussian(m0 - rv, v0 + rvar, m0, l0)
            c1, _ = rank1_gaussian(m1 - rv, v1 + rvar, m1, l1)
            rows.append({"chi2_per_bin_mc_only": float(c0[0] / rv.size), "chi2_per_bin": float(c1[0] / rv.size),
                         "fluorescence_rms_rel": float(np.sqrt(np.mean((m0[0][fl] - rv[fl]) ** 2)
                                                               / np.mean(rv[fl] ** 2))),
                         "reference_fluorescence_rms_rel_noise": float(np.sqrt(np.mean(rvar[fl])
                                                                               / np.mean(rv[fl] ** 2))),
                         "line_rel": float((m0[0][line] - rv[line]) / rv[line])})
        out[f"{seeds}-{n}"] = {"build_s": build, "simulations": b.simulations, "eps_shape": em.eps_shape,
                               "eps_level": em.eps_level, "kappa_shape": em.kappa_shape,
                               "kappa_level": em.kappa_level, "components": em.components,
                               "shape_smoother": list(em.shape_model), "points": rows}
    return out


def _spec(scene: dict, photons: int, design_points: int | None) -> dict:
    return {
        "scene": scene,
        "observable": {"detector": "front", "signal": "total", "range_nm": [470.0, 650.0]},
        "parameters": [
            {"name": "concentration_M", "path": "medium.fluorophores.0.concentration_M",
             "prior": {"kind": "log_uniform", "low": 3e-6, "high": 3e-5}},
            {"name": "scattering_per_cm", "path": "medium.scattering_per_cm",
             "prior": {"kind": "log_uniform", "low": 30.0, "high": 300.0}},
        ],
        "instrument": {"scale": "free"},
        "sampler": {"seed": 1},
        "forward_model": {"photons": photons, **({"design_points": design_points} if design_points else {})},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    ap.add_argument("--photons", type=int, default=200_000, help="photons per design simulation")
    ap.add_argument("--design-points", type=int, default=None)
    ap.add_argument("--data-photons", type=int, default=1_000_000)
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--forward-model-study", action="store_true", help="compare forward-model designs instead")
    args = ap.parse_args()

    import numba

    from simulator import warmup
    from simulator.calibration import calibrate, load_spec, write_lab_data
    from simulator.calibration.emulator import simulate_spectrum
    from simulator.calibration.posterior import rank1_gaussian

    threads = args.threads or numba.config.NUMBA_NUM_THREADS
    t_warm = warmup()
    if args.forward_model_study:
        print(json.dumps(study(threads), indent=1))
        return 0
    scene = json.loads((ROOT / "examples" / "egfp_scattering_cuvette.json").read_text())
    spec = _spec(scene, args.photons, args.design_points)
    model = load_spec(spec)
    truth_scene = model.scene_at([TRUTH["concentration_M"], TRUTH["scattering_per_cm"]])
    grid = truth_scene.spectral_grid.centres_nm
    t0 = time.perf_counter()
    ref = simulate_spectrum(truth_scene, detector=1, signal="total", bins=slice(None), photons=args.data_photons,
                            seed=10**6, threads=threads)
    t_data = time.perf_counter() - t0
    sel = (grid >= 470) & (grid <= 650)
    y = TRUTH["scale"] * ref.value[sel]
    fl_peak = float(np.max(y[grid[sel] > 495]))
    sd_noise = np.sqrt((0.02 * y) ** 2 + (0.005 * fl_peak) ** 2)
    rng = np.random.default_rng(2024)
    data = y + rng.normal(0.0, sd_noise)
    sigma = np.sqrt(sd_noise**2 + TRUTH["scale"] ** 2 * ref.variance[sel])

    out = args.out or Path(tempfile.mkdtemp(prefix="fluorosim-bench-calibration-"))
    out.mkdir(parents=True, exist_ok=True)
    write_lab_data(out / "data.csv", grid[sel], data, sigma,
                   comments=[f"synthetic: truth {TRUTH}, {args.data_photons} photons, seed 1000000"])
    (out / "spec.json").write_text(json.dumps(spec))

    t0 = time.perf_counter()
    result = calibrate(model, out / "data.csv", out, threads=threads, overwrite=True)
    wall = time.perf_counter() - t0
    s = result.summary
    fm = s["forward_model"]

    # the emulator at the truth against the 1e6-photon simulation (independent seed)
    em = result.forward_model.emulator
    z_truth = np.array([[np.log10(TRUTH["concentration_M"]), np.log10(TRUTH["scattering_per_cm"])]])
    m, v, level = em.predict(z_truth)
    ref_w = ref.value[result.forward_model.window]
    ref_v = ref.variance[result.forward_model.window]
    c2, _ = rank1_gaussian(m - ref_w, v + ref_v, m, level)
    chi2_truth = float(c2[0] / ref_w.size)
    rel_truth = float(np.sqrt(np.sum((m[0] - ref_w) ** 2) / np.sum(ref_w**2)))
    fl = em.wavelength_nm > 495
    rel_truth_fl = float(np.sqrt(np.sum((m[0][fl] - ref_w[fl]) ** 2) / np.sum(ref_w[fl] ** 2)))
    noise_fl = float(np.sqrt(np.sum(v[0][fl] + ref_v[fl]) / np.sum(ref_w[fl] ** 2)))

    truths = {"concentration_M": TRUTH["concentration_M"], "scattering_per_cm": TRUTH["scattering_per_cm"],
              "scale": TRUTH["scale"]}
    recovery = {n: {**s["parameters"][n], "truth": t,
                    "inside_95": bool(s["parameters"][n]["p2_5"] <= t <= s["parameters"][n]["p97_5"]),
                    "inside_68": bool(s["parameters"][n]["p16"] <= t <= s["parameters"][n]["p84"])}
                for n, t in truths.items()}
    figures = {
        "threads": threads, "warmup_s": t_warm, "data_simulation_s": t_data,
        "calibration_wall_s": wall,
        "full_simulations": fm["simulations"],
        "design_points": fm["design_points"], "holdout_points": fm["holdout_points"],
        "photons_per_simulation": fm["photons"],
        "simulation_s": fm["design_simulation_s"], "sampling_s": s["sampler"]["elapsed_s"],
        "emulator": {"relative_error_beyond_mc": fm["relative_error"], "error_inflation": fm["error_inflation"],
                     "holdout_shape_chi2_per_bin_mc_only": fm["holdout"]["shape_chi2_per_bin_mc_only"],
                     "holdout_level_chi2_mc_only": fm["holdout"]["level_chi2_mc_only"],
                     "holdout_chi2_per_bin_mc_only": fm["holdout"]["chi2_per_bin_mc_only"],
                     "holdout_rms_relative_residual": fm["holdout"]["rms_relative_residual"],
                     "holdout_rms_relative_noise_of_holdout": fm["holdout"]["rms_relative_noise_of_holdout"],
                     "holdout_band_total_relative_error_rms": fm["holdout"]["band_total_relative_error_rms"],
                     "holdout_band_total_relative_noise_rms": fm["holdout"]["band_total_relative_noise_rms"],
                     "at_truth_vs_1e6_photons_chi2_per_bin": chi2_truth,
                     "at_truth_rms_relative_difference": rel_truth,
                     "at_truth_fluorescence_rms_relative_difference": rel_truth_fl,
                     "at_truth_fluorescence_expected_noise": noise_fl,
                     "smoother": fm["shape_smoother"]},
        "diagnostics": s["diagnostics"],
        "recovery": recovery,
        "best_fit": s["best_fit"]["parameters"],
        "reduced_chi_square": s["checks"]["lab_data"]["value"],
        "emulator_at_best_fit_chi2_per_bin": s["checks"]["forward_model_at_best_fit"]["chi2_per_bin"],
        "checks_passed": s["checks"]["passed"],
        "out": str(out),
    }
    if args.json:
        print(json.dumps(figures, indent=1))
    else:
        print(f"calibration wall time {wall:.1f} s on {threads} threads ({fm['simulations']} full simulations of "
              f"{fm['photons']:,} photons, {fm['design_simulation_s']:.1f} s; sampling "
              f"{s['sampler']['elapsed_s']:.1f} s, {s['diagnostics']['steps']} steps, converged "
              f"{s['diagnostics']['converged']})")
        print(f"emulator: Monte Carlo sd inflated x{fm['error_inflation']['shape_per_bin']:.2f} (shape), "
              f"x{fm['error_inflation']['level']:.2f} (level); error beyond that "
              f"{100 * fm['relative_error']['shape_per_bin']:.2f}% per bin, {100 * fm['relative_error']['level']:.2f}% "
              "in level; hold-out chi2/bin "
              f"{fm['holdout']['chi2_per_bin_mc_only']:.3f}; at the truth vs 1e6 photons chi2/bin {chi2_truth:.3f}, "
              f"fluorescence RMS difference {100 * rel_truth_fl:.2f}% (noise {100 * noise_fl:.2f}%)")
        for n, r in recovery.items():
            print(f"  {n}: truth {r['truth']:.4g}, median {r['median']:.4g}, 95% [{r['p2_5']:.4g}, {r['p97_5']:.4g}]"
                  f" inside: {r['inside_95']}; tau {s['diagnostics']['autocorr_time'][n]:.1f}, ESS "
                  f"{s['diagnostics']['effective_samples'][n]:.0f}")
        print(f"acceptance {s['diagnostics']['acceptance_fraction']:.3f}; reduced chi-square "
              f"{figures['reduced_chi_square']:.3f}; checks passed {s['checks']['passed']}; outputs in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
