"""Light tracing to the cameras: the forward analog walk with next-event estimation (NEE) to every lens.

The walk is the forward kernel's (:mod:`.transport`; solvent scattering is not modelled here: the scene refuses it
with this estimator). At every vertex that is not specular -- a Henyey-Greenstein scattering and a fluorescence
emission -- each camera receives the expected contribution of the photon's going straight from the vertex to a
point sampled uniformly on its lens, refracted out through the face that the connection crosses:

    c = p(omega) T_Fresnel exp(-mu_t s) (d omega / d A_lens) A_lens,

with p the phase function per steradian (HG of the incoming direction; 1/4pi for an emission), T_Fresnel the
product of the unpolarized Fresnel transmittances of the medium/glass and glass/ambient (or medium/ambient)
interfaces, s the path length in the medium (glass does not attenuate in this model), and dω/dA_lens the Jacobian
of the refracted connection through the parallel planes of one face (below). The contribution goes to the pixel
that holds the perspective projection of the connection's exit point through the lens centre -- the forward
camera's model (a thin lens focused on the outer surfaces, docs/camera.md) -- in the band of the photon's
wavelength, as fluorescence if it fluoresced.

**The refracted connection.** For a face of axis a (outward sign s), the connection from x to the lens point l
crosses the inner plane, the glass and the ambient: heights h_j (along the face normal) in indices n_j, with the
Snell invariant k = n_j sin(theta_j) the same in every layer. Its transverse reach is rho(k) = k S(k),
S = sum_j h_j / sqrt(n_j^2 - k^2), increasing from 0 to infinity on [0, min n_j): rho(k) = |l - x|_transverse is
solved by safeguarded Newton iteration (to 1e-13 relative). The Jacobian follows from d omega = sin theta_x d theta_x
d phi and dA_z = rho d rho d phi: d omega / dA_z = 1 / (n_x^2 cos theta_x S(k) rho'(k)), rho' = sum h_j n_j^2 /
(n_j^2 - k^2)^(3/2) (for one layer of index 1: cos^3 theta / h^2, the inverse square law), and
dA_z = dA_lens |cos theta_lens| / cos theta_ambient.

**What NEE does not cover, and is counted the forward way.** A connection is one refraction per interface of one
face: the inner hit must lie on the inner face and the outer hit on the same face's outer rectangle. Every other
way of reaching the lens after the last non-specular vertex -- a Fresnel or total internal reflection after it,
leaving the glass through another face than the one it entered it by (the wall's edges), or no vertex at all (the
collimated beam is a delta: specular reflection, unscattered transmission) -- is counted when the photon escapes,
exactly as the forward camera counts (weight 1, the pixel of its exit point) and only then. The two sets of
paths are disjoint and together complete, so the image is unbiased (tests/simulator/test_light_tracing.py).

References
----------
Veach, "Robust Monte Carlo methods for light transport simulation", PhD thesis, Stanford (1997), ch. 10 (light
tracing, particle tracing with next-event estimation to the lens).
Walter, Zhao, Holzschuch & Bala, "Single scattering in refractive media with triangle mesh boundaries", ACM TOG
28(3):92 (2009) (the refracted connection solved by Newton iteration).
"""

import math

import numpy as np
from numba import njit, prange

from .boxes import entry_distance, exit_distance, interface, move_to_exit_plane
from .codes import (
    ABSORBED,
    E_FLUORESCENCE_ESCAPED,
    E_STOKES,
    N_ENERGY,
    N_FATES,
    N_WORK,
    R_SPECULAR,
    REGION_MEDIUM,
    REGION_WALL,
    TRUNCATED,
    W_INTERACTIONS,
    W_INTERFACES,
    W_SCATTERINGS,
)
from .detectors import detector_sees, in_view
from .flags import JIT, JIT_PARALLEL
from .rng import next_uniform
from .sampling import (
    fresnel_reflectance,
    hg_pdf_cos,
    sample_cdf,
    sample_disk,
    sample_isotropic,
)

# the shared steps on scalars and the photon's own arrays; those taking the scene's arrays (launch, leaving the
# medium, glass, tallies) stay written out in this hot loop: called, they cost 11-29% (kernels/steps.py)
from .steps import absorber, escape_fate, free_flight, hop, scatter_hg

