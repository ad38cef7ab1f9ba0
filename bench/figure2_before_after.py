"""One Figure 2 case of the standard quality, before and after the margin work, in one process (CPU s of this
process, all threads; the order alternates with ORDER): *before*, one light-traced scene with the face detectors in
the walk, a tenth of the case's photons in 64 chunks, 16 scenery paths per pixel and band; *after*, the case as
``build_cases`` makes it now (the Figure 2 scene of ``STANDARD_RENDER``'s budget in ``LIGHT_TRACING_CHUNKS`` chunks,
and the face detectors' forward scene). Prints per configuration CPU s, wall s, load, median_relative_error_lit
(whole image, glow alone) and the face detectors' fluorescence counts.

Usage: python bench/figure2_before_after.py DYE CONC THREADS [ORDER: after,before (default) or before,after]
"""

import json
import os
import sys
import time

from simulator import simulate
from simulator.reproduce import abdellah2017 as A

dye, conc, threads = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
order = (sys.argv[4] if len(sys.argv) > 4 else "after,before").split(",")
q = A.QUALITIES["standard"]
case = next(c for c in A.build_cases(q) if c.dye == dye and c.concentration_M == conc)
photons = q.photons_main if conc == A.MAIN_CONCENTRATION_M else q.photons_series
before = A.scene_for(dye, conc, int(photons * A.LIGHT_TRACING_PHOTON_FRACTION), case.scene["seed"], pixels=q.pixels,
                     estimator="light_tracing", samples_per_pixel=16)
before["chunk_photons"] = max(A.LIGHT_TRACING_CHUNK_PHOTONS, -(-before["photons"] // 64))


def counts(r):
    return {k: round(v.fluorescence_total * r.provenance.photons) for k, v in r.detectors.items()}


for name in order:
    l0, t0, c0 = os.getloadavg()[0], time.time(), time.process_time()
    if name == "before":
        r = simulate(before, threads=threads)
        cam, faces = r.cameras["camera"], counts(r)
        budget = {"photons": before["photons"], "chunks": -(-before["photons"] // before["chunk_photons"]), "spp": 16}
    else:
        rr, rf = simulate(case.render, threads=threads), simulate(case.scene, threads=threads)
        cam, faces = rr.cameras["camera"], counts(rf)
        budget = {"photons": case.render["photons"],
                  "chunks": -(-case.render["photons"] // case.render["chunk_photons"]),
                  "spp": case.render["scenery"]["samples_per_pixel"], "faces_photons": case.scene["photons"]}
    print(json.dumps({"config": name, "case": case.label, **budget, "cpu_s": round(time.process_time() - c0, 1),
                      "wall_s": round(time.time() - t0, 1), "load": [l0, os.getloadavg()[0]],
                      "median_relative_error_lit": cam.median_relative_error_lit,
                      "glow_median_relative_error_lit": cam.glow_median_relative_error_lit,
                      "fluorescence_counts": faces}), flush=True)
