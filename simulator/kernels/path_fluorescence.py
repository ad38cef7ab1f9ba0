"""Detector-side estimator of detected fluorescence (single fluorescence event), after Abdellah et al. 2017.

See docs/estimators.md. The detected fluorescence of detector D in bin m splits by how the excitation reached the
fluorophore:

* excitation scattered twice or more (a bounded emission density): paths start at D at lambda_m (a point on the
  aperture, a
  cosine-distributed direction inside the acceptance cone, Fresnel into the medium) and walk elastically; at every
  collision x the emission density there, sum_i mu_a,i(lambda_x) QY_i f_i(m) phi_scat(x), is scored (collision
  estimator) with the detector's etendue factor E n_out^2 / (4 pi n_medium^2). phi_scat(x) is estimated by a walk
  at lambda_x continued from x, each of whose collisions is connected to the ballistic beam by next-event
  estimation (equiangular sampling along a sampled polyline of the beam, its Fresnel reflections included);
* ballistic excitation (a line: no volume point can hit it) and excitation scattered once (whose fluence grows as
  1/d near a pencil beam): from the light side. The emission point is sampled on the beam (proportional to
  mu_a,i T(s)), or the first scattering on the beam and the excitation photon's next collision; the emitted
  photon continues at lambda_m with the forward kernel's physics.

References
----------
Abdellah, Bilgili, Eilemann, Markram, Schurmann, arXiv:1706.03024 (2017); Kulla & Fajardo, "Importance sampling
techniques for path tracing in participating media", EGSR 2012 (equiangular sampling).
"""

import math

import numpy as np
from numba import njit, prange

from .bidirectional import G_ON, escape_weight, nee_value, roulette_survival
from .bidirectional import height as detector_height
from .boxes import exit_distance, interface, sample_azimuth
from .codes import REGION_MEDIUM, REGION_WALL
from .detectors import detector_sees
from .flags import JIT, JIT_PARALLEL
from .rng import next_uniform
from .sampling import hg_pdf_cos, rotate_direction_cs, sample_cdf, sample_disk, sample_hg_cos, sample_isotropic
from .steps import (
    STEP_CROSSED,
    STEP_ESCAPED,
    STEP_LOST,
    STEP_REFLECTED,
    free_flight,
    glass_step,
    launch_source_photon,
    leave_medium,
)

EV_COLLISION = 0
EV_ESCAPED = 1
EV_LOST = 2
MAX_SEGMENTS = 64
"""Ballistic beam segments followed (reflections inside the medium); beyond them the beam's weight is < R^63."""
MIN_BEAM_WEIGHT = 1e-12
RESERVOIR = 4
"""Collisions of a detector-side walk at lambda_m at which the fluence at lambda_x is estimated (a uniform
subsample of all of them, weighted by their number over this): the walk at lambda_x is the costly part."""


@njit(**JIT)
def _scatter(d, p_scatter, g, state):
    """An analog collision: scatter (HG, direction d turned in place) with probability p_scatter, else absorbed.

    Returns whether the photon scattered; the uniform that decides is reused for the HG angle (u / p_scatter is
    uniform given u < p_scatter), as in the forward kernel.
    """
    u = next_uniform(state)
    if u >= p_scatter:
        return False
    cos_t = sample_hg_cos(g, u / p_scatter)
    cp, sp = sample_azimuth(state)
    d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cp, sp)
    return True


@njit(**JIT)
def _glass(ki, p, d, state):
    """:func:`~simulator.kernels.steps.glass_step` with the scene's geometry."""
    return glass_step(p, d, state, ki.inner_lo, ki.inner_hi, ki.outer_lo, ki.outer_hi, ki.n_wall, ki.n_medium,
                      ki.n_out)


@njit(**JIT)
def _fly(ki, p, d, region, mu_t, state, max_streak):
    """Move a photon to its next collision in the medium, or out of the outer surface.

    Returns (event, region, face): EV_COLLISION (p is the collision point), EV_ESCAPED through ``face`` (d is the
    refracted direction outside), or EV_LOST (travelling parallel to an infinite slab, or trapped by TIR).
    """
    streak = 0
    while True:
        if region == REGION_MEDIUM:
            t_b, axis = exit_distance(p, d, ki.inner_lo, ki.inner_hi)
            s = free_flight(mu_t, state)
            if s < t_b:
                for a in range(3):
                    p[a] += s * d[a]
                return EV_COLLISION, region, -1
            if axis < 0 or t_b == math.inf:
                return EV_LOST, region, -1
            step, face = leave_medium(p, d, t_b, axis, state, ki.inner_lo, ki.inner_hi, ki.n_medium, ki.n_wall,
                                      ki.has_walls, ki.n_out)
            if step == STEP_ESCAPED:
                return EV_ESCAPED, region, face
            if step == STEP_CROSSED:
                region = REGION_WALL
        else:
            step, face = _glass(ki, p, d, state)
            if step == STEP_LOST:
                return EV_LOST, region, -1
            if step == STEP_ESCAPED:
                return EV_ESCAPED, region, face
            if step == STEP_CROSSED:
                region = REGION_MEDIUM
        streak += 1
        if streak > max_streak:
            return EV_LOST, region, -1


