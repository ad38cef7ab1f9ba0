"""Non-scattering media: Beer-Lambert attenuation and incoherent multiple reflection between plane interfaces.

With no scattering (mu_s = 0) every photon travels on straight lines and is reflected or refracted only at
plane interfaces, so each ledger fraction has a closed form:

* internal transmittance of the medium along a path of length L: ``t = exp(-mu_a L)`` (Beer-Lambert);
* Fresnel power reflectance of unpolarized light at a smooth interface, the mean of the s and p reflectances
  (Born & Wolf, Principles of Optics, 7th ed., section 1.5.2, eqs. 21a-b in the sine/tangent form used in
  :func:`fresnel_sp`), at normal incidence ``r = ((n1 - n2) / (n1 + n2))^2``;
* an absorbing plate with the same interface reflectance ``r`` on both faces, incoherent (intensities add,
  phases are lost; valid for plates much thicker than the coherence length):
  ``T = (1 - r)^2 t / (1 - r^2 t^2)`` and ``R = r + r (1 - r)^2 t^2 / (1 - r^2 t^2)``, the sum of the
  geometric series of internal round trips (Born & Wolf section 7.6.1 for the coherent problem, whose
  incoherent limit this is; e.g. Heavens, Optical Properties of Thin Solid Films, 1955, ch. 4, or any text on
  incoherent slab transmission); more layers are composed by :func:`stack` (the same series, layer by layer).

In the ledger, ``R_specular`` is light that never entered the medium (the first interface's reflection, or
the front glass wall's multiple reflections), ``R_diffuse`` light that entered and came back out through the
entry face, ``T_unscattered`` light leaving through the opposite face without scattering; ``T_diffuse`` must
be 0. On the analog kernel (``shortcuts: false``: the tests below but the last) ledger fractions are
multinomial, with binomial standard error ``sqrt(p (1 - p) / (N - 1))`` (:mod:`simulator.result`); the tests use
the sigma of the EXACT fraction (the null hypothesis), so a category with no counts is still tested. The planner
runs these clear scenes on the weighted elastic kernel (exact Beer-Lambert weights; only the Fresnel choices are
random): the last test checks it against the same closed forms with its own reported errors. Tolerance: 4 sigma.
Seeds are fixed.
"""

import math

import pytest

from simulator import simulate

LEDGER_SUM_KEYS = ("R_specular", "R_diffuse", "T_unscattered", "T_diffuse", "escaped_other", "absorbed",
                   "truncated", "roulette")


# ---------------------------------------------------------------------------------------------- references


def fresnel_sp(n1, n2, theta_i):
    """(R_s, R_p) power reflectances for light from index n1 onto n2 at incidence angle theta_i (radians).

    Born & Wolf section 1.5.2: R_s = sin^2(ti - tt) / sin^2(ti + tt), R_p = tan^2(ti - tt) / tan^2(ti + tt),
    with Snell's law n1 sin ti = n2 sin tt; at normal incidence both are ((n1 - n2) / (n1 + n2))^2.
    Written independently of the kernel's cosine form."""
    if theta_i == 0.0:
        r = ((n1 - n2) / (n1 + n2)) ** 2
        return r, r
    theta_t = math.asin(n1 * math.sin(theta_i) / n2)
    rs = (math.sin(theta_i - theta_t) / math.sin(theta_i + theta_t)) ** 2
    rp = (math.tan(theta_i - theta_t) / math.tan(theta_i + theta_t)) ** 2
    return rs, rp


def plate(r, t):
    """(R, T) of an incoherent absorbing plate: interface reflectance r on both faces, internal transmittance t."""
    den = 1.0 - r * r * t * t
    return r + r * (1.0 - r) ** 2 * t * t / den, (1.0 - r) ** 2 * t / den


def interface(r):
    """A non-absorbing interface as a layer (R_front, T_front, R_back, T_back); r is the same from both sides."""
    return (r, 1.0 - r, r, 1.0 - r)


