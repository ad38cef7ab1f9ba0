"""Bidirectional estimation for face detectors: the forward analog walk with next-event estimation (NEE) to every
detector's aperture, combined with the walk's own escapes through it by multiple importance sampling (MIS).

The walk is the forward kernel's (:mod:`.transport`, as in :mod:`.light_tracing`; solvent scattering is not
modelled here: the scene refuses it with this estimator). A path that reaches detector D leaves its last
non-specular vertex x (a Henyey-Greenstein scattering, or a fluorescence emission) in some direction, refracts out
through D's face and crosses the outer plane at a point y inside D's aperture and acceptance cone. Two strategies
make such a path:

* **forward** -- the walk samples the direction from the phase function, the free path and the Fresnel choices;
  in area measure on the outer plane its density is

      p_fwd(y) = f(x -> y) = p(omega) T_Fresnel exp(-mu_t s) d omega / d A_y,

  p the phase function per steradian (HG of the incoming direction; 1/4pi for an emission), T_Fresnel the product
  of the unpolarized Fresnel transmittances of the interfaces crossed, s the path length in the medium (glass does
  not attenuate in this model) and d omega / d A_y the Jacobian of the refracted connection (the refracted map of
  :mod:`.light_tracing`, with the lens plane replaced by the outer plane: no ambient layer). The forward estimate
  of the path is f / p_fwd = 1.
* **NEE** -- at x a point y is drawn uniformly on a rectangle R(x) of the outer plane (:func:`nee_region`: the
  aperture's bounding rectangle cut to the face and to the spot x can reach inside the acceptance cone), after a
  Russian roulette on the connection's least attenuation (below, survival q(x)); its density is p_nee(y) =
  q(x) / |R(x)| and its estimate f(x -> y) / p_nee (0 for a point outside the aperture or the cone).

Each strategy's estimate is multiplied by the power-heuristic weight (Veach 1997, ch. 9; beta = 1 is the balance
heuristic) w_s = p_s^beta / (p_fwd^beta + p_nee^beta), both densities on the same measure (area on the outer
plane), so the weights of the two ways of making a path sum to 1 and the sum is unbiased. A forward escape
evaluates p_nee and f for its own last vertex (the same :func:`detector_connection`, re-solved through the escape
point), exactly as NEE would have.

**Paths NEE cannot make** keep forward weight 1 (the rule of :mod:`.light_tracing`): no non-specular vertex
(the collimated beam transmitted or reflected straight out), a Fresnel or total internal reflection after the last
vertex, or leaving the glass through another face than the one it was entered by after the last vertex (the
wall's edges); and every path to a detector whose NEE is off (``G_ON`` 0 in ``geo``: a slab's infinite face, or the
estimator's policy for large étendues).

**Roulette on the connection.** A vertex at a distance h from the detector's inner plane has a connection of at
least h, so its contribution carries exp(-mu_t s) <= exp(-mu_t h). Where that bound is below ``tau`` the
connection is made with probability q = exp(-mu_t h) / tau (its pdf q / |R| in the MIS weight: still exact);
beyond the optical depth :data:`DEEP` with the constant q = exp(-DEEP) / tau, drawn by geometric skipping, so that
in a turbid medium a vertex deep inside the sample costs a comparison instead of a Newton solve. The roulette is
written out in the walk: a call per vertex cost as much as a step of the walk (docs/performance.md).

References
----------
Veach, "Robust Monte Carlo methods for light transport simulation", PhD thesis, Stanford (1997), ch. 9
(multiple importance sampling: the balance and power heuristics) and ch. 10 (particle tracing with NEE).
Walter, Zhao, Holzschuch & Bala, ACM TOG 28(3):92 (2009) (the refracted connection by Newton iteration).
"""

import math
import types

import numpy as np
from numba import njit, prange

from .boxes import entry_distance, exit_distance, interface, move_to_exit_plane, sample_azimuth
from .codes import (
    ABSORBED,
    E_FLUORESCENCE_ESCAPED,
    E_STOKES,
    ESCAPED_OTHER,
    N_ENERGY,
    N_FATES,
    N_WORK,
    R_DIFFUSE,
    R_SPECULAR,
    REGION_MEDIUM,
    REGION_WALL,
    T_DIFFUSE,
    T_UNSCATTERED,
    TRUNCATED,
    W_INTERACTIONS,
    W_INTERFACES,
    W_SCATTERINGS,
)
from .flags import JIT, JIT_PARALLEL
from .light_tracing import (
    B_INNER_HI,
    B_INNER_LO,
    B_N_MEDIUM,
    B_N_OUT,
    B_N_WALL,
    B_OUTER_HI,
    B_OUTER_LO,
    B_WALLS,
    L_AXIS,
    L_LENS_R2,
    L_POS,
    L_RIGHT,
    L_UP,
    N_BOX,
    N_LENS,
    lens_geometry,
    project_to_pixel,
    solve_invariant,
    transverse,
)
from .rng import next_uniform
from .sampling import (
    fresnel_reflectance,
    hg_pdf_cos,
    rotate_direction_cs,
    sample_cdf,
    sample_disk,
    sample_hg_cos,
    sample_isotropic,
)

INV_4PI = 1.0 / (4.0 * math.pi)

_CAMERAS = True
"""Compile the cameras' code (NEE to the lenses, the MIS-weighted lens hits). False only in the variant
:data:`run_chunks_faces` for scenes without cameras, where numba's dead-branch pruning removes that code before
typing (a compile-time constant, as ``_FEATURES`` in :mod:`.transport`): their first compilation stays that of
the face detectors' kernel."""

# the MIS tally's columns (per detector): the weighted sums of each strategy
MIS_NEE = 0
MIS_FORWARD = 1
MIS_FORWARD_ONLY = 2
N_MIS = 3
# the NEE work counters
NW_CONNECTIONS = 0
NW_NONZERO = 1
N_NEE_WORK = 2


