"""``fluorosim reproduce abdellah2017``: the GFP/RFP cuvette experiment of Abdellah et al. 2017 (Figs. 2 and 3).

Abdellah, Bilgili, Eilemann, Markram & Schürmann, "A Physically Plausible Model for Rendering Highly Scattering
Fluorescent Participating Media", arXiv:1706.03024 (2017), render two cuvettes of a highly scattering solution
holding a fluorescent protein at 0.06 mol/L, EGFP excited at 460 nm and an RFP at 520 nm (Fig. 2), and compare the
normalised detected spectra with the proteins' emission spectra (Fig. 3). Here:

* **Cuvettes**: 1 x 1 x 4 cm of liquid in glass walls 0.125 cm thick (n 1.5) in air; water (refractive index
  and absorption from the spectra database: Segelstein 1981, chosen because it covers the whole 400-800 nm grid).
* **Dyes** from the spectra database by id: ``egfp`` (FPbase; 55 900 M^-1 cm^-1 at 488 nm, QY 0.60) and
  ``mcherry`` (the RFP with measured spectra here; FPbase; 72 000 M^-1 cm^-1 at 587 nm, QY 0.22), at 0.06 mol/L
  and in a series down to the dilute limit (6e-3 ... 6e-6 mol/L).
* **Scattering**: an Intralipid suspension of lipid volume fraction 1 % (Intralipid-10 % diluted ten-fold), with
  van Staveren et al.'s Mie fit (Appl. Opt. 30:4507, 1991), as coded in Virtual Photonics' VTS
  (``IntralipidScatterer``: mu_s = VF * 2.54e9 * lambda^-2.4 mm^-1, g = 1.1 - 5.8e-4 lambda, lambda in nm):
  mu_s = 84.6 cm^-1 at 500 nm (power law, exponent 2.4), g from 0.868 at 400 nm to 0.636 at 800 nm (0.833 at
  460 nm, 0.798 at 520 nm). Why: mu_s' = mu_s (1 - g) of about 14-17 cm^-1 over the emission bands is
  tissue-like and makes the 1 cm cuvette about 15 transport mean free paths across, i.e. "highly scattering",
  while the walk of a photon stays short enough for a five-minute quick run.
* **Light**: a collimated top-hat beam of radius 0.1 cm entering the centre of the "-x" face, at the excitation
  line; ``max_fluorescence_events`` 1 (the paper's single-event model: re-absorbed fluorescence is lost).
* **Detectors**: the standard right-angle fluorescence geometry, a 0.3 cm-radius aperture centred on the "+y"
  face ("side", every direction accepted); the whole entry face ("front", front-face geometry) for contrast; and,
  with the forward estimator, a camera 15 cm away, 35 degrees round from "+y" towards the entry side and
  12 degrees up, lens radius 2.5 cm, focused on the cuvette's surfaces (:mod:`simulator.camera`).

The three steps are :func:`build_cases` (scenes), :func:`run_cases` (simulations) and :func:`write_outputs`
(figure2.png, figure3.png, summary.json, report.md); :func:`reproduce` runs them in turn.
"""

from __future__ import annotations

import json
import math
import os
import platform
import threading
import time
import typing
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..api import load_scene, simulate
from ..camera import (
    EXPOSURE_PERCENTILE,
    LIT_FRACTION,
    exposure_factor,
    forward_luminance_error,
    median_relative_error_lit,
    xyz_to_srgb,
)
from ..checks import MIN_COUNTS
from ..lower import emission_distributions, lower_scene
from ..scene import Scene

PAPER = ("Abdellah, Bilgili, Eilemann, Markram & Schürmann, 'A Physically Plausible Model for Rendering Highly "
         "Scattering Fluorescent Participating Media', arXiv:1706.03024 (2017)")
DYES = {
    "egfp": {"label": "EGFP", "excitation_nm": 460.0},
    "mcherry": {"label": "mCherry", "excitation_nm": 520.0},
}
MAIN_CONCENTRATION_M = 0.06
CONCENTRATIONS_M = (0.06, 6e-3, 6e-4, 6e-5, 6e-6, 6e-7, 6e-8)
RENDER_DILUTE_M = 6e-5
"""The second concentration figure 2 renders (absorbance about 2 over 1 cm at the excitation)."""
GRID = {"start_nm": 400.0, "stop_nm": 800.0, "step_nm": 1.0}
INNER_SIZE_CM = (1.0, 1.0, 4.0)
WALL_CM = 0.125
N_WALL = 1.5
BEAM_RADIUS_CM = 0.1
SIDE_APERTURE_CM = 0.3
LIPID_VOLUME_FRACTION = 0.01
CAMERA_DISTANCE_CM = 15.0
CAMERA_AZIMUTH_DEG = 35.0
CAMERA_ELEVATION_DEG = 12.0
CAMERA_LENS_CM = 2.5
CAMERA_BAND_NM = 20.0
"""Spectral band of the camera images: 21 bands over 400-800 nm (a 240 x 512 image of 10 nm bands would exceed the
camera's cell limit, and each band costs the scenery one camera path per pixel sample)."""
CAMERA_TAN_HALF_WIDTH = 0.12  # +-1.8 cm at 15 cm: the cuvette, and the floor and backdrop beside and below it
FLOOR_REFLECTANCE = 0.7
BACKDROP_REFLECTANCE = 0.35
BACKDROP_DISTANCE_CM = 3.0
"""The backdrop's plane lies this far behind the cuvette's centre, facing the camera horizontally."""
AMBIENT_RADIANCE = {0.06: 0.5, 6e-5: 3.0}
"""Spectral radiance of the uniform environment (flat, W sr^-1 m^-2 nm^-1 per W of the beam) of each Figure 2
concentration: a white surface under it has a luminance (106.9 nm x this) of about 10% of the 99th percentile of
the glow's (quick run: 500 and 3200 W sr^-1 m^-2 per W at 0.06 M and 6e-5 M), so the glass shows beside a glow that
still sets the exposure. Other concentrations: the 6e-5 M value."""
BASE_SEED = 2017


@dataclass(frozen=True)
class Quality:
    """Photons per scene and camera resolution of a quality level."""

    name: str
    photons_main: int
    """Photons of each 0.06 mol/L scene (the ones the camera renders)."""
    photons_series: int
    """Photons of each other scene of the concentration series."""
    pixels: tuple[int, int]
    """Camera width x height."""
    samples_per_pixel: int = 2
    """Camera paths per pixel (and band) of the scenery (floor, backdrop, dim light) in Figure 2."""
    render: dict[tuple[str, float], tuple[int, int]] | None = None
    """Per Figure 2 image, ``(dye, concentration_M) -> (light-traced photons, scenery samples_per_pixel)``: budgets
    sized from the measured error per photon and per camera path (:data:`STANDARD_RENDER`); None: a tenth of the
    scene's photons (``LIGHT_TRACING_PHOTON_FRACTION``) and ``samples_per_pixel`` for every image."""