@njit(**JIT)
def _fly_tracked(ki, p, d, region, mu_t, state, max_streak, track):
    """:func:`_fly` (the same steps and random numbers) that also records in ``track`` what NEE's connections need
    of the flight from a vertex: ``track[0]`` 1 if a Fresnel or total internal reflection happened on the way,
    ``track[1]`` the inner face by which it entered the glass (-1: none); floats (a view of the walk's scratch)."""
    track[0] = 0
    track[1] = -1
    streak = 0
    while True:
        if region == REGION_MEDIUM:
            t_b, axis = exit_distance(p, d, ki.inner_lo, ki.inner_hi)
            s = free_flight(mu_t, state)
            if s < t_b:
                for a in range(3):
                    p[a] += s * d[a]
                return EV_COLLISION, region, -1
            if axis < 0 or t_b == math.inf:
                return EV_LOST, region, -1
            step, face = leave_medium(p, d, t_b, axis, state, ki.inner_lo, ki.inner_hi, ki.n_medium, ki.n_wall,
                                      ki.has_walls, ki.n_out)
            if step == STEP_ESCAPED:
                return EV_ESCAPED, region, face
            if step == STEP_CROSSED:
                region = REGION_WALL
                track[1] = face
            else:
                track[0] = 1
        else:
            step, face = _glass(ki, p, d, state)
            if step == STEP_LOST:
                return EV_LOST, region, -1
            if step == STEP_ESCAPED:
                return EV_ESCAPED, region, face
            if step == STEP_CROSSED:
                region = REGION_MEDIUM
            elif step == STEP_REFLECTED:
                track[0] = 1
        streak += 1
        if streak > max_streak:
            return EV_LOST, region, -1


# the scratch of the light side's NEE (:func:`nee_scratch`): views of one float array, so the walk allocates nothing
S_Y = 0  # 3: the sampled point on the outer plane
S_BOX = 3  # 4: NEE's rectangle
S_H = 7  # 3: layer heights
S_N = 10  # 3: layer indices
S_XV = 13  # 3: the last non-specular vertex
S_DV = 16  # 3: the direction into it
S_TRACK = 19  # 2: :func:`_fly_tracked`'s record of the flight
S_ACC = 21  # nd: the emission's NEE-weighted detections per detector
N_SCRATCH = 21
NW_FORWARD_ONLY = 2
"""The light side's NEE work counters: connections solved and non-zero (:mod:`.bidirectional`'s NW_CONNECTIONS,
NW_NONZERO), and escapes into a detector with NEE that NEE cannot make (forward weight 1)."""
N_PATH_NEE_WORK = 3


@njit(**JIT)
def nee_scratch(nd):
    """The scratch array of :func:`nee_at_vertex` / :func:`escape_to_detectors` for ``nd`` detectors (zeros)."""
    return np.zeros(N_SCRATCH + max(nd, 1))


@njit(**JIT)
def nee_at_vertex(geo, x, d_in, g, isotropic, mu_t, weight, beta, tau, state, scr, nee_work):
    """Next-event estimation from a vertex at ``x`` (a scattering with incoming direction ``d_in``, or an isotropic
    emission) of a light-side walk carrying ``weight``, to every detector whose NEE is on (``geo[k, G_ON]``): the
    connection roulette and one connection (:func:`simulator.kernels.bidirectional.nee_value`, power heuristic
    against the walk's own escapes), added to the emission's accumulator ``scr[S_ACC + k]``. Also records the
    vertex (``scr[S_XV:]``, ``scr[S_DV:]``) for :func:`escape_to_detectors`. No random number is drawn where no
    detector has NEE."""
    for a in range(3):
        scr[S_XV + a] = x[a]
        scr[S_DV + a] = d_in[a]
    y = scr[S_Y:S_Y + 3]
    box = scr[S_BOX:S_BOX + 4]
    hbuf = scr[S_H:S_H + 3]
    nbuf = scr[S_N:S_N + 3]
    for k in range(geo.shape[0]):
        if geo[k, G_ON] == 0.0:
            continue
        q = roulette_survival(mu_t, detector_height(geo, k, x), tau)
        if q < 1.0 and next_uniform(state) >= q:
            continue
        value, made = nee_value(geo, k, q, state, x, d_in, g, isotropic, mu_t, beta, y, box, hbuf, nbuf, nee_work)
        if made:
            scr[S_ACC + k] += weight * value


@njit(**JIT)
def escape_to_detectors(ki, geo, p, d, face, covered, isotropic, g, mu_t, m, weight, beta, tau, scr, hits, n_hits,
                        nee_work):
    """A light-side walk escaping at ``p`` along ``d`` through ``face``, last vertex in ``scr`` (see
    :func:`nee_at_vertex`): a detector without NEE records the forward hit ``weight`` in bin ``m`` (``hits``, as
    before NEE); one with NEE adds the MIS-weighted hit to the emission's accumulator (the weight of
    :func:`simulator.kernels.bidirectional.escape_weight`, 1 for a path NEE cannot make: counted in
    ``nee_work[NW_FORWARD_ONLY]``)."""
    for k in range(geo.shape[0]):
        if _detected(ki, k, p, d, face):
            if geo[k, G_ON] == 0.0:
                if n_hits[0] < hits.shape[0]:
                    h = n_hits[0]
                    hits[h, 0] = k
                    hits[h, 1] = m
                    hits[h, 2] = weight
                    n_hits[0] = h + 1
                continue
            wt, made = escape_weight(geo, k, covered, scr[S_XV:S_XV + 3], scr[S_DV:S_DV + 3], g, isotropic, mu_t,
                                      p, tau, beta, scr[S_BOX:S_BOX + 4], scr[S_H:S_H + 3], scr[S_N:S_N + 3])
            if not made:
                nee_work[NW_FORWARD_ONLY] += 1
            scr[S_ACC + k] += weight * wt