# the columns of ``geo`` (one row per face detector; simulator/estimators/bidirectional.py:nee_geometry): every
# number a connection reads, so that the per-vertex functions take one small array instead of the kernel inputs
# (a call passing the ~70 arrays of KernelInputs cost about 1 us: as much as the walk itself per photon)
G_ON = 0  # 1 where the detector gets NEE
G_AXIS = 1  # the face's axis
G_SGN = 2  # +1 for a high face, -1 for a low one
G_P_IN = 3  # the inner plane's coordinate along the axis, cm
G_P_OUT = 4  # the outer plane's
G_H_WALL = 5  # wall thickness, cm (0 without walls)
G_N_AIR = 6  # ambient index beyond the face
G_COS_MIN = 7  # cosine of the acceptance half-angle
G_R2 = 8  # squared aperture radius (inf: the whole face)
G_CENTRE = 9  # 3 columns: the aperture centre
G_INNER_LO = 12  # 3 columns: the inner box
G_INNER_HI = 15
G_NEE_LO = 18  # 3 columns: the aperture's bounding rectangle cut to the face's outer rectangle
G_NEE_HI = 21
G_REACH_M = 24  # the cone's reach: rho(k_c) = h c_m + c_w (inf: unbounded)
G_REACH_W = 25
G_N_MEDIUM = 26
G_N_WALL = 27
G_WALLS = 28  # 1 with walls
N_GEO = 29


@njit(**JIT)
def mis_weight(p_self, p_other, beta):
    """The power heuristic ``p_self^beta / (p_self^beta + p_other^beta)`` (Veach 1997, eq. 9.13), 0 where
    ``p_self`` is 0, without overflow for very unequal densities."""
    if p_self <= 0.0:
        return 0.0
    r = p_other / p_self
    if beta == 1.0:
        return 1.0 / (1.0 + r)
    return 1.0 / (1.0 + r ** beta)


DEEP = 8.0
"""Optical depth mu_t h beyond which a vertex is "deep" for a detector: its connection survives the roulette with
the constant probability exp(-DEEP) / tau, drawn by geometric skipping (one counter per detector), so a deep
vertex costs a comparison (no exp, no random number)."""


@njit(**JIT)
def roulette_survival(mu_t, h, tau):
    """Survival probability of the connection roulette for a vertex ``h`` cm from the inner plane:
    ``min(1, exp(-mu_t h) / tau)``, and ``exp(-DEEP) / tau`` beyond the optical depth :data:`DEEP` (1 with
    ``tau`` 0). Any positive survival keeps the estimator exact (the estimate is divided by it)."""
    if mu_t <= 0.0 or tau <= 0.0:
        return 1.0
    depth = mu_t * h
    if depth >= DEEP:
        return math.exp(-DEEP) / tau
    e = math.exp(-depth)
    return e / tau if e < tau else 1.0


@njit(**JIT)
def geometric_skip(q, u):
    """Trials up to and including the next success of Bernoulli(``q``) trials (>= 1), from a uniform ``u``."""
    if q >= 1.0:
        return 1
    return int(math.floor(math.log(u) / math.log1p(-q))) + 1


@njit(**JIT)
def height(geo, k, x):
    """Distance (cm) of ``x`` in the medium from detector ``k``'s inner plane."""
    return max(0.0, geo[k, G_SGN] * (geo[k, G_P_IN] - x[int(geo[k, G_AXIS])]))


@njit(**JIT)
def detector_connection(geo, k, x, d_in, g, isotropic, mu_t, y, hbuf, nbuf):
    """The forward density ``f(x -> y)`` (area measure on the outer plane, cm^-2) of leaving vertex ``x`` on the
    single refracted path to ``y`` on detector ``k``'s outer plane, through its face, inside its acceptance cone.

    ``f = p(omega) T_Fresnel exp(-mu_t s) d omega / d A_y`` (module docstring); 0 where no such path exists: the
    inner crossing outside the inner face, total internal reflection, outside the acceptance cone. ``y`` must lie
    on the face's outer rectangle (the caller's sampling, or the escape point). ``hbuf``/``nbuf``: 3 floats.
    """
    a = int(geo[k, G_AXIS])
    sgn = geo[k, G_SGN]
    n_med = geo[k, G_N_MEDIUM]
    n_wall = geo[k, G_N_WALL]
    walls = geo[k, G_WALLS] != 0.0
    h_med = height(geo, k, x)
    m = 0
    hbuf[m] = h_med
    nbuf[m] = n_med
    m += 1
    if walls:
        hbuf[m] = geo[k, G_H_WALL]
        nbuf[m] = n_wall
        m += 1
    rho, e0, e1, e2 = transverse(x[0], x[1], x[2], y[0], y[1], y[2], a)
    kk, s_sum, ds = solve_invariant(rho, hbuf, nbuf, m)
    n_air = geo[k, G_N_AIR]
    if kk >= n_air:
        return 0.0  # totally reflected at the exit
    sin_a = kk / n_air
    cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
    if cos_a < geo[k, G_COS_MIN] or cos_a <= 0.0:
        return 0.0  # outside the acceptance cone
    sin_m = kk / n_med
    cos_m = math.sqrt(max(0.0, 1.0 - sin_m * sin_m))
    if cos_m <= 0.0:
        return 0.0
    tan_m = sin_m / cos_m
    q0 = x[0] + h_med * tan_m * e0
    q1 = x[1] + h_med * tan_m * e1
    q2 = x[2] + h_med * tan_m * e2
    for c in range(3):
        if c == a:
            continue
        qc = q0 if c == 0 else (q1 if c == 1 else q2)
        if qc < geo[k, G_INNER_LO + c] or qc > geo[k, G_INNER_HI + c]:
            return 0.0  # crosses the inner plane outside the inner face
    if walls:
        sin_g = kk / n_wall
        cos_g = math.sqrt(max(0.0, 1.0 - sin_g * sin_g))
        r1, _ = fresnel_reflectance(n_med, n_wall, cos_m)
        r2, _ = fresnel_reflectance(n_wall, n_air, cos_g)
        t_fresnel = (1.0 - r1) * (1.0 - r2)
    else:
        r1, _ = fresnel_reflectance(n_med, n_air, cos_m)
        t_fresnel = 1.0 - r1
    if t_fresnel <= 0.0:
        return 0.0
    if isotropic:
        phase = INV_4PI
    else:
        o0 = sin_m * e0
        o1 = sin_m * e1
        o2 = sin_m * e2
        if a == 0:
            o0 = sgn * cos_m
        elif a == 1:
            o1 = sgn * cos_m
        else:
            o2 = sgn * cos_m
        phase = hg_pdf_cos(g, o0 * d_in[0] + o1 * d_in[1] + o2 * d_in[2]) / (2.0 * math.pi)
    jac = 1.0 / (n_med * n_med * cos_m * s_sum * ds)
    atten = math.exp(-mu_t * h_med / cos_m) if mu_t > 0.0 else 1.0
    return phase * t_fresnel * atten * jac