INV_4PI = 1.0 / (4.0 * math.pi)

# the columns of ``lens`` (one row per camera; :func:`lens_geometry`) and the entries of ``box``: every number a
# connection reads, so that the per-vertex functions take two small arrays instead of the kernel inputs (a call
# passing the ~70 arrays of KernelInputs cost about 1 us per vertex; the rule of simulator/kernels/bidirectional.py)
L_POS = 0  # 3 columns: the lens centre, cm
L_RIGHT = 3  # 3 columns: the unit image right
L_UP = 6  # 3 columns: the unit image up
L_AXIS = 9  # 3 columns: the unit view axis (from the camera towards the scene)
L_TAN = 12  # 2 columns: half-width and half-height of the image at unit distance
L_LENS_R2 = 14  # squared lens radius, cm^2
L_WIDTH = 15  # pixels across (an integer, exact in a float)
L_HEIGHT = 16  # pixels down
L_BANDS = 17  # spectral bands
L_OFFSET = 18  # the camera's first cell in the image
N_LENS = 19
B_INNER_LO = 0  # 3 entries: the medium box, cm
B_INNER_HI = 3
B_OUTER_LO = 6  # 3 entries: the outer box (the medium box without walls)
B_OUTER_HI = 9
B_N_OUT = 12  # 6 entries: the ambient index beyond each face
B_N_MEDIUM = 18
B_N_WALL = 19
B_WALLS = 20  # 1 with walls
N_BOX = 21


@njit(**JIT, inline="always")
def transverse(x0, x1, x2, y0, y1, y2, a):
    """The offset from the vertex (x0, x1, x2) to the point (y0, y1, y2) in the plane normal to axis ``a``: its length
    (cm) and unit direction (zero where the length is 0), the radial coordinate of the refracted connection
    (:func:`solve_invariant`)."""
    t0 = y0 - x0
    t1 = y1 - x1
    t2 = y2 - x2
    if a == 0:
        t0 = 0.0
    elif a == 1:
        t1 = 0.0
    else:
        t2 = 0.0
    rho = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if rho > 0.0:
        return rho, t0 / rho, t1 / rho, t2 / rho
    return rho, 0.0, 0.0, 0.0


@njit(**JIT)
def solve_invariant(rho, h, n, m):
    """Snell invariant ``k`` with ``sum_j h_j k / sqrt(n_j^2 - k^2) = rho`` over the first ``m`` layers.

    Returns ``(k, S, dS)``: the invariant, ``S = sum h_j / sqrt(n_j^2 - k^2)`` and ``rho'(k) = sum h_j n_j^2 /
    (n_j^2 - k^2)^(3/2)``. Safeguarded Newton iteration on [0, min n_j): a step leaving the bracket bisects.
    """
    kmax = n[0]
    for j in range(1, m):
        if n[j] < kmax:
            kmax = n[j]
    lo = 0.0
    hi = kmax
    # start from the unrefracted estimate, capped inside the bracket
    s0 = 0.0
    for j in range(m):
        s0 += h[j] / n[j]
    k = rho / s0 if s0 > 0.0 else 0.0
    if k >= kmax:
        k = 0.5 * kmax
    for _ in range(100):
        s = 0.0
        ds = 0.0
        for j in range(m):
            q = n[j] * n[j] - k * k
            r = 1.0 / math.sqrt(q)
            s += h[j] * r
            ds += h[j] * n[j] * n[j] * r * r * r
        f = k * s - rho
        if abs(f) <= 1e-13 * (rho + 1e-300):
            return k, s, ds
        if f > 0.0:
            hi = k
        else:
            lo = k
        k_new = k - f / ds
        if not (lo < k_new < hi):
            k_new = 0.5 * (lo + hi)
        if k_new == k:
            return k, s, ds
        k = k_new
    s = 0.0
    ds = 0.0
    for j in range(m):
        q = n[j] * n[j] - k * k
        r = 1.0 / math.sqrt(q)
        s += h[j] * r
        ds += h[j] * n[j] * n[j] * r * r * r
    return k, s, ds