@njit(**JIT)
def flush_emission(geo, m, scr, hits, n_hits):
    """Move one emission's NEE-weighted detections (all in its bin ``m``) from the accumulator to ``hits``: one
    hit per detector, so the path's squares (:func:`_flush`) are those of its total, however many connections
    it made."""
    for k in range(geo.shape[0]):
        v = scr[S_ACC + k]
        if v != 0.0:
            if n_hits[0] < hits.shape[0]:
                h = n_hits[0]
                hits[h, 0] = k
                hits[h, 1] = m
                hits[h, 2] = v
                n_hits[0] = h + 1
            scr[S_ACC + k] = 0.0


@njit(**JIT)
def _sample_beam(ki, mu_t_x, state, seg_p, seg_d, seg_len, seg_w):
    """Sample the ballistic polyline of one source photon inside the medium (Fresnel sampled at every face).

    Fills segment start points, directions, lengths and the ballistic survival weight at each start
    (exp(-mu_t * path in the medium so far)); returns the number of segments.
    """
    p = np.empty(3)
    d = np.empty(3)
    n_inside = ki.n_wall if ki.has_walls else ki.n_medium
    if not launch_source_photon(p, d, state, ki.src_pos, ki.src_dir, ki.src_radius, ki.src_u, ki.src_v,
                                ki.entry_face, ki.n_out, n_inside):
        return 0
    region = REGION_WALL if ki.has_walls else REGION_MEDIUM
    n = 0
    w = 1.0
    streak = 0
    while n < MAX_SEGMENTS and w > MIN_BEAM_WEIGHT:
        if region == REGION_MEDIUM:
            t_b, axis = exit_distance(p, d, ki.inner_lo, ki.inner_hi)
            if axis < 0 or t_b == math.inf:
                break
            for a in range(3):
                seg_p[n, a] = p[a]
                seg_d[n, a] = d[a]
            seg_len[n] = t_b
            seg_w[n] = w
            n += 1
            w *= math.exp(-mu_t_x * t_b)
            step, _face = leave_medium(p, d, t_b, axis, state, ki.inner_lo, ki.inner_hi, ki.n_medium, ki.n_wall,
                                       ki.has_walls, ki.n_out)
            if step == STEP_ESCAPED:
                break
            if step == STEP_CROSSED:
                region = REGION_WALL
        else:
            step, _face = _glass(ki, p, d, state)
            if step == STEP_LOST or step == STEP_ESCAPED:
                break
            if step == STEP_CROSSED:
                region = REGION_MEDIUM
        streak += 1
        if streak > ki.max_interface_streak:
            break
    return n


@njit(**JIT)
def _beam_nee(x, w_out, use_phase, mu_t_x, mu_s_x, g_x, seg_p, seg_d, seg_len, seg_w, n_seg, tube, state):
    """Single-scattered excitation at ``x``: one sample of the integral over the beam's ballistic segments.

    Returns the fluence (use_phase False) or the radiance scattered at x into direction ``w_out`` (use_phase
    True: times the HG phase function per steradian at x) of light scattered once on the beam, counting only
    connections to a segment whose line is at least ``tube`` (cm) from x: light whose next vertex lies closer to
    the segment it scattered on is counted from the light side (:func:`_ballistic_chunk`), so the weight here is
    bounded by about pi / tube instead of growing as 1/d.
    """
    if n_seg == 0:
        return 0.0
    j = min(int(next_uniform(state) * n_seg), n_seg - 1)
    sx = seg_p[j, 0]
    sy = seg_p[j, 1]
    sz = seg_p[j, 2]
    dx = seg_d[j, 0]
    dy = seg_d[j, 1]
    dz = seg_d[j, 2]
    t0 = (x[0] - sx) * dx + (x[1] - sy) * dy + (x[2] - sz) * dz
    px = x[0] - (sx + t0 * dx)
    py = x[1] - (sy + t0 * dy)
    pz = x[2] - (sz + t0 * dz)
    dperp = math.sqrt(px * px + py * py + pz * pz)
    if dperp <= 0.0 or dperp < tube:
        return 0.0
    ta = math.atan2(-t0, dperp)
    tb = math.atan2(seg_len[j] - t0, dperp)
    theta = ta + next_uniform(state) * (tb - ta)
    t = t0 + dperp * math.tan(theta)
    if t < 0.0:
        t = 0.0
    elif t > seg_len[j]:
        t = seg_len[j]
    rx = x[0] - (sx + t * dx)
    ry = x[1] - (sy + t * dy)
    rz = x[2] - (sz + t * dz)
    r2 = rx * rx + ry * ry + rz * rz
    r = math.sqrt(r2)
    # equiangular pdf of t: dperp / ((tb - ta) (dperp^2 + (t - t0)^2)) = dperp / ((tb - ta) r^2)
    inv_pdf = (tb - ta) * r2 / dperp * n_seg
    cos_scatter = (rx * dx + ry * dy + rz * dz) / r
    value = (seg_w[j] * math.exp(-mu_t_x * (t + r)) * mu_s_x * hg_pdf_cos(g_x, cos_scatter) / (2.0 * math.pi)
             / r2 * inv_pdf)
    if use_phase:
        cos_out = (rx * w_out[0] + ry * w_out[1] + rz * w_out[2]) / r
        value *= hg_pdf_cos(g_x, cos_out) / (2.0 * math.pi)
    return value


