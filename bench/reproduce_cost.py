"""Where the CPU of ``fluorosim reproduce abdellah2017`` goes, per Figure 2 scene, and what its image's
``median_relative_error_lit`` becomes at other budgets (simulator/reproduce/abdellah2017.py).

``render DYE CONC PHOTONS SPP THREADS OUT.npz [PIXELS_W PIXELS_H]``: one Figure 2 scene as ``build_cases`` makes it
(light tracing in ``LIGHT_TRACING_CHUNKS`` chunks, the scenery with ``SPP`` camera paths per pixel and band, the
standard quality's pixels unless given, no face detectors unless ``FACES=1``), with ``PHOTONS`` light-traced
photons. Prints the process's CPU seconds of
the light-traced walk (kernel and the per-chunk image moments together), of the image moments alone (their calls'
CPU time in the calling thread: with THREADS 1 everything runs in it) and of the scenery's camera paths, the glow's,
the scenery's and the whole image's median_relative_error_lit; saves per pixel the beam's and the scenery's
luminance and variance (``OUT.npz``) for ``predict``.

``predict OUT.npz PHOTONS SPP``: the whole image's median_relative_error_lit predicted for PHOTONS light-traced photons
and SPP paths per pixel and band, from the variances saved (the beam's variance scales as 1 / photons, the
scenery's as 1 / paths; the lit set is that of the saved means).

``MOMENTS=loop`` (render): light tracing's per-chunk image moments with ``_accumulate`` replaced by in-place adds of
the rows in order (the same sums bit for bit: ``((total + r0) + r1) ...``; ``np.add.accumulate`` along the first axis
of the concatenated rows is the slow part), to measure what that change in simulator/estimators/light_tracing.py
would save.

``forward DYE CONC PHOTONS``: CPU seconds per photon of the forward scene without the camera (the face detectors'
spectra), 1 thread, and the fluorescence counts per face detector.
"""

import json
import os
import sys
import time

import numpy as np

from simulator import simulate
from simulator.camera import LIT_FRACTION, median_relative_error_lit
from simulator.estimators import camera_paths as cp
from simulator.estimators import light_tracing as lt
from simulator.reproduce import abdellah2017 as A


def _load() -> list[str]:
    return open("/proc/loadavg").read().split()[:3]


