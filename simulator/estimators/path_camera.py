"""Cameras in the path-fluorescence estimator (``estimator: "path_fluorescence"`` with cameras): paths from the
pixels through the thin lens, and the light side with next-event estimation to the lenses
(:mod:`simulator.kernels.path_camera`; docs/estimators.md and docs/camera.md).

The image is fluorescence only (elastic light is not estimated by this estimator, as for face detectors: a
camera's ``counts`` equal its ``fluorescence_counts``), the sum of two independent estimates whose path spaces
are disjoint and together complete:

* the **light side** (ballistic excitation, excitation scattered once, and the tube / wall-reflection part of the
  rest), run chunk by chunk as the face detectors' path estimator; its image is a float sum of expected photons,
  with standard errors from the spread of the per-chunk images (as light tracing:
  :mod:`simulator.estimators.light_tracing`);
* the **pixel side** (excitation scattered at least twice, the face detectors' detector-side family), a fixed
  number of paths per pixel; cells and pixels are independent, so its standard errors are the per-pixel sample
  errors, and the variance of any sum of cells (a band, a block, the total) is the sum of theirs (a pixel's
  samples each add to one band: a pixel's luminance, total and energy get the errors of its samples' own).

Variances of the two add.

Budget
------
``photons`` is shared: half (``photons // 2``) are pixel-side paths, spread evenly over the pixels that can see
the cuvette (the pixel rectangle holding the projection of its outer box; the others add exactly 0), the rest run
as the face detectors' path estimator runs its chunks (light-side paths, and with face detectors in the scene
their detector-side paths as before), in at least :data:`LIGHT_SIDE_CHUNKS` chunks for the errors. Where the
medium does not scatter at the source's wavelengths the pixel side carries nothing and every photon is a
light-side path. The scene needs ``photons >= 4 x pixels``
(:meth:`simulator.scene.Scene._check_path_cameras`). Face detectors of the same scene get their spectra from the
same chunks (detector side) and light-side walk (their light side), as without cameras.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera import BLOCK_PX, camera_results_from_image, fluorescence_count_weights, image_groupings
from ..compiling import compile_for
from ..kernels.bidirectional import G_ON
from ..kernels.path_camera import run_path_camera_chunks, run_pixel_rows
from ..lower import KernelInputs
from ..runners import PER_CHUNK, Runner
from ..runners.threads import run_chunk_parts
from ..scene import PATH_CAMERA_MIN_PER_PIXEL
from ..seeding import chunk_states
from ..stopping import StoppingRule
from . import path_fluorescence as pf
from .bidirectional import MIS_BETA, ROULETTE_TAU, nee_geometry
from .driver import MAX_BATCH_BYTES, Progress, run_kernel
from .light_tracing import Grouping, add_image_chunks, chunk_spread_stderr

PIXEL_STREAM = 2**41
"""First spawn key of the pixel rows' generators (one per image row of every camera, in camera order): beyond
any photon chunk's index and the scenery's (2**40), so the streams never coincide for the same seed."""
ROWS_PER_CALL = 2
LIGHT_SIDE_CHUNKS = 64
"""The light side runs in at least this many chunks (chunks of ``min(chunk_photons, ceil(N / 64))`` photons, at
least ``MIN_CHUNK_PHOTONS``): its image errors come from the spread of the per-chunk images, and a block's or a
pixel's z-score against another estimator is a t with (chunks - 1) degrees of freedom (4 chunks, the default
chunk_photons at 1e5 photons, would put 2.8% of the blocks beyond 4 sigma)."""
MIN_CHUNK_PHOTONS = 256
CAMERA_TUBE_MEAN_FREE_PATHS = math.inf
"""The tube's radius with cameras, in mean free paths (inf: the cap, TUBE_MAX_FRACTION of the smallest inner
dimension). Any radius is unbiased (it only moves paths between the families); a large one keeps the pixel side
out of the once-scattered source's immediate surroundings, whose reach from the pixels is a rare event in a
strongly scattering medium: measured on the quick Figure 2 camera, EGFP 6e-5 M (mu_s 103 cm^-1, g 0.83, 1 mean free
path = 0.009 cm), one pixel-side sample carried 32-61% of the pixel side's total at 5e4-2e5 paths with the face
detectors' 1 mean free path."""
"""Image rows per kernel call on the thread pool (a row's cost varies with what it sees)."""

CAMERA_NOTE = ("estimator 'path_fluorescence' renders the cameras' single-event fluorescence only: elastic light is "
               "not estimated (counts == fluorescence_counts)")