FIGURE2_ERROR_TARGET = 0.045
"""What the standard quality's render budgets are sized for: each Figure 2 image's ``median_relative_error_lit``, and
the scenery's alone (floor, backdrop, glass), at most this (the issue's 5 %, less a tenth). The figures are those
of fixed seeds: a run on any machine gives them to every digit."""
STANDARD_RENDER = {
    # light-traced photons: 1e6 at 0.06 M, where the glow alone reaches 0.018 (EGFP; its whole image's lit set is
    # the glow) and 0.032 (mCherry; its lit set is mostly scenery) at 1e6, against 0.0075 and 0.011 at the 1e7 of
    # before (measured, bench/reproduce_cost.py); 1e6 at 6e-5 M as before, for the fluorescence-only row of
    # Figure 2 (the glow alone: 0.22 and 0.16), though the whole images there hardly depend on it (scenery).
    # Scenery paths per pixel and band: 16 x (error at 16 / FIGURE2_ERROR_TARGET)^2, rounded up, from the errors
    # the earlier standard run measured at 16 (whole image 0.040 mCherry 0.06 M, 0.0374 EGFP 6e-5 M, 0.0425 mCherry
    # 6e-5 M; EGFP 0.06 M's scenery alone about 0.043, estimated from 4 paths per pixel and band).
    ("egfp", 0.06): (1_000_000, 15),
    ("mcherry", 0.06): (1_000_000, 13),
    ("egfp", 6e-5): (1_000_000, 12),
    ("mcherry", 6e-5): (1_000_000, 15),
}
"""The standard quality's Figure 2 budgets (:attr:`Quality.render`), sized for :data:`FIGURE2_ERROR_TARGET`."""
QUALITIES = {
    "quick": Quality("quick", 10_000_000, 1_000_000, (60, 128), 4),
    "standard": Quality("standard", 100_000_000, 10_000_000, (240, 512), 16, STANDARD_RENDER),
    "reference": Quality("reference", 1_000_000_000, 100_000_000, (320, 600), 64),
}
TEST_QUALITY = Quality("test", 4_000, 2_000, (10, 22), 2)
"""A tiny run for the test suite (``--test-quality``, hidden): the same scenes with few photons."""


@dataclass
class Case:
    """One simulation of the reproduction: a dye at a concentration, and its scene (a dict, validated later)."""

    dye: str
    concentration_M: float
    scene: dict
    """The scene of the face detectors (Figure 3, the checks, the energy test); with the forward estimator, also
    the camera's."""
    main: bool
    render: dict | None = None
    """Figure 2's scene of this case, when it is a separate one (the light-tracing and bidirectional estimators:
    the camera with the scenery, no face detectors); None: ``scene`` carries the camera, if any."""

    @property
    def label(self) -> str:
        """E.g. 'EGFP 0.06 M'."""
        return f"{DYES[self.dye]['label']} {self.concentration_M:g} M"


def estimators() -> tuple[str, ...]:
    """Estimators the scene model accepts (its ``estimator`` field)."""
    return typing.get_args(Scene.model_fields["estimator"].annotation)


def intralipid(volume_fraction: float = LIPID_VOLUME_FRACTION) -> dict:
    """Scattering and anisotropy of an Intralipid suspension (van Staveren et al. 1991, as coded in VTS).

    mu_s = VF * 2.54e9 * lambda^-2.4 in mm^-1 (lambda in nm), written as a power law in cm^-1 at 500 nm; g =
    1.1 - 5.8e-4 lambda, linear, so two points at the grid's ends give it exactly.
    """
    mus_500_per_cm = 10.0 * volume_fraction * 2.54e9 * 500.0 ** -2.4
    ends = [GRID["start_nm"], GRID["stop_nm"]]
    return {
        "scattering_per_cm": {"at_500nm_per_cm": mus_500_per_cm, "power": 2.4},
        "anisotropy": {"wavelength_nm": ends, "values": [1.1 - 5.8e-4 * w for w in ends]},
    }


def scenery(concentration_M: float, samples_per_pixel: int) -> dict:
    """Figure 2's scenery: the floor the cuvette stands on, a backdrop behind it facing the camera, and a dim
    uniform environment (:data:`AMBIENT_RADIANCE`), rendered by camera paths (simulator/kernels/camera_paths.py)."""
    az = math.radians(CAMERA_AZIMUTH_DEG)
    n = [-math.sin(az), math.cos(az), 0.0]  # horizontal, towards the camera
    z_floor = -(0.5 * INNER_SIZE_CM[2] + WALL_CM)
    b = BACKDROP_DISTANCE_CM
    return {
        "surfaces": [
            {"name": "floor", "centre_cm": [0.0, 0.0, z_floor], "normal": [0.0, 0.0, 1.0],
             "reflectance": FLOOR_REFLECTANCE},
            {"name": "backdrop", "centre_cm": [-b * n[0], -b * n[1], 0.0], "normal": n,
             "reflectance": BACKDROP_REFLECTANCE},
        ],
        "environment": {"radiance": AMBIENT_RADIANCE.get(concentration_M, AMBIENT_RADIANCE[6e-5])},
        "samples_per_pixel": int(samples_per_pixel),
        # the same paths per pixel, shared among the bands by their CIE weight: the luminance's variance falls to
        # about half of the uniform share's (docs/camera.md)
        "band_allocation": "cie",
    }


def camera(pixels: tuple[int, int]) -> dict:
    """The camera detector of every scene (see the module docstring)."""
    az, el = math.radians(CAMERA_AZIMUTH_DEG), math.radians(CAMERA_ELEVATION_DEG)
    d = CAMERA_DISTANCE_CM
    position = [-d * math.sin(az) * math.cos(el), d * math.cos(az) * math.cos(el), d * math.sin(el)]
    return {"kind": "camera", "name": "camera", "position_cm": position, "look_at_cm": [0.0, 0.0, 0.0],
            "fov_deg": 2.0 * math.degrees(math.atan(CAMERA_TAN_HALF_WIDTH)), "pixels": list(pixels),
            "lens_radius_cm": CAMERA_LENS_CM, "band_nm": CAMERA_BAND_NM}


TAIL_FIT_NM = 20.0
"""Width of the end of a measured extinction spectrum that the exponential tail is fitted to."""


