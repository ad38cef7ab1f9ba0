"""Camera paths: radiance from the scenery's dim light, traced from the pixels through the thin lens into the scene.

The scenery (:class:`simulator.scene.Scenery`) is diffuse rectangles or planes (floor, backdrop), a uniform
environment and rectangular area lights, all in the ambient medium around the cuvette. These light sources are not
the beam: their image is estimated here, from the camera (the paper's direction, Abdellah et al. 2017), and added
to the beam's image (light tracing or the forward camera), so the sum is unbiased without any weighting between
the two.

**The measurement** is the camera model of the beam's image (docs/camera.md): a thin lens focused on the surface
each pixel sees, so a pixel records the radiance leaving the point ``p`` where its chief ray (from the lens centre
``c`` through the film point) first meets the cuvette's outer box or a rectangle, towards every point ``l`` of the
lens, divided by the pixel's étendue ``G``. With the film point uniform on the pixel (area ``a`` at unit distance,
image-plane coordinates ``x, y``) and ``l`` uniform on the lens (area ``A``), one sample of the pixel is

    L(p -> l) * a A / G * cos(theta_p,l) cos(theta_l) |p - c|^2 / (|p - l|^2 cos(theta_p,c) (1 + x^2 + y^2)^(3/2)),

the change of variables from the surface element at ``p`` to the chief ray's solid angle (``dA_p = |p - c|^2
dOmega / cos(theta_p,c)``, ``dOmega = dx dy / (1 + x^2 + y^2)^(3/2)``). ``l`` behind the face of ``p`` sees
nothing (zero, as the forward camera records nothing there). A chief ray that meets nothing sees the environment:
the limit ``|p| -> inf`` of the same factor, ``a A / (G (1 + x^2 + y^2)^2)``, whose mean over the pixel is 1.

**The path** from ``p`` is traced backwards along the ray from ``l``: at the glass and the liquid, Fresnel
reflection or refraction chosen with the unpolarized reflectance (as the forward kernels; every light is in the
ambient medium, so the n^2 factors of radiance cancel along a path and the weight is unchanged), in the medium
exponential flights in mu_s with the weight multiplied by exp(-mu_a s) and Henyey-Greenstein scattering (symmetric,
so sampled as forwards), at a surface the weight multiplied by its reflectance and a cosine-weighted bounce. A
path that reaches infinity adds the environment's radiance; at every surface bounce, next-event estimation (NEE)
samples a point uniformly on each area light and adds ``rho L_e cos cos' A_light / (pi r^2)`` when the segment is
free (the cuvette's box, the other rectangles and lights block it); a path that hits a light's front side adds its
radiance only when no NEE covered that segment (after the camera, or after the cuvette: a segment from a surface
straight to the light is NEE's). Russian roulette (survival 0.1 below weight 0.01) ends paths without bias;
``max_bounces`` truncates the rare endless ones (counted).

Not modelled: fluorescence excited by the dim light (its absorption by the dyes is absorption), the beam's light
reaching the surfaces, the solvent's Raman and molecular scattering (refused with this scenery, as with light
tracing), depth of field (the forward camera model).

A pixel's sample is one path per camera band, each at a grid bin uniform within its band (so its mean is the band's
mean radiance, and every band and the pixel's luminance get ``samples_per_pixel`` independent samples). Each
image row of a camera is one chunk with its own xoshiro256+ stream (``simulator.seeding.chunk_states``), so the
image does not depend on the thread count. With ``scenery.band_allocation`` "cie" the same number of paths per
pixel is shared unequally among the bands, by their weight in the colour matching functions (each band's samples
still independent, at least 2: its mean and standard error stay those of its own samples).

References
----------
Kajiya, "The rendering equation", SIGGRAPH 1986; Veach, "Robust Monte Carlo methods for light transport
simulation", PhD thesis, Stanford (1997), ch. 8 and 10 (path tracing, measurement equation, NEE);
Pharr, Jakob & Humphreys, "Physically Based Rendering", 4th ed. (2023), 5.2 (the thin lens camera's importance).
"""

import math

import numpy as np
from numba import njit

