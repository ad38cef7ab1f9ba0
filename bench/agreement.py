"""Agreement of the estimators on scenes that are not in the tests (issue 20's "unbiased" target).

Builds a set of varied scenes from a seed -- cuvettes of random size, wall thickness and index (or no walls), or
a slab; medium index 1.0-1.6; mu_s 0-60 cm^-1; g -0.3..0.95; one or two dyes (records of the spectra database or
inline spectra) at 1e-7..1e-2 M; a laser line or a lamp spectrum; pencil or top-hat beams of random radius,
position and tilt; two to four face detectors (whole faces, the entry face included, apertures 0.1-0.5 cm,
acceptance cones 5-90 degrees); ``max_fluorescence_events: 1`` (path_fluorescence needs it) -- and runs
``forward``, ``path_fluorescence`` and ``bidirectional`` on each (1 thread, a wall-time budget per estimator, seeds
derived from the scene's number), with ``bidirectional`` a second time with NEE forced on for every detector
(``--force-nee``; the planner's policy leaves it off for large detectors). Per detector it prints the
band-integrated z-scores of the detected fluorescence (z = (a - b) / sqrt(se_a^2 + se_b^2)) of bidirectional and
path_fluorescence against forward and against each other, bidirectional's z of all light (elastic included)
against forward, and the worst z over the 10 nm bands holding >= 1% of the detector's fluorescence; then the
ledger and energy-ledger comparison of bidirectional against forward (both are the same walk's analog counts) and
a summary: the z distribution (mean, spread, counts beyond 3, 4 and 4.5 against the normal law's expectation)
and each estimator's wall and CPU time.

A comparison is made only where forward saw enough photons for a normal error (``--min-counts``, 25 by default,
for a band total; the same for each band): a detector forward barely sees is reported as "low" rather than as a
z-score that could not be normal. Likewise an estimate of the other estimators whose relative error exceeds
1/sqrt(min-counts) (an effective sample of fewer than 25 hits: path_fluorescence's light side follows the emission
analog at lambda_m, so a narrow cone may get a handful of hits or none, and then an error of 0) is listed as
"under-sampled" with its z, apart from the z distribution. An estimate that is wrong with a small error bar --
the failure a user cannot see -- stays in it.

``--cameras N`` adds N camera scenes (forward against light_tracing and bidirectional): z of every 8 x 8 pixel
block with >= 150 forward photons, of the image totals (photons, fluorescence, energy fraction) and of each band
with >= 200 forward photons. ``--camera-estimators`` lists the estimators compared with forward on cameras
(default light_tracing,bidirectional; add path_fluorescence once it renders cameras: a scene it refuses is
reported as refused). ``--edge`` runs the edge scenes a demanding user makes (a detector on the entry face, a
beam entering through the wall's edge, a 0.05 cm aperture with a 5 degree cone, total internal reflection, a dye
with zero quantum yield, a clear medium, an index-matched slab with slides, a front-face detector with a tilted
axis), reporting refusals.

``--dump DIR`` writes each scene as JSON per estimator with the photons it ran (no time budget), so that any
line reproduces exactly: ``fluorosim run DIR/scene_K_ESTIMATOR.json`` (or ``simulate(json.load(...))``).

Usage: NUMBA_NUM_THREADS=1 FLUOROSIM_DATABASE_URL=sqlite:////tmp/x.db python bench/agreement.py [--scenes 30]
[--seed 20] [--budget 4] [--cameras 0] [--edge] [--force-nee] [--only K,L] [--dump DIR] [--json OUT]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from simulator import load_scene, simulate
from simulator.estimators.bidirectional import run_bidirectional
from simulator.lower import lower_scene
from simulator.planner import plan_scene

GRID = {"start_nm": 300.0, "stop_nm": 860.0, "step_nm": 5.0}
BAND_NM = 10.0
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")

# database records: laser lines near their absorption, a lamp band, and what the record lacks
DB_DYES: dict[str, dict[str, Any]] = {
    "egfp": {"lines": (458.0, 488.0), "lamp": (440.0, 500.0)},
    "mcherry": {"lines": (532.0, 561.0, 587.0), "lamp": (540.0, 600.0)},
    "fluorescein_ethanol": {"lines": (473.0, 488.0), "lamp": (450.0, 510.0)},
    "rhodamine6g_ethanol": {"lines": (514.0, 532.0), "lamp": (500.0, 545.0)},
    "quinine_sulfate": {"lines": (325.0, 350.0), "lamp": (320.0, 370.0)},
    "cy5": {"lines": (633.0, 640.0), "lamp": (600.0, 650.0),
            "extra": {"extinction_peak_per_M_per_cm": 250_000.0, "quantum_yield": 0.27}},
    "alexafluor488": {"lines": (488.0,), "lamp": (460.0, 500.0),
                      "extra": {"extinction_peak_per_M_per_cm": 73_000.0, "quantum_yield": 0.92}},
}


def loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def inline_dye(rng: np.random.Generator, name: str) -> tuple[dict, tuple[float, ...], tuple[float, float]]:
    """A dye with piecewise-linear absorption and emission bands (random peak, width, Stokes shift)."""
    peak = float(rng.uniform(380.0, 620.0))
    w = float(rng.uniform(15.0, 50.0))
    stokes = float(rng.uniform(15.0, 80.0))
    ew = float(rng.uniform(12.0, 45.0))
    epeak = min(peak + stokes, 800.0)
    eps = loguniform(rng, 1e3, 1.5e5)
    ext_w = [peak - 2.5 * w, peak - w, peak, peak + 0.6 * w, peak + 1.5 * w]
    ext_v = [0.05 * eps, 0.5 * eps, eps, 0.4 * eps, 0.0]
    em_w = [epeak - 1.5 * ew, epeak - 0.5 * ew, epeak, epeak + ew, epeak + 2.5 * ew]
    em_w = [min(x, 850.0 - 1e-3 * (4 - i)) for i, x in enumerate(em_w)]
    em_v = [0.0, 0.6, 1.0, 0.4, 0.0]
    qy = 0.0 if rng.random() < 0.08 else float(rng.uniform(0.05, 1.0))
    dye = {"name": name, "quantum_yield": round(qy, 3),
           "extinction": {"wavelength_nm": [round(x, 2) for x in ext_w], "per_M_per_cm": [round(v, 1) for v in ext_v]},
           "emission": {"wavelength_nm": [round(x, 2) for x in em_w], "relative": em_v}}
    lines = (round(peak - 0.3 * w, 1), round(peak, 1))
    return dye, lines, (round(peak - w, 1), round(peak + 0.5 * w, 1))


def pick_dye(rng: np.random.Generator, name: str) -> tuple[dict, tuple[float, ...], tuple[float, float]]:
    if rng.random() < 0.5:
        rec = str(rng.choice(sorted(DB_DYES)))
        info = DB_DYES[rec]
        return {"name": name, "dye": rec, **info.get("extra", {})}, info["lines"], info["lamp"]
    return inline_dye(rng, name)


def face_half(geometry: dict, axis: int) -> float:
    return 0.5 * geometry["inner_size_cm"][axis] + geometry.get("wall_thickness_cm", 0.0)


def face_source(rng: np.random.Generator, geometry: dict, face: str, radius: float | None) -> dict:
    """Position on ``face`` and a tilt that keep the beam's footprint inside the face."""
    axis, high = "xyz".index(face[1]), face[0] == "+"
    others = [a for a in range(3) if a != axis]
    out: dict[str, Any] = {"face": face}
    direction = np.zeros(3)
    direction[axis] = -1.0 if high else 1.0
    if rng.random() < 0.5:
        tilt = math.radians(float(rng.uniform(0.0, 40.0)))
        phi = float(rng.uniform(0.0, 2 * math.pi))
        d = direction * math.cos(tilt)
        d[others[0]] = math.sin(tilt) * math.cos(phi)
        d[others[1]] = math.sin(tilt) * math.sin(phi)
        direction = d
    cos_in = abs(direction[axis])
    reach = (radius or 0.0) / cos_in
    pos = []
    for a in others:
        # the beam enters the liquid (the wall's end face is an edge scene of its own: edge_scenes)
        room = max(0.0, 0.5 * geometry["inner_size_cm"][a] - reach) * 0.9
        pos.append(round(float(rng.uniform(-room, room)) * (1.0 if rng.random() < 0.6 else 0.0), 4))
    out["position_cm"] = pos
    if rng.random() >= 0.5 or abs(direction[axis]) < 1.0:
        out["direction"] = [round(float(c), 6) for c in direction]
    return out


