"""Cameras: the path-fluorescence estimator (pixel side + light side) against light tracing, per CPU second.

On the quick Figure 2 scene of ``simulator.reproduce.abdellah2017`` (the walled cuvette, its camera at the quick
resolution, no scenery and no face detectors: the camera alone), at the two rendered concentrations, each
estimator runs the same photons, alternating, ``--repeats`` times with different seeds (one thread, process CPU
time). Printed per estimator: the median over repeats of the CPU seconds and of the fluorescence image's median
relative error over its lit pixels (path_fluorescence renders fluorescence only, so light tracing's figure is
taken on its fluorescence too: each pixel's fluorescence luminance error from its cells' errors, the bands of a
photon's fluorescence being one band), err^2 x CPU s (lower is better), the fluorescence totals, and the pixel
side's share of path_fluorescence's image.

    python bench/path_camera.py [--photons 40000] [--repeats 3] [--dye egfp]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from simulator import load_scene, simulate
from simulator.camera import luminance_code_weights, median_relative_error_lit
from simulator.checks import mean_launched_energy
from simulator.lower import lower_scene
from simulator.reproduce import abdellah2017 as ab


def scene(dye: str, conc: float, estimator: str, photons: int, seed: int) -> dict:
    sc = ab.scene_for(dye, conc, photons, seed, pixels=ab.QUALITIES["quick"].pixels, estimator=estimator)
    sc["detectors"] = [d for d in sc["detectors"] if d.get("kind") == "camera"]
    sc["chunk_photons"] = max(256, photons // 40)
    return sc


def fluorescence_lit_error(sc: dict, cam) -> float:
    """Median over the lit pixels of the relative error of the fluorescence luminance (cells' errors added in
    quadrature over the bands)."""
    s = load_scene(sc)
    ki = lower_scene(s)
    lw = luminance_code_weights(s, ki, s.cameras[0], mean_launched_energy(ki))[:, 1]
    n = cam.launched_photons
    y = (cam.fluorescence_counts * lw).sum(axis=2) / n
    y_se = np.sqrt(((cam.fluorescence_counts_stderr * lw) ** 2).sum(axis=2)) / n
    return float(median_relative_error_lit(y, y_se))


def run_once(dye: str, conc: float, estimator: str, photons: int, seed: int) -> tuple[float, float, dict, tuple]:
    sc = scene(dye, conc, estimator, photons, seed)
    t0 = time.process_time()
    res = simulate(sc, threads=1)
    t = time.process_time() - t0
    cam = res.cameras["camera"]
    return t, fluorescence_lit_error(sc, cam), res.work, (cam.fluorescence_total, cam.fluorescence_total_stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=40_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dye", default=next(iter(ab.DYES)))
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} at start; dye {args.dye}; {args.photons} photons per run; "
          f"{args.repeats} alternating repeats; camera {ab.QUALITIES['quick'].pixels} pixels")
    ests = ("light_tracing", "path_fluorescence")
    for est in ests:  # compile both before timing
        run_once(args.dye, ab.RENDER_DILUTE_M, est, 40_000, 1)
    for conc in (ab.MAIN_CONCENTRATION_M, ab.RENDER_DILUTE_M):
        rows: dict[str, list[tuple[float, float]]] = {e: [] for e in ests}
        shares: list[float] = []
        totals: dict = {}
        for r in range(args.repeats):
            for est in (ests if r % 2 == 0 else ests[::-1]):
                t, err, work, tot = run_once(args.dye, conc, est, args.photons, 100 + r)
                rows[est].append((t, err))
                totals[est] = tot
                if est == "path_fluorescence":
                    shares.append(work["camera_pixel_side_share"])
        med = {}
        for est, v in rows.items():
            t = statistics.median(x for x, _ in v)
            e = statistics.median(y for _, y in v)
            med[est] = e * e * t
            print(f"{conc:g} M  {est:17s} CPU {t:7.2f} s  fluorescence lit-pixel error {e:.4f}  err^2 x CPU s "
                  f"{e * e * t:.3e}  (last run's fluorescence total {totals[est][0]:.4e} +- {totals[est][1]:.1e})")
        print(f"{conc:g} M  path_fluorescence efficiency / light_tracing's: "
              f"{med['light_tracing'] / med['path_fluorescence']:.3f}x  (pixel-side share of the image: "
              f"{', '.join(f'{s:.3f}' for s in shares)})")
    print(f"load average {os.getloadavg()[0]:.2f} at end")


if __name__ == "__main__":
    main()