@njit(**JIT)
def lens_geometry(ki):
    """The cameras' and the box's numbers that a connection reads, packed: ``(lens, box)``, ``lens`` (nc,
    :data:`N_LENS`) float64 by the ``L_`` columns, ``box`` (:data:`N_BOX`,) float64 by the ``B_`` entries (copies of
    the kernel inputs' values, so every result is bit for bit the same)."""
    nc = ki.cam_pos.shape[0]
    lens = np.zeros((nc, N_LENS))
    for k in range(nc):
        for c in range(3):
            lens[k, L_POS + c] = ki.cam_pos[k, c]
            lens[k, L_RIGHT + c] = ki.cam_right[k, c]
            lens[k, L_UP + c] = ki.cam_up[k, c]
            lens[k, L_AXIS + c] = ki.cam_axis[k, c]
        lens[k, L_TAN] = ki.cam_tan[k, 0]
        lens[k, L_TAN + 1] = ki.cam_tan[k, 1]
        lens[k, L_LENS_R2] = ki.cam_lens_r2[k]
        lens[k, L_WIDTH] = ki.cam_shape[k, 0]
        lens[k, L_HEIGHT] = ki.cam_shape[k, 1]
        lens[k, L_BANDS] = ki.cam_shape[k, 2]
        lens[k, L_OFFSET] = ki.cam_offset[k]
    box = np.zeros(N_BOX)
    for c in range(3):
        box[B_INNER_LO + c] = ki.inner_lo[c]
        box[B_INNER_HI + c] = ki.inner_hi[c]
        box[B_OUTER_LO + c] = ki.outer_lo[c]
        box[B_OUTER_HI + c] = ki.outer_hi[c]
    for f in range(6):
        box[B_N_OUT + f] = ki.n_out[f]
    box[B_N_MEDIUM] = ki.n_medium
    box[B_N_WALL] = ki.n_wall
    box[B_WALLS] = 1.0 if ki.has_walls != 0 else 0.0
    return lens, box


@njit(**JIT)
def project_to_pixel(lens, k, q0, q1, q2):
    """Pixel cell (camera ``k``'s offset included, band 0) of a point at ``q`` relative to the lens centre; -1 if
    outside the frame or behind the lens."""
    depth = q0 * lens[k, L_AXIS] + q1 * lens[k, L_AXIS + 1] + q2 * lens[k, L_AXIS + 2]
    if depth <= 0.0:
        return -1
    xs = (q0 * lens[k, L_RIGHT] + q1 * lens[k, L_RIGHT + 1] + q2 * lens[k, L_RIGHT + 2]) / (depth * lens[k, L_TAN])
    ys = (q0 * lens[k, L_UP] + q1 * lens[k, L_UP + 1] + q2 * lens[k, L_UP + 2]) / (depth * lens[k, L_TAN + 1])
    if not (abs(xs) < 1.0 and abs(ys) < 1.0):
        return -1
    width = int(lens[k, L_WIDTH])
    height = int(lens[k, L_HEIGHT])
    col = min(int(0.5 * (xs + 1.0) * width), width - 1)
    row = min(int(0.5 * (1.0 - ys) * height), height - 1)
    return int(lens[k, L_OFFSET]) + (row * width + col) * int(lens[k, L_BANDS])