def random_detectors(rng: np.random.Generator, geometry: dict, slab: bool, source_face: str) -> list[dict]:
    n = int(rng.integers(2, 5))
    dets = []
    for k in range(n):
        face = str(rng.choice(("top", "bottom") if slab else FACES))
        if not slab and k == 0 and rng.random() < 0.3:
            face = source_face  # the entry face: reflected beam and front-face fluorescence
        det: dict[str, Any] = {"name": f"d{k}_{face}", "face": face}
        kind = rng.random()
        if slab or kind < 0.65:
            det["aperture_radius_cm"] = round(float(rng.uniform(0.1, 0.5)), 3)
            if not slab and rng.random() < 0.5:
                axis = "xyz".index(face[1])
                det["centre_cm"] = [round(float(rng.uniform(-0.5, 0.5)) * face_half(geometry, a), 4)
                                    for a in range(3) if a != axis]
        if rng.random() < 0.6:
            det["acceptance_half_angle_deg"] = round(float(rng.choice((5.0, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0,
                                                                          90.0))), 1)
        dets.append(det)
    return dets


def random_scene(k: int, seed: int) -> dict:
    """Scene ``k`` of the set drawn from ``seed`` (a raw dict; dye references resolved by load_scene)."""
    rng = np.random.default_rng([seed, k])
    slab = rng.random() < 0.12
    if slab:
        geometry: dict[str, Any] = {"kind": "slab", "thickness_cm": round(loguniform(rng, 0.05, 2.0), 3),
                                    "n_medium": round(float(rng.uniform(1.0, 1.6)), 3)}
        if rng.random() < 0.5:
            geometry["slides"] = {"thickness_cm": round(float(rng.uniform(0.05, 0.2)), 3),
                                  "n": round(float(rng.uniform(1.3, 1.8)), 3)}
    else:
        geometry = {"kind": "cuvette", "inner_size_cm": [round(float(rng.uniform(0.3, 2.5)), 3) for _ in range(3)],
                    "n_medium": round(float(rng.uniform(1.0, 1.6)), 3)}
        if rng.random() < 0.75:
            geometry["wall_thickness_cm"] = round(float(rng.uniform(0.02, 0.3)), 3)
            geometry["n_wall"] = round(float(rng.uniform(1.3, 1.9)), 3)
        if rng.random() < 0.2:
            geometry["n_outside"] = round(float(rng.uniform(1.1, 1.4)), 3)
    mu_s = 0.0 if rng.random() < 0.25 else loguniform(rng, 0.1, 60.0)
    medium: dict[str, Any] = {"scattering_per_cm": round(mu_s, 4), "anisotropy": round(float(rng.uniform(-0.3, 0.95)),
                                                                                          3)}
    if rng.random() < 0.5:
        medium["absorption_per_cm"] = round(loguniform(rng, 0.01, 1.0), 4)
    dyes, lines, lamps = [], [], []
    for i in range(1 if rng.random() < 0.65 else 2):
        d, ln, lamp = pick_dye(rng, f"dye{i}")
        d["concentration_M"] = float(f"{loguniform(rng, 1e-7, 1e-2):.3g}")
        dyes.append(d)
        lines.append(ln)
        lamps.append(lamp)
    medium["fluorophores"] = dyes
    beam = rng.random() < 0.5
    if slab:
        source: dict[str, Any] = {"kind": "pencil"}
        if rng.random() < 0.5:
            t = math.radians(float(rng.uniform(0.0, 40.0)))
            source["direction"] = [round(math.sin(t), 6), 0.0, round(math.cos(t), 6)]
        if beam:
            source = {**source, "kind": "beam", "radius_cm": round(float(rng.uniform(0.02, 0.3)), 3)}
    else:
        face = "-x" if rng.random() < 0.8 else str(rng.choice(FACES))
        radius = None
        if beam:
            axis = "xyz".index(face[1])
            small = min(face_half(geometry, a) for a in range(3) if a != axis)
            radius = round(float(rng.uniform(0.02, min(0.3, 0.5 * small))), 3)
        source = {"kind": "beam" if beam else "pencil", **face_source(rng, geometry, face, radius)}
        if radius is not None:
            source["radius_cm"] = radius
    if rng.random() < 0.7:
        source["wavelength_nm"] = float(rng.choice(lines[0]))
    else:
        lo, hi = lamps[0]
        source["spectrum"] = {"wavelength_nm": [lo, 0.5 * (lo + hi), hi], "values": [1.0, float(rng.uniform(0.3, 3.0)),
                                                                                      1.0]}
    detectors = random_detectors(rng, geometry, slab, source.get("face", "top"))
    return {"geometry": geometry, "medium": medium, "source": source, "detectors": detectors,
            "spectral_grid": dict(GRID), "max_fluorescence_events": 1, "chunk_photons": 2000}