def render(dye: str, conc: float, photons: int, spp: int, threads: int, out: str, pixels=None) -> None:
    q = A.QUALITIES["standard"]
    pixels = tuple(pixels) if pixels else q.pixels
    faces = os.environ.get("FACES", "0") == "1"  # the face detectors in the same walk (as before the split)
    scene = A.scene_for(dye, conc, photons, 2020, pixels=pixels, estimator="light_tracing", samples_per_pixel=spp,
                        faces=faces)
    scene["chunk_photons"] = A.light_tracing_chunk_photons(photons)
    clock = {"scenery_cpu_s": 0.0, "moments_cpu_s": 0.0}
    captured = {}
    run_cp, add_chunks, add_img = cp.run_camera_paths, lt.LightTally.add_chunks, cp.add_scenery_image

    def timed_cp(*a, **k):
        c0 = time.process_time()
        try:
            return run_cp(*a, **k)
        finally:
            clock["scenery_cpu_s"] += time.process_time() - c0

    def timed_add(self, raw, n):
        c0 = time.thread_time()
        try:
            return add_chunks(self, raw, n)
        finally:
            clock["moments_cpu_s"] += time.thread_time() - c0

    def capture(camera, radiance, radiance_stderr, y, y_stderr, n, beam_rel):
        y_beam = np.asarray(camera.xyz)[..., 1].copy()
        se_beam = np.nan_to_num(np.asarray(beam_rel, dtype=float) * y_beam, nan=0.0)
        captured.update(y_beam=y_beam, var_beam=se_beam**2, y_scen=np.asarray(y).copy(),
                        var_scen=np.asarray(y_stderr) ** 2)
        return add_img(camera, radiance, radiance_stderr, y, y_stderr, n, beam_rel)

    cp.run_camera_paths, lt.LightTally.add_chunks, cp.add_scenery_image = timed_cp, timed_add, capture
    if os.environ.get("MOMENTS") == "loop":
        lt._accumulate = _accumulate_in_place
    # compile or load first (a tiny scene of the same kind)
    warm = A.scene_for(dye, conc, 8192, 1, pixels=(8, 8), estimator="light_tracing", samples_per_pixel=2)
    warm["chunk_photons"] = 4096
    simulate(warm, threads=threads)
    clock.update(scenery_cpu_s=0.0, moments_cpu_s=0.0)
    l0, t0, c0 = _load(), time.time(), time.process_time()
    r = simulate(scene, threads=threads)
    cpu, wall = time.process_time() - c0, time.time() - t0
    cam = r.cameras["camera"]
    np.savez_compressed(out, photons=photons, spp=spp, **captured)
    det = {k: round(v.fluorescence_total * r.provenance.photons) for k, v in r.detectors.items()}
    print(json.dumps({
        "mode": "render", "label": f"{dye} {conc:g}", "photons": photons, "faces": faces,
        "moments": os.environ.get("MOMENTS", "accumulate"),
        "chunks": -(-photons // scene["chunk_photons"]), "spp": spp, "pixels": list(pixels), "threads": threads,
        "cpu_s": round(cpu, 2), "wall_s": round(wall, 2),
        "light_tracing_cpu_s": round(cpu - clock["scenery_cpu_s"], 2),
        "moments_cpu_s": round(clock["moments_cpu_s"], 2), "scenery_cpu_s": round(clock["scenery_cpu_s"], 2),
        "median_relative_error_lit": cam.median_relative_error_lit,
        "glow_median_relative_error_lit": cam.glow_median_relative_error_lit,
        "scenery_median_relative_error_lit": median_relative_error_lit(captured["y_scen"],
                                                                       np.sqrt(captured["var_scen"])),
        "fluorescence_counts": det, "load": [l0, _load()]}), flush=True)


def _accumulate_in_place(total: np.ndarray, rows: np.ndarray) -> None:
    for r in rows:
        total += r


def predict(path: str, photons: int, spp: int) -> dict:
    d = np.load(path)
    y = d["y_beam"] + d["y_scen"]
    var = d["var_beam"] * float(d["photons"]) / photons + d["var_scen"] * float(d["spp"]) / spp
    lit = y >= LIT_FRACTION * y.max()
    return {"mode": "predict", "npz": path, "photons": photons, "spp": spp,
            "median_relative_error_lit": median_relative_error_lit(y, np.sqrt(var)), "lit_pixels": int(lit.sum())}


def forward(dye: str, conc: float, photons: int) -> None:
    simulate(A.scene_for(dye, conc, 2000, 7, pixels=None), threads=1)  # compile or load
    c0 = time.process_time()
    r = simulate(A.scene_for(dye, conc, photons, 2020, pixels=None), threads=1)
    cpu = time.process_time() - c0
    det = {k: round(v.fluorescence_total * r.provenance.photons) for k, v in r.detectors.items()}
    print(json.dumps({"mode": "forward", "label": f"{dye} {conc:g}", "photons": photons, "cpu_s": round(cpu, 2),
                      "us_per_photon": round(cpu / photons * 1e6, 3), "fluorescence_counts": det, "load": _load()}),
          flush=True)


if __name__ == "__main__":
    os.environ.setdefault("NUMBA_NUM_THREADS", "2")
    mode, args = sys.argv[1], sys.argv[2:]
    if mode == "render":
        px = [int(v) for v in args[6:8]] if len(args) >= 8 else None
        render(args[0], float(args[1]), int(args[2]), int(args[3]), int(args[4]), args[5], px)
    elif mode == "predict":
        print(json.dumps(predict(args[0], int(args[1]), int(args[2]))))
    elif mode == "forward":
        forward(args[0], float(args[1]), int(args[2]))
    else:
        raise SystemExit(__doc__)