def extinction_tail(dye: str) -> dict | None:
    """An exponential extrapolation of ``dye``'s extinction beyond its measured range, where it emits there.

    mCherry's measured excitation spectrum ends at 650 nm while still falling by half every ~5 nm, and its emission
    runs to 800 nm: taken as 0 beyond 650 nm (the database's rule), a concentrated sample would show a step at
    650 nm in its detected spectrum. The tail is ``eps(end) * exp(-(lambda - end) / tau)``, with ``tau`` fitted to
    ln(eps) over the last ``TAIL_FIT_NM`` nm of the measurement. Returns None when the dye emits nothing beyond
    its measured extinction or the extinction does not decay there; else ``{"end_nm", "tau_nm",
    "epsilon_end_per_M_per_cm", "wavelength_nm", "per_M_per_cm"}`` on the grid's edges and centres beyond ``end``.
    """
    probe = load_scene(scene_for(dye, 1e-6, 1, 0, pixels=None, tail=False))
    rec = next(r for r in probe.records_used if r["field"] == "medium.fluorophores.0.extinction")
    end = float(rec["range_nm"][1])
    f = probe.medium.fluorophores[0]
    emission_beyond = any(w > end and v > 0
                          for w, v in zip(f.emission.wavelength_nm, f.emission.relative, strict=False))
    if end >= GRID["stop_nm"] or not emission_beyond:
        return None
    w = np.asarray(f.extinction.wavelength_nm)
    e = np.asarray(f.extinction.per_M_per_cm)
    fit = (w >= end - TAIL_FIT_NM) & (w <= end) & (e > 0)
    if fit.sum() < 3:
        return None
    slope = float(np.polyfit(w[fit], np.log(e[fit]), 1)[0])
    if not slope < 0:
        return None
    eps_end = float(np.interp(end, w, e))
    grid_w = np.arange(math.floor(end) + 1.0, GRID["stop_nm"] + 1.0, GRID["step_nm"] / 2.0)
    grid_w = grid_w[grid_w <= GRID["stop_nm"] + 0.5 * GRID["step_nm"]]
    return {"end_nm": end, "tau_nm": -1.0 / slope, "epsilon_end_per_M_per_cm": eps_end,
            "wavelength_nm": grid_w.tolist(), "per_M_per_cm": (eps_end * np.exp(slope * (grid_w - end))).tolist()}


def _tail_absorption(tail: dict, concentration_M: float) -> dict:
    """The tail as a background absorption spectrum (cm^-1) covering the whole grid (0 up to the measured end)."""
    lo = GRID["start_nm"] - 0.5 * GRID["step_nm"]
    w = [lo, tail["end_nm"], *tail["wavelength_nm"]]
    v = [0.0, 0.0, *(math.log(10.0) * concentration_M * e for e in tail["per_M_per_cm"])]
    return {"wavelength_nm": w, "values": v}


def scene_for(dye: str, concentration_M: float, photons: int, seed: int, *, pixels: tuple[int, int] | None,
              estimator: str = "forward", max_fluorescence_events: int | None = 1, tail: bool = True,
              samples_per_pixel: int | None = None, faces: bool = True) -> dict:
    """The scene of one cuvette: ``dye`` at ``concentration_M`` in the scattering solution.

    ``pixels`` None leaves the camera out (it needs the forward estimator); ``samples_per_pixel`` adds the
    scenery (:func:`scenery`) to a scene with the camera; ``faces`` False leaves the face detectors out (a
    Figure 2 scene of its own: the camera only). With ``tail``, the dye's extinction
    beyond its measured range (:func:`extinction_tail`) is added as background absorption: with at most one
    fluorescence event per photon (``max_fluorescence_events`` 1, the default here) a re-absorbed fluorescence
    photon is lost whether the dye or the background absorbs it, and the excitation lines lie inside the measured
    ranges, so this is the dye's tail exactly; with cascades it would not be (the scene builder refuses).
    """
    medium_extra = {}
    if tail:
        t = extinction_tail(dye)
        if t is not None:
            if max_fluorescence_events != 1:
                raise ValueError("the extinction tail is modelled as background absorption, exact only with "
                                 "max_fluorescence_events = 1")
            medium_extra["absorption_per_cm"] = _tail_absorption(t, concentration_M)
    detectors = [
        {"name": "side", "face": "+y", "aperture_radius_cm": SIDE_APERTURE_CM},
        {"name": "side_face", "face": "+y"},
        {"name": "front", "face": "-x"},
    ] if faces else []
    if pixels is not None:
        detectors.append(camera(pixels))
    extra = {}
    if pixels is not None and samples_per_pixel is not None:
        extra["scenery"] = scenery(concentration_M, samples_per_pixel)
    return {
        **extra,
        "geometry": {"kind": "cuvette", "inner_size_cm": list(INNER_SIZE_CM), "wall_thickness_cm": WALL_CM,
                     "n_wall": N_WALL, "n_outside": 1.0},
        "medium": {"solvent": "water", "solvent_absorption_variant": "segelstein_1981", **intralipid(),
                   **medium_extra, "fluorophores": [{"dye": dye, "concentration_M": concentration_M}]},
        "source": {"kind": "beam", "radius_cm": BEAM_RADIUS_CM, "wavelength_nm": DYES[dye]["excitation_nm"]},
        "detectors": detectors,
        "spectral_grid": dict(GRID),
        "photons": int(photons),
        "seed": int(seed),
        "max_fluorescence_events": max_fluorescence_events,
        "estimator": estimator,
    }


LIGHT_TRACING_PHOTON_FRACTION = 0.1
"""With estimator "light_tracing" and a quality without render budgets (:attr:`Quality.render`), the Figure 2
scenes run this fraction of the quality's photons (a light-traced photon of the dilute cuvette costs about 16x a
forward one: one connection per camera at each of its ~130 vertices), in ``LIGHT_TRACING_CHUNKS`` chunks (at least
``LIGHT_TRACING_CHUNK_PHOTONS`` photons each). The face detectors of those cases run the same number of photons
(their own scene)."""
LIGHT_TRACING_CHUNK_PHOTONS = 4096
LIGHT_TRACING_CHUNKS = 32
"""Chunks of a light-traced Figure 2 scene: enough for the per-pixel errors from the spread of the per-chunk images
(31 degrees of freedom: the median over pixels of an error estimated so is low by about 1 %, since the median of
sqrt(chi^2_31 / 31) is 0.989), and no more, since each chunk carries a whole image (2 x 240 x 512 x 21 floats at
standard) whose moments are added per chunk, in one thread: at standard about 0.43 CPU s per chunk (64 chunks of
a 1e6-photon scene: 27.6 of its 34.7 CPU s of light tracing, EGFP 0.06 M, bench/reproduce_cost.py; earlier,
262 144 photons in 64, 16 and 4 chunks took 41.1, 11.6 and 3.7 CPU s with the same glow error, docs/camera.md)."""
RENDER_SEED_OFFSET = 1000
"""A separate Figure 2 scene's seed is its case's plus this (its own random streams, not the face detectors')."""
DEFAULT_ESTIMATOR = "light_tracing"
"""The estimator of Figure 2's scenes when none is given (the CLI's ``--estimator`` default): light tracing renders
the glow with a median relative error of its lit pixels far below the forward camera's at the same CPU time."""