def bulk(t):
    """A clear absorbing layer of internal transmittance t, no reflection."""
    return (0.0, t, 0.0, t)


def stack(*layers):
    """Compose incoherent layers, front first: the geometric series of round trips between each pair.

    For layers 1 then 2: T = T1 T2 / (1 - R1' R2), R = R1 + T1 T1' R2 / (1 - R1' R2), and for light from the
    back T' = T2' T1' / (1 - R1' R2), R' = R2' + T2' T2 R1' / (1 - R1' R2) (primes: incidence from the back).
    Equivalent to multiplying 2x2 incoherent intensity transfer matrices."""
    rf, tf, rb, tb = layers[0]
    for r2, t2, r2b, t2b in layers[1:]:
        den = 1.0 - rb * r2
        rf, tf, rb, tb = rf + tf * tb * r2 / den, tf * t2 / den, r2b + t2b * t2 * rb / den, t2b * tb / den
    return rf, tf, rb, tb


def test_reference_formulas_agree():
    """The explicit plate formula and the layer composition agree (a check of the test's own references)."""
    r, t = 0.04, 0.3
    R, T = plate(r, t)
    rf, tf, _, _ = stack(interface(r), bulk(t), interface(r))
    assert abs(R - rf) < 1e-15 and abs(T - tf) < 1e-15
    # energy is conserved with t = 1
    rf, tf, _, _ = stack(interface(0.04), interface(0.1), bulk(1.0), interface(0.2))
    assert abs(rf + tf - 1.0) < 1e-15
    # Fresnel: the s and p forms reduce to the normal-incidence value, Brewster's angle zeroes R_p
    rs, rp = fresnel_sp(1.0, 1.5, 1e-7)
    assert abs(rs - 0.04) < 1e-12 and abs(rp - 0.04) < 1e-12
    assert fresnel_sp(1.0, 1.5, math.atan(1.5))[1] < 1e-30


# ---------------------------------------------------------------------------------------------- helpers


def _slab(mu_a, d_cm, n_medium, photons, seed, direction=None, shortcuts=False):
    source = {"kind": "pencil", "wavelength_nm": 500}
    if direction is not None:
        source["direction"] = list(direction)
    return simulate({
        "geometry": {"kind": "slab", "thickness_cm": d_cm, "n_medium": n_medium, "n_above": 1.0, "n_below": 1.0},
        "medium": {"absorption_per_cm": mu_a, "scattering_per_cm": 0.0},
        "source": source,
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
        "photons": photons,
        "seed": seed,
        "shortcuts": shortcuts,
    })


def _cuvette(mu_a, inner_cm, wall_cm, n_wall, n_medium, photons, seed, shortcuts=False):
    return simulate({
        "geometry": {"kind": "cuvette", "inner_size_cm": list(inner_cm), "wall_thickness_cm": wall_cm,
                     "n_wall": n_wall, "n_medium": n_medium, "n_outside": 1.0},
        "medium": {"absorption_per_cm": mu_a, "scattering_per_cm": 0.0},
        "source": {"kind": "pencil", "wavelength_nm": 500},
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
        "photons": photons,
        "seed": seed,
        "shortcuts": shortcuts,
    })


def _sigma(p, n):
    return math.sqrt(max(p * (1.0 - p), 0.0) / (n - 1))


def _check(res, key, ref, extra=0.0):
    """|ledger[key] - ref| < 4 sigma(ref) + extra; ``key`` may be a tuple of keys to add."""
    keys = (key,) if isinstance(key, str) else key
    got = sum(res.ledger[k] for k in keys)
    n = res.provenance.photons
    sigma = _sigma(ref, n)
    assert abs(got - ref) < 4 * sigma + extra, (
        f"{'+'.join(keys)}: MC {got:.7g} vs exact {ref:.7g} "
        f"(sigma {sigma:.2g}, {(got - ref) / max(sigma, 1e-300):+.2f})"
    )