from .boxes import entry_distance, exit_distance, interface, sample_azimuth
from .codes import (
    CP_N_WORK,
    CP_W_EVENTS,
    CP_W_PATHS,
    CP_W_ROULETTE_KILLS,
    CP_W_TRUNCATED,
    HIT_BOX,
    HIT_NONE,
    HIT_RECT,
)
from .flags import JIT, JIT_PARALLEL
from .rng import next_uniform
from .sampling import rotate_direction_cs, sample_disk, sample_hg_cos
from .steps import STEP_CROSSED, STEP_ESCAPED, STEP_LOST, glass_step, leave_medium

ROULETTE_THRESHOLD = 0.01
"""Path weight below which a camera path plays Russian roulette."""
ROULETTE_SURVIVAL = 0.1
EPS_CM = 1e-9
"""Smallest distance to a rectangle that counts as a hit (a ray leaving a surface does not meet it again)."""


@njit(**JIT)
def rect_distance(si, r, p, d):
    """Distance along ``d`` from ``p`` to rectangle ``r`` of the scenery (inf: misses it or travels away)."""
    dn = d[0] * si.rect_normal[r, 0] + d[1] * si.rect_normal[r, 1] + d[2] * si.rect_normal[r, 2]
    if dn == 0.0:
        return math.inf
    q0 = si.rect_centre[r, 0] - p[0]
    q1 = si.rect_centre[r, 1] - p[1]
    q2 = si.rect_centre[r, 2] - p[2]
    t = (q0 * si.rect_normal[r, 0] + q1 * si.rect_normal[r, 1] + q2 * si.rect_normal[r, 2]) / dn
    if not t > EPS_CM:
        return math.inf
    h0 = p[0] + t * d[0] - si.rect_centre[r, 0]
    h1 = p[1] + t * d[1] - si.rect_centre[r, 1]
    h2 = p[2] + t * d[2] - si.rect_centre[r, 2]
    a = h0 * si.rect_u[r, 0] + h1 * si.rect_u[r, 1] + h2 * si.rect_u[r, 2]
    b = h0 * si.rect_v[r, 0] + h1 * si.rect_v[r, 1] + h2 * si.rect_v[r, 2]
    if abs(a) > si.rect_half[r, 0] or abs(b) > si.rect_half[r, 1]:
        return math.inf
    return t


@njit(**JIT)
def ambient_hit(ki, si, p, d, skip, test_box):
    """First thing a ray from ``p`` along ``d`` in the ambient meets: ``(kind, index, t)`` with kind HIT_NONE,
    HIT_BOX (index: the axis of the entry face) or HIT_RECT (index: the rectangle); rectangle ``skip`` is not
    tested (the one the ray leaves), nor the box unless ``test_box``."""
    t_min = math.inf
    kind = HIT_NONE
    idx = -1
    if test_box:
        t, axis = entry_distance(p, d, ki.outer_lo, ki.outer_hi)
        if axis >= 0 and t < t_min:
            t_min = t
            kind = HIT_BOX
            idx = axis
    for r in range(si.rect_centre.shape[0]):
        if r == skip:
            continue
        t = rect_distance(si, r, p, d)
        if t < t_min:
            t_min = t
            kind = HIT_RECT
            idx = r
    return kind, idx, t_min


@njit(**JIT)
def segment_free(ki, si, x, y, skip_a, skip_b, d):
    """Whether the segment from ``x`` to ``y`` meets neither the cuvette's box nor a rectangle other than
    ``skip_a``, ``skip_b``; ``d`` is scratch (3 floats)."""
    d0 = y[0] - x[0]
    d1 = y[1] - x[1]
    d2 = y[2] - x[2]
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    d[0] = d0 / dist
    d[1] = d1 / dist
    d[2] = d2 / dist
    t, axis = entry_distance(x, d, ki.outer_lo, ki.outer_hi)
    if axis >= 0 and t < dist:
        return False
    for r in range(si.rect_centre.shape[0]):
        if r == skip_a or r == skip_b:
            continue
        if rect_distance(si, r, x, d) < dist * (1.0 - 1e-12):
            return False
    return True