@njit(**JIT)
def _scattered_fluence(ki, x, wx, state, seg_p, seg_d, seg_len, seg_w, n_seg, tube):
    """Estimate of the fluence at x of excitation (wavelength index wx) that has scattered at least twice.

    (Light scattered once is sampled from the light side, where its 1/d density near a pencil beam is a density,
    not a weight.)"""
    mu_t_x = ki.mu_t[wx]
    p_s = ki.interact_cdf[wx, 0]
    mu_s_x = mu_t_x * p_s
    g_x = ki.g[wx]
    if mu_s_x <= 0.0:
        return 0.0
    w_out = np.empty(3)
    # radiance arriving at x from a uniformly sampled direction, by a walk at lambda_x whose every collision is
    # connected to the beam: light scattered on the beam, again at the collision, and then reaching x
    p = x.copy()
    d = np.empty(3)
    d[0], d[1], d[2] = sample_isotropic(next_uniform(state), next_uniform(state))
    region = REGION_MEDIUM
    radiance = 0.0
    for _ in range(ki.max_interactions):
        ev, region, _face = _fly(ki, p, d, region, mu_t_x, state, ki.max_interface_streak)
        if ev != EV_COLLISION:
            break
        for a in range(3):
            w_out[a] = -d[a]
        radiance += p_s * _beam_nee(p, w_out, True, mu_t_x, mu_s_x, g_x, seg_p, seg_d, seg_len, seg_w, n_seg,
                                    tube, state)
        if not _scatter(d, p_s, g_x, state):
            break
    return 4.0 * math.pi * radiance


@njit(**JIT)
def _launch_from_detector(ki, k, p, d, state, sin2_max):
    """A point on detector k's aperture and an inward direction (cosine-distributed in its cone), refracted in."""
    face = ki.det_face[k]
    axis = face >> 1
    sign = 1.0 if face & 1 else -1.0
    a1 = (axis + 1) % 3
    a2 = (axis + 2) % 3
    if ki.det_r2[k] == math.inf:
        p[a1] = ki.outer_lo[a1] + next_uniform(state) * (ki.outer_hi[a1] - ki.outer_lo[a1])
        p[a2] = ki.outer_lo[a2] + next_uniform(state) * (ki.outer_hi[a2] - ki.outer_lo[a2])
    else:
        da, db = sample_disk(next_uniform(state), next_uniform(state), math.sqrt(ki.det_r2[k]))
        p[a1] = ki.det_centre[k, a1] + da
        p[a2] = ki.det_centre[k, a2] + db
    p[axis] = ki.outer_hi[axis] if face & 1 else ki.outer_lo[axis]
    sin2 = next_uniform(state) * sin2_max
    cos_t = math.sqrt(1.0 - sin2)
    sin_t = math.sqrt(sin2)
    cp, sp = sample_azimuth(state)
    d[axis] = -sign * cos_t
    d[a1] = sin_t * cp
    d[a2] = sin_t * sp
    n_next = ki.n_wall if ki.has_walls else ki.n_medium
    if not interface(d, axis, ki.n_out[face], n_next, state):
        return -1
    return REGION_WALL if ki.has_walls else REGION_MEDIUM


@njit(**JIT)
def _detected(ki, k, p, d, face):
    """Whether a photon leaving through ``face`` at p with direction d is inside detector k's aperture and cone."""
    return detector_sees(p, d, face, k, ki.det_face, ki.det_centre, ki.det_r2, ki.det_cos_min,
                         ki.det_axis)


@njit(**JIT)
def emission_factor(ki, wx, m):
    """The emission density factor sum_i mu_a,i(lambda_x) QY_i f_i(m) (cm^-1) of excitation at wavelength index
    ``wx`` into grid bin ``m``."""
    nf = ki.quantum_yield.shape[0]
    mu_t_x = ki.mu_t[wx]
    emit = 0.0
    for i in range(nf):
        mu_ai = mu_t_x * (ki.interact_cdf[wx, 2 + i] - ki.interact_cdf[wx, 1 + i])
        f_im = ki.emission_cdf[i, m] - (ki.emission_cdf[i, m - 1] if m > 0 else 0.0)
        emit += mu_ai * ki.quantum_yield[i] * f_im
    return emit


@njit(**JIT)
def adjoint_score(ki, p, d, region, m, wx, state, seg_p, seg_d, seg_len, seg_w, n_seg, tube, kept, x, work):
    """The analog walk at lambda_m (bin ``m``) of a detector-side path from ``p``, ``d`` in ``region``: the
    collision estimate sum over its collisions of phi_scat(lambda_x) / mu_t(lambda_m), on a reservoir subsample of
    RESERVOIR collisions (module docstring); ``kept``, ``x`` scratch."""
    mu_t_m = ki.mu_t[m]
    p_s_m = ki.interact_cdf[m, 0]
    g_m = ki.g[m]
    # the walk at lambda_m keeps a uniform sample of RESERVOIR of its collisions (reservoir sampling); the
    # fluence at lambda_x is estimated at those only, each weighted by collisions / sampled: an unbiased
    # subsample of the collision estimator that costs one lambda_x walk per sampled collision, not per collision
    collisions = 0
    for _step in range(ki.max_interactions):
        ev, region, _face = _fly(ki, p, d, region, mu_t_m, state, ki.max_interface_streak)
        if ev != EV_COLLISION:
            break
        work[0] += 1
        collisions += 1
        slot = collisions - 1 if collisions <= RESERVOIR else int(next_uniform(state) * collisions)
        if slot < RESERVOIR:
            for a in range(3):
                kept[slot, a] = p[a]
        if not _scatter(d, p_s_m, g_m, state):
            break
    score = 0.0
    n_kept = min(collisions, RESERVOIR)
    for j in range(n_kept):
        for a in range(3):
            x[a] = kept[j, a]
        score += _scattered_fluence(ki, x, wx, state, seg_p, seg_d, seg_len, seg_w, n_seg, tube)
    if n_kept > 0:
        score *= collisions / (n_kept * mu_t_m)
    return score


