"""CPU time of the path-fluorescence estimator on face detectors (the cuvettes of bench/estimators.py, EGFP 0.06 M
and 6e-6 M, with its side_cone detector; 1 thread), for a side-by-side check of a change to the shared path
kernels against a baseline checkout: run it alternately in both trees, e.g.

    for i in 1 2 3; do (cd /tmp/base0 && PYTHONPATH=/tmp/base0 python $WT/bench/path_faces_speed.py 20000);
                       (cd $WT && python bench/path_faces_speed.py 20000); done

It prints the CPU seconds of each run and the side detector's total (identical in both trees when the change
keeps the results bit for bit).
"""

import sys
import time

from simulator import simulate
from simulator.reproduce.abdellah2017 import scene_for


def main() -> None:
    photons = int(sys.argv[1]) if len(sys.argv) > 1 else 20_000
    out = []
    for dye, c in (("egfp", 0.06), ("egfp", 6e-6)):
        sc = scene_for(dye, c, photons=photons, seed=1, pixels=None)
        sc["detectors"].append({"name": "side_cone", "face": "+y", "aperture_radius_cm": 0.3,
                                "acceptance_half_angle_deg": 20.0})
        sc["estimator"] = "path_fluorescence"
        simulate(dict(sc, photons=2000), threads=1)  # compile or load before timing
        t = time.process_time()
        r = simulate(sc, threads=1)
        out.append(f"{dye} {c:g}: {time.process_time() - t:.2f} CPU s, side total {r.detectors['side'].total:.6g}")
    print(" | ".join(out))


if __name__ == "__main__":
    main()