# ---------------------------------------------------------------------------------------------- edge scenes
def _edge_base() -> dict:
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1, "n_wall": 1.5,
                     "n_medium": 1.33},
        "medium": {"scattering_per_cm": 5.0, "anisotropy": 0.6, "fluorophores": [{
            "name": "dye", "concentration_M": 2e-5, "quantum_yield": 0.7,
            "extinction": {"wavelength_nm": [400.0, 450.0, 500.0, 520.0], "per_M_per_cm": [1e4, 3e4, 1e4, 0.0]},
            "emission": {"wavelength_nm": [480.0, 530.0, 640.0], "relative": [0.0, 1.0, 0.0]}}]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "detectors": [{"name": "side", "face": "+y", "aperture_radius_cm": 0.3, "acceptance_half_angle_deg": 20.0},
                      {"name": "through", "face": "+x"}],
        "spectral_grid": dict(GRID), "max_fluorescence_events": 1, "chunk_photons": 2000,
    }


def edge_scenes() -> dict[str, dict]:
    out: dict[str, dict] = {}
    sc = _edge_base()
    sc["detectors"] = [{"name": "entry_cone", "face": "-x", "aperture_radius_cm": 0.2,
                        "acceptance_half_angle_deg": 10.0},
                       {"name": "entry_face", "face": "-x"}, {"name": "side", "face": "+y"}]
    out["detector on the entry face"] = sc
    sc = _edge_base()
    # the beam enters the -x face's outer surface over the +y wall's end (0.5 < y < 0.6): it travels in the glass
    sc["source"] = {"kind": "pencil", "wavelength_nm": 450.0, "position_cm": [0.55, 0.0]}
    out["beam into the wall's edge"] = sc
    sc = _edge_base()
    sc["source"] = {"kind": "pencil", "wavelength_nm": 450.0, "position_cm": [0.5, 0.0],
                    "direction": [0.9, -0.43589, 0.0]}
    out["beam on the liquid/wall corner, tilted"] = sc
    sc = _edge_base()
    sc["detectors"] = [{"name": "tiny5", "face": "+y", "aperture_radius_cm": 0.05, "acceptance_half_angle_deg": 5.0},
                       {"name": "side", "face": "+y", "aperture_radius_cm": 0.3}]
    out["0.05 cm aperture, 5 deg cone"] = sc
    sc = _edge_base()
    sc["geometry"].update({"n_medium": 1.6, "n_wall": 1.35})
    sc["detectors"].append({"name": "top30", "face": "+z", "aperture_radius_cm": 0.4,
                            "acceptance_half_angle_deg": 30.0})
    out["TIR at the liquid/glass (n 1.6 / 1.35)"] = sc
    sc = _edge_base()
    sc["geometry"].update({"n_medium": 1.33, "n_wall": 1.5, "n_outside": 1.45})
    out["immersed cuvette (n_outside 1.45)"] = sc
    sc = _edge_base()
    sc["medium"]["fluorophores"].append({
        "name": "dark", "concentration_M": 2e-5, "quantum_yield": 0.0,
        "extinction": {"wavelength_nm": [420.0, 480.0, 560.0], "per_M_per_cm": [0.0, 2e4, 0.0]},
        "emission": {"wavelength_nm": [600.0, 650.0, 700.0], "relative": [0.0, 1.0, 0.0]}})
    out["second dye with zero quantum yield"] = sc
    sc = _edge_base()
    sc["medium"]["fluorophores"][0]["quantum_yield"] = 0.0
    out["only dye has zero quantum yield"] = sc
    sc = _edge_base()
    sc["medium"]["scattering_per_cm"] = 0.0
    sc["detectors"][0]["acceptance_half_angle_deg"] = 10.0
    out["clear medium, 10 deg cone"] = sc
    sc = _edge_base()
    sc["geometry"] = {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.0}
    out["no walls, n_medium 1 (index matched)"] = sc
    sc = _edge_base()
    sc["geometry"] = {"kind": "slab", "thickness_cm": 0.5, "n_medium": 1.4, "slides": {"thickness_cm": 0.1, "n": 1.5}}
    sc["detectors"] = [{"name": "top", "face": "top", "aperture_radius_cm": 0.3, "acceptance_half_angle_deg": 15.0},
                       {"name": "bottom", "face": "bottom", "aperture_radius_cm": 0.5}]
    out["slab with slides, apertures"] = sc
    sc = _edge_base()
    sc["source"] = {"kind": "beam", "radius_cm": 0.59, "wavelength_nm": 450.0}
    out["beam as wide as the face"] = sc
    sc = _edge_base()
    sc["detectors"] = [{"name": "front30", "face": "-x", "aperture_radius_cm": 0.4, "acceptance_half_angle_deg": 15.0,
                        "axis": {"tilt_deg": 30.0, "toward": "+y"}},
                       {"name": "side", "face": "+y", "aperture_radius_cm": 0.3, "acceptance_half_angle_deg": 20.0}]
    out["front-face detector, axis tilted 30 deg"] = sc
    return out


