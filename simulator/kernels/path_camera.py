"""Cameras in the path-fluorescence estimator: paths from the pixels through the thin lens, and the light side with
next-event estimation to the lenses.

The estimator's two families of single-event fluorescence paths (:mod:`.path_fluorescence`, docs/estimators.md)
carry over to a camera (the thin lens focused on the outer surfaces, docs/camera.md):

* **Pixel side** (the paper's direction; excitation scattered at least twice, the second excitation vertex reached
  straight from the first and outside the tube around the beam: the face detectors' detector-side family). A film
  point uniform on the pixel gives the chief ray from the lens centre ``c``; its hit ``p`` on the outer box is the
  point in focus (a chief ray that misses the box adds nothing); a lens point ``l`` uniform on the disk gives the
  ray ``l -> p``, refracted in with the forward kernel's Fresnel sampling, and then the same analog walk at
  lambda_m with a reservoir of collisions at which the fluence of twice-scattered excitation is estimated
  (:func:`.path_fluorescence.adjoint_score`). One sample is

      a A cos(theta_p,l) cos(theta_l) |p - c|^2 / (|p - l|^2 cos(theta_p,c) (1 + x^2 + y^2)^(3/2))
        * n_out^2 / (4 pi n_medium^2) * sum_i mu_a,i(lambda_x) QY_i f_i(m) * score / p(m),

  (``a`` the pixel's film area at unit distance, ``A`` the lens area: the measurement of
  :mod:`.camera_paths` times the pixel's étendue ``G``, so it is in expected photons per launched photon like the
  light side's counts; n_out^2 / n_medium^2 the radiance's change of index; lambda_m drawn from p(m), the
  fluorophores' emission weighted by quantum yield), added to the band of bin m.
* **Light side** (ballistic excitation, excitation scattered once, and a second excitation vertex in the tube or
  behind a wall reflection: :func:`.path_fluorescence._ballistic_chunk`'s sampling). The emission at lambda_m makes
  light tracing's next-event estimation to every lens at the emission vertex (isotropic) and at each scattering
  (:func:`.light_tracing.connect_to_lenses`, weighted by the emission's weight), and at escape counts the forward
  way exactly the paths the connection cannot make (a reflection since the last vertex, or out of the glass through
  another face than the one entered: :func:`.light_tracing.count_escape`). Face detectors of the same scene are
  tallied by the same walk as :func:`.path_fluorescence._emit_and_follow` does.

References
----------
Abdellah, Bilgili, Eilemann, Markram, Schurmann, arXiv:1706.03024 (2017); Veach, "Robust Monte Carlo methods for
light transport simulation", PhD thesis, Stanford (1997), ch. 10 (light tracing).
"""

import math

import numpy as np
from numba import njit, prange

from .boxes import entry_distance, interface, sample_azimuth
from .camera_paths import film_ray, focus_factor
from .codes import REGION_MEDIUM, REGION_WALL
from .flags import JIT, JIT_PARALLEL
from .light_tracing import connect_to_lenses, count_escape, lens_geometry
from .path_fluorescence import (
    EV_COLLISION,
    EV_ESCAPED,
    MAX_SEGMENTS,
    N_PATH_NEE_WORK,
    RESERVOIR,
    S_DV,
    S_TRACK,
    _adjoint_chunk,
    _ballistic_emission,
    _excite_walk,
    _first_scatter,
    _flush,
    _fly_tracked,
    _pick_emitter,
    _rescatter_from_light_side,
    _sample_beam,
    adjoint_score,
    emission_factor,
    escape_to_detectors,
    flush_emission,
    nee_at_vertex,
    nee_scratch,
)
from .rng import next_uniform
from .sampling import rotate_direction_cs, sample_cdf, sample_hg_cos, sample_isotropic

INV_4PI = 1.0 / (4.0 * math.pi)