@njit(**JIT)
def light_nee(ki, si, state, x, nx, skip, w, y, scratch):
    """Next-event estimate at a diffuse point ``x`` (unit normal ``nx`` on the side the path came from) of the
    radiance it reflects from the area lights, per unit reflectance: sum over lights of L_e cos_x cos_y A / (pi
    r^2) for a point ``y`` uniform on each light, when the segment is free."""
    total = 0.0
    for j in range(si.light_index.shape[0]):
        r = si.light_index[j]
        a = (2.0 * next_uniform(state) - 1.0) * si.rect_half[r, 0]
        b = (2.0 * next_uniform(state) - 1.0) * si.rect_half[r, 1]
        for c in range(3):
            y[c] = si.rect_centre[r, c] + a * si.rect_u[r, c] + b * si.rect_v[r, c]
        v0 = y[0] - x[0]
        v1 = y[1] - x[1]
        v2 = y[2] - x[2]
        r2 = v0 * v0 + v1 * v1 + v2 * v2
        dist = math.sqrt(r2)
        cos_x = (v0 * nx[0] + v1 * nx[1] + v2 * nx[2]) / dist
        cos_y = -(v0 * si.rect_normal[r, 0] + v1 * si.rect_normal[r, 1] + v2 * si.rect_normal[r, 2]) / dist
        if cos_x <= 0.0 or cos_y <= 0.0:
            continue
        le = si.rect_value[r, w]
        if le <= 0.0:
            continue
        if not segment_free(ki, si, x, y, skip, r, scratch):
            continue
        area = 4.0 * si.rect_half[r, 0] * si.rect_half[r, 1]
        total += le * cos_x * cos_y * area / (math.pi * r2)
    return total


@njit(**JIT)
def trace_inside(ki, state, p, d, w, work, max_events, events):
    """Walk a camera path that has just crossed into the cuvette (glass, or the medium without walls) until it
    leaves through the outer surface. Returns ``(weight factor, events)``: the product of the Beer-Lambert factors
    (and roulette), 0 when the path ended inside (roulette, truncation, lost); on leaving, ``p`` is on the outer
    surface and ``d`` the refracted direction in the ambient."""
    region_wall = ki.has_walls != 0
    mu_s = ki.mu_s[w]
    mu_a = ki.mu_a[w]
    g = ki.g[w]
    # the weight is boost x exp(-tau): the absorption's optical depth is summed and exponentiated once, on leaving
    # (one exp per path, not per flight); roulette plays when the weight falls below ROULETTE_THRESHOLD, i.e. when
    # tau exceeds tau_roulette = ln(boost / ROULETTE_THRESHOLD)
    tau = 0.0
    boost = 1.0
    tau_roulette = -math.log(ROULETTE_THRESHOLD)
    while True:
        events += 1
        if events > max_events:
            work[CP_W_TRUNCATED] += 1
            return 0.0, events
        if region_wall:
            step, _ = glass_step(p, d, state, ki.inner_lo, ki.inner_hi, ki.outer_lo, ki.outer_hi, ki.n_wall,
                                 ki.n_medium, ki.n_out)
            if step == STEP_LOST:
                return 0.0, events
            if step == STEP_ESCAPED:
                return boost * math.exp(-tau), events
            if step == STEP_CROSSED:
                region_wall = False
            continue
        t_b, axis = exit_distance(p, d, ki.inner_lo, ki.inner_hi)
        s = -math.log(next_uniform(state)) / mu_s if mu_s > 0.0 else math.inf
        if s < t_b:
            tau += mu_a * s
            for a in range(3):
                p[a] += s * d[a]
            cos_t = sample_hg_cos(g, next_uniform(state))
            cos_p, sin_p = sample_azimuth(state)
            d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cos_p, sin_p)
        else:
            if axis < 0:
                return 0.0, events
            tau += mu_a * t_b
            step, _ = leave_medium(p, d, t_b, axis, state, ki.inner_lo, ki.inner_hi, ki.n_medium, ki.n_wall,
                                   ki.has_walls, ki.n_out)
            if step == STEP_ESCAPED:
                return boost * math.exp(-tau), events
            if step == STEP_CROSSED:
                region_wall = True
        if tau > tau_roulette:
            if next_uniform(state) < ROULETTE_SURVIVAL:
                boost /= ROULETTE_SURVIVAL
                tau_roulette -= math.log(ROULETTE_SURVIVAL)
            else:
                work[CP_W_ROULETTE_KILLS] += 1
                return 0.0, events