@njit(**JIT)
def nee_region(geo, k, x, box):
    """The rectangle on detector ``k``'s outer plane in which NEE from ``x`` samples its point, written to ``box``
    (lo and hi along the face's first transverse axis, then its second); returns its area (cm^2, 0 if empty).

    It is the aperture's bounding rectangle cut to the face (``G_NEE_LO``/``G_NEE_HI``) and cut again to the
    square around x's foot point that bounds the points x can reach inside the acceptance cone: with k_c = n_out
    sin(theta_c) the largest Snell invariant the cone accepts, the refracted reach rho(k_c) = h c_m + c_w is
    linear in x's height h above the inner plane (inf where grazing light gets arbitrarily far). Far vertices
    sample the aperture, near ones the small spot they can reach."""
    a = int(geo[k, G_AXIS])
    c1 = (a + 1) % 3
    c2 = (a + 2) % 3
    reach = height(geo, k, x) * geo[k, G_REACH_M] + geo[k, G_REACH_W]
    box[0] = max(geo[k, G_NEE_LO + c1], x[c1] - reach)
    box[1] = min(geo[k, G_NEE_HI + c1], x[c1] + reach)
    box[2] = max(geo[k, G_NEE_LO + c2], x[c2] - reach)
    box[3] = min(geo[k, G_NEE_HI + c2], x[c2] + reach)
    if not (box[1] > box[0] and box[3] > box[2]):
        return 0.0
    return (box[1] - box[0]) * (box[3] - box[2])


@njit(**JIT)
def in_aperture(geo, k, y):
    """Whether ``y`` on detector ``k``'s outer plane lies inside its aperture (the whole face: always)."""
    r2_max = geo[k, G_R2]
    if r2_max == math.inf:
        return True
    a = int(geo[k, G_AXIS])
    r2 = 0.0
    for c in range(3):
        if c != a:
            r2 += (y[c] - geo[k, G_CENTRE + c]) ** 2
    return r2 <= r2_max


@njit(**JIT)
def add_detected(k, b, value, fluoresced, emitter, buf, tot, by_em, mark, touched, nt):
    """Add ``value`` to the photon's buffer of detector ``k``, bin ``b`` (``buf[0]`` all light, ``buf[1]`` the
    fluorescence, also by emitter); returns the updated count of touched bins."""
    buf[0, k, b] += value
    tot[k, 0] += value
    if fluoresced:
        buf[1, k, b] += value
        tot[k, 1] += value
        by_em[k, emitter, b] += value
    if not mark[b]:
        mark[b] = True
        touched[nt] = b
        nt += 1
    return nt


@njit(**JIT)
def connect_one(geo, k, q, state, x, d_in, g, isotropic, mu_t, b, fluoresced, emitter, beta, y, box, hbuf, nbuf,
                buf, tot, by_em, mark, touched, nt, mis, nee_work):
    """NEE from the vertex at ``x`` to detector ``k``, whose connection survived the roulette with probability
    ``q``: one point uniform on its :func:`nee_region`, the MIS-weighted estimate added to the photon's buffers;
    returns the updated count of touched bins."""
    # nee_value's arithmetic, written out: calling it (a tuple return) cost the walk with NEE 1.1-2.8% per photon
    # (bench/bidirectional_cost.py, session 8)
    area = nee_region(geo, k, x, box)
    if area <= 0.0:
        return nt
    a = int(geo[k, G_AXIS])
    c1 = (a + 1) % 3
    c2 = (a + 2) % 3
    y[a] = geo[k, G_P_OUT]
    y[c1] = box[0] + next_uniform(state) * (box[1] - box[0])
    y[c2] = box[2] + next_uniform(state) * (box[3] - box[2])
    if not in_aperture(geo, k, y):
        return nt
    nee_work[NW_CONNECTIONS] += 1
    f = detector_connection(geo, k, x, d_in, g, isotropic, mu_t, y, hbuf, nbuf)
    if f <= 0.0:
        return nt
    nee_work[NW_NONZERO] += 1
    p_nee = q / area
    value = mis_weight(p_nee, f, beta) * f / p_nee
    mis[k, MIS_NEE] += value
    return add_detected(k, b, value, fluoresced, emitter, buf, tot, by_em, mark, touched, nt)