@njit(**JIT)
def _emit_and_follow_cam(ki, lens, box, p, i, weight, state, hits, n_hits, image, d, hbuf, nbuf, geo, beta, tau, scr,
                         nee_work, work):
    """Emission by fluorophore i at p (isotropic, bin from its emission) of expected photons ``weight``, followed at
    lambda_m: next-event estimation to the lenses at the emission and at every scattering, the forward count at
    escape of what the connections do not make, and the face detectors as :func:`.path_fluorescence._emit_and_follow`
    tallies them (bidirectional's NEE and MIS for those whose NEE is on, the walk's escapes for the others)."""
    m = sample_cdf(ki.emission_cdf[i], next_uniform(state))
    mu_t_m = ki.mu_t[m]
    p_s_m = ki.interact_cdf[m, 0]
    g_m = ki.g[m]
    b = ki.out_bin[m]
    connect_to_lenses(lens, box, ki.cam_band, state, p, d, g_m, True, mu_t_m, b, True, image, hbuf, nbuf, weight)
    d[0], d[1], d[2] = sample_isotropic(next_uniform(state), next_uniform(state))
    track = scr[S_TRACK:S_TRACK + 2]
    nee_at_vertex(geo, p, d, g_m, True, mu_t_m, weight, beta, tau, state, scr, nee_work)
    isotropic = True
    region = REGION_MEDIUM
    for _step in range(ki.max_interactions):
        ev, region, face = _fly_tracked(ki, p, d, region, mu_t_m, state, ki.max_interface_streak, track)
        if ev == EV_ESCAPED:
            # paths the connections made already: no reflection since the vertex, out through the face entered
            covered = track[0] == 0.0 and (not ki.has_walls or track[1] == face)
            escape_to_detectors(ki, geo, p, d, face, covered, isotropic, g_m, mu_t_m, m, weight, beta, tau, scr,
                                hits, n_hits, nee_work)
            if not covered:
                count_escape(lens, ki.cam_band, p, d, b, True, image, weight)
            break
        if ev != EV_COLLISION:
            break
        work[1] += 1
        u = next_uniform(state)
        if u >= p_s_m:
            break
        for a in range(3):
            scr[S_DV + a] = d[a]  # the direction into the collision, before the scattering turns d
        connect_to_lenses(lens, box, ki.cam_band, state, p, d, g_m, False, mu_t_m, b, True, image, hbuf, nbuf,
                          weight)
        cos_t = sample_hg_cos(g_m, u / p_s_m)
        cp, sp = sample_azimuth(state)
        d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cp, sp)
        isotropic = False
        nee_at_vertex(geo, p, scr[S_DV:S_DV + 3], g_m, False, mu_t_m, weight, beta, tau, state, scr, nee_work)
    flush_emission(geo, m, scr, hits, n_hits)


@njit(**JIT)
def _light_camera_chunk(ki, lens, box, state, n_paths, tube_cm, out_sum, out_sq, out_tsq, image, work, geo, beta,
                        tau, nee_work):
    """Light-side paths (:func:`.path_fluorescence._ballistic_chunk`'s sampling, the same families) whose emissions
    are followed by :func:`_emit_and_follow_cam` (cameras and face detectors)."""
    nf = ki.quantum_yield.shape[0]
    p = np.empty(3)
    d = np.empty(3)
    de = np.empty(3)
    seg_p = np.empty((MAX_SEGMENTS, 3))
    seg_d = np.empty((MAX_SEGMENTS, 3))
    seg_len = np.empty(MAX_SEGMENTS)
    seg_w = np.empty(MAX_SEGMENTS)
    prob = np.empty((MAX_SEGMENTS, max(nf, 1)))
    y = np.empty(3)
    d0 = np.empty(3)
    q = np.empty(3)
    hbuf = np.empty(3)
    nbuf = np.empty(3)
    nd = ki.det_face.shape[0]
    scr = nee_scratch(nd)
    hits = np.empty((3 * max(nd, 1), 3))
    n_hits = np.zeros(1, dtype=np.int64)
    det_acc = np.zeros(max(nd, 1))
    for _ in range(n_paths):
        _flush(hits, n_hits, det_acc, out_sum, out_sq, out_tsq)
        wx = ki.source_line if ki.source_line >= 0 else sample_cdf(ki.source_cdf, next_uniform(state))
        mu_t_x = ki.mu_t[wx]
        p_s_x = ki.interact_cdf[wx, 0]
        n_seg = _sample_beam(ki, mu_t_x, state, seg_p, seg_d, seg_len, seg_w)
        if n_seg == 0 or mu_t_x <= 0.0:
            continue
        total, scatter_total, ii = _ballistic_emission(ki, wx, mu_t_x, p_s_x, n_seg, seg_p, seg_d, seg_len, seg_w,
                                                       prob, state, p)
        if ii >= 0:
            _emit_and_follow_cam(ki, lens, box, p, ii, total, state, hits, n_hits, image, de, hbuf, nbuf, geo, beta,
                                 tau, scr, nee_work, work)
        if scatter_total <= 0.0:
            continue
        collided, jj = _first_scatter(ki, wx, mu_t_x, p_s_x, n_seg, seg_p, seg_d, seg_len, seg_w, prob,
                                      scatter_total, state, p, d, y, d0)
        if not collided:
            continue
        emit, ii = _pick_emitter(ki, wx, prob, state)
        if ii >= 0:
            for a in range(3):
                q[a] = p[a]
            _emit_and_follow_cam(ki, lens, box, q, ii, scatter_total * emit, state, hits, n_hits, image, de, hbuf,
                                 nbuf, geo, beta, tau, scr, nee_work, work)
        if _rescatter_from_light_side(ki, wx, p_s_x, jj, seg_p, seg_d, tube_cm, y, d0, p, d):
            i, factor = _excite_walk(ki, p, d, wx, state, work)
            if i >= 0:
                _emit_and_follow_cam(ki, lens, box, p, i, scatter_total * p_s_x * factor, state, hits, n_hits,
                                     image, de, hbuf, nbuf, geo, beta, tau, scr, nee_work, work)
    _flush(hits, n_hits, det_acc, out_sum, out_sq, out_tsq)