@njit(**JIT)
def trace_camera_path(ki, si, state, p, d, kind, idx, w, work, nrm, y, scratch):
    """Radiance (per unit of the sample's geometric factor) arriving at the lens along ``-d`` from the point
    ``p`` that the ray from the lens meets first (``kind``/``idx`` as :func:`ambient_hit`; ``p`` on that surface,
    ``d`` the ray's direction from the lens)."""
    radiance = 0.0
    beta = 1.0
    covered = False  # whether NEE from the last vertex already counted a direct hit of a light
    skip = -1
    events = 0
    max_events = si.max_bounces
    while True:
        if kind == HIT_NONE:
            if si.env_on != 0:
                radiance += beta * si.env_radiance[w]
            return radiance, events
        if kind == HIT_RECT:
            r = idx
            dn = d[0] * si.rect_normal[r, 0] + d[1] * si.rect_normal[r, 1] + d[2] * si.rect_normal[r, 2]
            if si.rect_light[r] != 0:
                if dn < 0.0 and not covered:
                    radiance += beta * si.rect_value[r, w]
                return radiance, events  # lights are black otherwise
            events += 1
            if events > max_events:
                work[CP_W_TRUNCATED] += 1
                return radiance, events
            rho = si.rect_value[r, w]
            if rho <= 0.0:
                return radiance, events
            beta *= rho
            side = -1.0 if dn > 0.0 else 1.0  # the normal on the side the path arrived from
            for c in range(3):
                nrm[c] = side * si.rect_normal[r, c]
            if si.light_index.shape[0] > 0:
                radiance += beta * light_nee(ki, si, state, p, nrm, r, w, y, scratch)
                covered = True
            # cosine-weighted bounce about the normal
            a, b = sample_disk(next_uniform(state), next_uniform(state), 1.0)
            z = math.sqrt(max(0.0, 1.0 - a * a - b * b))
            for c in range(3):
                d[c] = a * si.rect_u[r, c] + b * si.rect_v[r, c] + z * nrm[c]
            if beta < ROULETTE_THRESHOLD:
                if next_uniform(state) < ROULETTE_SURVIVAL:
                    beta /= ROULETTE_SURVIVAL
                else:
                    work[CP_W_ROULETTE_KILLS] += 1
                    return radiance, events
            skip = r
            kind, idx, t = ambient_hit(ki, si, p, d, skip, True)
            if kind != HIT_NONE:
                for c in range(3):
                    p[c] += t * d[c]
            continue
        # HIT_BOX: p on the outer surface, entering through the face of axis idx
        covered = False
        axis = idx
        face = 2 * axis + (1 if d[axis] < 0.0 else 0)
        p[axis] = ki.outer_hi[axis] if d[axis] < 0.0 else ki.outer_lo[axis]
        n_inside = ki.n_wall if ki.has_walls != 0 else ki.n_medium
        events += 1
        if interface(d, axis, ki.n_out[face], n_inside, state):
            f, events = trace_inside(ki, state, p, d, w, work, max_events, events)
            if f == 0.0:
                return radiance, events
            beta *= f
        kind, idx, t = ambient_hit(ki, si, p, d, -1, False)  # the box is convex: it is not met again
        if kind != HIT_NONE:
            for c in range(3):
                p[c] += t * d[c]


@njit(**JIT)
def film_ray(ki, state, k, col, row, d):
    """The chief ray of a film point uniform on pixel (``row``, ``col``) of camera ``k`` (its unit direction from
    the lens centre in ``d``) and a lens point uniform on the disk: returns ``(inv, da, db)``, ``inv = 1 / sqrt(1
    + x^2 + y^2)`` of the film point's image-plane coordinates and the lens point's offsets along the image's right
    and up (cm)."""
    w_px = ki.cam_shape[k, 0]
    h_px = ki.cam_shape[k, 1]
    xs = (2.0 * (col + next_uniform(state)) / w_px - 1.0) * ki.cam_tan[k, 0]
    ys = (1.0 - 2.0 * (row + next_uniform(state)) / h_px) * ki.cam_tan[k, 1]
    r2 = xs * xs + ys * ys
    inv = 1.0 / math.sqrt(1.0 + r2)
    for a in range(3):
        d[a] = (ki.cam_axis[k, a] + xs * ki.cam_right[k, a] + ys * ki.cam_up[k, a]) * inv
    da, db = sample_disk(next_uniform(state), next_uniform(state), math.sqrt(ki.cam_lens_r2[k]))
    return inv, da, db