@njit(**JIT)
def nee_value(geo, k, q, state, x, d_in, g, isotropic, mu_t, beta, y, box, hbuf, nbuf, nee_work):
    """One NEE connection from the vertex at ``x`` to detector ``k`` (survived the roulette with probability
    ``q``): a point uniform on its :func:`nee_region`; returns ``(w_nee f / p_nee, made)``, ``made`` False where
    the point misses the aperture or no refracted path reaches it inside the cone (then the value is 0). The part
    of :func:`connect_one` that does not touch the walk's buffers, shared with the path estimator's light side
    (:mod:`.path_fluorescence`)."""
    area = nee_region(geo, k, x, box)
    if area <= 0.0:
        return 0.0, False
    a = int(geo[k, G_AXIS])
    c1 = (a + 1) % 3
    c2 = (a + 2) % 3
    y[a] = geo[k, G_P_OUT]
    y[c1] = box[0] + next_uniform(state) * (box[1] - box[0])
    y[c2] = box[2] + next_uniform(state) * (box[3] - box[2])
    if not in_aperture(geo, k, y):
        return 0.0, False
    nee_work[NW_CONNECTIONS] += 1
    f = detector_connection(geo, k, x, d_in, g, isotropic, mu_t, y, hbuf, nbuf)
    if f <= 0.0:
        return 0.0, False
    nee_work[NW_NONZERO] += 1
    p_nee = q / area
    return mis_weight(p_nee, f, beta) * f / p_nee, True


@njit(**JIT)
def escape_weight(geo, k, covered, xv, dv, g, isotropic, mu_t, p, tau, beta, box, hbuf, nbuf):
    """The MIS weight of a walk's escape at ``p`` (on detector ``k``'s outer plane, inside its aperture and cone)
    whose last non-specular vertex is ``xv`` (direction into it ``dv``): the power heuristic of the forward density
    ``f(xv -> p)`` against NEE's ``q / |R(xv)|`` where NEE makes the same path (``covered``: no reflection since
    the vertex, out of the glass through the face it entered it by; :func:`detector_connection` non-zero), 1 where
    it cannot. The arithmetic of the escapes in :func:`_trace_photons` (written out there for speed); returns
    ``(weight, nee_could)``."""
    f = 0.0
    if covered:
        f = detector_connection(geo, k, xv, dv, g, isotropic, mu_t, p, hbuf, nbuf)
    if f > 0.0:
        q = roulette_survival(mu_t, height(geo, k, xv), tau)
        area = nee_region(geo, k, xv, box)
        return (mis_weight(f, q / area, beta) if area > 0.0 else 1.0), True
    return 1.0, False


# ---------------------------------------------------------------------------------------------- cameras
# The same MIS for the cameras' thin lenses (issue 20): the forward walk's own lens hits and the light-traced NEE
# of :mod:`.light_tracing` (a point uniform on the lens disk, connected through each face by the refracted path),
# both densities per unit lens area. NEE's density is 1 / A_lens; the forward walk's, for the path from its last
# non-specular vertex x out through a face to the lens point l, is f(x -> l) = p(omega) T_Fresnel exp(-mu_t s)
# d omega / d A_lens (light tracing's connection value c = f A_lens). The pixel of both is the projection of the
# exit point through the lens centre (the forward camera's rule), so the two strategies make the same paths and
# the power-heuristic weights of a path sum to 1. Paths NEE cannot make (no vertex, a reflection after the last
# vertex, out of the glass through another face than the one it entered it by) keep forward weight 1.


@njit(**JIT)
def lens_connection(lens, box, k, face, x, d_in, g, isotropic, mu_t, l0, l1, l2, hbuf, nbuf):
    """The forward density ``f(x -> l)`` (per unit lens area, cm^-2) of the refracted path from vertex ``x`` out
    through ``face`` to the point ``l`` of camera ``k``'s lens, and the image cell it lands in (camera offset
    included, band 0): ``(f, cell)``, ``(0, -1)`` where no such path exists or it lands outside the frame.

    The arithmetic of :func:`simulator.kernels.light_tracing.connect_to_lenses` for one face and one lens point
    (there ``c = f A_lens``): ``lens``/``box`` from :func:`simulator.kernels.light_tracing.lens_geometry`;
    ``d_in`` the direction into a scattering (ignored when ``isotropic``: an emission); ``hbuf``/``nbuf`` 3 floats.
    """
    walls = box[B_WALLS] != 0.0
    n_med = box[B_N_MEDIUM]
    n_wall = box[B_N_WALL]
    a = face >> 1
    sgn = 1.0 if (face & 1) else -1.0
    p_out = box[B_OUTER_HI + a] if (face & 1) else box[B_OUTER_LO + a]
    p_in = box[B_INNER_HI + a] if (face & 1) else box[B_INNER_LO + a]
    la = l0 if a == 0 else (l1 if a == 1 else l2)
    h_air = sgn * (la - p_out)
    if h_air <= 0.0:
        return 0.0, -1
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
    rho, e0, e1, e2 = transverse(x[0], x[1], x[2], l0, l1, l2, a)
    kk, s_sum, ds = solve_invariant(rho, hbuf, nbuf, m)
    sin_m = kk / n_med
    cos_m = math.sqrt(max(0.0, 1.0 - sin_m * sin_m))
    if cos_m <= 0.0:
        return 0.0, -1
    tan_m = sin_m / cos_m
    y0 = x[0] + h_med * tan_m * e0
    y1 = x[1] + h_med * tan_m * e1
    y2 = x[2] + h_med * tan_m * e2
    for c in range(3):
        if c == a:
            continue
        yc = y0 if c == 0 else (y1 if c == 1 else y2)
        if yc < box[B_INNER_LO + c] or yc > box[B_INNER_HI + c]:
            return 0.0, -1  # crosses the inner plane outside the inner face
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
                return 0.0, -1  # leaves the glass through another face
        r1, _ = fresnel_reflectance(n_med, n_wall, cos_m)
        r2, _ = fresnel_reflectance(n_wall, n_air, cos_g)
        t_fresnel = (1.0 - r1) * (1.0 - r2)
    else:
        r1, _ = fresnel_reflectance(n_med, n_air, cos_m)
        t_fresnel = 1.0 - r1
    if t_fresnel <= 0.0:
        return 0.0, -1
    if a == 0:
        y0 = p_out
    elif a == 1:
        y1 = p_out
    else:
        y2 = p_out
    sin_a = kk / n_air
    cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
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
        return 0.0, -1  # reaches the lens from behind
    cell = project_to_pixel(lens, k, y0 - lens[k, L_POS], y1 - lens[k, L_POS + 1], y2 - lens[k, L_POS + 2])
    if cell < 0:
        return 0.0, -1
    if isotropic:
        phase = INV_4PI
    else:
        o0 = sin_m * e0
        o1 = sin_m * e1
        o2 = sin_m * e2
        if a == 0:
            o0 = sgn * cos_m
        elif a == 1:
            o1 = sgn * cos_m
        else:
            o2 = sgn * cos_m
        phase = hg_pdf_cos(g, o0 * d_in[0] + o1 * d_in[1] + o2 * d_in[2]) / (2.0 * math.pi)
    jac = (-cos_lens / cos_a) / (n_med * n_med * cos_m * s_sum * ds)
    atten = math.exp(-mu_t * h_med / cos_m) if mu_t > 0.0 else 1.0
    return phase * t_fresnel * atten * jac, cell