def _check_conservation(res):
    assert abs(sum(res.ledger[k] for k in LEDGER_SUM_KEYS) - 1.0) < 1e-12
    assert res.ledger["T_diffuse"] == 0.0  # nothing scatters
    assert res.ledger["truncated"] == 0.0
    assert res.ledger["escaped_other"] == 0.0  # on-axis at normal incidence / laterally infinite slab


# ---------------------------------------------------------------------------------------------- (a) matched slab


@pytest.mark.parametrize(
    "tau, photons",
    [
        (2.0, 1_000_000),  # T = exp(-2) = 0.1353
        (1e-6, 10_000_000),  # T = 1 - 1e-6: ~10 absorptions expected
        (10.0, 10_000_000),  # T = exp(-10) = 4.54e-5: ~454 transmitted
    ],
)
def test_matched_absorbing_slab_is_beer_lambert(tau, photons):
    """n_medium = n_above = n_below = 1: no reflection at all, T_unscattered = exp(-mu_a d), R = 0."""
    d = 0.5
    res = _slab(tau / d, d, 1.0, photons, seed=101)
    _check_conservation(res)
    assert res.ledger["R_specular"] == 0.0 and res.ledger["R_diffuse"] == 0.0
    exact = math.exp(-tau)  # -expm1 would matter only below tau ~ 1e-16
    # 1/N: one photon's worth of count resolution (the binomial sigma is ~0 when T is ~1)
    _check(res, "T_unscattered", exact, extra=1.0 / photons)
    _check(res, "absorbed", 1.0 - exact, extra=1.0 / photons)


# ---------------------------------------------------------------------------------------------- (b) mismatched slab


def test_mismatched_absorbing_slab_incoherent_plate():
    """n = 1.5 plate in air, mu_a d = 1: r = 0.04, t = exp(-1)."""
    n, mu_a, d = 1.5, 1.0, 1.0
    rs, rp = fresnel_sp(1.0, n, 0.0)
    r = 0.5 * (rs + rp)  # = ((n - 1) / (n + 1))^2 = 0.04
    t = math.exp(-mu_a * d)
    R, T = plate(r, t)
    res = _slab(mu_a, d, n, 1_000_000, seed=102)
    _check_conservation(res)
    _check(res, "R_specular", r)  # first-surface reflection: never entered
    _check(res, "R_diffuse", R - r)  # entered, came back out through the top
    _check(res, ("R_specular", "R_diffuse"), R)
    _check(res, "T_unscattered", T)
    _check(res, "absorbed", 1.0 - R - T)


# ---------------------------------------------------------------------------------------------- (c) cuvettes


def test_cuvette_without_walls_incoherent_plate():
    """Clear absorbing liquid (n = 1.33) box in air, no glass: the pencil beam at the centre of face -x goes
    along x, so it is the plate of thickness Lx = 1 cm; mu_a = 0.7 cm^-1."""
    n, mu_a, size = 1.33, 0.7, (1.0, 1.0, 1.0)
    r = ((n - 1) / (n + 1)) ** 2
    R, T = plate(r, math.exp(-mu_a * size[0]))
    res = _cuvette(mu_a, size, 0.0, 1.5, n, 1_000_000, seed=103)
    _check_conservation(res)
    _check(res, "R_specular", r)
    _check(res, "R_diffuse", R - r)
    _check(res, "T_unscattered", T)