@dataclass
class PixelTally:
    """The pixel side per camera: per cell sums of the samples and squares (height, width, bands), per pixel the
    same of each sample's total, luminance and energy (height, width, 3), and the paths per pixel (0 outside the
    pixels that can see the cuvette)."""

    cell_sum: list[np.ndarray]
    cell_sq: list[np.ndarray]
    pix_sum: list[np.ndarray]
    pix_sq: list[np.ndarray]
    n: list[np.ndarray]
    work: np.ndarray
    paths: int

    def cells(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Camera ``k``'s mean and variance of the mean per cell (expected photons per launched photon)."""
        return _mean_var(self.cell_sum[k], self.cell_sq[k], self.n[k][..., None])

    def pixels(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Camera ``k``'s per-pixel mean and variance of the total, luminance and energy (height, width, 3)."""
        return _mean_var(self.pix_sum[k], self.pix_sq[k], self.n[k][..., None])


def _mean_var(s: np.ndarray, sq: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``n`` samples with sum ``s`` and sum of squares ``sq`` and the variance of that mean (0 where no
    sample was taken: those cells are exactly 0)."""
    nf = np.broadcast_to(np.asarray(n, dtype=float), s.shape)
    safe = np.maximum(nf, 1.0)
    m = s / safe
    var = np.maximum(sq / safe - m * m, 0.0) / np.maximum(nf - 1.0, 1.0)
    return np.where(nf > 0, m, 0.0), np.where(nf > 0, var, 0.0)


@dataclass
class PathCameraTally(pf.PathTally):
    """The path tally of the face detectors plus the cameras' light-side images (per-chunk moments, as
    :class:`simulator.estimators.light_tracing.LightTally`) and the pixel side."""

    camera_cells: int = 0
    groupings: dict[str, Grouping] = field(default_factory=dict)
    image: np.ndarray = field(init=False)
    image_sq: np.ndarray = field(init=False)
    image_n: np.ndarray = field(init=False)
    n_sq: float = 0.0
    pixel: PixelTally | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self.image = np.zeros(2 * self.camera_cells)
        self.image_sq = np.zeros(2 * self.camera_cells)
        self.image_n = np.zeros(2 * self.camera_cells)

    def add_camera_chunks(self, raw: tuple, n_adjoint: np.ndarray, n_light: np.ndarray) -> None:
        self.add_chunks(raw[:8], n_adjoint, n_light)
        add_image_chunks(self, raw[8], n_light)

    def light_stderr(self, total: np.ndarray, sq: np.ndarray, xn: np.ndarray) -> np.ndarray:
        """Standard error of ``total / N`` (N light-side paths) from the per-chunk moments (light tracing's
        formula)."""
        return chunk_spread_stderr(total, sq, xn, self.n_sq, float(self.light_paths), self.chunks)


def pixel_rows(scene, ki: KernelInputs) -> list[tuple[int, int, int, int]]:
    """``(camera, row, first column, end column)`` of every image row that can see the cuvette: the pixel
    rectangle holding the perspective projection of the outer box's corners (the projection of a convex box is
    the hull of its corners' projections), widened by a pixel; the whole frame when a corner lies behind the lens.
    Chief rays of the other pixels miss the box: they add exactly 0."""
    lo, hi = ki.outer_lo, ki.outer_hi
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    out = []
    for k, cam in enumerate(scene.cameras):
        w, h = cam.pixels
        q = corners - ki.cam_pos[k]
        depth = q @ ki.cam_axis[k]
        if np.any(depth <= 0.0):
            c0, c1, r0, r1 = 0, w, 0, h
        else:
            xs = (q @ ki.cam_right[k]) / (depth * ki.cam_tan[k, 0])
            ys = (q @ ki.cam_up[k]) / (depth * ki.cam_tan[k, 1])
            cols = np.floor(0.5 * (xs + 1.0) * w)
            rows = np.floor(0.5 * (1.0 - ys) * h)
            c0, c1 = int(max(0, cols.min() - 1)), int(min(w, cols.max() + 2))
            r0, r1 = int(max(0, rows.min() - 1)), int(min(h, rows.max() + 2))
        if c0 < c1:
            out += [(k, r, c0, c1) for r in range(r0, r1)]
    return out


def run_pixel_side(scene, ki: KernelInputs, *, paths: int, seed: int, threads: int = 1) -> PixelTally:
    """``paths`` pixel-side paths (fewer: a whole number per pixel that can see the cuvette), image rows as chunks
    with their own streams (bit-identical at any thread count)."""
    pdf, cdf = pf.emission_sampling(ki)
    tube = pf.tube_radii_cm(ki, CAMERA_TUBE_MEAN_FREE_PATHS)
    cams = scene.cameras
    rows = pixel_rows(scene, ki)
    n_pixels = sum(c1 - c0 for _, _, c0, c1 in rows)
    per_pixel = paths // n_pixels if n_pixels else 0
    nbands = [int(ki.cam_shape[k, 2]) for k in range(len(cams))]
    lum_w = np.zeros((len(cams), max(nbands)))
    en_w = np.zeros_like(lum_w)
    for k, cam in enumerate(cams):
        lum_w[k, : nbands[k]], en_w[k, : nbands[k]] = fluorescence_count_weights(scene, ki, cam)
    pix_w = np.asarray([(2.0 * ki.cam_tan[k, 0] / c.pixels[0]) * (2.0 * ki.cam_tan[k, 1] / c.pixels[1])
                        * math.pi * ki.cam_lens_r2[k] for k, c in enumerate(cams)])
    width = max(c.pixels[0] for c in cams)
    row_cells = max(c.pixels[0] * nbands[k] for k, c in enumerate(cams))
    out = PixelTally([np.zeros((c.pixels[1], c.pixels[0], nbands[k])) for k, c in enumerate(cams)],
                     [np.zeros((c.pixels[1], c.pixels[0], nbands[k])) for k, c in enumerate(cams)],
                     [np.zeros((c.pixels[1], c.pixels[0], 3)) for c in cams],
                     [np.zeros((c.pixels[1], c.pixels[0], 3)) for c in cams],
                     [np.zeros((c.pixels[1], c.pixels[0])) for c in cams], np.zeros(2, dtype=np.int64),
                     per_pixel * n_pixels)
    if per_pixel == 0 or not rows:
        return out
    # one stream per image row of every camera (in camera order), whether or not the row is traced
    first_row = np.cumsum([0] + [c.pixels[1] for c in cams])
    all_states = chunk_states(seed, PIXEL_STREAM, int(first_row[-1]))
    idx = np.asarray([first_row[k] + r for k, r, _, _ in rows], dtype=np.int64)
    states = np.ascontiguousarray(all_states[idx])
    row_cam = np.asarray([k for k, _, _, _ in rows], dtype=np.int64)
    row_y = np.asarray([r for _, r, _, _ in rows], dtype=np.int64)
    col_lo = np.asarray([c0 for _, _, c0, _ in rows], dtype=np.int64)
    col_hi = np.asarray([c1 for _, _, _, c1 in rows], dtype=np.int64)
    rest = (per_pixel, pdf, cdf, tube, pix_w, lum_w, en_w, row_cells, width)
    # compile (or load) in this thread: the run's threads would queue on numba's lock
    compile_for(run_pixel_rows, (ki, states[:1], row_cam[:1], row_y[:1], col_lo[:1], col_hi[:1], *rest))
    n_calls = -(-len(rows) // ROWS_PER_CALL)
    call = _Rows(ki, (states, row_cam, row_y, col_lo, col_hi), rest)
    parts = [raw for _, raw in run_chunk_parts(call, [PER_CHUNK], [np.arange(n_calls)], n_calls, threads)]
    cs, cq, ps, pq, work = (np.concatenate([p[i] for p in parts]) for i in range(5))
    out.work += work.sum(axis=0)
    for i, (k, r, c0, c1) in enumerate(rows):
        nb = nbands[k]
        out.cell_sum[k][r, c0:c1] = cs[i, : cams[k].pixels[0] * nb].reshape(-1, nb)[c0:c1]
        out.cell_sq[k][r, c0:c1] = cq[i, : cams[k].pixels[0] * nb].reshape(-1, nb)[c0:c1]
        out.pix_sum[k][r, c0:c1] = ps[i, c0:c1]
        out.pix_sq[k][r, c0:c1] = pq[i, c0:c1]
        out.n[k][r, c0:c1] = per_pixel
    return out


class _Rows:
    """A kernel-like callable for :func:`simulator.runners.threads.run_chunk_parts`: called with the indices of
    calls of ROWS_PER_CALL image rows, runs them in order and joins their outputs."""

    def __init__(self, ki: KernelInputs, per_row: tuple, rest: tuple):
        self.ki, self.per_row, self.rest = ki, per_row, rest

    def __call__(self, calls: np.ndarray) -> tuple:
        parts = []
        for i in calls:
            sl = slice(int(i) * ROWS_PER_CALL, (int(i) + 1) * ROWS_PER_CALL)
            parts.append(run_pixel_rows(self.ki, *(a[sl] for a in self.per_row), *self.rest))
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(5))


def run_path_camera(scene, ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, threads: int = 1,
                    progress: Progress | None = None, rule: StoppingRule | None = None,
                    runner: Runner | None = None, batch_chunks: int | None = None, beta: float = MIS_BETA,
                    tau: float = ROULETTE_TAU, nee: Sequence[bool] | None = None) -> PathCameraTally:
    """Run the path estimator on a scene with cameras (module docstring's budget); the face detectors' light side
    as :func:`simulator.estimators.path_fluorescence.run_path_fluorescence` (``beta``, ``tau``, ``nee``)."""
    nd, nb = ki.det_face.shape[0], ki.source_cdf.shape[0]
    pdf, cdf = pf.emission_sampling(ki)
    etendue = pf.etendue_factors(scene, ki)
    tube = pf.tube_radii_cm(ki, CAMERA_TUBE_MEAN_FREE_PATHS)
    scatters = pf.scatters_at_source(ki)
    detector_side = scatters and nd > 0
    pixel_paths = photons // 2 if scatters else 0
    light_photons = photons - pixel_paths
    chunk_photons = min(chunk_photons, max(MIN_CHUNK_PHOTONS, -(-light_photons // LIGHT_SIDE_CHUNKS)))
    cells = int(sum(int(np.prod(s)) for s in ki.cam_shape))
    groupings = {name: Grouping(reduce, groups) for name, (reduce, groups) in image_groupings(scene, ki).items()}
    tally = PathCameraTally(n_detectors=nd, n_bins=nb, camera_cells=cells, groupings=groupings)
    geo = nee_geometry(scene, ki, nee)
    tally.nee_on = geo[:, G_ON] != 0.0
    n_groups = sum(g.groups for g in groupings.values())
    bytes_per_chunk = 48 * max(1, nd) * nb + 1024 + 64 * cells + 32 * n_groups
    max_batch = max(threads, min(64 * threads, MAX_BATCH_BYTES // bytes_per_chunk))

    def split(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if detector_side:
            n_adj = np.maximum(n // 2 // nd, 1)
            return n_adj, np.maximum(n - n_adj * nd, 0)
        return np.zeros_like(n), n.copy()

    if rule is not None and rule.time_budget_s is not None and pixel_paths > 0:
        # the pixel side runs after the light side: half the time budget for each
        rule = dataclasses.replace(rule, time_budget_s=rule.time_budget_s / 2.0)
    tally.stopping = run_kernel(runner, run_path_camera_chunks,
                                (ki, PER_CHUNK, PER_CHUNK, PER_CHUNK, pdf, cdf, etendue, tube, geo, float(beta),
                                 float(tau)), seed=seed,
                                per_chunk=split,
                                add=lambda raw, part, a: tally.add_camera_chunks(raw, a[0][part], a[1][part]),
                                photons=light_photons, chunk_photons=chunk_photons, threads=threads,
                                max_batch=max_batch, error=lambda: pf.path_error(tally, rule), rule=rule,
                                batch_chunks=batch_chunks, progress=progress)
    if rule is not None and rule.adaptive:
        # the pixel side cannot stop part-way (each pixel needs its own samples), so an adaptive run gives it the
        # light side's share of what ran: as many paths as the light side's photons, half the budget each
        # (but never fewer than the scene's minimum per pixel, which validation guaranteed photons // 2 holds:
        # a pixel without its own samples would leave its family out of the image)
        floor = PATH_CAMERA_MIN_PER_PIXEL * sum(c.pixels[0] * c.pixels[1] for c in scene.cameras)
        pixel_paths = min(pixel_paths, max(tally.adjoint_paths * nd + tally.light_paths, floor))
    tally.pixel = run_pixel_side(scene, ki, paths=pixel_paths, seed=seed, threads=threads)
    return tally


def _blocks(per_pixel: np.ndarray) -> np.ndarray:
    """Sums over BLOCK_PX x BLOCK_PX pixel blocks (row-major), as :func:`simulator.camera.image_groupings`."""
    h, w = per_pixel.shape
    hb, wb = -(-h // BLOCK_PX), -(-w // BLOCK_PX)
    padded = np.zeros((hb * BLOCK_PX, wb * BLOCK_PX))
    padded[:h, :w] = per_pixel
    return padded.reshape(hb, BLOCK_PX, wb, BLOCK_PX).sum(axis=(1, 3)).ravel()


def combined_image(scene, ki: KernelInputs, tally: PathCameraTally) -> tuple[np.ndarray, np.ndarray, dict]:
    """Per launched photon: the image (code ``2 * cell + fluoresced``), its standard error, and the groupings'
    means and standard errors, light side plus pixel side (independent: variances add)."""
    n_light = max(tally.light_paths, 1)
    mean = tally.image / n_light
    var = tally.light_stderr(tally.image, tally.image_sq, tally.image_n) ** 2
    groups = {}
    for name, g in tally.groupings.items():
        groups[name] = [g.total / n_light, tally.light_stderr(g.total, g.sq, g.xn) ** 2]
    px = tally.pixel
    if px is not None and px.paths > 0:
        pix_mean = np.zeros_like(mean)
        pix_var = np.zeros_like(mean)
        gvar: dict[str, list[np.ndarray]] = {n: [] for n in groups}
        for k, _cam in enumerate(scene.cameras):
            w, h, nbands = (int(v) for v in ki.cam_shape[k])
            start = int(ki.cam_offset[k])
            cm, cv = px.cells(k)
            pm, pv = px.pixels(k)
            pix_mean[2 * start + 1: 2 * (start + w * h * nbands): 2] = cm.ravel()
            pix_var[2 * start + 1: 2 * (start + w * h * nbands): 2] = cv.ravel()
            gvar["luminance"].append(pv[..., 1].ravel())
            band_var = cv.sum(axis=(0, 1))
            gvar["bands"].append(band_var)
            gvar["bands_fluorescence"].append(band_var)
            total_var = float(pv[..., 0].sum())
            gvar["totals"].append(np.array([total_var, total_var]))
            gvar["energy"].append(np.array([float(pv[..., 2].sum())]))
            gvar["blocks"].append(_blocks(pv[..., 0]))
        mean = mean + pix_mean
        var = var + pix_var
        for name, g in tally.groupings.items():
            groups[name][0] = groups[name][0] + g.reduce(pix_mean[None])[0]
            groups[name][1] = groups[name][1] + np.concatenate(gvar[name])
    return mean, np.sqrt(var), {name: (m, np.sqrt(v)) for name, (m, v) in groups.items()}


def result_fields(scene, ki: KernelInputs, tally: PathCameraTally) -> dict:
    """Face detectors' spectra (as without cameras) and the cameras' images (light_tracing's fields, estimator
    ``"path_fluorescence"``, fluorescence only); ``work`` holds the families' shares of the images."""
    fields = pf.result_fields(scene, ki, tally)
    mean, se, groups = combined_image(scene, ki, tally)
    n = tally.light_paths
    fields["cameras"] = camera_results_from_image(scene, ki, photons=n, image=mean * n, image_stderr=se,
                                                  groups=groups, estimator="path_fluorescence")
    px = tally.pixel
    pixel_paths = px.paths if px is not None else 0
    light_total = float(tally.image.sum() / max(n, 1))
    pixel_total = 0.0
    if px is not None and pixel_paths:
        pixel_total = float(sum(float(px.cells(k)[0].sum()) for k in range(len(scene.cameras))))
    total = light_total + pixel_total
    fields["photons"] = int(fields["photons"]) + pixel_paths
    fields["work"] = {**fields["work"], "pixel_side_paths": float(pixel_paths),
                      "pixel_side_paths_per_pixel": float(pixel_paths // max(1, _lit_pixels(px))),
                      "pixel_side_collisions": float(px.work[0]) if px is not None else 0.0,
                      "camera_light_side_share": light_total / total if total > 0 else math.nan,
                      "camera_pixel_side_share": pixel_total / total if total > 0 else math.nan}
    fields["warnings"] = [*fields["warnings"], CAMERA_NOTE]
    if tally.chunks < 2:
        fields["warnings"].append(
            f"cameras: the light side ran {tally.chunks} chunk(s) of chunk_photons {scene.chunk_photons}; its image "
            "errors come from the spread of per-chunk images and need at least 2 (they are NaN): lower "
            "chunk_photons")
    return fields


def _lit_pixels(px: PixelTally | None) -> int:
    """Pixels that got pixel-side paths."""
    return 0 if px is None else int(sum(int((n > 0).sum()) for n in px.n))


def run(scene, ki: KernelInputs, **kw) -> pf.PathTally:
    """The registry's entry for estimator ``path_fluorescence``: :func:`run_path_camera` with cameras, else
    :func:`simulator.estimators.path_fluorescence.run` (unchanged)."""
    if scene.cameras:
        return run_path_camera(scene, ki, **kw)
    return pf.run(scene, ki, **kw)


def result_fields_any(scene, ki: KernelInputs, tally: pf.PathTally) -> dict:
    """The registry's ``result_fields``: with cameras :func:`result_fields`, else the face detectors' own."""
    if isinstance(tally, PathCameraTally):
        return result_fields(scene, ki, tally)
    return pf.result_fields(scene, ki, tally)


detectors = pf.detectors