# ---------------------------------------------------------------------------------------------- running
def run_one(raw: dict, estimator: str, seed: int, budget_s: float, cap: int) -> dict:
    """Run one estimator with a time budget; the result, CPU and wall seconds, or the refusal."""
    sc = copy.deepcopy(raw)
    sc.update({"estimator": estimator, "seed": seed, "photons": cap, "time_budget_s": budget_s})
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = simulate(sc, threads=1)
    except Exception as exc:  # noqa: BLE001 -- a refusal or a crash is a finding to report
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        why = next((ln for ln in lines if "error," in ln), lines[-1] if lines else "")
        return {"error": f"{type(exc).__name__}: {why[:300]}"}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # a run that compiled a kernel is left out of the timing (its CPU time holds the compilation)
    timed = res.provenance.compile_s < 0.05
    return {"result": res, "wall": wall, "cpu": cpu, "timed": timed, "photons": res.provenance.photons,
            "scene": {**{k: v for k, v in sc.items() if k != "time_budget_s"}, "photons": res.provenance.photons}}


def add_timing(timing: dict, key: str, r: dict) -> None:
    t = timing.setdefault(key, {"wall": 0.0, "cpu": 0.0, "photons": 0, "runs": 0, "compiled": 0})
    if not r["timed"]:
        t["compiled"] += 1
        return
    t["wall"] += r["wall"]
    t["cpu"] += r["cpu"]
    t["photons"] += r["photons"]
    t["runs"] += 1


def bands(spectrum: list[float], stderr: list[float], step_nm: float) -> tuple[np.ndarray, np.ndarray]:
    k = max(1, int(round(BAND_NM / step_nm)))
    per = np.asarray(spectrum) * step_nm
    se = np.asarray(stderr) * step_nm
    m = per.size // k * k
    return per[:m].reshape(-1, k).sum(axis=1), np.sqrt((se[:m] ** 2).reshape(-1, k).sum(axis=1))


def zscore(a: float, sa: float, b: float, sb: float) -> float:
    s = math.hypot(sa, sb)
    if s == 0.0:
        return 0.0 if a == b else math.copysign(math.inf, a - b)
    return (a - b) / s


def sampled(value: np.ndarray | float, stderr: np.ndarray | float, min_counts: int) -> np.ndarray:
    """Whether an estimate rests on enough samples for a normal error: a relative error of at most
    1/sqrt(min_counts), the relative error of a count of ``min_counts`` (a weighted estimate's effective sample
    size is 1/relative error^2 for independent, equally weighted hits). An estimate with few hits is reported as
    under-sampled, not as a z-score: its sample error is unreliable (0 where no hit came), though the estimator
    says so by its own relative error."""
    v, e = np.asarray(value, dtype=float), np.asarray(stderr, dtype=float)
    return (v > 0) & (e <= np.abs(v) / math.sqrt(min_counts))