def test_cuvette_with_glass_walls_incoherent_stack():
    """Liquid n = 1.33 (mu_a = 0.7 cm^-1, Lx = 1 cm) in non-absorbing glass walls n = 1.5, 0.1 cm thick, air
    outside: air/glass, glass/liquid, liquid/glass, glass/air, absorption only in the liquid. R_specular is the
    front wall's own reflection (air/glass/liquid: the light never reached the liquid's bulk)."""
    n_w, n_m, mu_a, size = 1.5, 1.33, 0.7, (1.0, 1.0, 1.0)
    r_ag = ((n_w - 1.0) / (n_w + 1.0)) ** 2
    r_gm = ((n_w - n_m) / (n_w + n_m)) ** 2
    t = math.exp(-mu_a * size[0])
    front = stack(interface(r_ag), interface(r_gm))  # glass itself absorbs nothing: bulk(1) omitted
    R, T, _, _ = stack(interface(r_ag), interface(r_gm), bulk(t), interface(r_gm), interface(r_ag))
    res = _cuvette(mu_a, size, 0.1, n_w, n_m, 1_000_000, seed=104)
    _check_conservation(res)
    _check(res, "R_specular", front[0])
    _check(res, ("R_specular", "R_diffuse"), R)
    _check(res, "R_diffuse", R - front[0])
    _check(res, "T_unscattered", T)
    _check(res, "absorbed", 1.0 - R - T)


# ---------------------------------------------------------------------------------------------- (d) oblique


@pytest.mark.parametrize("theta_deg", [30.0, 60.0])
def test_oblique_incidence_on_absorbing_slab(theta_deg):
    """Pencil beam at theta onto an n = 1.5 slab (d = 0.5 cm, mu_a = 1 cm^-1) through "top" (towards +z).

    Inside, the refraction angle theta_t (Snell) makes the path d / cos(theta_t); the reflectance at the bottom
    and at the top from inside (at theta_t) equals the entry reflectance (Stokes reciprocity: R(1->n, theta_i)
    = R(n->1, theta_t), for s and p separately).

    Polarization. The exact incoherent answer for unpolarized light is the MEAN of the s and p series,
    T = (T_s + T_p) / 2 with T_x = plate(R_x, t). The kernel does not track polarization: at every bounce it
    reflects with the unpolarized mean R = (R_s + R_p) / 2, independently of the photon's history, so its
    expectation is plate((R_s + R_p) / 2, t), which is what is asserted. The two differ because (1 - r)^2 is
    convex: T_avg - T_exact ~ -t (R_s - R_p)^2 / 4 to first order. Here (computed below and asserted as the
    size of this modelling limitation): at 30 degrees T_avg - T_exact = -1.97e-4 (relative -3.6e-4, 0.4 sigma
    at 1e6 photons) and R_avg - R_exact = +1.69e-4; at 60 degrees T_avg - T_exact = -4.79e-3 (relative -1.05%,
    ~10 sigma at 1e6 photons) and R_avg - R_exact = +3.78e-3 (absorptance +1.0e-3). So at 60 degrees the MC is
    measurably off the physical answer for unpolarized light; a polarization-resolved MC would match the
    s/p-mean instead.
    """
    n, mu_a, d = 1.5, 1.0, 0.5
    th = math.radians(theta_deg)
    th_t = math.asin(math.sin(th) / n)
    t = math.exp(-mu_a * d / math.cos(th_t))
    rs, rp = fresnel_sp(1.0, n, th)
    # reciprocity check of the reference: the inside reflectances at theta_t are the same
    rs_in, rp_in = fresnel_sp(n, 1.0, th_t)
    assert abs(rs_in - rs) < 1e-12 and abs(rp_in - rp) < 1e-12
    r_avg = 0.5 * (rs + rp)
    R_avg, T_avg = plate(r_avg, t)  # the MC's expectation (no polarization tracking)
    (R_s, T_s), (R_p, T_p) = plate(rs, t), plate(rp, t)
    R_exact, T_exact = 0.5 * (R_s + R_p), 0.5 * (T_s + T_p)  # physical, unpolarized incoherent light
    gap_t, gap_r = {30.0: (-1.97e-4, 1.69e-4), 60.0: (-4.79e-3, 3.78e-3)}[theta_deg]  # quoted above
    assert abs((T_avg - T_exact) - gap_t) < 0.01 * abs(gap_t)
    assert abs((R_avg - R_exact) - gap_r) < 0.01 * abs(gap_r)

    res = _slab(mu_a, d, n, 1_000_000, seed=105, direction=(math.sin(th), 0.0, math.cos(th)))
    _check_conservation(res)
    _check(res, "R_specular", r_avg)
    _check(res, "R_diffuse", R_avg - r_avg)
    _check(res, ("R_specular", "R_diffuse"), R_avg)
    _check(res, "T_unscattered", T_avg)
    _check(res, "absorbed", 1.0 - R_avg - T_avg)