@njit(**JIT)
def lens_hit(lens, k, p, d, hit):
    """Where a photon escaping at ``p`` along ``d`` crosses camera ``k``'s lens: the point in ``hit`` (cm) and the
    cell of its pixel (the projection of ``p``; camera offset included, band 0), -1 if it misses the lens or the
    frame (the test of :func:`simulator.kernels.light_tracing.count_escape`)."""
    den = d[0] * lens[k, L_AXIS] + d[1] * lens[k, L_AXIS + 1] + d[2] * lens[k, L_AXIS + 2]
    if den >= 0.0:
        return -1
    q0 = p[0] - lens[k, L_POS]
    q1 = p[1] - lens[k, L_POS + 1]
    q2 = p[2] - lens[k, L_POS + 2]
    depth = q0 * lens[k, L_AXIS] + q1 * lens[k, L_AXIS + 1] + q2 * lens[k, L_AXIS + 2]
    if depth <= 0.0:
        return -1
    t = -depth / den
    h0 = q0 + t * d[0]
    h1 = q1 + t * d[1]
    h2 = q2 + t * d[2]
    if h0 * h0 + h1 * h1 + h2 * h2 > lens[k, L_LENS_R2]:
        return -1
    hit[0] = lens[k, L_POS] + h0
    hit[1] = lens[k, L_POS + 1] + h1
    hit[2] = lens[k, L_POS + 2] + h2
    return project_to_pixel(lens, k, q0, q1, q2)


@njit(**JIT)
def connect_cameras(lens, box, cam_band, state, x, d_in, g, isotropic, mu_t, b, fluoresced, beta, image, cam_mis,
                    hbuf, nbuf):
    """NEE from the vertex at ``x`` to every camera: one point uniform on each lens (the uniforms of
    :func:`simulator.kernels.light_tracing.connect_to_lenses`), connected through every face; each non-zero
    connection adds ``w_nee f A_lens`` to ``image`` (code ``2 * cell + fluoresced``) and to ``cam_mis[k, MIS_NEE]``,
    ``w_nee`` the power heuristic of the densities 1 / A_lens and f."""
    fl = 1 if fluoresced else 0
    for k in range(lens.shape[0]):
        r2 = lens[k, L_LENS_R2]
        da, db = sample_disk(next_uniform(state), next_uniform(state), math.sqrt(r2))
        l0 = lens[k, L_POS] + da * lens[k, L_RIGHT] + db * lens[k, L_UP]
        l1 = lens[k, L_POS + 1] + da * lens[k, L_RIGHT + 1] + db * lens[k, L_UP + 1]
        l2 = lens[k, L_POS + 2] + da * lens[k, L_RIGHT + 2] + db * lens[k, L_UP + 2]
        area = math.pi * r2
        p_nee = 1.0 / area
        for face in range(6):
            a = face >> 1
            la = l0 if a == 0 else (l1 if a == 1 else l2)
            if (face & 1 and la <= box[B_OUTER_HI + a]) or (not face & 1 and la >= box[B_OUTER_LO + a]):
                continue  # the lens point is not beyond this face's outer plane (lens_connection's first test)
            f, cell = lens_connection(lens, box, k, face, x, d_in, g, isotropic, mu_t, l0, l1, l2, hbuf, nbuf)
            if f <= 0.0:
                continue
            value = mis_weight(p_nee, f, beta) * f * area
            image[2 * (cell + cam_band[k, b]) + fl] += value
            cam_mis[k, MIS_NEE] += value


@njit(**JIT)
def escape_to_cameras(lens, box, cam_band, p, d, face, covered, xv, dv, g, isotropic, mu_t, b, fluoresced, beta,
                      image, cam_mis, hit, hbuf, nbuf):
    """A photon escaping at ``p`` along ``d`` through ``face``: its forward count in the pixel of every lens it
    crosses, MIS-weighted ``f^beta / (f^beta + (1 / A_lens)^beta)`` where NEE from its last vertex ``xv`` makes the
    same path (``covered`` and a non-zero :func:`lens_connection` at the lens point), 1 where it cannot."""
    fl = 1 if fluoresced else 0
    for k in range(lens.shape[0]):
        cell = lens_hit(lens, k, p, d, hit)
        if cell < 0:
            continue
        f = 0.0
        if covered:
            f, _ = lens_connection(lens, box, k, face, xv, dv, g, isotropic, mu_t, hit[0], hit[1], hit[2], hbuf,
                                   nbuf)
        if f > 0.0:
            wt = mis_weight(f, 1.0 / (math.pi * lens[k, L_LENS_R2]), beta)
            cam_mis[k, MIS_FORWARD] += wt
        else:
            wt = 1.0
            cam_mis[k, MIS_FORWARD_ONLY] += 1.0
        image[2 * (cell + cam_band[k, b]) + fl] += wt