@np.errstate(divide="ignore", invalid="ignore")
def compare_detectors(fwd, others: dict[str, Any], n_fwd: int, min_counts: int, step_nm: float,
                      out: dict) -> list[str]:
    """Lines of the per-detector comparison; z-scores appended to ``out`` ("total", "band" lists; estimates with
    too few samples, by forward's count or the other estimator's relative error, to "undersampled")."""
    lines = []
    for name, f in fwd.detectors.items():
        counts = f.fluorescence_total * n_fwd
        cells = [f"{name:>16} fwd {f.fluorescence_total:.4g}±{f.fluorescence_total_stderr:.2g} ({counts:.0f} ph)"]
        fb, fs = bands(f.fluorescence_photons_per_nm, f.fluorescence_photons_per_nm_stderr, step_nm)
        fcount = fb * n_fwd
        held = fb >= 0.01 * max(fb.sum(), 1e-300)
        keep = held & (fcount >= min_counts)
        est_b = {}
        for est, res in others.items():
            d = res.detectors.get(name) if res is not None else None
            if d is None:
                cells.append(f"{est[:4]} -")
                continue
            bb, bs = bands(d.fluorescence_photons_per_nm, d.fluorescence_photons_per_nm_stderr, step_nm)
            est_b[est] = (d, bb, bs)
            if not np.all(np.isfinite(bb)) or not np.all(np.isfinite(bs)) or not math.isfinite(d.fluorescence_total):
                cells.append(f"{est[:4]} NaN!")
                out.setdefault("nan", []).append((name, est))
                continue
            if counts < min_counts:
                cells.append(f"{est[:4]} {d.fluorescence_total:.4g}±{d.fluorescence_total_stderr:.2g} low")
                continue
            z = zscore(d.fluorescence_total, d.fluorescence_total_stderr, f.fluorescence_total,
                       f.fluorescence_total_stderr)
            if sampled(d.fluorescence_total, d.fluorescence_total_stderr, min_counts):
                out["total"].append((z, name, est))
                tag = ""
            else:
                out["undersampled"].append((z, name, f"{est} total"))
                tag = "(under-sampled)"
            ok = keep & sampled(bb, bs, min_counts)
            for x in ((bb - fb) / np.hypot(fs, bs))[keep & ~ok]:
                out["undersampled"].append((float(x), name, f"{est} band"))
            zb = (bb - fb)[ok] / np.hypot(fs, bs)[ok]
            zb = zb[np.isfinite(zb)]
            out["band"].extend((float(x), name, est) for x in zb)
            worst = float(zb[np.argmax(np.abs(zb))]) if zb.size else math.nan
            cells.append(f"{est[:4]} z {z:+.2f}{tag} band {worst:+.2f}/{zb.size}"
                         + (f" ({int((keep & ~ok).sum())} under-sampled)" if (keep & ~ok).any() else ""))
            if est == "bidirectional" and f.total * n_fwd >= min_counts and sampled(d.total, d.total_stderr,
                                                                                     min_counts):
                za = zscore(d.total, d.total_stderr, f.total, f.total_stderr)
                out["all_light"].append((za, name, est))
                cells.append(f"all {za:+.2f}")
        if "bidirectional" in est_b and "path_fluorescence" in est_b:
            (b, bb, bs), (p, pb, ps) = est_b["bidirectional"], est_b["path_fluorescence"]
            if b.fluorescence_total > 0 or p.fluorescence_total > 0:
                z = zscore(b.fluorescence_total, b.fluorescence_total_stderr, p.fluorescence_total,
                           p.fluorescence_total_stderr)
                both = (sampled(b.fluorescence_total, b.fluorescence_total_stderr, min_counts)
                        and sampled(p.fluorescence_total, p.fluorescence_total_stderr, min_counts))
                if math.isfinite(z):
                    out["bid_path" if both else "undersampled"].append((z, name, "bid-path total"))
                    cells.append(f"bid-path {z:+.2f}" + ("" if both else "(under-sampled)"))
                held_b = bb >= 0.01 * max(bb.sum(), 1e-300)
                ok = held_b & sampled(bb, bs, min_counts) & sampled(pb, ps, min_counts)
                for x in ((bb - pb) / np.hypot(bs, ps))[held_b & ~ok]:
                    if math.isfinite(x):
                        out["undersampled"].append((float(x), name, "bid-path band"))
                zbp = (bb - pb)[ok] / np.hypot(bs, ps)[ok]
                if zbp.size:
                    out["bid_path_band"].extend((float(x), name, "bid-path band") for x in zbp)
                    cells.append(f"band {zbp[np.argmax(np.abs(zbp))]:+.2f}/{zbp.size}")
        lines.append("  ".join(cells))
    return lines


def compare_ledgers(fwd, bid, out: dict) -> str:
    worst = (0.0, "")
    for led, sel in (("ledger", "ledger_stderr"), ("energy_ledger", "energy_ledger_stderr")):
        a, sa = getattr(bid, led), getattr(bid, sel)
        b, sb = getattr(fwd, led), getattr(fwd, sel)
        for key in a:
            if key not in b or (a[key] == 0.0 and b[key] == 0.0):
                continue
            z = zscore(a[key], sa.get(key, 0.0), b[key], sb.get(key, 0.0))
            if not math.isfinite(z):
                continue
            out["ledger"].append((z, key, led))
            if abs(z) > abs(worst[0]):
                worst = (z, f"{led}.{key}")
    return f"  ledgers bid vs fwd: worst z {worst[0]:+.2f} ({worst[1]})"