@njit(**JIT)
def connect_to_lenses(lens, box, cam_band, state, x, d_in, g, isotropic, mu_t, b, fluoresced, image, hbuf,
                      nbuf, weight=1.0):
    """Add the next-event contributions of a vertex at ``x`` to every camera's image (in place).

    ``d_in`` is the direction before a scattering (ignored when ``isotropic``: an emission), ``g`` the HG
    anisotropy, ``mu_t`` the medium's attenuation (cm^-1) and ``b`` the output bin at the photon's wavelength.
    ``hbuf``/``nbuf`` are scratch arrays of 3 floats. ``weight``: the photon's weight (1 in light tracing; the
    path estimator's light side carries expected emissions per launched photon).
    """
    nc = lens.shape[0]
    walls = box[B_WALLS] != 0.0
    n_med = box[B_N_MEDIUM]
    n_wall = box[B_N_WALL]
    for k in range(nc):
        da, db = sample_disk(next_uniform(state), next_uniform(state), math.sqrt(lens[k, L_LENS_R2]))
        l0 = lens[k, L_POS] + da * lens[k, L_RIGHT] + db * lens[k, L_UP]
        l1 = lens[k, L_POS + 1] + da * lens[k, L_RIGHT + 1] + db * lens[k, L_UP + 1]
        l2 = lens[k, L_POS + 2] + da * lens[k, L_RIGHT + 2] + db * lens[k, L_UP + 2]
        lens_area = math.pi * lens[k, L_LENS_R2]
        for face in range(6):
            a = face >> 1
            sgn = 1.0 if (face & 1) else -1.0
            p_out = box[B_OUTER_HI + a] if (face & 1) else box[B_OUTER_LO + a]
            p_in = box[B_INNER_HI + a] if (face & 1) else box[B_INNER_LO + a]
            la = l0 if a == 0 else (l1 if a == 1 else l2)
            h_air = sgn * (la - p_out)
            if h_air <= 0.0:
                continue  # the lens point is not beyond this face's outer plane
            h_med = sgn * (p_in - x[a])
            if h_med < 0.0:
                h_med = 0.0
            n_air = box[B_N_OUT + face]
            m = 0
            hbuf[m] = h_med
            nbuf[m] = n_med
            m += 1
            if walls:
                hbuf[m] = sgn * (p_out - p_in)
                nbuf[m] = n_wall
                m += 1
            hbuf[m] = h_air
            nbuf[m] = n_air
            m += 1
            rho, e0, e1, e2 = transverse(x[0], x[1], x[2], l0, l1, l2, a)  # transverse offset from x to the lens point
            kk, s_sum, ds = solve_invariant(rho, hbuf, nbuf, m)
            sin_m = kk / n_med
            cos_m = math.sqrt(max(0.0, 1.0 - sin_m * sin_m))
            if cos_m <= 0.0:
                continue
            # inner hit: must lie on the inner face
            tan_m = sin_m / cos_m
            y0 = x[0] + h_med * tan_m * e0
            y1 = x[1] + h_med * tan_m * e1
            y2 = x[2] + h_med * tan_m * e2
            ok = True
            for c in range(3):
                if c == a:
                    continue
                yc = y0 if c == 0 else (y1 if c == 1 else y2)
                if yc < box[B_INNER_LO + c] or yc > box[B_INNER_HI + c]:
                    ok = False
            if not ok:
                continue
            t_fresnel = 1.0
            if walls:
                sin_g = kk / n_wall
                cos_g = math.sqrt(max(0.0, 1.0 - sin_g * sin_g))
                hg_ = sgn * (p_out - p_in)
                tan_g = sin_g / cos_g
                y0 += hg_ * tan_g * e0
                y1 += hg_ * tan_g * e1
                y2 += hg_ * tan_g * e2
                for c in range(3):
                    if c == a:
                        continue
                    yc = y0 if c == 0 else (y1 if c == 1 else y2)
                    if yc < box[B_OUTER_LO + c] or yc > box[B_OUTER_HI + c]:
                        ok = False
                if not ok:
                    continue
                r1, _ = fresnel_reflectance(n_med, n_wall, cos_m)
                r2, _ = fresnel_reflectance(n_wall, n_air, cos_g)
                t_fresnel = (1.0 - r1) * (1.0 - r2)
            else:
                r1, _ = fresnel_reflectance(n_med, n_air, cos_m)
                t_fresnel = 1.0 - r1
            if t_fresnel <= 0.0:
                continue
            if a == 0:
                y0 = p_out
            elif a == 1:
                y1 = p_out
            else:
                y2 = p_out
            sin_a = kk / n_air
            cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
            # direction in the ambient medium, towards the lens
            w0 = sin_a * e0
            w1 = sin_a * e1
            w2 = sin_a * e2
            if a == 0:
                w0 = sgn * cos_a
            elif a == 1:
                w1 = sgn * cos_a
            else:
                w2 = sgn * cos_a
            cos_lens = w0 * lens[k, L_AXIS] + w1 * lens[k, L_AXIS + 1] + w2 * lens[k, L_AXIS + 2]
            if cos_lens >= 0.0 or cos_a <= 0.0:
                continue  # reaches the lens from behind
            cell = project_to_pixel(lens, k, y0 - lens[k, L_POS], y1 - lens[k, L_POS + 1], y2 - lens[k, L_POS + 2])
            if cell < 0:
                continue
            if isotropic:
                phase = INV_4PI
            else:
                # direction at x
                o0 = sin_m * e0
                o1 = sin_m * e1
                o2 = sin_m * e2
                if a == 0:
                    o0 = sgn * cos_m
                elif a == 1:
                    o1 = sgn * cos_m
                else:
                    o2 = sgn * cos_m
                cos_s = o0 * d_in[0] + o1 * d_in[1] + o2 * d_in[2]
                phase = hg_pdf_cos(g, cos_s) / (2.0 * math.pi)
            jac = (-cos_lens / cos_a) / (n_med * n_med * cos_m * s_sum * ds)
            atten = math.exp(-mu_t * h_med / cos_m) if mu_t > 0.0 else 1.0
            c_val = phase * t_fresnel * atten * jac * lens_area
            image[2 * (cell + cam_band[k, b]) + (1 if fluoresced else 0)] += c_val * weight