@njit(**JIT_PARALLEL)
def run_path_camera_chunks(ki, states, n_adjoint, n_light, emission_pdf, emission_cdf_mix, etendue_factors, tube_cm,
                           geo, beta, tau):
    """Chunks of the path estimator in a scene with cameras: the face detectors' detector-side paths (as
    :func:`.path_fluorescence.run_path_chunks`) and light-side paths seen by the face detectors and the cameras.

    ``geo``, ``beta``, ``tau``: the face detectors' NEE, as :func:`.path_fluorescence.run_path_chunks`. Returns its
    eight outputs and, last, the per-chunk camera images
    (n_chunks, 2 x camera cells) float64 by code ``2 * cell + fluoresced`` (fluorescence only), in expected photons.
    """
    n = states.shape[0]
    nd = ki.det_face.shape[0]
    nb = ki.source_cdf.shape[0]
    nc = ki.cam_pos.shape[0]
    cells = 0
    for k in range(nc):
        cells += ki.cam_shape[k, 0] * ki.cam_shape[k, 1] * ki.cam_shape[k, 2]
    adj_sum = np.zeros((n, nd, nb))
    adj_sq = np.zeros((n, nd, nb))
    adj_tsq = np.zeros((n, nd))
    bal_sum = np.zeros((n, nd, nb))
    bal_sq = np.zeros((n, nd, nb))
    bal_tsq = np.zeros((n, nd))
    work = np.zeros((n, 2), dtype=np.int64)
    nee_work = np.zeros((n, N_PATH_NEE_WORK), dtype=np.int64)
    image = np.zeros((n, 2 * cells))
    lens, box = lens_geometry(ki)
    for c in prange(n):
        state = states[c].copy()
        for k in range(nd):
            _adjoint_chunk(ki, k, state, n_adjoint[c], emission_pdf, emission_cdf_mix, etendue_factors[k],
                           tube_cm, adj_sum[c, k], adj_sq[c, k], adj_tsq[c, k:k + 1], work[c])
        _light_camera_chunk(ki, lens, box, state, n_light[c], tube_cm, bal_sum[c], bal_sq[c], bal_tsq[c], image[c],
                            work[c], geo, beta, tau, nee_work[c])
    return adj_sum, adj_sq, adj_tsq, bal_sum, bal_sq, bal_tsq, work, nee_work, image


@njit(**JIT)
def _pixel_sample(ki, k, col, row, pw, emission_pdf, emission_cdf_mix, tube_cm, state, p, d, seg_p, seg_d, seg_len,
                  seg_w, kept, x, work):
    """One pixel-side path of pixel (``row``, ``col``) of camera ``k`` (module docstring): ``(value, band)``, the
    sample's expected photons per launched photon and its camera band (value 0: the chief ray misses the box, the
    lens point does not see the focus point, the ray is reflected, or nothing emits)."""
    c = ki.cam_pos[k]
    inv, da, db = film_ray(ki, state, k, col, row, d)
    t, axis = entry_distance(c, d, ki.outer_lo, ki.outer_hi)
    if axis < 0:
        return 0.0, 0
    for a in range(3):
        p[a] = c[a] + t * d[a]
    sgn = -1.0 if d[axis] > 0.0 else 1.0
    n0 = sgn if axis == 0 else 0.0
    n1 = sgn if axis == 1 else 0.0
    n2 = sgn if axis == 2 else 0.0
    geo = focus_factor(ki, k, p, d, t, n0, n1, n2, da, db, pw, inv)
    if geo == 0.0:
        return 0.0, 0
    face = 2 * axis + (1 if d[axis] < 0.0 else 0)
    p[axis] = ki.outer_hi[axis] if d[axis] < 0.0 else ki.outer_lo[axis]
    m = sample_cdf(emission_cdf_mix, next_uniform(state))
    pdf_m = emission_pdf[m]
    band = ki.cam_band[k, ki.out_bin[m]]
    wx = ki.source_line if ki.source_line >= 0 else sample_cdf(ki.source_cdf, next_uniform(state))
    n_inside = ki.n_wall if ki.has_walls else ki.n_medium
    if not interface(d, axis, ki.n_out[face], n_inside, state):
        return 0.0, band  # reflected into the ambient: no fluorescence there
    region = REGION_WALL if ki.has_walls else REGION_MEDIUM
    n_seg = _sample_beam(ki, ki.mu_t[wx], state, seg_p, seg_d, seg_len, seg_w)
    emit = emission_factor(ki, wx, m)
    if emit <= 0.0:
        return 0.0, band
    score = adjoint_score(ki, p, d, region, m, wx, state, seg_p, seg_d, seg_len, seg_w, n_seg, tube_cm[wx], kept, x,
                          work)
    n_out = ki.n_out[face]
    return geo * n_out * n_out * INV_4PI / (ki.n_medium * ki.n_medium) * emit * score / pdf_m, band