@njit(**JIT)
def focus_factor(ki, k, p, d, t, n0, n1, n2, da, db, pw, inv):
    """The sample's geometric factor (module docstring) for the focus point ``p = c + t d`` on a surface of unit
    normal (n0, n1, n2) on the lens side, and the lens point (``da``, ``db``: :func:`film_ray`): ``pw`` times
    cos(theta_p,l) cos(theta_l) |p - c|^2 / (|p - l|^2 cos(theta_p,c) (1 + x^2 + y^2)^(3/2)); 0 when ``p`` is not
    seen from the lens point. On return ``d`` is the unit direction from the lens point to ``p``."""
    c = ki.cam_pos[k]
    cos_pc = -(d[0] * n0 + d[1] * n1 + d[2] * n2)
    q0 = p[0] - (c[0] + da * ki.cam_right[k, 0] + db * ki.cam_up[k, 0])
    q1 = p[1] - (c[1] + da * ki.cam_right[k, 1] + db * ki.cam_up[k, 1])
    q2 = p[2] - (c[2] + da * ki.cam_right[k, 2] + db * ki.cam_up[k, 2])
    ql2 = q0 * q0 + q1 * q1 + q2 * q2
    ql = math.sqrt(ql2)
    cos_pl = -(q0 * n0 + q1 * n1 + q2 * n2) / ql
    if cos_pl <= 0.0 or cos_pc <= 0.0:
        return 0.0  # p is not seen from this lens point
    cos_l = (q0 * ki.cam_axis[k, 0] + q1 * ki.cam_axis[k, 1] + q2 * ki.cam_axis[k, 2]) / ql
    geo = pw * cos_pl * cos_l * t * t / (ql2 * cos_pc) * inv ** 3
    d[0] = q0 / ql
    d[1] = q1 / ql
    d[2] = q2 / ql
    return geo


@njit(**JIT)
def _sample(ki, si, state, k, col, row, w, pw, p, d, nrm, y, scratch, work):
    """One sample of pixel (``row``, ``col``) of camera ``k`` at grid bin ``w``: the radiance times the sample's
    geometric factor (module docstring); ``pw`` is the pixel's a A / G."""
    c = ki.cam_pos[k]
    inv, da, db = film_ray(ki, state, k, col, row, d)
    work[CP_W_PATHS] += 1
    kind, idx, t = ambient_hit(ki, si, c, d, -1, True)
    if kind == HIT_NONE:
        if si.env_on != 0:
            return pw * inv ** 4 * si.env_radiance[w]
        return 0.0
    # the focus point p, the normal of its surface on the lens side, and the ray from the lens point to p
    for a in range(3):
        p[a] = c[a] + t * d[a]
    n0 = 0.0
    n1 = 0.0
    n2 = 0.0
    if kind == HIT_BOX:
        sgn = -1.0 if d[idx] > 0.0 else 1.0
        if idx == 0:
            n0 = sgn
        elif idx == 1:
            n1 = sgn
        else:
            n2 = sgn
    else:
        sgn = -1.0 if (d[0] * si.rect_normal[idx, 0] + d[1] * si.rect_normal[idx, 1]
                       + d[2] * si.rect_normal[idx, 2]) > 0.0 else 1.0
        n0 = sgn * si.rect_normal[idx, 0]
        n1 = sgn * si.rect_normal[idx, 1]
        n2 = sgn * si.rect_normal[idx, 2]
    geo = focus_factor(ki, k, p, d, t, n0, n1, n2, da, db, pw, inv)
    if geo == 0.0:
        return 0.0
    rad, events = trace_camera_path(ki, si, state, p, d, kind, idx, w, work, nrm, y, scratch)
    work[CP_W_EVENTS] += events
    return geo * rad