# ---------------------------------------------------------------------------------------------- (e) weighted kernel


def _check_weighted(res, key, ref):
    """|ledger[key] - ref| < 4 (reported se) + 1e-12 (rounding); a tuple of keys adds their errors (a bound)."""
    keys = (key,) if isinstance(key, str) else key
    got = sum(res.ledger[k] for k in keys)
    se = sum(res.ledger_stderr[k] for k in keys)
    assert abs(got - ref) < 4 * se + 1e-12, f"{'+'.join(keys)}: {got:.9g} vs exact {ref:.9g} (se {se:.2g})"
    return (got - ref) / se if se > 0 else 0.0


def test_weighted_kernel_meets_every_closed_form():
    """The planner's kernel for these clear scenes (weighted elastic) against the same references, with 1e5 packets
    and its own standard errors: the matched slabs are exact (no random choice is left), the others carry only the
    Fresnel choices' noise."""
    n_ph = 100_000
    for tau in (2.0, 1e-6, 10.0):
        res = _slab(tau / 0.5, 0.5, 1.0, n_ph, seed=201, shortcuts=True)
        assert res.plan.kernel == "weighted"
        _check_conservation(res)
        assert res.ledger["T_unscattered"] == pytest.approx(math.exp(-tau), rel=1e-12)
        assert res.ledger["absorbed"] == pytest.approx(-math.expm1(-tau), rel=1e-9)
    R, T = plate(0.04, math.exp(-1.0))
    res = _slab(1.0, 1.0, 1.5, n_ph, seed=202, shortcuts=True)
    _check_conservation(res)
    for key, ref in (("R_specular", 0.04), ("R_diffuse", R - 0.04), ("T_unscattered", T), ("absorbed", 1 - R - T)):
        _check_weighted(res, key, ref)
    r = ((1.33 - 1) / 2.33) ** 2
    R, T = plate(r, math.exp(-0.7))
    res = _cuvette(0.7, (1.0, 1.0, 1.0), 0.0, 1.5, 1.33, n_ph, seed=203, shortcuts=True)
    _check_conservation(res)
    for key, ref in (("R_specular", r), ("R_diffuse", R - r), ("T_unscattered", T)):
        _check_weighted(res, key, ref)
    r_ag, r_gm = (0.5 / 2.5) ** 2, (0.17 / 2.83) ** 2
    front = stack(interface(r_ag), interface(r_gm))
    R, T, _, _ = stack(interface(r_ag), interface(r_gm), bulk(math.exp(-0.7)), interface(r_gm), interface(r_ag))
    res = _cuvette(0.7, (1.0, 1.0, 1.0), 0.1, 1.5, 1.33, n_ph, seed=204, shortcuts=True)
    _check_conservation(res)
    for key, ref in (("R_specular", front[0]), ("R_diffuse", R - front[0]), ("T_unscattered", T),
                     ("absorbed", 1 - R - T)):
        _check_weighted(res, key, ref)
    for theta_deg in (30.0, 60.0):
        th = math.radians(theta_deg)
        th_t = math.asin(math.sin(th) / 1.5)
        rs, rp = fresnel_sp(1.0, 1.5, th)
        r_avg = 0.5 * (rs + rp)
        R_avg, T_avg = plate(r_avg, math.exp(-0.5 / math.cos(th_t)))
        res = _slab(1.0, 0.5, 1.5, n_ph, seed=205, direction=(math.sin(th), 0.0, math.cos(th)), shortcuts=True)
        _check_conservation(res)
        for key, ref in (("R_specular", r_avg), ("R_diffuse", R_avg - r_avg), ("T_unscattered", T_avg)):
            _check_weighted(res, key, ref)