@njit(**JIT)
def _adjoint_chunk(ki, k, state, n_paths, emission_pdf, emission_cdf_mix, etendue_factor, tube_cm, out_sum, out_sq,
                   out_tsq, work):
    """Detector-side paths of detector k: scattered-excitation fluorescence per bin (sums of contributions)."""
    p = np.empty(3)
    d = np.empty(3)
    seg_p = np.empty((MAX_SEGMENTS, 3))
    seg_d = np.empty((MAX_SEGMENTS, 3))
    seg_len = np.empty(MAX_SEGMENTS)
    seg_w = np.empty(MAX_SEGMENTS)
    kept = np.empty((RESERVOIR, 3))
    x = np.empty(3)
    cos_c = ki.det_cos_min[k]
    sin2_max = 1.0 - cos_c * cos_c
    for _ in range(n_paths):
        m = sample_cdf(emission_cdf_mix, next_uniform(state))
        pdf_m = emission_pdf[m]
        wx = ki.source_line if ki.source_line >= 0 else sample_cdf(ki.source_cdf, next_uniform(state))
        mu_t_x = ki.mu_t[wx]
        region = _launch_from_detector(ki, k, p, d, state, sin2_max)
        if region < 0:
            continue
        n_seg = _sample_beam(ki, mu_t_x, state, seg_p, seg_d, seg_len, seg_w)
        emit = emission_factor(ki, wx, m)
        if emit <= 0.0:
            continue
        score = adjoint_score(ki, p, d, region, m, wx, state, seg_p, seg_d, seg_len, seg_w, n_seg, tube_cm[wx], kept,
                              x, work)
        c = etendue_factor * emit * score / pdf_m
        out_sum[m] += c
        out_sq[m] += c * c
        out_tsq[0] += c * c  # a path adds to one bin: its band total is c


@njit(**JIT)
def _follow_forward(ki, p, d, m, weight, state, hits, n_hits, work):
    """The analog walk at lambda_m from p along d to the detectors, every escape through one a hit of ``weight``
    in bin m (the light side where no detector gets NEE)."""
    nd = ki.det_face.shape[0]
    mu_t_m = ki.mu_t[m]
    p_s_m = ki.interact_cdf[m, 0]
    g_m = ki.g[m]
    region = REGION_MEDIUM
    for _step in range(ki.max_interactions):
        ev, region, face = _fly(ki, p, d, region, mu_t_m, state, ki.max_interface_streak)
        if ev == EV_ESCAPED:
            for k in range(nd):
                if _detected(ki, k, p, d, face) and n_hits[0] < hits.shape[0]:
                    h = n_hits[0]
                    hits[h, 0] = k
                    hits[h, 1] = m
                    hits[h, 2] = weight
                    n_hits[0] = h + 1
            return
        if ev != EV_COLLISION:
            return
        work[1] += 1
        if not _scatter(d, p_s_m, g_m, state):
            return


@njit(**JIT)
def _emit_and_follow(ki, p, i, weight, state, hits, n_hits, work, geo, beta, tau, scr, nee_work):
    """Emission by fluorophore i at p (isotropic, bin from its emission), followed at lambda_m to the detectors.

    The walk at lambda_m is the forward kernel's analog walk; detectors whose NEE is on (``geo``: the policy and
    geometry of estimator ``bidirectional``) also get bidirectional's next-event connections from the emission
    vertex and from every scattering, weighted by the power heuristic against the walk's own escapes
    (:func:`nee_at_vertex`, :func:`escape_to_detectors`): a narrow aperture gets a contribution from nearly every
    emission instead of a hit from one in 1e4-1e5 (docs/estimators.md). Detectors without NEE count the walk's
    escapes, as before (the same random numbers where no detector has NEE).
    """
    d = np.empty(3)
    m = sample_cdf(ki.emission_cdf[i], next_uniform(state))
    d[0], d[1], d[2] = sample_isotropic(next_uniform(state), next_uniform(state))
    any_nee = False
    for k in range(geo.shape[0]):
        if geo[k, G_ON] != 0.0:
            any_nee = True
    if not any_nee:
        # the walk as before NEE, written apart: the NEE bookkeeping cost scenes without it ~16% of their time
        _follow_forward(ki, p, d, m, weight, state, hits, n_hits, work)
        return
    track = scr[S_TRACK:S_TRACK + 2]
    mu_t_m = ki.mu_t[m]
    p_s_m = ki.interact_cdf[m, 0]
    g_m = ki.g[m]
    nee_at_vertex(geo, p, d, g_m, True, mu_t_m, weight, beta, tau, state, scr, nee_work)
    isotropic = True
    region = REGION_MEDIUM
    for _step in range(ki.max_interactions):
        ev, region, face = _fly_tracked(ki, p, d, region, mu_t_m, state, ki.max_interface_streak, track)
        if ev == EV_ESCAPED:
            covered = track[0] == 0.0 and (not ki.has_walls or track[1] == face)
            escape_to_detectors(ki, geo, p, d, face, covered, isotropic, g_m, mu_t_m, m, weight, beta, tau, scr,
                                hits, n_hits, nee_work)
            break
        if ev != EV_COLLISION:
            break
        work[1] += 1
        for a in range(3):
            scr[S_DV + a] = d[a]  # the direction into the collision, before the scattering turns d
        if not _scatter(d, p_s_m, g_m, state):
            break
        isotropic = False
        nee_at_vertex(geo, p, scr[S_DV:S_DV + 3], g_m, False, mu_t_m, weight, beta, tau, state, scr,
                      nee_work)
    flush_emission(geo, m, scr, hits, n_hits)