@njit(**JIT)
def _pixel_row(ki, k, row, col_lo, col_hi, n_per_pixel, emission_pdf, emission_cdf_mix, tube_cm, pw, lum_w, en_w,
               state, cell_sum, cell_sq, pix_sum, pix_sq, work):
    """The pixel-side paths of columns ``col_lo .. col_hi - 1`` of image row ``row`` of camera ``k``: per cell
    (``col * bands + band``) the sums of the samples' values and squares; per pixel the same of each sample's total,
    luminance (``lum_w[k, band]`` per unit value) and energy (``en_w[k, band]``), columns 0, 1, 2."""
    nbands = ki.cam_shape[k, 2]
    p = np.empty(3)
    d = np.empty(3)
    seg_p = np.empty((MAX_SEGMENTS, 3))
    seg_d = np.empty((MAX_SEGMENTS, 3))
    seg_len = np.empty(MAX_SEGMENTS)
    seg_w = np.empty(MAX_SEGMENTS)
    kept = np.empty((RESERVOIR, 3))
    x = np.empty(3)
    for col in range(col_lo, col_hi):
        for _ in range(n_per_pixel):
            value, band = _pixel_sample(ki, k, col, row, pw, emission_pdf, emission_cdf_mix, tube_cm, state, p, d,
                                        seg_p, seg_d, seg_len, seg_w, kept, x, work)
            if value == 0.0:
                continue
            cell = col * nbands + band
            cell_sum[cell] += value
            cell_sq[cell] += value * value
            lum = value * lum_w[k, band]
            en = value * en_w[k, band]
            pix_sum[col, 0] += value
            pix_sq[col, 0] += value * value
            pix_sum[col, 1] += lum
            pix_sq[col, 1] += lum * lum
            pix_sum[col, 2] += en
            pix_sq[col, 2] += en * en


@njit(**JIT)
def run_pixel_rows(ki, states, row_cam, row_y, col_lo, col_hi, n_per_pixel, emission_pdf, emission_cdf_mix,
                   tube_cm, pix_w, lum_w, en_w, row_cells, row_pixels):
    """Pixel-side paths of image rows (one chunk each: camera ``row_cam[i]``, row ``row_y[i]``, columns
    ``col_lo[i] .. col_hi[i] - 1``, ``n_per_pixel`` paths per pixel, generator ``states[i]``); ``pix_w`` (cameras,)
    the pixel's film area at unit distance times the lens area (cm^2 sr).

    Returns cell_sum, cell_sq (rows, row_cells); pix_sum, pix_sq (rows, row_pixels, 3); work (rows, 2).
    """
    n = states.shape[0]
    cell_sum = np.zeros((n, row_cells))
    cell_sq = np.zeros((n, row_cells))
    pix_sum = np.zeros((n, row_pixels, 3))
    pix_sq = np.zeros((n, row_pixels, 3))
    work = np.zeros((n, 2), dtype=np.int64)
    for i in range(n):
        state = states[i].copy()
        _pixel_row(ki, row_cam[i], row_y[i], col_lo[i], col_hi[i], n_per_pixel, emission_pdf, emission_cdf_mix,
                   tube_cm, pix_w[row_cam[i]], lum_w, en_w, state, cell_sum[i], cell_sq[i], pix_sum[i], pix_sq[i],
                   work[i])
    return cell_sum, cell_sq, pix_sum, pix_sq, work