@njit(**JIT)
def _trace_row(ki, si, cam_lum, pix_w, band_n, weighted, state, k, row, cell_sum, cell_sq, lum_sum, lum_sq, work):
    """All samples of image row ``row`` of camera ``k`` (adding to the row's tallies, in place).

    ``weighted`` 0: a pixel's sample is one path per band, at a bin uniform within the band, so that every band of
    every pixel has ``samples_per_pixel`` independent samples, and so has the pixel's luminance (``lum_sum``,
    ``lum_sq``: sums over the samples of their luminance and its square). ``weighted`` 1: band ``b`` of every pixel
    gets ``band_n[k, b]`` independent paths (each at a bin uniform within the band; the caller shares the pixel's
    paths among the bands by their weight in the colour matching functions), and the luminance sums stay 0: the
    bands' samples are independent, so the pixel's luminance and its variance follow from the bands' means and
    variances (:mod:`simulator.estimators.camera_paths`)."""
    w_px = ki.cam_shape[k, 0]
    nbands = ki.cam_shape[k, 2]
    spp = si.samples_per_pixel
    p = np.empty(3)
    d = np.empty(3)
    nrm = np.empty(3)
    y = np.empty(3)
    scratch = np.empty(3)
    pix0 = si.cam_pixel_offset[k] + row * w_px
    if weighted != 0:
        n_max = 0
        for band in range(nbands):
            n_max = max(n_max, band_n[k, band])
        for col in range(w_px):
            pw = pix_w[pix0 + col]
            for s in range(n_max):
                for band in range(nbands):
                    if s >= band_n[k, band]:
                        continue
                    lo_bin = si.band_first_bin[k, band]
                    n_in = si.band_first_bin[k, band + 1] - lo_bin
                    w = lo_bin + min(int(next_uniform(state) * n_in), n_in - 1)
                    value = _sample(ki, si, state, k, col, row, w, pw, p, d, nrm, y, scratch, work)
                    cell = col * nbands + band
                    cell_sum[cell] += value
                    cell_sq[cell] += value * value
        return 0
    for col in range(w_px):
        pw = pix_w[pix0 + col]
        for _ in range(spp):
            lum = 0.0
            for band in range(nbands):
                lo_bin = si.band_first_bin[k, band]
                n_in = si.band_first_bin[k, band + 1] - lo_bin
                w = lo_bin + min(int(next_uniform(state) * n_in), n_in - 1)
                value = _sample(ki, si, state, k, col, row, w, pw, p, d, nrm, y, scratch, work)
                cell = col * nbands + band
                cell_sum[cell] += value
                cell_sq[cell] += value * value
                lum += value * cam_lum[k, band]
            lum_sum[col] += lum
            lum_sq[col] += lum * lum
    return 0


@njit(**JIT_PARALLEL)
def run_camera_rows(ki, si, cam_lum, pix_w, band_n, weighted, states, row_cam, row_y, row_cells, row_pixels):
    """Trace the camera paths of image rows (one chunk each: camera ``row_cam[i]``, row ``row_y[i]``, generator
    ``states[i]``); ``band_n`` (cameras, max bands) int64 and ``weighted`` as :func:`_trace_row`.

    Returns
    -------
    cell_sum, cell_sq : ndarray, shape (rows, row_cells)
        Per pixel and band of each row (``col * bands + band``): the sum over the pixel's samples of their band
        radiance (W sr^-1 m^-2 nm^-1 per W of the beam) and of its square.
    lum_sum, lum_sq : ndarray, shape (rows, row_pixels)
        The same for each pixel's CIE Y (W sr^-1 m^-2 per W of the beam); 0 when ``weighted``.
    work : ndarray of int64, shape (rows, CP_N_WORK)
    """
    n = states.shape[0]
    cell_sum = np.zeros((n, row_cells))
    cell_sq = np.zeros((n, row_cells))
    lum_sum = np.zeros((n, row_pixels))
    lum_sq = np.zeros((n, row_pixels))
    work = np.zeros((n, CP_N_WORK), dtype=np.int64)
    for i in range(n):
        state = states[i].copy()
        _trace_row(ki, si, cam_lum, pix_w, band_n, weighted, state, row_cam[i], row_y[i], cell_sum[i], cell_sq[i],
                   lum_sum[i], lum_sq[i], work[i])
    return cell_sum, cell_sq, lum_sum, lum_sq, work