@njit(**JIT)
def _straight(y, d0, p, d):
    """Whether p was reached from y by a straight flight along d0 (no reflection or refraction on the way)."""
    if d[0] != d0[0] or d[1] != d0[1] or d[2] != d0[2]:
        return False
    vx = p[0] - y[0]
    vy = p[1] - y[1]
    vz = p[2] - y[2]
    cx = vy * d0[2] - vz * d0[1]
    cy = vz * d0[0] - vx * d0[2]
    cz = vx * d0[1] - vy * d0[0]
    return vx * d0[0] + vy * d0[1] + vz * d0[2] >= 0.0 and cx * cx + cy * cy + cz * cz <= 1e-18


@njit(**JIT)
def _line_distance(x, a, u):
    """Distance (cm) from x to the line through a with unit direction u."""
    t = (x[0] - a[0]) * u[0] + (x[1] - a[1]) * u[1] + (x[2] - a[2]) * u[2]
    px = x[0] - (a[0] + t * u[0])
    py = x[1] - (a[1] + t * u[1])
    pz = x[2] - (a[2] + t * u[2])
    return math.sqrt(px * px + py * py + pz * pz)


@njit(**JIT)
def _excite_walk(ki, p, d, wx, state, work):
    """Excitation scattering at p, then a walk at lambda_x that ends where the analog walk would (escape, or an
    absorption of any kind), and the one emission it is scored by.

    The emission is an expected-value (collision) estimate: every collision of the walk has the emission weight
    e = sum_i P(fluorophore i absorbs | collision) QY_i (the same at each: one wavelength, a uniform medium); one
    of the walk's n collisions is kept, uniformly (reservoir sampling), and one photon is emitted there with weight
    n e (fluorophore i in proportion to its term). A collision is reached with the analog walk's probability (the
    walk goes on where the analog one scatters) and E[n e 1(c kept)] = e, so the expectation is the analog
    absorption's, but every walk emits: an analog absorption made this part of the light side a rare event at low
    dye absorption (one path in 1e4-5e4 carrying ~40% of a narrow-cone detector's light and the typical run's
    error bar far too small: tests/simulator/test_path_light_side.py, docs/estimators.md "Agreement on scenes not
    in the tests").

    Returns ``(i, factor)``: the emitting fluorophore (p is then the kept collision) and the emission's weight
    n e, quantum yield included; ``(-1, 0.0)`` when no collision can emit.
    """
    nf = ki.quantum_yield.shape[0]
    mu_t_x = ki.mu_t[wx]
    p_s = ki.interact_cdf[wx, 0]
    g_x = ki.g[wx]
    cos_t = sample_hg_cos(g_x, next_uniform(state))
    cp, sp = sample_azimuth(state)
    d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cp, sp)
    e_c = 0.0  # the emission weight of a collision
    for i in range(nf):
        e_c += (ki.interact_cdf[wx, 2 + i] - ki.interact_cdf[wx, 1 + i]) * ki.quantum_yield[i]
    total = 0.0
    kept = np.empty(3)
    region = REGION_MEDIUM
    for _step in range(ki.max_interactions):
        ev, region, _face = _fly(ki, p, d, region, mu_t_x, state, ki.max_interface_streak)
        if ev != EV_COLLISION:
            break
        work[1] += 1
        if e_c > 0.0:
            total += e_c
            if next_uniform(state) * total < e_c:
                for a in range(3):
                    kept[a] = p[a]
        u = next_uniform(state)
        if u >= p_s:
            break
        cos_t = sample_hg_cos(g_x, u / p_s)
        cp, sp = sample_azimuth(state)
        d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cp, sp)
    if total <= 0.0:
        return -1, 0.0
    target = next_uniform(state) * e_c
    acc = 0.0
    chosen = -1
    for i in range(nf):
        term = (ki.interact_cdf[wx, 2 + i] - ki.interact_cdf[wx, 1 + i]) * ki.quantum_yield[i]
        if term > 0.0:
            chosen = i  # the last emitting one, should rounding leave target >= acc
            acc += term
            if target < acc:
                break
    for a in range(3):
        p[a] = kept[a]
    return chosen, total


@njit(**JIT)
def _excite_and_follow(ki, p, d, wx, weight, state, hits, n_hits, work, geo, beta, tau, scr, nee_work):
    """Excitation scattering at p (``weight`` includes the scattering probability), then :func:`_excite_walk`'s
    walk at lambda_x, and its emission followed at lambda_m to the detectors."""
    i, factor = _excite_walk(ki, p, d, wx, state, work)
    if i >= 0:
        _emit_and_follow(ki, p, i, weight * factor, state, hits, n_hits, work, geo, beta, tau, scr, nee_work)


