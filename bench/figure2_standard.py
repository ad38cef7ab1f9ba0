"""The four Figure 2 cases of ``fluorosim reproduce abdellah2017 --quality standard`` (default estimator), built
and run as the command builds them: each case's Figure 2 scene (light tracing, camera and scenery) and its face
detectors' forward scene, one scene at a time (``run_cases(lanes=1)``, so that each scene's CPU seconds are its
own); per scene CPU s (this process, all threads), wall s, load; per image median_relative_error_lit (whole, glow
alone), lit pixels, budgets; per face-detector scene the fluorescence counts; writes figure2.png.

Usage: python bench/figure2_standard.py THREADS OUT_DIR
"""

import json
import os
import sys
import time
from pathlib import Path

from simulator.reproduce import abdellah2017 as A

threads = int(sys.argv[1])
out = Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
figure2 = (A.MAIN_CONCENTRATION_M, A.RENDER_DILUTE_M)
cases = [c for c in A.build_cases(A.QUALITIES["standard"]) if c.concentration_M in figure2]
marks: list[tuple[str, float, float, float]] = []


def progress(i, n, label):
    marks.append((label, time.process_time(), time.time(), os.getloadavg()[0]))


T0, C0 = time.time(), time.process_time()
results = A.run_cases(cases, threads=threads, progress=progress, lanes=1)
marks.append(("end", time.process_time(), time.time(), os.getloadavg()[0]))
for (label, c0, t0, l0), (_, c1, t1, l1) in zip(marks, marks[1:], strict=False):
    print(json.dumps({"scene": label, "cpu_s": round(c1 - c0, 1), "wall_s": round(t1 - t0, 1), "load": [l0, l1]}),
          flush=True)
for case, cr in zip(cases, results, strict=True):
    summ = A._case_summary(case, cr)
    cam = summ["camera"]
    print(json.dumps({
        "label": case.label, "render": summ["render"], "median_relative_error_lit": cam["median_relative_error_lit"],
        "glow_median_relative_error_lit": cam["glow_median_relative_error_lit"], "lit_pixels": cam["lit_pixels"],
        "pixels": cam["pixels"], "scenery_work": cam["scenery_work"], "faces_photons": summ["photons"],
        "fluorescence_counts": {k: round(v["fluorescence_total"] * summ["photons"])
                                for k, v in summ["detectors"].items()}}), flush=True)
fig = A._figure2(out / "figure2.png", cases, results)
print(json.dumps({"total_cpu_s": round(time.process_time() - C0, 1), "total_wall_s": round(time.time() - T0, 1),
                  "threads": threads, "figure2": fig}, default=str), flush=True)