@njit(**JIT)
def count_escape(lens, cam_band, p, d, b, fluoresced, image, weight=1.0):
    """The forward camera's count (``weight``: 1 in light tracing) of a photon escaping at ``p`` along ``d`` (paths
    NEE does not make)."""
    for k in range(lens.shape[0]):
        den = d[0] * lens[k, L_AXIS] + d[1] * lens[k, L_AXIS + 1] + d[2] * lens[k, L_AXIS + 2]
        if den >= 0.0:
            continue
        q0 = p[0] - lens[k, L_POS]
        q1 = p[1] - lens[k, L_POS + 1]
        q2 = p[2] - lens[k, L_POS + 2]
        depth = q0 * lens[k, L_AXIS] + q1 * lens[k, L_AXIS + 1] + q2 * lens[k, L_AXIS + 2]
        if depth <= 0.0:
            continue
        t = -depth / den
        h0 = q0 + t * d[0]
        h1 = q1 + t * d[1]
        h2 = q2 + t * d[2]
        if h0 * h0 + h1 * h1 + h2 * h2 > lens[k, L_LENS_R2]:
            continue
        cell = project_to_pixel(lens, k, q0, q1, q2)
        if cell < 0:
            continue
        image[2 * (cell + cam_band[k, b]) + (1 if fluoresced else 0)] += weight