@njit(**JIT)
def _flush(hits, n_hits, det_acc, out_sum, out_sq, out_tsq):
    """Add one light-side path's detections (up to three emissions, each possibly seen by several detectors):
    sums per bin, squares of the path's total per bin and per detector band (so the standard errors are those of
    independent paths, however many of its emissions a path detects)."""
    n = n_hits[0]
    for a in range(n):
        k = int(hits[a, 0])
        out_sum[k, int(hits[a, 1])] += hits[a, 2]
        det_acc[k] += hits[a, 2]
    for a in range(n):
        k = int(hits[a, 0])
        if det_acc[k] != 0.0:
            out_tsq[k] += det_acc[k] * det_acc[k]
            det_acc[k] = 0.0
    for a in range(n):
        w = hits[a, 2]
        if w == 0.0:
            continue
        k = int(hits[a, 0])
        m = int(hits[a, 1])
        for b in range(a + 1, n):
            if int(hits[b, 0]) == k and int(hits[b, 1]) == m:
                w += hits[b, 2]
                hits[b, 2] = 0.0
        out_sq[k, m] += w * w
    n_hits[0] = 0


@njit(**JIT)
def _pick(prob, n_seg, nf, total, u):
    """Segment and fluorophore chosen in proportion to ``prob[j, i]`` (``total`` is their sum)."""
    target = u * total
    acc = 0.0
    for j in range(n_seg):
        for i in range(nf):
            acc += prob[j, i]
            if target < acc:
                return j, i
    return n_seg - 1, nf - 1


@njit(**JIT)
def _depth(mu, length, u):
    """A depth in [0, length] with density proportional to exp(-mu s)."""
    if mu * length < 1e-12:
        return u * length
    return -math.log1p(u * math.expm1(-mu * length)) / mu


@njit(**JIT)
def _ballistic_emission(ki, wx, mu_t_x, p_s_x, n_seg, seg_p, seg_d, seg_len, seg_w, prob, state, p):
    """Light side (i): an emission point on the beam polyline (in ``p``) in proportion to mu_a,i T(s) QY_i.

    Returns ``(total, scatter_total, i)``: the expected emissions per launched photon excited by the ballistic beam
    (the emission's weight), the expected first scatterings on the beam, and the emitting fluorophore (-1: none).
    """
    nf = ki.quantum_yield.shape[0]
    total = 0.0
    scatter_total = 0.0
    for j in range(n_seg):
        interacting = seg_w[j] * -math.expm1(-mu_t_x * seg_len[j])
        scatter_total += interacting * p_s_x
        for i in range(nf):
            prob[j, i] = interacting * (ki.interact_cdf[wx, 2 + i] - ki.interact_cdf[wx, 1 + i]) * \
                ki.quantum_yield[i]
            total += prob[j, i]
    if total > 0.0:
        jj, ii = _pick(prob, n_seg, nf, total, next_uniform(state))
        t = _depth(mu_t_x, seg_len[jj], next_uniform(state))
        for a in range(3):
            p[a] = seg_p[jj, a] + t * seg_d[jj, a]
        return total, scatter_total, ii
    return total, scatter_total, -1


@njit(**JIT)
def _first_scatter(ki, wx, mu_t_x, p_s_x, n_seg, seg_p, seg_d, seg_len, seg_w, prob, scatter_total, state, p, d, y,
                   d0):
    """Light side (ii): a first scattering point y on the beam in proportion to mu_s T(s), an HG direction d0 and
    the excitation photon's flight to its next collision ``p`` (``d`` its direction there).

    Returns ``(collided, jj)``: whether the flight ended in a collision in the medium, and the beam segment of y.
    """
    for j in range(n_seg):
        prob[j, 0] = seg_w[j] * -math.expm1(-mu_t_x * seg_len[j]) * p_s_x
    jj, _i = _pick(prob, n_seg, 1, scatter_total, next_uniform(state))
    t = _depth(mu_t_x, seg_len[jj], next_uniform(state))
    for a in range(3):
        p[a] = seg_p[jj, a] + t * seg_d[jj, a]
        d[a] = seg_d[jj, a]
    cos_t = sample_hg_cos(ki.g[wx], next_uniform(state))
    cp, sp = sample_azimuth(state)
    d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cp, sp)
    for a in range(3):
        y[a] = p[a]
        d0[a] = d[a]
    ev, _region, _face = _fly(ki, p, d, REGION_MEDIUM, mu_t_x, state, ki.max_interface_streak)
    return ev == EV_COLLISION, jj


@njit(**JIT)
def _pick_emitter(ki, wx, prob, state):
    """At a collision of the once-scattered excitation: the fluorophore that absorbs and emits, chosen in proportion
    to its mu_a,i / mu_t QY_i; returns ``(their sum, i)`` (i = -1 when the sum is 0, and no uniform is drawn)."""
    nf = ki.quantum_yield.shape[0]
    emit = 0.0
    for i in range(nf):
        prob[0, i] = (ki.interact_cdf[wx, 2 + i] - ki.interact_cdf[wx, 1 + i]) * ki.quantum_yield[i]
        emit += prob[0, i]
    if emit > 0.0:
        _j, ii = _pick(prob, 1, nf, emit, next_uniform(state))
        return emit, ii
    return emit, -1


@njit(**JIT)
def _rescatter_from_light_side(ki, wx, p_s_x, jj, seg_p, seg_d, tube_cm, y, d0, p, d):
    """Light side (iii): whether the excitation's second vertex ``p`` belongs to the light side (it scatters again
    there and is followed): reached through a wall reflection, or within the tube around y's segment line."""
    if p_s_x <= 0.0:
        return False
    straight = _straight(y, d0, p, d)
    return not (straight and _line_distance(p, seg_p[jj], seg_d[jj]) >= tube_cm[wx])