def forced_nee(raw: dict, seed: int, photons: int, fwd, n_fwd: int, min_counts: int, out: dict) -> str:
    """Bidirectional with NEE forced on for every detector (the estimator module's ``nee`` override)."""
    sc = load_scene({**raw, "estimator": "bidirectional", "seed": seed, "photons": photons})
    ki = lower_scene(sc)
    plan, changes = plan_scene(sc, ki)
    if changes:
        return "  forced NEE: skipped (the planner changes the scene)"
    nd = ki.det_face.shape[0]
    t0 = time.process_time()
    tally = run_bidirectional(sc, ki, photons=photons, seed=seed, chunk_photons=sc.chunk_photons, threads=1,
                              nee=[True] * nd)
    cpu = time.process_time() - t0
    _, _, tot, tot_se = tally.estimates(True)
    cells = [f"  forced NEE ({photons} ph, {cpu:.1f} s):"]
    for k, (name, f) in enumerate(fwd.detectors.items()):
        if f.fluorescence_total * n_fwd < min_counts:
            continue
        if not (math.isfinite(tot[k]) and math.isfinite(tot_se[k])):
            out.setdefault("nan", []).append((name, "forced_nee"))
            cells.append(f"{name} NaN!")
            continue
        z = zscore(float(tot[k]), float(tot_se[k]), f.fluorescence_total, f.fluorescence_total_stderr)
        out["forced_nee"].append((z, name, "forced_nee"))
        cells.append(f"{name} {z:+.2f}")
    return " ".join(cells)


def face_scene_report(label: str, raw: dict, k: int, args, out: dict, timing: dict) -> None:
    print(f"\n=== {label}: {describe(raw)}", flush=True)
    runs = {}
    for j, est in enumerate(("forward", "path_fluorescence", "bidirectional")):
        budget = args.budget * (args.forward_factor if est == "forward" else 1.0)
        r = run_one(raw, est, 1000 * k + 17 * j + args.seed, budget, 10**9)
        runs[est] = r
        if "error" in r:
            print(f"  {est}: REFUSED/FAILED {r['error']}")
            out["refusals"].append((label, est, r["error"]))
            continue
        add_timing(timing, est, r)
        if args.dump:
            Path(args.dump).mkdir(parents=True, exist_ok=True)
            slug = label.replace(" ", "_").replace("/", "_")
            (Path(args.dump) / f"{slug}_{est}.json").write_text(json.dumps(r["scene"]))
    if "error" in runs["forward"]:
        return
    fwd = runs["forward"]["result"]
    n_fwd = runs["forward"]["photons"]
    step = GRID["step_nm"]
    others = {e: runs[e].get("result") for e in ("bidirectional", "path_fluorescence")}
    print("  photons: " + ", ".join(f"{e} {runs[e].get('photons', '-')}" for e in runs)
          + f"; nee: {nee_summary(others['bidirectional'])}")
    for line in compare_detectors(fwd, others, n_fwd, args.min_counts, step, out):
        print("  " + line)
    if others["bidirectional"] is not None:
        print(compare_ledgers(fwd, others["bidirectional"], out))
        if args.force_nee:
            print(forced_nee(raw, 1000 * k + 99 + args.seed, runs["bidirectional"]["photons"], fwd, n_fwd,
                             args.min_counts, out))


def nee_summary(res) -> str:
    if res is None or res.plan is None:
        return "-"
    on = [it.effect.split("'")[1] for it in res.plan.items if it.effect.startswith("next-event") and it.modelled]
    return ",".join(on) or "none"


def describe(raw: dict) -> str:
    g, m, s = raw["geometry"], raw["medium"], raw["source"]
    geo = (f"slab {g['thickness_cm']} cm n {g['n_medium']}" + (" slides" if g.get("slides") else "")
           if g["kind"] == "slab" else
           f"cuvette {g['inner_size_cm']} wall {g.get('wall_thickness_cm', 0)}/{g.get('n_wall', '-')} "
           f"n {g['n_medium']} out {g.get('n_outside', 1.0)}")
    dyes = "+".join(f"{f.get('dye', 'inline')}({f['concentration_M']:.2g} M"
                    + (f", qy {f['quantum_yield']}" if 'quantum_yield' in f else "") + ")" for f in m["fluorophores"])
    light = f"line {s['wavelength_nm']}" if "wavelength_nm" in s else f"lamp {s['spectrum']['wavelength_nm'][0]}-" \
                                                                       f"{s['spectrum']['wavelength_nm'][-1]}"
    beam = f"{s['kind']}" + (f" r {s['radius_cm']}" if "radius_cm" in s else "") + \
           (" tilted" if s.get("direction") else "") + (f" on {s.get('face')}" if s.get("face") else "")
    dets = ", ".join(d["name"] + (f" r{d['aperture_radius_cm']}" if "aperture_radius_cm" in d else " face")
                     + (f" {d['acceptance_half_angle_deg']:g}deg" if "acceptance_half_angle_deg" in d else "")
                     for d in raw["detectors"] if d.get("kind", "face") == "face")
    return f"{geo}; mus {m['scattering_per_cm']} g {m['anisotropy']}; {dyes}; {light}; {beam}; {dets}"