@njit(**JIT)
def _trace_photons(ki, state, n_photons, geo, beta, tau, fates, energy, energy_sq,
                   energy_xy, launched, det_count, det_fluor, fl_abs, fl_emit, fl_sq, work, det_w, det_w2, fl_w,
                   fl_w2, tot_sq, by_em, mis, nee_work, lens, box, image, cam_mis):
    """The walk of :func:`simulator.kernels.light_tracing._trace_photons` (the forward kernel's, without the
    solvent's events) with NEE to the detectors and the cameras at every scattering and emission and MIS-weighted
    escapes (``lens``/``box``: :func:`simulator.kernels.light_tracing.lens_geometry`; ``image`` by code
    ``2 * cell + fluoresced``)."""
    nc = lens.shape[0]
    hit = np.empty(3)
    nf = ki.quantum_yield.shape[0]
    nd = ki.det_face.shape[0]
    nb = ki.source_cdf.shape[0]
    p = np.empty(3)
    d = np.empty(3)
    y = np.empty(3)
    rect = np.empty(4)
    hbuf = np.empty(3)
    nbuf = np.empty(3)
    skip = np.ones(nd, dtype=np.int64)
    xv = np.zeros(3)  # the last non-specular vertex, the direction into it, whether it was an emission
    dv = np.zeros(3)
    iso_v = False
    buf = np.zeros((2, nd, nb))
    tot = np.zeros((nd, 2))
    mark = np.zeros(nb, dtype=np.bool_)
    touched = np.zeros(nb, dtype=np.int64)
    photon_abs = np.zeros(nf, dtype=np.int64)
    photon_emit = np.zeros(nf, dtype=np.int64)
    entry = ki.entry_face
    entry_axis = entry >> 1
    # the detectors with NEE, their face's axis, side and inner plane; the deep vertices' survival
    nee_k = np.zeros(nd, dtype=np.int64)
    nee_axis = np.zeros(nd, dtype=np.int64)
    nee_sgn = np.zeros(nd)
    nee_pin = np.zeros(nd)
    n_nee = 0
    deep_on = tau > 0.0
    q_deep = math.exp(-DEEP) / tau if deep_on else 1.0
    for k in range(nd):
        if geo[k, G_ON] != 0.0:
            nee_k[n_nee] = k
            nee_axis[n_nee] = int(geo[k, G_AXIS])
            nee_sgn[n_nee] = geo[k, G_SGN]
            nee_pin[n_nee] = geo[k, G_P_IN]
            n_nee += 1
            if deep_on:
                skip[k] = geometric_skip(q_deep, next_uniform(state))
    any_nee = n_nee > 0
    # the last vertex is kept (and NEE made from it) when some detector or camera gets NEE
    track = any_nee or nc > 0
    for _ in range(n_photons):
        nt = 0
        if ki.source_line >= 0:
            w = ki.source_line
        else:
            w = sample_cdf(ki.source_cdf, next_uniform(state))
        e0 = ki.inv_wavelength[w]
        # the launch and the entry interface: the forward kernel's inline code (the same random numbers in the
        # same order as steps.launch_source_photon). Written out, not called: with steps.py's helpers (inlined
        # by numba, with their array arguments as variables of their own) the walk was 1.3x the forward kernel's
        # per photon where photons end within a few steps (docs/performance.md, "The walk's cost per photon found")
        for a in range(3):
            p[a] = ki.src_pos[a]
            d[a] = ki.src_dir[a]
        if ki.src_radius > 0.0:
            da, db = sample_disk(next_uniform(state), next_uniform(state), ki.src_radius)
            for a in range(3):
                p[a] += da * ki.src_u[a] + db * ki.src_v[a]
            # slide the point along the beam onto the entry face's outer plane
            t = (ki.src_pos[entry_axis] - p[entry_axis]) / d[entry_axis]
            for a in range(3):
                p[a] += t * d[a]
            p[entry_axis] = ki.src_pos[entry_axis]
        n_next = ki.n_wall if ki.has_walls else ki.n_medium
        crossed = interface(d, entry_axis, ki.n_out[entry], n_next, state)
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
        work[W_INTERFACES] += 1
        region = REGION_WALL if ki.has_walls else REGION_MEDIUM
        if not crossed:
            fate = R_SPECULAR
        elif region == REGION_MEDIUM:
            entered = True
        pending = False
        while True:
            # the walk, left at each vertex from which NEE is made (pending) and resumed after it: the NEE code
            # outside the walk's own loop, which it slowed by up to 0.2 of forward's time per photon even with
            # NEE off (docs/performance.md, "The walk's cost per photon found")
            while fate < 0:
                if region == REGION_MEDIUM:
                    t_b, axis = exit_distance(p, d, ki.inner_lo, ki.inner_hi)
                    if mu_t > 0.0:
                        s = -math.log(next_uniform(state)) / mu_t
                    else:
                        s = math.inf
                    if s < t_b:
                        for a in range(3):
                            p[a] += s * d[a]
                        n_int += 1
                        streak = 0
                        if n_int > ki.max_interactions:
                            fate = TRUNCATED
                            break
                        u = next_uniform(state)
                        if u < p_scatter:
                            pending = track
                            vertex = True
                            reflected = False
                            if track:
                                iso_v = False
                                for a in range(3):
                                    xv[a] = p[a]
                                    dv[a] = d[a]
                            cos_t = sample_hg_cos(g, u / p_scatter)
                            cos_p, sin_p = sample_azimuth(state)
                            d[0], d[1], d[2] = rotate_direction_cs(d[0], d[1], d[2], cos_t, cos_p, sin_p)
                            scattered = True
                            work[W_SCATTERINGS] += 1
                            if pending:
                                break
                            continue
                        k = 1
                        while k < nf + 1 and u >= ki.interact_cdf[w, k]:
                            k += 1
                        if k == 1:
                            fate = ABSORBED
                            break
                        i = k - 2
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
                            pending = track
                            vertex = True
                            reflected = False
                            if track:
                                iso_v = True
                                for a in range(3):
                                    xv[a] = p[a]
                            d[0], d[1], d[2] = sample_isotropic(next_uniform(state), next_uniform(state))
                            if pending:
                                break
                            continue
                        fate = ABSORBED
                        break
                    if axis < 0 or t_b == math.inf:
                        fate = TRUNCATED
                        break
                    # the medium's boundary (steps.leave_medium, written out as above)
                    face = move_to_exit_plane(p, d, t_b, axis, ki.inner_lo, ki.inner_hi)
                    n2 = ki.n_wall if ki.has_walls else ki.n_out[face]
                    crossed = interface(d, axis, ki.n_medium, n2, state)
                    work[W_INTERFACES] += 1
                    if not crossed:
                        reflected = True
                    elif not ki.has_walls:
                        break  # escaped through `face`
                    streak += 1
                    if streak > ki.max_interface_streak:
                        fate = TRUNCATED
                        break
                    if crossed:
                        region = REGION_WALL
                        wall_face = face
                else:
                    # in the glass (steps.glass_step, written out as above)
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
                            break  # escaped through `face`
                        reflected = True
                    streak += 1
                    if streak > ki.max_interface_streak:
                        fate = TRUNCATED
                        break
            if not pending:
                break
            # NEE from the vertex just made (xv; the direction into it dv), after the connection roulette
            # (roulette_survival; deep vertices by the geometric counters): written out, as a call per vertex
            # cost as much as a step of the walk
            pending = False
            for j in range(n_nee):
                k = nee_k[j]
                h = nee_sgn[j] * (nee_pin[j] - xv[nee_axis[j]])
                if h < 0.0:
                    h = 0.0
                if deep_on and mu_t * h >= DEEP:
                    skip[k] -= 1
                    if skip[k] > 0:
                        continue
                    q = q_deep
                    skip[k] = geometric_skip(q, next_uniform(state))
                else:
                    q = roulette_survival(mu_t, h, tau)
                    if q < 1.0 and next_uniform(state) >= q:
                        continue
                nt = connect_one(geo, k, q, state, xv, dv, g, iso_v, mu_t, ki.out_bin[w], n_fl > 0,
                                 last_emitter, beta, y, rect, hbuf, nbuf, buf, tot, by_em, mark, touched, nt, mis,
                                 nee_work)
            if _CAMERAS and nc > 0:
                connect_cameras(lens, box, ki.cam_band, state, xv, dv, g, iso_v, mu_t, ki.out_bin[w], n_fl > 0,
                                beta, image, cam_mis, hbuf, nbuf)
        fluoresced = n_fl > 0
        x = ki.inv_wavelength[w]
        if fate < 0 or fate == R_SPECULAR:
            if fate < 0:
                if face == entry:
                    fate = R_DIFFUSE if entered else R_SPECULAR
                elif face == ki.opposite_face and entered:
                    fate = T_DIFFUSE if (scattered or fluoresced) else T_UNSCATTERED
                else:
                    fate = ESCAPED_OTHER
            if fluoresced:
                fates[N_FATES] += 1
                energy[E_FLUORESCENCE_ESCAPED] += x
                energy_sq[E_FLUORESCENCE_ESCAPED] += x * x
                energy_xy[E_FLUORESCENCE_ESCAPED] += x * e0
            b = ki.out_bin[w]
            # a path NEE makes: a vertex, no reflection since it, out through the face it entered the wall by
            covered = vertex and not reflected and (not ki.has_walls or wall_face == face)
            ax = face >> 1
            for k in range(nd):
                # detectors.detector_sees written out (the same arithmetic), as the steps above
                if ki.det_face[k] != face:
                    continue
                r2 = 0.0
                for a in range(3):
                    if a != ax:
                        r2 += (p[a] - ki.det_centre[k, a]) ** 2
                if r2 > ki.det_r2[k]:
                    continue
                if ki.det_axis[k, ax] == 0.0:
                    seen = abs(d[ax]) >= ki.det_cos_min[k]
                else:
                    seen = d[0] * ki.det_axis[k, 0] + d[1] * ki.det_axis[k, 1] + d[2] * ki.det_axis[k, 2] >= \
                        ki.det_cos_min[k]
                if seen:
                    det_count[k, b] += 1
                    if fluoresced:
                        det_fluor[k, last_emitter, b] += 1
                    if geo[k, G_ON] == 0.0:
                        # weight 1 on every path: the estimate is the analog count (the estimator adds it; a
                        # photon escapes once, so its per-photon value is 0 or 1 and its square the same)
                        continue
                    wt = 1.0
                    f = 0.0
                    if covered:
                        f = detector_connection(geo, k, xv, dv, g, iso_v, mu_t, p, hbuf, nbuf)
                    if f > 0.0:
                        q = roulette_survival(mu_t, height(geo, k, xv), tau)
                        area = nee_region(geo, k, xv, rect)
                        wt = mis_weight(f, q / area, beta) if area > 0.0 else 1.0
                        mis[k, MIS_FORWARD] += wt
                    else:
                        mis[k, MIS_FORWARD_ONLY] += 1.0
                    nt = add_detected(k, b, wt, fluoresced, last_emitter, buf, tot, by_em, mark, touched, nt)
            if _CAMERAS and nc > 0:
                escape_to_cameras(lens, box, ki.cam_band, p, d, face, covered, xv, dv, g, iso_v, mu_t, b, fluoresced,
                                  beta, image, cam_mis, hit, hbuf, nbuf)
        # the photon's own totals: their squares give the per-photon variances (detectors with NEE only: the
        # others' are their analog counts, which the estimator adds)
        for j in range(nt):
            bb = touched[j]
            mark[bb] = False
            for jj in range(n_nee):
                k = nee_k[jj]
                v = buf[0, k, bb]
                det_w[k, bb] += v
                det_w2[k, bb] += v * v
                v = buf[1, k, bb]
                fl_w[k, bb] += v
                fl_w2[k, bb] += v * v
                buf[0, k, bb] = 0.0
                buf[1, k, bb] = 0.0
        for jj in range(n_nee):
            k = nee_k[jj]
            tot_sq[k, 0] += tot[k, 0] * tot[k, 0]
            tot_sq[k, 1] += tot[k, 1] * tot[k, 1]
            tot[k, 0] = 0.0
            tot[k, 1] = 0.0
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
def run_chunks(ki, states, n_photons, geo, beta, tau):
    """Trace chunks of photons with NEE to the face detectors and MIS.

    ``geo`` (nd, N_GEO): the detectors' connection geometry (the ``G_*`` columns; NEE where ``G_ON`` is 1);
    ``beta``: the power heuristic's exponent; ``tau``: the connection roulette's threshold.

    Returns the forward kernel's per-chunk outputs (:func:`simulator.kernels.transport.run_chunks`: its camera
    event rows empty, no Raman rows; ``det_count``/``det_fluor`` the walk's analog counts) and, per chunk: the
    MIS-weighted detected light ``det_w`` (nd, nb) and its per-photon squares ``det_w2``; the same for the
    fluorescence ``fl_w``, ``fl_w2``; the squares of each photon's band totals ``tot_sq`` (nd, 2: all,
    fluorescence); the fluorescence by last emitter ``by_em`` (nd, nf, nb); the weighted sums by strategy ``mis``
    (nd, 3: NEE, forward, forward only; all of these 0 for a detector without NEE, whose estimate is its analog
    count: the estimator adds it); the NEE work ``nee_work`` (2: connections solved, non-zero); the
    cameras' images ``image`` (2 x camera cells, by code ``2 * cell + fluoresced``, in expected photons per chunk:
    :func:`simulator.kernels.light_tracing.run_chunks`'s) and their weighted sums by strategy ``cam_mis`` (nc, 3).
    """
    n = states.shape[0]
    nd = ki.det_face.shape[0]
    nb = ki.source_cdf.shape[0]
    nf = ki.quantum_yield.shape[0]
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
    det_w = np.zeros((n, nd, nb))
    det_w2 = np.zeros((n, nd, nb))
    fl_w = np.zeros((n, nd, nb))
    fl_w2 = np.zeros((n, nd, nb))
    tot_sq = np.zeros((n, nd, 2))
    by_em = np.zeros((n, nd, max(nf, 1), nb))
    mis = np.zeros((n, nd, N_MIS))
    nee_work = np.zeros((n, N_NEE_WORK), dtype=np.int64)
    nc = ki.cam_pos.shape[0]
    cells = 0
    for k in range(nc):
        cells += ki.cam_shape[k, 0] * ki.cam_shape[k, 1] * ki.cam_shape[k, 2]
    image = np.zeros((n, 2 * cells))
    cam_mis = np.zeros((n, nc, N_MIS))
    if _CAMERAS:
        lens, box = lens_geometry(ki)
    else:
        lens = np.zeros((0, N_LENS))
        box = np.zeros(N_BOX)
    for c in prange(n):
        state = states[c].copy()
        _trace_photons(ki, state, n_photons[c], geo, beta, tau, fates[c], energy[c],
                       energy_sq[c], energy_xy[c], launched[c], det_count[c], det_fluor[c], fl_abs[c], fl_emit[c],
                       fl_sq[c], work[c], det_w[c], det_w2[c], fl_w[c], fl_w2[c], tot_sq[c], by_em[c], mis[c],
                       nee_work[c], lens, box, image[c], cam_mis[c])
    return (fates, energy, energy_sq, energy_xy, launched, det_count, det_fluor, fl_abs, fl_emit, fl_sq, work,
            cam_events, cam_n, det_raman, image, det_w, det_w2, fl_w, fl_w2, tot_sq, by_em, mis, nee_work, cam_mis)


def _variant(dispatcher, namespace: dict, suffix: str, options: dict):
    """The same Python function compiled with the module's globals replaced by ``namespace`` (its own dispatcher
    and cache index, named ``<name><suffix>``; the rule of :func:`simulator.kernels.transport._plain_variant`)."""
    f = dispatcher.py_func
    g = types.FunctionType(f.__code__, namespace, f.__name__ + suffix, f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + suffix
    g.__doc__ = f.__doc__
    return njit(**options)(g)


_faces_namespace = {**globals(), "_CAMERAS": False}
_trace_photons_faces = _variant(_trace_photons, _faces_namespace, "_faces", JIT)
run_chunks_faces = _variant(run_chunks, _faces_namespace, "_faces", JIT_PARALLEL)
""":func:`run_chunks` for a scene without cameras: the same source compiled with ``_CAMERAS`` False (same
arguments, same outputs, the same tallies bit for bit: the removed branches were not taken)."""
_faces_namespace.update(_trace_photons=_trace_photons_faces)