def light_tracing_chunk_photons(photons: int) -> int:
    """Photons per chunk of a light-traced scene of ``photons``: ``LIGHT_TRACING_CHUNKS`` chunks, at least
    ``LIGHT_TRACING_CHUNK_PHOTONS`` photons each."""
    return max(LIGHT_TRACING_CHUNK_PHOTONS, -(-int(photons) // LIGHT_TRACING_CHUNKS))


def render_budget(quality: Quality, dye: str, concentration_M: float) -> tuple[int, int]:
    """Light-traced photons and scenery samples_per_pixel of the Figure 2 image of ``dye`` at ``concentration_M``:
    the quality's budget (:attr:`Quality.render`), else a tenth of the case's photons (at least two chunks) and the
    quality's ``samples_per_pixel``."""
    if quality.render is not None and (dye, concentration_M) in quality.render:
        photons, spp = quality.render[(dye, concentration_M)]
        return int(photons), int(spp)
    photons = quality.photons_main if concentration_M == MAIN_CONCENTRATION_M else quality.photons_series
    return max(2 * LIGHT_TRACING_CHUNK_PHOTONS, int(photons * LIGHT_TRACING_PHOTON_FRACTION)), quality.samples_per_pixel


def build_cases(quality: Quality, estimator: str = DEFAULT_ESTIMATOR,
                concentrations: tuple[float, ...] = CONCENTRATIONS_M) -> list[Case]:
    """The scenes: per dye, the 0.06 mol/L cuvette (camera included with the forward estimator) and the series.

    With ``estimator`` "light_tracing" the two concentrations of Figure 2 (0.06 M and ``RENDER_DILUTE_M``) get a
    Figure 2 scene of their own (``Case.render``): light tracing to the camera, with the scenery, no face
    detectors, with the budgets of :func:`render_budget`; every case's face detectors are a forward scene without
    the camera (at the Figure 2 concentrations of as many photons as the light-traced walk had before the split:
    a tenth of the quality's). "bidirectional" the same, its MIS for the camera, and every face-detector scene
    bidirectional.
    """
    if estimator not in estimators():
        raise ValueError(f"estimator must be one of {list(estimators())} (got {estimator!r})")
    cases = []
    seed = BASE_SEED
    for dye in DYES:
        for c in concentrations:
            main = c == MAIN_CONCENTRATION_M
            photons = quality.photons_main if main else quality.photons_series
            render = None
            if estimator in ("light_tracing", "bidirectional", "path_fluorescence"):
                in_figure2 = c in (MAIN_CONCENTRATION_M, RENDER_DILUTE_M)
                # light tracing needs a camera: the face detectors run forward; bidirectional and path_fluorescence
                # run them all
                faces_estimator = "forward" if estimator == "light_tracing" else estimator
                if in_figure2:
                    n, spp = render_budget(quality, dye, c)
                    render = scene_for(dye, c, n, seed + RENDER_SEED_OFFSET, pixels=quality.pixels,
                                       estimator=estimator, samples_per_pixel=spp, faces=False)
                    render["chunk_photons"] = light_tracing_chunk_photons(n)
                    photons = max(2 * LIGHT_TRACING_CHUNK_PHOTONS, int(photons * LIGHT_TRACING_PHOTON_FRACTION))
                scene = scene_for(dye, c, photons, seed, pixels=None, estimator=faces_estimator)
            else:
                pixels = quality.pixels if estimator == "forward" else None
                in_figure2 = c in (MAIN_CONCENTRATION_M, RENDER_DILUTE_M)
                scene = scene_for(dye, c, photons, seed, pixels=pixels, estimator=estimator,
                                  samples_per_pixel=quality.samples_per_pixel if in_figure2 else None)
            cases.append(Case(dye, c, scene, main, render))
            seed += 1
    return cases


@dataclass
class CaseResult:
    """The simulations of one case: its face detectors' (``result``) and, where separate, its Figure 2 image's."""

    result: typing.Any
    render: typing.Any = None

    @property
    def camera_result(self) -> typing.Any:
        """The result holding the case's camera (the Figure 2 scene's, else ``result``)."""
        return self.render if self.render is not None else self.result


RUN_LANES = 2
"""Scenes simulated at once by :func:`run_cases` (each on the run's ``threads`` threads): a light-traced scene adds
its per-chunk images to their moments in one thread, and meanwhile a second scene keeps the other core busy."""


def run_lanes(threads: int | None) -> int:
    """Scenes :func:`run_cases` runs at once by default: :data:`RUN_LANES`, one with ``threads`` 1."""
    return 1 if threads == 1 else RUN_LANES


def run_cases(cases: list[Case], *, threads: int | None = None, progress=None,
              lanes: int | None = None) -> list[CaseResult]:
    """Simulate every case's scenes; returns one :class:`CaseResult` per case, in order.

    ``lanes`` scenes run at once (default :data:`RUN_LANES`, 1 with ``threads`` 1), each on ``threads`` threads,
    the costliest first (the Figure 2 scenes, then the face detectors' in the order of the cases); each result is
    the same as alone (a scene's result depends on its seed only). ``progress(i, n, label)`` before each scene (i
    counts the scenes started, n all of them; called from the lanes' threads, one at a time).
    """
    jobs = [(i, "render", case.render) for i, case in enumerate(cases) if case.render is not None]
    jobs += [(i, "result", case.scene) for i, case in enumerate(cases)]
    out: list[dict] = [{} for _ in cases]
    n_lanes = max(1, min(run_lanes(threads) if lanes is None else lanes, len(jobs)))
    lock = threading.Lock()
    started = iter(range(len(jobs)))

    def one(job: tuple[int, str, dict]) -> None:
        i, kind, scene = job
        with lock:
            k = next(started)
            if progress is not None:
                progress(k, len(jobs), cases[i].label + (" (Figure 2)" if kind == "render" else ""))
        out[i][kind] = simulate(scene, threads=threads)

    if n_lanes == 1:
        for job in jobs:
            one(job)
    else:
        with ThreadPoolExecutor(max_workers=n_lanes, thread_name_prefix="fluorosim-case") as pool:
            for f in [pool.submit(one, job) for job in jobs]:
                f.result()
    return [CaseResult(o["result"], o.get("render")) for o in out]


def _case_results(results: list) -> list[CaseResult]:
    """``results`` as :class:`CaseResult` (plain simulation results: cases without a separate Figure 2 scene)."""
    return [r if isinstance(r, CaseResult) else CaseResult(r) for r in results]


# ---------------------------------------------------------------------------------------------- outputs
MIN_FIT_COUNTS = 5
"""Bins with fewer detected fluorescence photons are left out of the effective path length fit."""


def effective_path_length(counts: np.ndarray, emission: np.ndarray, mu_a_per_cm: np.ndarray) -> dict | None:
    """Fit ln(detected / emitted shape) = a - mu_a(lambda) L over the bins: the mean reabsorption path length.

    To first order in the absorption (the first cumulant of the path-length distribution), light detected after
    paths of length L is attenuated by exp(-mu_a(lambda) <L>), so the ratio of the detected fluorescence to the
    emission spectrum falls linearly in mu_a with slope -<L>. Weighted least squares (weights: the counts, the
    inverse Poisson variance of ln(counts)) over bins with at least ``MIN_FIT_COUNTS`` counts and emission above
    1e-3 of its peak; the standard error is scaled by the reduced chi-square when that exceeds 1.

    Returns ``{"L_cm", "L_cm_stderr", "bins", "reduced_chi2"}`` or None (fewer than 5 usable bins, or no spread in
    mu_a to fit).
    """
    e = emission / emission.sum()
    use = (counts >= MIN_FIT_COUNTS) & (e > 1e-3 * e.max())
    if use.sum() < 5 or np.ptp(mu_a_per_cm[use]) <= 0:
        return None
    y = np.log(counts[use] / (counts.sum() * e[use]))
    x = mu_a_per_cm[use]
    w = counts[use].astype(float)
    design = np.stack([np.ones_like(x), -x], axis=1)
    cov = np.linalg.inv(design.T @ (design * w[:, None]))
    beta = cov @ (design.T @ (w * y))
    resid = y - design @ beta
    dof = max(int(use.sum()) - 2, 1)
    red = float(np.sum(w * resid**2) / dof)
    return {"L_cm": float(beta[1]), "L_cm_stderr": float(math.sqrt(cov[1, 1] * max(red, 1.0))),
            "bins": int(use.sum()), "reduced_chi2": red}


def _path_lengths(scene, result) -> dict:
    ki = lower_scene(scene)
    nb = scene.spectral_grid.n_bins
    mu_a = ki.mu_a[:nb]
    emission = emission_distributions(ki)[0]
    step = scene.spectral_grid.step_nm
    out = {}
    for name, det in result.detectors.items():
        counts = np.rint(np.asarray(det.fluorescence_photons_per_nm) * result.provenance.photons * step)
        out[name] = effective_path_length(counts, emission, mu_a)
    return out


def _agreement(result, detector: str) -> dict | None:
    for s in result.checks.spectral:
        if s.detector == detector:
            return {k: v for k, v in s.model_dump().items() if k not in ("detector", "fluorophore")}
    return None


RENDER_CHECK_PREFIX = "Figure 2 scene: "
"""Prefix of the checks (and notes) of a case's separate Figure 2 scene in its summary and report."""


def _case_summary(case: Case, cr: CaseResult) -> dict:
    result, render = cr.result, cr.render
    scene = load_scene(case.scene)
    energy = [c.model_dump() for c in result.checks.energy]
    runs = [result.checks]
    notes = list(result.checks.notes)
    if render is not None:
        energy += [{**c.model_dump(), "name": RENDER_CHECK_PREFIX + c.name} for c in render.checks.energy]
        runs.append(render.checks)
        notes += [RENDER_CHECK_PREFIX + n for n in render.checks.notes]
    out = {
        "dye": case.dye,
        "label": DYES[case.dye]["label"],
        "concentration_M": case.concentration_M,
        "excitation_nm": DYES[case.dye]["excitation_nm"],
        "absorbance_at_excitation_per_cm": float(
            scene.medium.fluorophores[0].extinction.at(np.array([DYES[case.dye]["excitation_nm"]]), outside=0.0)[0]
            * case.concentration_M),
        "photons": result.provenance.photons,
        "seed": result.provenance.seed,
        "elapsed_s": result.elapsed_s,
        "scene_sha256": result.provenance.scene_sha256,
        "ledger": result.ledger,
        "energy_ledger": result.energy_ledger,
        "energy_checks": energy,
        "energy_passed": all(c["verdict"] != "failed" for c in energy),
        "checks": {"passed": all(k.passed for k in runs), "assessable": sum(k.assessable for k in runs),
                   "failed": sum(k.failed for k in runs), "not_assessable": sum(k.not_assessable for k in runs),
                   "version": result.checks.version},
        "spectral_checks": [s.model_dump() for s in result.checks.spectral],
        "check_notes": notes,
        # the path estimator keeps no fluorophore tallies (None then)
        "fluorescence_emitted_per_photon": getattr(result.fluorophores.get(scene.medium.fluorophores[0].name),
                                                   "emitted", None),
        "detectors": {},
        # the case's separate Figure 2 scene (light tracing or bidirectional), or None: its camera is below
        "render": None if render is None or case.render is None else {
            "estimator": case.render["estimator"], "photons": render.provenance.photons,
            "seed": render.provenance.seed, "elapsed_s": render.elapsed_s,
            "scene_sha256": render.provenance.scene_sha256,
            "chunks": -(-render.provenance.photons // case.render["chunk_photons"]),
            "samples_per_pixel": case.render["scenery"]["samples_per_pixel"]},
        "warnings": list(dict.fromkeys([*result.warnings, *(render.warnings if render is not None else [])])),
    }
    paths = _path_lengths(scene, result)
    for name, det in result.detectors.items():
        out["detectors"][name] = {
            "total": det.total, "total_stderr": det.total_stderr,
            "fluorescence_total": det.fluorescence_total, "fluorescence_total_stderr": det.fluorescence_total_stderr,
            "spectral_agreement": _agreement(result, name),
            "effective_path_length": paths[name],
        }
    out["camera"] = None  # scenes without a camera (light tracing renders only Figure 2's)
    cam_result = cr.camera_result
    for k, (name, cam) in enumerate(cam_result.cameras.items()):
        if cam.median_relative_error_lit is None and cam.estimator is None:
            y, y_se = forward_luminance_error(cam, scene, lower_scene(scene), k)
            lit_error = median_relative_error_lit(y, y_se)
        else:
            lit_error = cam.median_relative_error_lit
        out["camera"] = {"name": name, "estimator": cam.estimator or "forward", "pixels": list(cam.pixels),
                         "photons": cam.launched_photons, "total": cam.total,
                         "fluorescence_total": cam.fluorescence_total, "energy_fraction": cam.energy_fraction,
                         # integer photon counts (forward) or expected photons (light tracing)
                         "counts": (float if cam.estimator else int)(cam.counts.sum()),
                         "fluorescence_counts": (float if cam.estimator else int)(cam.fluorescence_counts.sum()),
                         "median_relative_error_lit": lit_error,
                         # the pixels that median is over (>= 1% of the peak luminance) and the image's long side
                         "lit_pixels": _lit_pixels(cam, scene, k),
                         "long_side_pixels": max(cam.pixels)}
        if cam.scenery_samples_per_pixel is not None:
            # the whole image's figure above (glow plus scenery), and the glow's own
            out["camera"]["scenery_samples_per_pixel"] = cam.scenery_samples_per_pixel
            out["camera"]["glow_median_relative_error_lit"] = cam.glow_median_relative_error_lit
            out["camera"]["scenery_work"] = {k: v for k, v in cam_result.work.items() if k.startswith("camera_path")}
    return out


def _lit_pixels(cam, scene, k: int) -> int:
    """Pixels of camera ``k``'s whole image (beam and scenery) holding at least ``LIT_FRACTION`` of its peak
    luminance: the set ``median_relative_error_lit`` is the median over."""
    y = np.asarray(cam.xyz)[..., 1]
    peak = float(y.max()) if y.size else 0.0
    return int((y >= LIT_FRACTION * peak).sum()) if peak > 0.0 else 0


def _figure2(path: Path, cases: list[Case], results: list) -> dict:
    """The rendering: the two cuvettes side by side at 0.06 mol/L, and at the render's dilute concentration.

    Rows: 0.06 M (all light: at this concentration the camera sees fluorescence only), RENDER_DILUTE_M all light
    (scattered excitation and fluorescence), RENDER_DILUTE_M fluorescence only (an ideal emission filter). One
    exposure per row, shared by both cuvettes so that their brightness compares.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_key = {(c.dye, c.concentration_M): r.camera_result for c, r in zip(cases, _case_results(results), strict=False)}
    rows = [(MAIN_CONCENTRATION_M, "xyz", "all light"), (RENDER_DILUTE_M, "xyz", "all light"),
            (RENDER_DILUTE_M, "fluorescence_xyz", "fluorescence only (emission filter)")]
    rows = [r for r in rows if all((d, r[0]) in by_key for d in DYES)]
    info: dict = {"percentile": EXPOSURE_PERCENTILE, "rows": []}
    fig, axes = plt.subplots(len(rows), len(DYES), figsize=(2.4 * len(DYES) + 0.6, 4.1 * len(rows)),
                             squeeze=False)
    cams = {k: r.cameras.get("camera") for k, r in by_key.items() if k[1] in {r_[0] for r_ in rows}}
    if any(c is None for c in cams.values()):
        for ax in axes.ravel():
            ax.axis("off")
        fig.text(0.5, 0.5, "camera images are recorded by the forward estimator only", ha="center")
        fig.savefig(path, dpi=120)
        plt.close(fig)
        info["note"] = "no camera images (estimator other than forward)"
        return info
    for i, (conc, attr, title) in enumerate(rows):
        images = [getattr(cams[(d, conc)], attr) for d in DYES]
        k = exposure_factor(images)
        info["rows"].append({"concentration_M": conc, "light": title, "exposure_factor": k,
                             "median_relative_error_lit": {d: cams[(d, conc)].median_relative_error_lit
                                                           for d in DYES},
                             "glow_median_relative_error_lit": {d: cams[(d, conc)].glow_median_relative_error_lit
                                                                for d in DYES}})
        for j, (dye, im) in enumerate(zip(DYES, images, strict=False)):
            ax = axes[i, j]
            ax.imshow(xyz_to_srgb(im, k), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{DYES[dye]['label']} {conc:g} M, ex {DYES[dye]['excitation_nm']:g} nm\n{title}\n"
                         f"exposure k = {k:.3g}", fontsize=7)
    fig.suptitle("Abdellah et al. 2017, Fig. 2: EGFP and mCherry cuvettes", fontsize=9)
    fig.text(0.5, 0.005,
             f"sRGB of CIE 1931 XYZ (W sr^-1 m^-2 per W of source) x k; per row, k maps the "
             f"{EXPOSURE_PERCENTILE:g}th percentile\nof luminance over the lit pixels of both images to 1 "
             "(brighter pixels clip)", ha="center", fontsize=6.5)
    fig.tight_layout(rect=(0, 0.03, 1, 0.98))
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return info


def _rebin(values: np.ndarray, factor: int) -> np.ndarray:
    n = values.size // factor * factor
    return values[:n].reshape(-1, factor).sum(axis=1)


def _figure3(path: Path, cases: list[Case], results: list) -> None:
    """Normalised detected fluorescence SPDs (side and front) against the measured emission, per dye."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(DYES), figsize=(5.2 * len(DYES), 7.0), squeeze=False, sharex="col")
    cmap = plt.get_cmap("viridis")
    for j, dye in enumerate(DYES):
        dye_cases = [(c, r.result) for c, r in zip(cases, _case_results(results), strict=False) if c.dye == dye]
        scene = load_scene(dye_cases[0][0].scene)
        wl = scene.spectral_grid.centres_nm
        em = scene.medium.fluorophores[0].emission.at(wl, outside=0.0)
        factor = 5
        wl5 = _rebin(wl, factor) / factor
        for i, detector in enumerate(("side", "front")):
            ax = axes[i, j]
            ax.plot(wl5, _rebin(em, factor) / _rebin(em, factor).max(), color="black", lw=2.0,
                    label="measured emission (database)")
            for k, (case, result) in enumerate(dye_cases):
                per_nm = np.asarray(result.detectors[detector].fluorescence_photons_per_nm)
                counts = round(float(per_nm.sum()) * scene.spectral_grid.step_nm * result.provenance.photons)
                colour = cmap(k / max(1, len(dye_cases) - 1) * 0.85)
                if counts < MIN_COUNTS:  # as in the checks: too few photons for a shape
                    ax.plot([], [], color=colour, lw=0.5, ls=":",
                            label=f"{case.concentration_M:g} M: {counts} photons, not shown")
                    continue
                spd = _rebin(per_nm, factor)
                ax.plot(wl5, spd / spd.max(), color=colour, lw=2.2 if case.main else 1.0,
                        label=f"{case.concentration_M:g} M")
            ax.set_title(f"{DYES[dye]['label']}, excited at {DYES[dye]['excitation_nm']:g} nm: "
                         f"{'90° side aperture' if detector == 'side' else 'front face'}", fontsize=9)
            ax.set_ylabel("normalised SPD (peak = 1, 5 nm bins)")
            ax.set_xlim(450 if dye == "egfp" else 540, 800)
            ax.legend(fontsize=7)
        axes[-1, j].set_xlabel("wavelength (nm)")
    fig.suptitle("Abdellah et al. 2017, Fig. 3: detected fluorescence against the measured emission spectra",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _pm(v: float, e: float, digits: int = 2) -> str:
    return f"{v:.{digits}f} ± {e:.{digits}f}"


DETECTOR_TITLES = {
    "side": "side aperture (90°: 0.3 cm radius, centre of the +y face)",
    "side_face": "whole side face (+y)",
    "front": "front face (the whole entry face, -x)",
}


def _agreement_table(summary: dict, dye: str, detector: str) -> list[str]:
    lines = [("| c (M) | A(ex), 1 cm | counts | spectral angle (°) | noise floor (°) | peak shift (nm) | "
             "centroid shift (nm) | expected (nm) ± model | first order (nm) | L_eff (cm) | verdict |"),
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for c in (c for c in summary["cases"] if c["dye"] == dye):
        d = c["detectors"][detector]
        a, L = d["spectral_agreement"], d["effective_path_length"]
        head = f"| {c['concentration_M']:g} | {c['absorbance_at_excitation_per_cm']:.3g} | "
        if a is None:
            lines.append(head + f"{d['fluorescence_total'] * c['photons']:.0f} | not assessed (fewer than 30 "
                         "counts) | | | | | | | not assessable |")
            continue
        path = f"{L['L_cm']:.3g} ± {L['L_cm_stderr']:.2g}" if L else "–"
        lines.append(head + f"{a['counts']} | {_pm(a['spectral_angle_deg'], a['spectral_angle_deg_stderr'], 1)} | "
                     f"{a['spectral_angle_noise_floor_deg']:.1f} | "
                     f"{_pm(a['peak_shift_nm'], a['peak_shift_nm_stderr'], 1)}"
                     f" | {_pm(a['centroid_shift_nm'], a['centroid_shift_nm_stderr'])} | "
                     f"{_pm(a['expected_centroid_shift_nm'], a['model_centroid_uncertainty_nm'])} | "
                     f"{a['first_order_centroid_shift_nm']:.2f} | {path} | {a['verdict'].replace('_', ' ')} |")
    return lines


def _render_lines(summary: dict) -> list[str]:
    """The report's paragraph on the separate Figure 2 scenes (none: an empty list)."""
    renders = [c for c in summary["cases"] if c.get("render")]
    if not renders:
        return []

    def f(v: float | None) -> str:
        return "–" if v is None else f"{v:.4f}"

    parts = [f"{c['label']} {c['concentration_M']:g} M: {c['render']['photons']:,} photons in "
             f"{c['render']['chunks']} chunks, {c['render']['samples_per_pixel']} scenery paths per pixel and band, "
             f"median_relative_error_lit {f(c['camera']['median_relative_error_lit'])} (glow alone "
             f"{f(c['camera'].get('glow_median_relative_error_lit'))})" for c in renders]
    return [("Figure 2's images are scenes of their own (estimator `" + renders[0]["render"]["estimator"]
             + "`, the camera and the scenery, no face detectors); those cases' face detectors are scenes of their "
             "own without the camera, of `cases[].photons` photons (summary.json). " + "; ".join(parts) + "."), ""]


def _report(summary: dict) -> str:
    q = summary["quality"]
    lines = [
        "# Reproduction of Abdellah et al. 2017 (Figs. 2 and 3)",
        "",
        f"{summary['paper']}.",
        "",
        (f"Quality `{q['name']}`: {q['photons_main']:,} photons per 0.06 M scene, {q['photons_series']:,} per "
        f"other scene; camera {q['pixels'][0]} x {q['pixels'][1]} pixels. Estimator `{summary['estimator']}`. "
        f"Wall time {summary['wall_time_s']:.1f} s, {summary['machine'].get('lanes') or 1} scene(s) at a time on "
        f"{summary['machine']['threads']} numba thread(s) each; CPU time "
        + (f"{summary['cpu_time_s']:.1f} s." if summary.get("cpu_time_s") is not None else "not recorded.")),
        "",
        *_render_lines(summary),
        "## Setup",
        "",
    ]
    lines += [f"* {s}" for s in summary["setup"]]
    lines += ["", "## Energy test", "",
              (f"Every ledger closes and no detector receives more energy than the light emitted: "
              f"**{'passed' if summary['energy_test']['passed'] else 'FAILED'}** "
              f"({summary['energy_test']['checks']} checks over {len(summary['cases'])} scenes, "
              "`simulator/checks.py`: ledgers |sum - 1| <= 1e-9; detected energy <= 1 + 4 sigma of the energy the "
              "light emitted; Stokes loss >= -4 sigma; emitted <= QY x absorbed + 4 sigma). Detected energy as a "
              "fraction of the emitted energy:"),
              "", ("| scene | photon ledger sum | energy ledger sum | side | side face | front | camera | "
              "Stokes loss | passed |"), "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    prefixes = ("photon ledger", "energy ledger", "detector 'side'", "detector 'side_face'", "detector 'front'",
                "camera", "Stokes")
    for c in summary["cases"]:
        cells = []
        for prefix in prefixes:
            hit = [k["value"] for k in c["energy_checks"]
                   if k["name"].removeprefix(RENDER_CHECK_PREFIX).startswith(prefix)]
            cells.append(f"{hit[0]:.6g}" if hit else "–")
        lines.append(f"| {c['label']} {c['concentration_M']:g} M | " + " | ".join(cells)
                     + f" | {'yes' if c['energy_passed'] else 'NO'} |")
    lines += [
        "", "## Spectral agreement with the measured emission, and reabsorption", "",
        ("Per detector: the spectral angle between the normalised detected fluorescence and the dye's emission "
        "spectrum (degrees; the noise floor is the angle that Monte Carlo noise alone gives at these counts), the "
        "peak and centroid shifts (nm, detected minus measured) with bootstrap standard errors, the centroid shift "
        "`simulator/checks.py` expects with its model's uncertainty (the model is listed per check below; in this "
        "highly scattering solution, between the straight-path and the diffusive regimes, it is the first-order "
        "inner filter bracketed by no reabsorption and by exp(-3 mu_eff L)), the first-order estimate alone, and "
        "L_eff, the mean reabsorption path length fitted to the detected/measured ratio, ln ratio = a - mu_a(lambda) "
        "L_eff (first order in the absorption). The light detected has travelled several cm, not the 0.5 cm "
        "straight path, so reabsorption red-shifts the spectrum at concentrations where a straight path would not; "
        "where the model's bracket is too wide for a check that could tell a wrong spectrum from a right one, the "
        "verdict is `not assessable`, with the reason, instead of passed or failed."), ""]
    for dye, v in DYES.items():
        lines += [f"### {v['label']} (excited at {v['excitation_nm']:g} nm)", ""]
        for det in ("side", "side_face", "front"):
            lines += [f"{DETECTOR_TITLES[det]}:", "", *_agreement_table(summary, dye, det), ""]
    version = summary["cases"][0]["checks"]["version"] if summary["cases"] else "?"
    lines += ["## Every check, with its model", "",
              (f"Verdicts of `simulator/checks.py` (CHECKS_VERSION {version}): a scene passes when no assessable "
               "check failed; each says how many checks were assessable."), ""]
    for c in summary["cases"]:
        k = c["checks"]
        lines += [(f"### {c['label']} {c['concentration_M']:g} M: {'passed' if k['passed'] else 'FAILED'} "
                  f"({k['assessable']} assessable, {k['failed']} failed, {k['not_assessable']} not assessable)"), "",
                  "| check | verdict | value | model | reason |", "|---|---|---:|---|---|"]
        for e in c["energy_checks"]:
            lines.append(f"| {e['name']} | {e['verdict'].replace('_', ' ')} | {e['value']:.6g} ± {e['stderr']:.2g} | "
                         f"{e['model']} | {e['reason']} |")
        for sp in c["spectral_checks"]:
            lines.append(f"| spectrum at '{sp['detector']}' ({sp['fluorophore']}) | {sp['verdict'].replace('_', ' ')} "
                         f"| centroid {sp['centroid_shift_nm']:.2f} ± {sp['centroid_shift_nm_stderr']:.2f} nm | "
                         f"{sp['model']} | {sp['reason']} |")
        for note in c["check_notes"]:
            lines.append(f"| {note.split(':')[0]} | not assessable | | | {note.split(': ', 1)[-1]} |")
        lines.append("")
    f2 = summary["figure2"]
    rows = "; ".join(f"{r['concentration_M']:g} M {r['light']}: k = {r['exposure_factor']:.4g}"
                     for r in f2.get("rows", []))
    lines += ["## Figures", "",
              "* `figure2.png`: both cuvettes rendered by the camera (sRGB of CIE 1931 XYZ; XYZ in W sr^-1 m^-2 per "
              f"W of source). The exposure, per row: k maps the {f2.get('percentile', 99):g}th percentile of luminance "
              "Y over the lit pixels of both images to Y = 1 (brighter pixels clip). "
              + (rows + "." if rows else f2.get("note", "")),
              ("* `figure3.png`: normalised detected fluorescence (peak = 1, 5 nm bins) at the side aperture and the "
              "front face, 0.06 M thick and the series thin, against the measured emission (black)."), ""]
    if summary.get("warnings"):
        lines += ["## Warnings", ""] + [f"* {w}" for w in summary["warnings"]] + [""]
    return "\n".join(lines)


def write_outputs(out_dir: str | Path, cases: list[Case], results: list, *, quality: Quality, estimator: str,
                  wall_time_s: float, threads: int, cpu_time_s: float | None = None,
                  load_average: list[float] | None = None, lanes: int | None = None) -> dict:
    """Write figure2.png, figure3.png, summary.json and report.md into ``out_dir``; returns the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = _case_results(results)
    case_summaries = [_case_summary(c, r) for c, r in zip(cases, results, strict=False)]
    figure2 = _figure2(out / "figure2.png", cases, results)
    _figure3(out / "figure3.png", cases, results)
    n_checks = sum(len(c["energy_checks"]) for c in case_summaries)
    scattering = intralipid()
    by_text: dict[str, list[str]] = {}
    for c in case_summaries:
        for w in c["warnings"]:
            by_text.setdefault(w, []).append(f"{c['label']} {c['concentration_M']:g} M")
    warnings = [f"{w} ({', '.join(where)})" for w, where in by_text.items()]
    tails = {d: extinction_tail(d) for d in DYES}
    summary = {
        "paper": PAPER,
        "quality": {"name": quality.name, "photons_main": quality.photons_main,
                    "photons_series": quality.photons_series, "pixels": list(quality.pixels),
                    "samples_per_pixel": quality.samples_per_pixel,
                    # Figure 2's budgets per image, where the quality sizes them (else None)
                    "render": None if quality.render is None else [
                        {"dye": d, "concentration_M": c, "photons": n, "samples_per_pixel": spp}
                        for (d, c), (n, spp) in quality.render.items()],
                    "figure2_error_target": FIGURE2_ERROR_TARGET if quality.render is not None else None},
        "estimator": estimator,
        "wall_time_s": wall_time_s,
        # CPU seconds of this process (all its threads), and the machine's 1-minute load average at the start and
        # the end: the wall time of a shared machine says little without them
        "cpu_time_s": cpu_time_s,
        "load_average": load_average,
        # threads: of each scene; lanes: scenes run at once (run_cases)
        "machine": {"threads": threads, "lanes": lanes, "processor": platform.processor() or platform.machine(),
                    "python": platform.python_version()},
        "setup": [
            (f"cuvettes: {INNER_SIZE_CM[0]:g} x {INNER_SIZE_CM[1]:g} x {INNER_SIZE_CM[2]:g} cm of liquid, glass walls "
            f"{WALL_CM:g} cm (n {N_WALL:g}) in air; water from the database (Segelstein 1981 absorption and index)"),
            (f"scattering: Intralipid, lipid volume fraction {LIPID_VOLUME_FRACTION:g} (van Staveren et al., "
             "Appl. Opt. "
            f"30:4507, 1991, as coded in VTS): mu_s = {scattering['scattering_per_cm']['at_500nm_per_cm']:.1f} cm^-1 "
            "x (lambda / 500 nm)^-2.4, g = 1.1 - 5.8e-4 lambda/nm"),
            (f"light: top-hat beam, radius {BEAM_RADIUS_CM:g} cm, into the centre of the -x face; EGFP at 460 nm, "
            "mCherry at 520 nm; at most one fluorescence event per photon (the paper's model)"),
            (f"detectors: 'side' = {SIDE_APERTURE_CM:g} cm-radius aperture centred on the +y face (90°); 'side_face' "
            f"= the whole +y face; 'front' = the whole -x face; camera {CAMERA_DISTANCE_CM:g} cm away, "
            f"{CAMERA_AZIMUTH_DEG:g}° from +y towards -x, "
            f"{CAMERA_ELEVATION_DEG:g}° up, lens radius {CAMERA_LENS_CM:g} cm, 10 nm bands"),
            "concentrations: " + ", ".join(f"{c:g}" for c in CONCENTRATIONS_M) + " mol/L",
            *(f"{DYES[d]['label']}: the measured extinction ends at {t['end_nm']:g} nm "
              f"({t['epsilon_end_per_M_per_cm']:.3g} M^-1 cm^-1, still falling); beyond it, an exponential tail "
              f"(decay length {t['tau_nm']:.2f} nm, fitted to the last {TAIL_FIT_NM:g} nm) is added as background "
              "absorption (exact with one fluorescence event per photon), so that no artificial edge appears in the "
              "detected spectra; the database warning about the extinction taken as 0 there refers to the dye "
              "record itself" for d, t in tails.items() if t is not None),
        ],
        "extinction_tails": tails,
        "scattering": {"model": "Intralipid (van Staveren et al. 1991; VTS IntralipidScatterer)",
                       "lipid_volume_fraction": LIPID_VOLUME_FRACTION, **scattering},
        "energy_test": {"passed": all(c["energy_passed"] for c in case_summaries), "checks": n_checks},
        "checks": {"passed": all(c["checks"]["passed"] for c in case_summaries),
                   **{k: sum(c["checks"][k] for c in case_summaries)
                      for k in ("assessable", "failed", "not_assessable")}},
        "spectral_agreement": {
            dye: {f"{c['concentration_M']:g}": c["detectors"]["side"]["spectral_agreement"]
                  for c in case_summaries if c["dye"] == dye}
            for dye in DYES
        },
        "figure2": figure2,
        "cases": case_summaries,
        "warnings": warnings,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    (out / "report.md").write_text(_report(summary) + "\n")
    return summary


def reproduce(out_dir: str | Path = "abdellah2017", quality: str | Quality = "quick", *,
              estimator: str = DEFAULT_ESTIMATOR, threads: int | None = None, progress=None) -> dict:
    """Build, run and write the reproduction; returns the summary (also written to ``out_dir/summary.json``).

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    quality : {"quick", "standard", "reference"} or Quality
        Photons per scene and camera resolution (:data:`QUALITIES`).
    estimator : str
        The Figure 2 scenes' ``estimator`` (:data:`DEFAULT_ESTIMATOR`; :func:`build_cases`).
    threads : int, optional
        Numba threads (default: all) of each scene; :func:`run_lanes` scenes run at once. Results do not depend
        on it.
    progress : callable, optional
        ``progress(scene_index, n_scenes, label)`` before each scene (:func:`run_cases`).
    """
    import numba

    q = QUALITIES[quality] if isinstance(quality, str) else quality
    t0 = time.perf_counter()
    c0 = time.process_time()
    load0 = os.getloadavg()[0]
    cases = build_cases(q, estimator)
    results = run_cases(cases, threads=threads, progress=progress)
    n_threads = threads or numba.get_num_threads()
    return write_outputs(out_dir, cases, results, quality=q, estimator=estimator,
                         wall_time_s=time.perf_counter() - t0, threads=n_threads,
                         cpu_time_s=time.process_time() - c0, load_average=[load0, os.getloadavg()[0]],
                         lanes=run_lanes(threads))