# ---------------------------------------------------------------------------------------------- cameras
def camera_scene(k: int, seed: int) -> dict:
    """A small camera scene: a random cuvette scene's medium, a camera outside looking at the cuvette."""
    raw = random_scene(10_000 + k, seed)
    rng = np.random.default_rng([seed, 10_000 + k, 1])
    if raw["geometry"]["kind"] == "slab":
        raw["geometry"] = {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1,
                           "n_wall": 1.5, "n_medium": 1.33}
        raw["source"] = {k2: v for k2, v in raw["source"].items() if k2 in ("kind", "radius_cm", "wavelength_nm",
                                                                             "spectrum")}
    # enough signal for a picture: a moderate concentration, some scattering
    for f in raw["medium"]["fluorophores"]:
        f["concentration_M"] = float(f"{loguniform(rng, 1e-6, 1e-4):.3g}")
    if raw["medium"]["scattering_per_cm"] > 20.0:
        raw["medium"]["scattering_per_cm"] = round(float(rng.uniform(1.0, 20.0)), 3)
    g = raw["geometry"]
    size = max(g["inner_size_cm"]) + 2 * g.get("wall_thickness_cm", 0.0)
    dist = float(rng.uniform(2.5, 4.0)) * size
    theta, phi = float(rng.uniform(0.2, 1.2)), float(rng.uniform(0.0, 2 * math.pi))
    pos = [dist * math.sin(theta) * math.cos(phi), dist * math.sin(theta) * math.sin(phi), dist * math.cos(theta)]
    fov = math.degrees(2 * math.atan(0.75 * size / dist))
    pixels = [int(rng.choice((16, 24, 32))), int(rng.choice((16, 24)))]
    lens = round(float(rng.uniform(0.3, 1.2)) * size / 2, 3)
    raw["detectors"] = [{"kind": "camera", "name": "cam", "position_cm": [round(c, 3) for c in pos],
                         "look_at_cm": [0.0, 0.0, 0.0], "fov_deg": round(fov, 2), "pixels": pixels,
                         "lens_radius_cm": lens, "band_nm": 40.0},
                        {"name": "side", "face": "+y", "aperture_radius_cm": 0.2, "acceptance_half_angle_deg": 20.0}]
    raw["chunk_photons"] = 2000
    return raw