@njit(**JIT)
def _trace_photons(ki, lens, box, state, n_photons, fates, energy, energy_sq, energy_xy, launched, det_count, det_fluor,
                   fl_abs, fl_emit, fl_sq, work, image):
    """The forward walk of :func:`simulator.kernels.transport._trace_photons` without the solvent's events, with
    next-event estimation to the cameras at every scattering and emission (adding to ``image``, by code
    ``2 * cell + fluoresced``); ``lens``/``box``: :func:`lens_geometry`."""
    nf = ki.quantum_yield.shape[0]
    nd = ki.det_face.shape[0]
    p = np.empty(3)
    d = np.empty(3)
    hbuf = np.empty(3)
    nbuf = np.empty(3)
    photon_abs = np.zeros(nf, dtype=np.int64)
    photon_emit = np.zeros(nf, dtype=np.int64)
    entry = ki.entry_face
    entry_axis = entry >> 1
    for _ in range(n_photons):
        if ki.source_line >= 0:
            w = ki.source_line
        else:
            w = sample_cdf(ki.source_cdf, next_uniform(state))
        e0 = ki.inv_wavelength[w]
        for a in range(3):
            p[a] = ki.src_pos[a]
            d[a] = ki.src_dir[a]
        if ki.src_radius > 0.0:
            da, db = sample_disk(next_uniform(state), next_uniform(state), ki.src_radius)
            for a in range(3):
                p[a] += da * ki.src_u[a] + db * ki.src_v[a]
            t = (ki.src_pos[entry_axis] - p[entry_axis]) / d[entry_axis]
            for a in range(3):
                p[a] += t * d[a]
            p[entry_axis] = ki.src_pos[entry_axis]
        entered = False
        scattered = False
        n_fl = 0
        last_emitter = 0
        n_int = 0
        streak = 0
        stokes = 0.0
        fate = -1
        face = entry
        mu_t = ki.mu_t[w]
        p_scatter = ki.interact_cdf[w, 0]
        g = ki.g[w]
        # NEE bookkeeping: whether the path since its last non-specular vertex is one NEE makes
        vertex = False
        reflected = False
        wall_face = -1
        n_next = ki.n_wall if ki.has_walls else ki.n_medium
        crossed = interface(d, entry_axis, ki.n_out[entry], n_next, state)
        work[W_INTERFACES] += 1
        region = REGION_WALL if ki.has_walls else REGION_MEDIUM
        if not crossed:
            fate = R_SPECULAR
        elif region == REGION_MEDIUM:
            entered = True
        while fate < 0:
            if region == REGION_MEDIUM:
                t_b, axis = exit_distance(p, d, ki.inner_lo, ki.inner_hi)
                s = free_flight(mu_t, state)
                if s < t_b:
                    n_int, over = hop(p, d, s, n_int, ki.max_interactions)
                    streak = 0
                    if over:
                        fate = TRUNCATED
                        break
                    u = next_uniform(state)
                    if u < p_scatter:
                        connect_to_lenses(lens, box, ki.cam_band, state, p, d, g, False, mu_t, ki.out_bin[w],
                                          n_fl > 0, image, hbuf, nbuf)
                        vertex = True
                        reflected = False
                        scatter_hg(d, g, u / p_scatter, state)
                        scattered = True
                        work[W_SCATTERINGS] += 1
                        continue
                    i = absorber(ki.interact_cdf, w, u, nf)
                    if i < 0:
                        fate = ABSORBED
                        break
                    photon_abs[i] += 1
                    if n_fl < ki.max_fluorescence_events and next_uniform(state) < ki.quantum_yield[i]:
                        photon_emit[i] += 1
                        n_fl += 1
                        last_emitter = i
                        e_old = ki.inv_wavelength[w]
                        w = sample_cdf(ki.emission_cdf[i], next_uniform(state))
                        stokes += e_old - ki.inv_wavelength[w]
                        mu_t = ki.mu_t[w]
                        p_scatter = ki.interact_cdf[w, 0]
                        g = ki.g[w]
                        connect_to_lenses(lens, box, ki.cam_band, state, p, d, g, True, mu_t, ki.out_bin[w], True,
                                          image, hbuf, nbuf)
                        vertex = True
                        reflected = False
                        d[0], d[1], d[2] = sample_isotropic(next_uniform(state), next_uniform(state))
                        continue
                    fate = ABSORBED
                    break
                if axis < 0 or t_b == math.inf:
                    fate = TRUNCATED
                    break
                face = move_to_exit_plane(p, d, t_b, axis, ki.inner_lo, ki.inner_hi)
                n2 = ki.n_wall if ki.has_walls else ki.n_out[face]
                crossed = interface(d, axis, ki.n_medium, n2, state)
                work[W_INTERFACES] += 1
                if not crossed:
                    reflected = True
                if crossed and not ki.has_walls:
                    break
                streak += 1
                if streak > ki.max_interface_streak:
                    fate = TRUNCATED
                    break
                if crossed:
                    region = REGION_WALL
                    wall_face = face
            else:
                t_out, a_out = exit_distance(p, d, ki.outer_lo, ki.outer_hi)
                t_in, a_in = entry_distance(p, d, ki.inner_lo, ki.inner_hi)
                if t_in < t_out:
                    for a in range(3):
                        p[a] += t_in * d[a]
                    p[a_in] = ki.inner_lo[a_in] if d[a_in] > 0.0 else ki.inner_hi[a_in]
                    crossed = interface(d, a_in, ki.n_wall, ki.n_medium, state)
                    work[W_INTERFACES] += 1
                    if crossed:
                        region = REGION_MEDIUM
                        entered = True
                    else:
                        reflected = True
                else:
                    if a_out < 0 or t_out == math.inf:
                        fate = TRUNCATED
                        break
                    face = move_to_exit_plane(p, d, t_out, a_out, ki.outer_lo, ki.outer_hi)
                    crossed = interface(d, a_out, ki.n_wall, ki.n_out[face], state)
                    work[W_INTERFACES] += 1
                    if crossed:
                        break
                    reflected = True
                streak += 1
                if streak > ki.max_interface_streak:
                    fate = TRUNCATED
                    break
        fluoresced = n_fl > 0
        x = ki.inv_wavelength[w]
        if fate < 0 or fate == R_SPECULAR:
            if fate < 0:
                fate = escape_fate(face, entry, ki.opposite_face, entered, scattered, fluoresced)
            if fluoresced:
                fates[N_FATES] += 1
                energy[E_FLUORESCENCE_ESCAPED] += x
                energy_sq[E_FLUORESCENCE_ESCAPED] += x * x
                energy_xy[E_FLUORESCENCE_ESCAPED] += x * e0
            b = ki.out_bin[w]
            for k in range(nd):
                if detector_sees(p, d, face, k, ki.det_face, ki.det_centre, ki.det_r2, ki.det_cos_min,
                                 ki.det_axis) and (
                        ki.det_view[k] == 0 or in_view(p, d, face, k, ki.det_view_centre, ki.det_view_half,
                                                       ki.det_view_optics)):
                    det_count[k, b] += 1
                    if fluoresced:
                        det_fluor[k, last_emitter, b] += 1
            # paths NEE made already: a vertex, no reflection since it, out through the face it entered the wall by
            covered = vertex and not reflected and (not ki.has_walls or wall_face == face)
            if not covered:
                count_escape(lens, ki.cam_band, p, d, b, fluoresced, image)
        fates[fate] += 1
        energy[fate] += x
        energy_sq[fate] += x * x
        energy_xy[fate] += x * e0
        energy[E_STOKES] += stokes
        energy_sq[E_STOKES] += stokes * stokes
        energy_xy[E_STOKES] += stokes * e0
        launched[0] += e0
        launched[1] += e0 * e0
        work[W_INTERACTIONS] += n_int
        for i in range(nf):
            if photon_abs[i] > 0:
                fl_abs[i] += photon_abs[i]
                fl_sq[0, i] += photon_abs[i] * photon_abs[i]
                fl_emit[i] += photon_emit[i]
                fl_sq[1, i] += photon_emit[i] * photon_emit[i]
                photon_abs[i] = 0
                photon_emit[i] = 0


