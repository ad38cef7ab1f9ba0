"""Unit tests of the pure sampling helpers in :mod:`simulator.kernels.sampling`.

Every helper takes its uniform deviates ``u`` explicitly, so instead of drawing random numbers the tests feed
a fixed *midpoint grid* ``u_k = (k + 1/2) / K`` (k = 0..K-1) and compare the outputs with the target pdf / CDF,
in the spirit of pbrt-v4's ``SamplingMatch`` tests (Pharr, Jakob & Humphreys, "Physically Based Rendering",
4th ed., 2023, section A.1 and ``src/pbrt/util/sampling_test.cpp``). No test is random: whatever randomness
is used (directions for ``rotate_direction``, random discrete distributions) comes from a fixed numpy seed.

Tolerances used repeatedly below (each test states which one applies):

* Kolmogorov distance. If ``x_k = F^{-1}(u_k)`` exactly, then ``F(x_k) = u_k`` and the empirical CDF of the
  K grid points is at sup-distance exactly ``1/(2K)`` from F. We allow ``1/K`` plus a round-off allowance.
* Grid means. For a function f of bounded total variation V on (0, 1), ``|mean_k f(u_k) - int_0^1 f| <= V/K``
  (on each cell, f at the midpoint differs from its cell average by at most the variation over the cell).
* Frequencies. An interval of length p contains between ``K p - 1`` and ``K p + 1`` grid midpoints, so an
  empirical frequency is within ``1/K`` of p.
* ``EPS = 2**-52`` is the double-precision machine epsilon; round-off allowances are small multiples of it.

The helpers are numba dispatchers; calling them from Python costs ~0.3 us a call, so the grids below
(~6.5e4 points) keep the file well under a second of run time after compilation.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from simulator.kernels.sampling import (
    HG_ISOTROPIC_G,
    fresnel_reflectance,
    hg_pdf_cos,
    rotate_direction,
    sample_cdf,
    sample_disk,
    sample_hg_cos,
    sample_isotropic,
    sample_step,
)

EPS = np.finfo(np.float64).eps  # 2**-52
K = 1 << 16  # 1-D grid size: 1/K = 1.5e-5
U_GRID = (np.arange(K) + 0.5) / K
K2 = 256  # per-axis size of the 2-D product grids (K2**2 = 65536 points)
U2_GRID = (np.arange(K2) + 0.5) / K2

# Extreme deviates that the generator in simulator.kernels.rng can produce: ((m + 0.5) * 2**-52) for m = 0
# and m = 2**52 - 1.
U_TINY = 2.0**-53
U_BIG = 1.0 - 2.0**-53


def _apply(f, us):
    """Evaluate ``f(u)`` (a call of a numba helper) over ``us`` into a float array."""
    return np.fromiter((f(u) for u in us), dtype=np.float64, count=len(us))


def _ks_distance(samples, cdf_values_sorted):
    """Kolmogorov sup-distance between the ECDF of ``samples`` and a CDF given at the sorted samples.

    ``D = max_i max(i/n - F(x_(i)), F(x_(i)) - (i-1)/n)`` (Kolmogorov 1933; e.g. Press et al., Numerical
    Recipes 3rd ed., section 14.3.3).
    """
    n = len(samples)
    i = np.arange(1, n + 1)
    return max(np.max(i / n - cdf_values_sorted), np.max(cdf_values_sorted - (i - 1) / n))


# ---------------------------------------------------------------------------------------------------------
# sample_step: p(s) = mu_t exp(-mu_t s)   (MCML, Wang, Jacques & Zheng 1995, eq. 3.19; pbrt SampleExponential)
# ---------------------------------------------------------------------------------------------------------

MU_T_VALUES = (0.1, 1.0, 37.5, 1.0e3)


@pytest.mark.parametrize("mu_t", MU_T_VALUES)
def test_step_grid_cdf_matches_exponential(mu_t):
    s = _apply(lambda u: sample_step(u, mu_t), U_GRID)
    assert np.all(np.isfinite(s)) and np.all(s > 0.0)
    s.sort()
    cdf = -np.expm1(-mu_t * s)  # 1 - exp(-mu_t s), accurate for small s
    # Tolerance: the inverse CDF is exact, so D = 1/(2K); 1/K leaves room for log/exp round-off (~1e-16).
    assert _ks_distance(s, cdf) <= 1.0 / K + 1e-12


@pytest.mark.parametrize("mu_t", MU_T_VALUES)
def test_step_grid_mean_is_one_over_mu_t(mu_t):
    mean = _apply(lambda u: sample_step(u, mu_t), U_GRID).mean()
    # Exact value of the midpoint-grid mean of -ln(u_k):
    #   ln K - (ln Gamma(K + 1/2) - ln Gamma(1/2)) / K = 1 - ln 2 / (2K) + O(K^-2)   (Stirling series),
    # so |mu_t * mean - 1| <= 1/K. The lgamma evaluation is good to ~1e-15 after division by K; the sum of
    # K logs accumulates ~K * EPS relative error at most, hence 1e-10 relative.
    exact = math.log(K) - (math.lgamma(K + 0.5) - math.lgamma(0.5)) / K
    assert abs(mu_t * mean - exact) <= 1e-10
    assert abs(mu_t * mean - 1.0) <= 1.0 / K


def test_step_scales_as_one_over_mu_t():
    # -ln(u)/mu is one log and one division: relative agreement within 2 EPS (two roundings).
    for u in (U_TINY, 1e-3, 0.25, 0.5, 0.9, U_BIG):
        base = sample_step(u, 1.0)
        for mu_t in MU_T_VALUES:
            assert sample_step(u, mu_t) == pytest.approx(base / mu_t, rel=2 * EPS)


def test_step_zero_attenuation_is_infinite():
    for u in (U_TINY, 0.3, 0.5, U_BIG):
        assert sample_step(u, 0.0) == math.inf


@pytest.mark.parametrize("mu_t", (1.0e8, 1.0e-8))
def test_step_extreme_attenuation_is_finite_positive(mu_t):
    us = np.concatenate(([U_TINY, U_BIG], U_GRID[:: K // 256]))
    s = _apply(lambda u: sample_step(u, mu_t), us)
    assert np.all(np.isfinite(s))
    assert np.all(s > 0.0)


# ---------------------------------------------------------------------------------------------------------
# Henyey-Greenstein (Henyey & Greenstein, ApJ 93:70, 1941; inverse CDF: MCML eq. 3.28; Jacques, Alter & Prahl,
# Lasers Life Sci. 1:309, 1987)
# ---------------------------------------------------------------------------------------------------------

HG_G_VALUES = (-0.99, -0.9, -0.5, -1e-7, 0.0, 1e-7, 2e-6, 0.3, 0.75, 0.9, 0.99)


def _hg_cdf(g, mu):
    """Closed-form HG CDF on [-1, 1], from integrating hg_pdf_cos:

    F(mu) = (1 - g^2) / (2 g) * [ A^(-1/2) - (1 + g)^(-1) ],  A = 1 + g^2 - 2 g mu = (1 + g)^2 - 2 g (1 + mu).

    The bracket cancels to ~EPS absolute, i.e. ~EPS/g after the prefactor, which is 1e-9 at g = 1e-7.
    Multiplying through by the conjugate, (1 + g) - sqrt(A) = 2 g (1 + mu) / ((1 + g) + sqrt(A)), gives the
    equivalent, cancellation-free form used here (a few EPS relative, and (1 + mu)/2 at g = 0):

    F(mu) = (1 - g) (1 + mu) / ( sqrt(A) ((1 + g) + sqrt(A)) ),  F(-1) = 0, F(1) = 1.
    """
    mu = np.asarray(mu, dtype=np.float64)
    root = np.sqrt(1.0 + g * g - 2.0 * g * mu)
    return (1.0 - g) * (1.0 + mu) / (root * ((1.0 + g) + root))


def _hg_isotropic_allowance(g):
    """Extra tolerance where sample_hg_cos deliberately samples isotropically (|g| < HG_ISOTROPIC_G).

    To first order in g the HG pdf is (1 + 3 g mu)/2 (Legendre expansion, <P_l> = g^l), so its CDF differs
    from the isotropic (1 + mu)/2 by 3 g (mu^2 - 1)/4, i.e. by at most 3|g|/4 <= |g|.
    """
    return abs(g) if abs(g) < HG_ISOTROPIC_G else 0.0


@pytest.fixture(scope="module")
def hg_grid_samples():
    return {g: _apply(lambda u, g=g: sample_hg_cos(g, u), U_GRID) for g in HG_G_VALUES}


@pytest.mark.parametrize("g", HG_G_VALUES)
def test_hg_range_and_monotone_inverse_cdf(g, hg_grid_samples):
    c = hg_grid_samples[g]
    assert np.all(c >= -1.0) and np.all(c <= 1.0)
    # an inverse CDF is non-decreasing in u
    assert np.all(np.diff(c) >= 0.0)
    # and reaches the ends of [-1, 1] at the extreme deviates the generator can emit
    lo, hi = sample_hg_cos(g, U_TINY), sample_hg_cos(g, U_BIG)
    assert -1.0 <= lo <= c[0] and c[-1] <= hi <= 1.0
    # the slope of the inverse CDF is at most 1/min(pdf) = 2 (1+|g|)^3 / (1-g^2) <= 1.6e3 for |g| <= 0.99, so
    # 2**-53 from either end of (0, 1) moves cos(theta) by < 1e-13 from -1 / +1. Round-off: the inverse CDF
    # computes (1 + g^2 - tmp^2)/(2g) with tmp^2 ~ (1 +- g)^2 rounded to ~2 EPS, i.e. ~2 EPS/|g| absolute
    # (1.1e-10 at g = 2e-6; nothing in the isotropic branch).
    tol = 1e-12 + (2.0 * EPS / abs(g) if abs(g) >= HG_ISOTROPIC_G else 0.0)
    assert lo == pytest.approx(-1.0, abs=tol) and hi == pytest.approx(1.0, abs=tol)


@pytest.mark.parametrize("g", HG_G_VALUES)
def test_hg_closed_form_cdf_matches_quadrature_of_pdf(g):
    # Validates _hg_cdf (the reference used below) against scipy quad of the kernel's own hg_pdf_cos.
    # QUADPACK's requested accuracy is 1e-12 (its error estimates are ~1e-14 here); bound 1e-10.
    for mu in (-0.999, -0.7, -0.2, 0.0, 0.3, 0.8, 0.95, 0.999):
        value, _ = quad(lambda c: hg_pdf_cos(g, c), -1.0, mu, epsabs=1e-13, epsrel=1e-12, limit=200)
        assert _hg_cdf(g, mu) == pytest.approx(value, abs=1e-10)
    assert _hg_cdf(g, -1.0) == pytest.approx(0.0, abs=1e-12)
    assert _hg_cdf(g, 1.0) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("g", HG_G_VALUES)
def test_hg_pdf_normalised_with_mean_g(g):
    # QUADPACK accuracy requested 1e-12 (its error estimate is ~1e-14 here); 1e-10 is a safe bound.
    norm, _ = quad(lambda c: hg_pdf_cos(g, c), -1.0, 1.0, epsabs=1e-13, epsrel=1e-12, limit=200)
    mean, _ = quad(lambda c: c * hg_pdf_cos(g, c), -1.0, 1.0, epsabs=1e-13, epsrel=1e-12, limit=200)
    assert norm == pytest.approx(1.0, abs=1e-10)
    assert mean == pytest.approx(g, abs=1e-10)  # <cos theta> = g by definition of the HG anisotropy


@pytest.mark.parametrize("g", HG_G_VALUES)
def test_hg_grid_samples_invert_the_cdf(g, hg_grid_samples):
    c = hg_grid_samples[g]
    # Pointwise: F(F^{-1}(u_k)) = u_k. Round-off: c carries a few EPS absolute error (more, ~EPS/|g|, for
    # tiny g) and F' = pdf <= (1+|g|)/(2(1-|g|)^2) <= 1e4, so |F(c_k) - u_k| < 1e-11 << 1e-9.
    tol = 1e-9 + _hg_isotropic_allowance(g)
    assert np.max(np.abs(_hg_cdf(g, c) - U_GRID)) <= tol
    # Kolmogorov distance of the grid sample (exact value 1/(2K) for an exact inverse CDF), bound 1/K + tol.
    cs = np.sort(c)
    assert _ks_distance(cs, _hg_cdf(g, cs)) <= 1.0 / K + tol


@pytest.mark.parametrize("g", HG_G_VALUES)
def test_hg_grid_moments(g, hg_grid_samples):
    c = hg_grid_samples[g]
    # <P_1> = g and <P_2> = g^2 for HG, i.e. <mu> = g and <mu^2> = (1 + 2 g^2)/3.
    # Bound: mu(u) is monotone from -1 to 1 (variation 2) and mu(u)^2 falls from 1 to 0 then rises to 1
    # (variation 2), so each grid mean is within 2/K of its integral; in the isotropic branch the exact
    # moments are those of g = 0, which differ by |g| and 2 g^2 / 3 respectively.
    iso = abs(g) < HG_ISOTROPIC_G
    assert abs(c.mean() - g) <= 2.0 / K + (abs(g) if iso else 0.0)
    assert abs((c * c).mean() - (1.0 + 2.0 * g * g) / 3.0) <= 2.0 / K + (g * g if iso else 0.0)


def test_hg_zero_g_is_exactly_isotropic():
    for u in (U_TINY, 0.1, 0.5, 0.75, U_BIG):
        assert sample_hg_cos(0.0, u) == 2.0 * u - 1.0


def test_hg_continuous_across_isotropic_threshold():
    # Just above the threshold the HG inverse CDF differs from 2u - 1 by O(g) (<= 3|g|/2 from the first-order
    # expansion of F^{-1}), plus round-off ~EPS/g ~ 1e-10 from the 0/0-like cancellation.
    g = 1.5 * HG_ISOTROPIC_G
    for u in U_GRID[:: K // 64]:
        assert abs(sample_hg_cos(g, u) - (2.0 * u - 1.0)) <= 2.0 * g + 1e-9


# ---------------------------------------------------------------------------------------------------------
# Fresnel reflectance (Born & Wolf, Principles of Optics, 7th ed., section 1.5.2, eqs. (21a)-(21b);
# MCML section 3.6)
# ---------------------------------------------------------------------------------------------------------

FRESNEL_PAIRS = ((1.0, 1.33), (1.33, 1.0), (1.5, 1.0), (1.0, 2.5), (1.0, 1.5), (1.4, 1.33))


def _fresnel_reference(n1, n2, theta_i):
    """Unpolarised reflectance from the angle forms of the Fresnel equations (Born & Wolf eq. 21):

    r_s = -sin(theta_i - theta_t) / sin(theta_i + theta_t),  r_p = tan(theta_i - theta_t) / tan(theta_i + theta_t),
    with Snell's law n1 sin(theta_i) = n2 sin(theta_t); R = (r_s^2 + r_p^2) / 2. Valid for 0 < theta_i below
    the critical angle (0/0 at normal incidence).
    """
    theta_t = np.arcsin(n1 / n2 * np.sin(theta_i))
    rs = -np.sin(theta_i - theta_t) / np.sin(theta_i + theta_t)
    rp = np.tan(theta_i - theta_t) / np.tan(theta_i + theta_t)
    return 0.5 * (rs * rs + rp * rp), np.cos(theta_t)


def _theta_max(n1, n2):
    """Largest incidence angle with a transmitted ray: the critical angle asin(n2/n1) or pi/2."""
    return math.asin(n2 / n1) if n1 > n2 else 0.5 * math.pi


@pytest.mark.parametrize("n1, n2", FRESNEL_PAIRS)
def test_fresnel_normal_incidence(n1, n2):
    expected = ((n1 - n2) / (n1 + n2)) ** 2
    r, cos_t = fresnel_reflectance(n1, n2, 1.0)
    assert r == pytest.approx(expected, rel=4 * EPS)
    assert cos_t == 1.0
    # continuity of the normal-incidence shortcut (cos_i > 1 - 1e-12) with the general formula: R differs
    # from its normal value by O(sin^2 theta_i) = O(2e-12) there.
    r_general, _ = fresnel_reflectance(n1, n2, 1.0 - 2e-12)
    assert r_general == pytest.approx(expected, abs=1e-11)


def test_fresnel_air_glass_is_four_percent():
    r, _ = fresnel_reflectance(1.0, 1.5, 1.0)
    assert r == pytest.approx(0.04, rel=4 * EPS)  # ((1 - 1.5)/(1 + 1.5))^2 = 0.04 exactly in reals


@pytest.mark.parametrize("n1, n2", FRESNEL_PAIRS)
def test_fresnel_matches_born_wolf_angle_forms(n1, n2):
    # Grid of 400 angles in (0, theta_max), kept 1e-3 rad away from 0 (reference is 0/0) and from the critical
    # angle / grazing incidence. Tolerance 1e-10: both formulas lose at most ~EPS / |theta_i - theta_t| or
    # ~EPS / cos^2(theta_t) relative accuracy, < 1e-12 on this grid; and the rounding of cos(theta_i) moves the
    # angle by ~EPS/sin(theta_i) <= 2e-13 rad where |dR/dtheta| < 100 (the sqrt singularity 1e-3 rad away).
    theta = np.linspace(1e-3, _theta_max(n1, n2) - 1e-3, 400)
    ref_r, ref_cos_t = _fresnel_reference(n1, n2, theta)
    for th, rr, rc in zip(theta, ref_r, ref_cos_t, strict=True):
        r, cos_t = fresnel_reflectance(n1, n2, math.cos(th))
        assert 0.0 <= r <= 1.0
        assert r == pytest.approx(rr, abs=1e-10)
        assert cos_t == pytest.approx(rc, abs=1e-10)


@pytest.mark.parametrize("n1, n2", FRESNEL_PAIRS)
def test_fresnel_brewster_angle(n1, n2):
    # At Brewster's angle tan(theta_B) = n2/n1, theta_i + theta_t = pi/2, so r_p = 0 and R = R_s / 2 with
    # r_s = -sin(theta_B - theta_t) = cos(2 theta_B) = (n1^2 - n2^2)/(n1^2 + n2^2) (Born & Wolf section 1.5.3).
    # R is flat in R_p there (double zero) and R_s' = O(1): round-off of cos_i gives < 1e-15; bound 1e-12.
    cos_b = n1 / math.hypot(n1, n2)  # cos(atan(n2/n1))
    r, cos_t = fresnel_reflectance(n1, n2, cos_b)
    rs = (n1 * n1 - n2 * n2) / (n1 * n1 + n2 * n2)
    assert r == pytest.approx(0.5 * rs * rs, abs=1e-12)
    # and the transmitted ray is perpendicular to the reflected one: cos(theta_t) = sin(theta_B)
    assert cos_t == pytest.approx(n2 / math.hypot(n1, n2), abs=1e-12)


@pytest.mark.parametrize("n1, n2", [(n1, n2) for n1, n2 in FRESNEL_PAIRS if n1 > n2])
def test_fresnel_total_internal_reflection(n1, n2):
    theta_c = math.asin(n2 / n1)
    # beyond the critical angle (1e-9 rad margin against the rounding of cos(theta)), up to grazing incidence
    for th in np.linspace(theta_c + 1e-9, 0.5 * math.pi, 200):
        r, cos_t = fresnel_reflectance(n1, n2, max(0.0, math.cos(th)))
        assert r == 1.0
        assert cos_t == 0.0
    # just below it there is transmission, and R -> 1 as theta -> theta_c (R = 1 - O(sqrt(theta_c - theta)))
    r_below, cos_t_below = fresnel_reflectance(n1, n2, math.cos(theta_c - 1e-9))
    assert r_below < 1.0 and cos_t_below > 0.0
    assert r_below > 0.99


@pytest.mark.parametrize("n", (1.0, 1.33, 1.5))
def test_fresnel_matched_indices_reflect_nothing(n):
    for cos_i in np.linspace(0.0, 1.0, 51):
        r, cos_t = fresnel_reflectance(n, n, cos_i)
        assert r == 0.0
        assert cos_t == cos_i


@pytest.mark.parametrize("n1, n2", FRESNEL_PAIRS)
def test_fresnel_reciprocity_and_snell(n1, n2):
    # Stokes reciprocity: R(n1 -> n2, theta_i) = R(n2 -> n1, theta_t) (Born & Wolf section 1.6.4, Stokes'
    # relations r' = -r). Same 1e-10 bound as against the reference.
    theta = np.linspace(0.0, _theta_max(n1, n2) - 1e-3, 300)
    for th in theta:
        cos_i = math.cos(th)
        r, cos_t = fresnel_reflectance(n1, n2, cos_i)
        r_back, cos_back = fresnel_reflectance(n2, n1, cos_t)
        assert r_back == pytest.approx(r, abs=1e-10)
        assert cos_back == pytest.approx(cos_i, abs=1e-10)
        # Snell: n1^2 sin^2(theta_i) = n2^2 sin^2(theta_t), compared in squares to avoid sqrt(1 - cos^2) loss.
        # Each side carries <= ~4 EPS relative error from (1 - cos^2) and the products (Sterbenz makes
        # 1 - cos^2 exact near cos = 1), scaled by n^2: bound 16 EPS * max(n1, n2)^2.
        lhs = n1 * n1 * (1.0 - cos_i * cos_i)
        rhs = n2 * n2 * (1.0 - cos_t * cos_t)
        assert abs(lhs - rhs) <= 16 * EPS * max(n1, n2) ** 2


@pytest.mark.parametrize("n1, n2", [(n1, n2) for n1, n2 in FRESNEL_PAIRS if n1 < n2])
def test_fresnel_grazing_incidence_tends_to_one(n1, n2):
    r0, _ = fresnel_reflectance(n1, n2, 0.0)
    assert r0 == 1.0  # r_s = -1 and r_p = 1 exactly at cos_i = 0
    # Bound: 1 - r_s^2 = 4ab/(a+b)^2 <= 4a/b with a = n1 cos_i, b = n2 cos_t (and likewise for r_p), so
    #   1 - R <= 2 cos_i (n1/n2 + n2/n1) / cos_t <= 2 cos_i (n1/n2 + n2/n1) / cos_t(grazing),
    # cos_t(grazing) = sqrt(1 - (n1/n2)^2); 1e-15 allows for round-off.
    cos_t_graz = math.sqrt(1.0 - (n1 / n2) ** 2)
    previous = 0.0
    for cos_i in (1e-1, 1e-2, 1e-3, 1e-5, 1e-7, 1e-9):
        r, _ = fresnel_reflectance(n1, n2, cos_i)
        assert r < 1.0
        assert 1.0 - r <= 2.0 * cos_i * (n1 / n2 + n2 / n1) / cos_t_graz + 1e-15
        assert r >= previous  # monotone increase towards grazing (no Brewster dip at these small cos_i)
        previous = r


# ---------------------------------------------------------------------------------------------------------
# sample_cdf: discrete inverse-CDF sampling (binary search)
# ---------------------------------------------------------------------------------------------------------


def _cdf_cases():
    cases = {
        "single": np.array([1.0]),
        "two": np.array([0.3, 1.0]),
        # dyadic probabilities (exact cumulative sums) with zero bins first, inside, in a run, and last
        "dyadic_zeros": np.cumsum([0.0, 0.25, 0.0, 0.0, 0.5, 0.125, 0.125, 0.0]),
        "leading_zeros": np.cumsum([0.0, 0.0, 0.0, 1.0]),
        "trailing_zeros": np.cumsum([1.0, 0.0, 0.0]),
    }
    rng = np.random.default_rng(20240611)
    for n in (5, 16, 97, 1000):
        p = rng.dirichlet(np.ones(n))
        p[rng.random(n) < 0.3] = 0.0  # about 30% zero-probability bins
        if p.sum() == 0.0:
            p[0] = 1.0
        c = np.cumsum(p / p.sum())
        c[-1] = 1.0  # the documented precondition cdf[-1] == 1
        cases[f"random{n}"] = c
    return cases


CDF_CASES = _cdf_cases()


def _probs(cdf):
    return np.diff(np.concatenate(([0.0], cdf)))


@pytest.mark.parametrize("name", sorted(CDF_CASES))
def test_sample_cdf_is_smallest_index_with_u_below_cdf(name):
    cdf = CDF_CASES[name]
    # reference: numpy's searchsorted(side="right") returns exactly the smallest i with u < cdf[i]
    us = np.concatenate((U_GRID, cdf[cdf < 1.0], np.nextafter(cdf, 0.0)[cdf > 0.0], [U_TINY, U_BIG]))
    got = np.array([sample_cdf(cdf, u) for u in us])
    np.testing.assert_array_equal(got, np.searchsorted(cdf, us, side="right"))


@pytest.mark.parametrize("name", sorted(CDF_CASES))
def test_sample_cdf_never_picks_zero_probability_bins_and_matches_frequencies(name):
    cdf = CDF_CASES[name]
    p = _probs(cdf)
    # fine grid plus the bin edges themselves and their neighbours, where an off-by-one would show
    edges = np.concatenate((cdf, np.nextafter(cdf, 0.0), np.nextafter(cdf, 1.0)))
    edges = edges[(edges > 0.0) & (edges < 1.0)]
    us = np.concatenate((U_GRID, edges, [U_TINY, U_BIG]))
    idx = np.array([sample_cdf(cdf, u) for u in us])
    assert idx.min() >= 0 and idx.max() < len(cdf)
    assert np.all(p[idx] > 0.0)
    # frequencies over the midpoint grid alone: within 1/K of the bin probabilities (see module docstring)
    counts = np.bincount(idx[:K], minlength=len(cdf))
    np.testing.assert_array_less(np.abs(counts / K - p), 1.0 / K + 1e-15)


def test_sample_cdf_boundaries():
    cdf = np.array([0.25, 0.5, 0.5, 1.0])
    assert sample_cdf(cdf, 0.0) == 0
    assert sample_cdf(cdf, np.nextafter(0.25, 0.0)) == 0
    assert sample_cdf(cdf, 0.25) == 1  # u == cdf[0] is not < cdf[0]
    assert sample_cdf(cdf, 0.5) == 3  # skips the empty bin 2
    assert sample_cdf(cdf, U_BIG) == 3


# ---------------------------------------------------------------------------------------------------------
# sample_isotropic: uniform on the unit sphere (cos theta = 1 - 2 u1, phi = 2 pi u2; MCML section 3.3;
# pbrt SampleUniformSphere)
# ---------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def isotropic_grid():
    return np.array([sample_isotropic(u1, u2) for u1 in U2_GRID for u2 in U2_GRID])


def test_isotropic_unit_norm(isotropic_grid):
    # sqrt(1 - z^2), cos, sin each carry ~1 EPS; |norm - 1| <= 4 EPS
    norms = np.linalg.norm(isotropic_grid, axis=1)
    assert np.max(np.abs(norms - 1.0)) <= 4 * EPS
    for u1, u2 in ((U_TINY, 0.3), (U_BIG, 0.7), (0.5, U_BIG)):
        assert math.sqrt(sum(c * c for c in sample_isotropic(u1, u2))) == pytest.approx(1.0, abs=4 * EPS)


def test_isotropic_grid_moments(isotropic_grid):
    x, y, z = isotropic_grid.T
    # The midpoint grid in u1 is symmetric about 1/2, so mean z = 0 exactly; K2 equispaced phi over a full
    # period give mean cos = mean sin = 0 exactly (roots of unity). Only round-off remains: 1e-12.
    for comp in (x, y, z):
        assert abs(comp.mean()) <= 1e-12
    # mean z^2: the midpoint rule on f(u) = (1 - 2u)^2 (f'' = 8) is short by exactly 8/(24 K2^2) = 1/(3 K2^2).
    assert abs((z * z).mean() - (1.0 / 3.0 - 1.0 / (3.0 * K2 * K2))) <= 1e-12
    assert abs((z * z).mean() - 1.0 / 3.0) <= 1.0 / (3.0 * K2 * K2) + 1e-12
    # mean cos^2 over >= 3 equispaced angles is exactly 1/2, so <x^2> = <y^2> = (1 - <z^2>)/2
    assert (x * x).mean() == pytest.approx(0.5 * (1.0 - (z * z).mean()), abs=1e-12)
    assert (y * y).mean() == pytest.approx(0.5 * (1.0 - (z * z).mean()), abs=1e-12)
    assert abs((x * y).mean()) <= 1e-12


def test_isotropic_cap_fraction(isotropic_grid):
    # Archimedes' hat-box theorem: a cap z > h has area fraction (1 - h)/2; frequency bound 1/K2 (docstring).
    z = isotropic_grid[:, 2]
    for h in (-0.8, -0.3, 0.0, 0.5, 0.9):
        assert abs(np.mean(z > h) - 0.5 * (1.0 - h)) <= 1.0 / K2


# ---------------------------------------------------------------------------------------------------------
# sample_disk: uniform on a disk (r = R sqrt(u1), phi = 2 pi u2; pbrt SampleUniformDiskPolar)
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("radius", (1.0, 0.3))
def test_disk_within_radius_and_area_fractions(radius):
    pts = np.array([sample_disk(u1, u2, radius) for u1 in U2_GRID for u2 in U2_GRID])
    r2 = (pts * pts).sum(axis=1)
    # r^2 (cos^2 + sin^2) with ~4 roundings: <= R^2 (1 + 4 EPS)
    assert np.all(r2 <= radius * radius * (1.0 + 4 * EPS))
    assert sample_disk(U_BIG, 0.1, radius)[0] ** 2 + sample_disk(U_BIG, 0.1, radius)[1] ** 2 <= radius**2
    # area fraction inside rho is (rho/R)^2; here the event is a condition on u1 only, so the frequency is
    # that of an interval of the K2-point u1 grid: bound 1/K2.
    assert abs(np.mean(r2 < (0.5 * radius) ** 2) - 0.25) <= 1.0 / K2
    for f in (0.1, 0.3, 0.7, 0.9):
        assert abs(np.mean(r2 < (f * radius) ** 2) - f * f) <= 1.0 / K2
    # centred: mean a = mean b = 0 exactly on the phi grid (roots of unity); <r^2> = R^2 <u1> = R^2/2 exactly
    assert np.max(np.abs(pts.mean(axis=0))) <= 1e-12 * radius
    assert r2.mean() == pytest.approx(0.5 * radius * radius, rel=1e-12)


# ---------------------------------------------------------------------------------------------------------
# rotate_direction (MCML eqs. 3.30-3.31 with the near-pole branch |uz| > 1 - 1e-12 of MCML's COSZERO)
# ---------------------------------------------------------------------------------------------------------


def _random_rotation_inputs(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    cos_t = rng.uniform(-1.0, 1.0, n)
    cos_t[:4] = (1.0, -1.0, 0.0, 0.999999)
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    return v, cos_t, phi


def _dot_tolerance(uz):
    # The general branch divides by sqrt(1 - uz^2), whose relative error is ~EPS/(1 - uz^2); its effect on
    # the dot product is ~EPS/sqrt(1 - uz^2) (the error is along u times sqrt(1 - uz^2)). Plus ~10 roundings.
    return 16 * EPS * (1.0 + 1.0 / math.sqrt(max(1.0 - uz * uz, 1e-300)))


def test_rotate_random_directions_unit_and_deflection_cosine():
    v, cos_t, phi = _random_rotation_inputs(2000, 7)
    for (ux, uy, uz), ct, ph in zip(v, cos_t, phi, strict=True):
        n = np.array(rotate_direction(ux, uy, uz, ct, ph))
        assert abs(math.sqrt(n @ n) - 1.0) <= 4 * EPS  # renormalised in the kernel
        assert abs(n @ (ux, uy, uz) - ct) <= _dot_tolerance(uz)


@pytest.mark.parametrize("uz", (1.0, -1.0, 1.0 - 1e-13, -(1.0 - 1e-13), 1.0 - 2e-12, -(1.0 - 2e-12)))
def test_rotate_near_pole(uz):
    # uz = +-1 and +-(1 - 1e-13) take the pole branch; +-(1 - 2e-12) the general branch just past it.
    s = math.sqrt(1.0 - uz * uz)
    rng = np.random.default_rng(11)
    for a, ct, ph in zip(rng.uniform(0, 2 * math.pi, 200), rng.uniform(-1, 1, 200), rng.uniform(0, 2 * math.pi, 200),
                         strict=True):
        u = np.array((s * math.cos(a), s * math.sin(a), uz))
        n = np.array(rotate_direction(u[0], u[1], u[2], ct, ph))
        assert abs(math.sqrt(n @ n) - 1.0) <= 4 * EPS
        if abs(uz) > 1.0 - 1e-12:
            # The pole branch treats u as exactly +-z (as MCML does), so dot(u, n) differs from cos_t by
            # (ux, uy).(nx, ny) + (|uz| - 1) cos_t, at most sqrt(1 - uz^2) sin_t + (1 - |uz|) |cos_t|
            # (= 0 for uz = +-1, <= 4.5e-7 for uz = 1 - 1e-13).
            tol = s * math.sqrt(1.0 - ct * ct) + (1.0 - abs(uz)) * abs(ct) + 4 * EPS
        else:
            tol = _dot_tolerance(uz)
        assert abs(n @ u - ct) <= tol


def test_rotate_azimuth_geometry():
    # For a fixed u and cos_t the new directions lie on a cone about u: for two azimuths,
    # dot(n1, n2) = cos_t^2 + sin_t^2 cos(phi1 - phi2), and over a full equispaced phi grid the mean of n is
    # cos_t u (the perpendicular parts are sin_t times roots of unity). Round-off bound 1e-12.
    v, cos_t, _ = _random_rotation_inputs(50, 3)
    v = np.vstack((v, [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]))
    cos_t = np.concatenate((cos_t, [0.3, -0.6]))
    phis = 2.0 * math.pi * (np.arange(16) + 0.5) / 16
    for u, ct in zip(v, cos_t, strict=True):
        ns = np.array([rotate_direction(u[0], u[1], u[2], ct, ph) for ph in phis])
        np.testing.assert_allclose(ns.mean(axis=0), ct * u, atol=1e-12)
        st2 = 1.0 - ct * ct
        gram = ns @ ns.T
        expected = ct * ct + st2 * np.cos(phis[:, None] - phis[None, :])
        np.testing.assert_allclose(gram, expected, atol=1e-12)


def test_rotate_forward_and_backward():
    v, _, phi = _random_rotation_inputs(100, 5)
    for u, ph in zip(v, phi, strict=True):
        np.testing.assert_allclose(rotate_direction(u[0], u[1], u[2], 1.0, ph), u, atol=8 * EPS)
        np.testing.assert_allclose(rotate_direction(u[0], u[1], u[2], -1.0, ph), -u, atol=8 * EPS)