def camera_blocks(cam, fluorescence: bool = False) -> tuple[np.ndarray, np.ndarray]:
    n = cam.launched_photons
    counts = (cam.fluorescence_counts if fluorescence else cam.counts).sum(axis=2)
    h, w = counts.shape
    hh, ww = -(-h // 8) * 8, -(-w // 8) * 8
    pad = np.zeros((hh, ww))
    pad[:h, :w] = counts
    fb = pad.reshape(hh // 8, 8, ww // 8, 8).sum(axis=(1, 3))
    return fb, np.sqrt(fb * (1.0 - fb / n)) / n


def camera_report(label: str, raw: dict, k: int, args, out: dict, timing: dict) -> None:
    print(f"\n=== {label}: {describe(raw)}; camera {raw['detectors'][0]['pixels']} lens "
          f"{raw['detectors'][0]['lens_radius_cm']}", flush=True)
    fwd_run = run_one(raw, "forward", 5000 + 1000 * k + args.seed, args.budget * args.forward_factor * 2, 10**9)
    if "error" in fwd_run:
        print(f"  forward: FAILED {fwd_run['error']}")
        out["refusals"].append((label, "forward", fwd_run["error"]))
        return
    f = fwd_run["result"].cameras["cam"]
    fb, f_se = camera_blocks(f)
    print(f"  forward {fwd_run['photons']} photons, {int(f.counts.sum())} through the lens")
    images = {}
    for j, est in enumerate(args.camera_estimators):
        r = run_one(raw, est, 5000 + 1000 * k + 17 * (j + 1) + args.seed, args.budget, 10**9)
        if "error" in r:
            print(f"  {est}: REFUSED/FAILED {r['error']}")
            out["refusals"].append((label, est, r["error"]))
            continue
        add_timing(timing, f"{est} (camera)", r)
        c = r["result"].cameras["cam"]
        if c.block_counts is None:
            print(f"  {est}: no block counts")
            continue
        if not (np.all(np.isfinite(c.counts)) and np.all(np.isfinite(c.block_counts_stderr))):
            print(f"  {est}: NaN in the image!")
            out.setdefault("nan", []).append((label, est))
            continue
        images[est] = c
        # path_fluorescence estimates the fluorescence only: it is compared with forward's fluorescence
        fl = est == "path_fluorescence"
        fb, f_se = camera_blocks(f, fluorescence=fl)
        ok = fb >= 150
        zb = (c.block_counts[ok] - fb[ok] / f.launched_photons) / np.hypot(c.block_counts_stderr[ok], f_se[ok])
        out["camera_block"].extend((float(z), label, est) for z in zb)
        worst = zb[np.argmax(np.abs(zb))] if zb.size else math.nan
        cells = [f"  {est} {r['photons']} ph: blocks {ok.sum()} worst {worst:+.2f} "
                 f"spread {zb.std() if zb.size > 1 else 0:.2f}"]
        pairs = ((("fluorescence_total", "fluorescence_total_stderr"),) if fl else
                 (("total", "total_stderr"), ("fluorescence_total", "fluorescence_total_stderr"),
                  ("energy_fraction", "energy_fraction_stderr")))
        for a, s in pairs:
            z = zscore(getattr(c, a), getattr(c, s), getattr(f, a), getattr(f, s))
            if getattr(f, a) * f.launched_photons >= args.min_counts or a == "energy_fraction":
                out["camera_total"].append((z, label, f"{est}.{a}"))
            cells.append(f"{a} {z:+.2f}")
        widths = np.diff(f.band_edges_nm)
        per_nm = "fluorescence_photons_per_nm" if fl else "photons_per_nm"
        bf, bc = np.asarray(getattr(f, per_nm)) * widths, np.asarray(getattr(c, per_nm)) * widths
        se = np.hypot(getattr(f, per_nm + "_stderr"), getattr(c, per_nm + "_stderr")) * widths
        okb = (bf * f.launched_photons >= 200) & (se > 0)
        zband = (bc - bf)[okb] / se[okb]
        out["camera_band"].extend((float(z), label, est) for z in zband)
        cells.append(f"bands {okb.sum()} worst {zband[np.argmax(np.abs(zband))] if zband.size else math.nan:+.2f}")
        print("  ".join(cells))
    if "light_tracing" in images and "bidirectional" in images:
        a, b = images["light_tracing"], images["bidirectional"]
        lit = a.block_counts > 0.05 * a.block_counts.max()
        se = np.hypot(a.block_counts_stderr, b.block_counts_stderr)
        lit &= se > 0
        zlb = (b.block_counts - a.block_counts)[lit] / se[lit]
        out["camera_lt_bid"].extend((float(z), label, "bid-lt block") for z in zlb)
        if zlb.size:
            print(f"  bidirectional vs light_tracing: {lit.sum()} lit blocks, "
                  f"worst {zlb[np.argmax(np.abs(zlb))]:+.2f}, "
                  f"spread {zlb.std():.2f}")


# ---------------------------------------------------------------------------------------------- summary
def z_stats(name: str, zs: list[tuple[float, str, str]]) -> None:
    if not zs:
        print(f"{name:>22}: none")
        return
    z = np.array([x[0] for x in zs])
    finite = z[np.isfinite(z)]
    n = finite.size
    exp4, exp45 = n * 6.334e-5, n * 6.795e-6
    print(f"{name:>22}: n {n:5d} mean {finite.mean():+.3f} spread {finite.std():.3f} "
          f"|z|>3 {int((abs(finite) > 3).sum())} (normal {n * 2.7e-3:.2f}) >4 {int((abs(finite) > 4).sum())} "
          f"({exp4:.3f}) >4.5 {int((abs(finite) > 4.5).sum())} ({exp45:.4f}) non-finite {int((~np.isfinite(z)).sum())}")
    for x, a, b in sorted(zs, key=lambda t: -abs(t[0]) if math.isfinite(t[0]) else -1e300)[:3]:
        if abs(x) > 3 or not math.isfinite(x):
            print(f"{'':>24}{x:+.2f} {a} {b}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=30)
    p.add_argument("--seed", type=int, default=20)
    p.add_argument("--budget", type=float, default=4.0, help="wall seconds per estimator run")
    p.add_argument("--forward-factor", type=float, default=1.5, help="forward's budget over the others'")
    p.add_argument("--min-counts", type=int, default=25)
    p.add_argument("--only", type=str, default=None, help="scene numbers K,L,... to run")
    p.add_argument("--cameras", type=int, default=0)
    p.add_argument("--camera-estimators", type=str, default="light_tracing,bidirectional",
                   help="estimators compared with forward on cameras (path_fluorescence: once it renders cameras)")
    p.add_argument("--edge", action="store_true")
    p.add_argument("--force-nee", action="store_true")
    p.add_argument("--dump", type=str, default=None)
    p.add_argument("--json", type=str, default=None)
    args = p.parse_args()
    args.camera_estimators = [e for e in args.camera_estimators.split(",") if e]
    print(f"# bench/agreement.py seed {args.seed} scenes {args.scenes} budget {args.budget} s "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '-')} load {os.getloadavg()}", flush=True)
    out: dict[str, list] = {k: [] for k in (
        "total", "band", "all_light", "bid_path", "bid_path_band", "ledger", "forced_nee", "camera_block",
        "camera_total", "camera_band", "camera_lt_bid", "undersampled", "refusals")}
    timing: dict[str, dict] = {}
    t_start = time.perf_counter()
    only = None if args.only is None else {int(x) for x in args.only.split(",")}
    for k in range(args.scenes):
        if only is not None and k not in only:
            continue
        face_scene_report(f"scene {k}", random_scene(k, args.seed), k, args, out, timing)
    if args.edge:
        for j, (label, raw) in enumerate(edge_scenes().items()):
            face_scene_report(f"edge {j} ({label})", raw, 500 + j, args, out, timing)
    for k in range(args.cameras):
        camera_report(f"camera {k}", camera_scene(k, args.seed), k, args, out, timing)
    print(f"\n# summary (load {os.getloadavg()}, {time.perf_counter() - t_start:.0f} s)")
    z_stats("fluor. band totals", out["total"])
    z_stats("10 nm bands", out["band"])
    z_stats("bid all light", out["all_light"])
    z_stats("bid vs path", out["bid_path"])
    z_stats("bid vs path, bands", out["bid_path_band"])
    z_stats("ledgers bid vs fwd", out["ledger"])
    z_stats("forced NEE", out["forced_nee"])
    z_stats("camera 8x8 blocks", out["camera_block"])
    z_stats("camera totals", out["camera_total"])
    z_stats("camera bands", out["camera_band"])
    z_stats("camera bid vs lt blocks", out["camera_lt_bid"])
    for est in ("bidirectional", "path_fluorescence"):
        z_stats(f"totals {est[:13]}", [x for x in out["total"] if x[2] == est])
        z_stats(f"bands {est[:13]}", [x for x in out["band"] if x[2] == est])
    z_stats("under-sampled (info)", out["undersampled"])
    print(f"NaN: {out.get('nan', [])}")
    print("refusals / failures:")
    for r in out["refusals"]:
        print(f"  {r[0]} {r[1]}: {r[2]}")
    print("time per estimator (runs that compiled a kernel left out): runs, wall s, CPU s, photons or paths, "
          "CPU us per photon, runs left out")
    for est, t in timing.items():
        print(f"  {est:>26}: {t['runs']:3d} {t['wall']:8.1f} {t['cpu']:8.1f} {t['photons']:12d} "
              f"{1e6 * t['cpu'] / max(t['photons'], 1):8.2f} {t['compiled']:3d}")
    if args.json:
        Path(args.json).write_text(json.dumps({k: v for k, v in out.items()}, default=str))


if __name__ == "__main__":
    main()