@njit(**JIT_PARALLEL)
def run_chunks(ki, states, n_photons):
    """Trace chunks of photons with NEE to the cameras; the forward kernel's per-chunk outputs
    (:func:`simulator.kernels.transport.run_chunks`: its camera event rows empty, no Raman rows) and, last, the
    per-chunk images ``image`` (n_chunks, 2 x camera cells) float64, by code ``2 * cell + fluoresced``, in
    expected photons per chunk."""
    n = states.shape[0]
    nd = ki.det_face.shape[0]
    nb = ki.source_cdf.shape[0]
    nf = ki.quantum_yield.shape[0]
    nc = ki.cam_pos.shape[0]
    cells = 0
    for k in range(nc):
        cells += ki.cam_shape[k, 0] * ki.cam_shape[k, 1] * ki.cam_shape[k, 2]
    fates = np.zeros((n, N_FATES + 2), dtype=np.int64)
    energy = np.zeros((n, N_ENERGY))
    energy_sq = np.zeros((n, N_ENERGY))
    energy_xy = np.zeros((n, N_ENERGY))
    launched = np.zeros((n, 2))
    det_count = np.zeros((n, nd, nb), dtype=np.int64)
    det_fluor = np.zeros((n, nd, max(nf, 1), nb), dtype=np.int64)
    fl_abs = np.zeros((n, nf), dtype=np.int64)
    fl_emit = np.zeros((n, nf), dtype=np.int64)
    fl_sq = np.zeros((n, 2, nf), dtype=np.int64)
    work = np.zeros((n, N_WORK), dtype=np.int64)
    cam_events = np.zeros((n, 0), dtype=np.int64)
    cam_n = np.zeros((n, 1), dtype=np.int64)
    det_raman = np.zeros((n, 0, 0), dtype=np.int64)
    image = np.zeros((n, 2 * cells))
    lens, box = lens_geometry(ki)
    for c in prange(n):
        state = states[c].copy()
        _trace_photons(ki, lens, box, state, n_photons[c], fates[c], energy[c], energy_sq[c], energy_xy[c], launched[c],
                       det_count[c], det_fluor[c], fl_abs[c], fl_emit[c], fl_sq[c], work[c], image[c])
    return (fates, energy, energy_sq, energy_xy, launched, det_count, det_fluor, fl_abs, fl_emit, fl_sq, work,
            cam_events, cam_n, det_raman, image)