@njit(**JIT)
def _ballistic_chunk(ki, state, n_paths, tube_cm, out_sum, out_sq, out_tsq, work, geo, beta, tau, nee_work):
    """Light-side paths: emission excited by the ballistic beam, or by light scattered once on the beam.

    Each path samples a beam polyline, then (i) an emission point on it in proportion to mu_a,i T(s) QY_i, and
    (ii) a first scattering point on it in proportion to mu_s T(s), an HG direction, and the excitation photon's
    next collision x, where fluorophore i absorbs with probability mu_a,i / mu_t (expected value) and emits.
    Both emissions are followed at lambda_m to the detectors.
    """
    nf = ki.quantum_yield.shape[0]
    p = np.empty(3)
    d = np.empty(3)
    seg_p = np.empty((MAX_SEGMENTS, 3))
    seg_d = np.empty((MAX_SEGMENTS, 3))
    seg_len = np.empty(MAX_SEGMENTS)
    seg_w = np.empty(MAX_SEGMENTS)
    prob = np.empty((MAX_SEGMENTS, max(nf, 1)))
    y = np.empty(3)
    d0 = np.empty(3)
    q = np.empty(3)
    nd = ki.det_face.shape[0]
    hits = np.empty((3 * max(nd, 1), 3))
    n_hits = np.zeros(1, dtype=np.int64)
    det_acc = np.zeros(max(nd, 1))
    scr = nee_scratch(nd)
    for _ in range(n_paths):
        _flush(hits, n_hits, det_acc, out_sum, out_sq, out_tsq)
        wx = ki.source_line if ki.source_line >= 0 else sample_cdf(ki.source_cdf, next_uniform(state))
        mu_t_x = ki.mu_t[wx]
        p_s_x = ki.interact_cdf[wx, 0]
        n_seg = _sample_beam(ki, mu_t_x, state, seg_p, seg_d, seg_len, seg_w)
        if n_seg == 0 or mu_t_x <= 0.0:
            continue
        # (i) ballistic excitation
        total, scatter_total, ii = _ballistic_emission(ki, wx, mu_t_x, p_s_x, n_seg, seg_p, seg_d, seg_len, seg_w,
                                                       prob, state, p)
        if ii >= 0:
            _emit_and_follow(ki, p, ii, total, state, hits, n_hits, work, geo, beta, tau, scr, nee_work)
        # (ii) excitation scattered once on the beam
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
            _emit_and_follow(ki, q, ii, scatter_total * emit, state, hits, n_hits, work, geo, beta, tau, scr,
                             nee_work)
        # (iii) the excitation scatters again at p: from the light side when p was reached through a wall
        # reflection, or lies within tube_cm of the line it scattered from (the detector side connects only
        # straight, farther second vertices to the beam)
        if _rescatter_from_light_side(ki, wx, p_s_x, jj, seg_p, seg_d, tube_cm, y, d0, p, d):
            _excite_and_follow(ki, p, d, wx, scatter_total * p_s_x, state, hits, n_hits, work, geo, beta, tau, scr,
                               nee_work)
    _flush(hits, n_hits, det_acc, out_sum, out_sq, out_tsq)


@njit(**JIT_PARALLEL)
def run_path_chunks(ki, states, n_adjoint, n_ballistic, emission_pdf, emission_cdf_mix, etendue_factors, tube_cm, geo,
                    beta, tau):
    """Run chunks of both path families.

    ``geo`` (nd, N_GEO), ``beta``, ``tau``: the light side's NEE to the face detectors (the connection geometry
    of :func:`simulator.estimators.bidirectional.nee_geometry`, NEE where ``G_ON`` is 1; the power heuristic's
    exponent; the connection roulette's threshold). Returns per chunk: detector-side sums (n, nd, nb), their
    squares, squares of the path band totals (n, nd), the same three for the light side, work counters (n, 2):
    detector-side and light-side collisions, and the light side's NEE work (n, 3: connections solved, non-zero,
    forward-only escapes).
    """
    n = states.shape[0]
    nd = ki.det_face.shape[0]
    nb = ki.source_cdf.shape[0]
    adj_sum = np.zeros((n, nd, nb))
    adj_sq = np.zeros((n, nd, nb))
    adj_tsq = np.zeros((n, nd))
    bal_sum = np.zeros((n, nd, nb))
    bal_sq = np.zeros((n, nd, nb))
    bal_tsq = np.zeros((n, nd))
    work = np.zeros((n, 2), dtype=np.int64)
    nee_work = np.zeros((n, N_PATH_NEE_WORK), dtype=np.int64)
    for c in prange(n):
        state = states[c].copy()
        for k in range(nd):
            _adjoint_chunk(ki, k, state, n_adjoint[c], emission_pdf, emission_cdf_mix, etendue_factors[k],
                           tube_cm, adj_sum[c, k], adj_sq[c, k], adj_tsq[c, k:k + 1], work[c])
        _ballistic_chunk(ki, state, n_ballistic[c], tube_cm, bal_sum[c], bal_sq[c], bal_tsq[c], work[c], geo, beta,
                         tau, nee_work[c])
    return adj_sum, adj_sq, adj_tsq, bal_sum, bal_sq, bal_tsq, work, nee_work
