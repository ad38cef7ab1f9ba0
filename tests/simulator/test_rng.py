"""Unit tests of the xoshiro256+ generator in :mod:`simulator.kernels.rng`.

Reference: D. Blackman & S. Vigna, "Scrambled linear pseudorandom number generators", ACM Trans. Math. Softw.
47(4):36 (2021); reference C code https://prng.di.unimi.it/xoshiro256plus.c:

    result = s[0] + s[3];  t = s[1] << 17;
    s[2] ^= s[0];  s[3] ^= s[1];  s[1] ^= s[2];  s[0] ^= s[3];  s[2] ^= t;  s[3] = rotl(s[3], 45);

The kernel maps the 64-bit output x to the double ((x >> 12) + 1/2) * 2**-52 (the top 52 bits, centred in
their cell; exactly representable, so the largest value is 1 - 2**-53 < 1). The pure-Python reference below uses \
unbounded ints masked to 64 bits.

Statistical checks use N = 1e6 draws from a fixed seed (so they are deterministic) and 5-standard-error
bounds, with the standard errors of a U(0, 1) sample: sd(mean) = sqrt(1/12 / N) = 2.9e-4;
sd(sample variance) = sqrt((mu_4 - sigma^4) / N) with mu_4 = 1/80, sigma^4 = 1/144, i.e. sqrt(1/180 / N) =
7.5e-5; sd(lag-1 autocorrelation) = 1/sqrt(N) = 1e-3 (Box & Jenkins, Time Series Analysis, eq. 2.1.13).
"""

import math

import numpy as np
import pytest
from numba import njit
from scipy import stats

from simulator.kernels.rng import next_uniform

MASK64 = (1 << 64) - 1
N_DRAWS = 1_000_000


def _rotl(x, k):
    return ((x << k) | (x >> (64 - k))) & MASK64


def _reference_step(s):
    """One xoshiro256+ step on a list of 4 Python ints; returns (double, new state)."""
    s0, s1, s2, s3 = s
    result = (s0 + s3) & MASK64
    t = (s1 << 17) & MASK64
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return ((result >> 12) + 0.5) * 2.0**-52, [s0, s1, s2, s3]


def _reference_sequence(seed, n):
    s = [int(v) for v in seed]
    out, states = [], []
    for _ in range(n):
        u, s = _reference_step(s)
        out.append(u)
        states.append(list(s))
    return out, states


@njit(cache=False)
def _draw(state, n):
    """Fill an array with n successive next_uniform(state) values (state advanced in place)."""
    out = np.empty(n, dtype=np.float64)
    for i in range(n):
        out[i] = next_uniform(state)
    return out


def _seed_state(entropy):
    return np.random.SeedSequence(entropy).generate_state(4, dtype=np.uint64)


@pytest.fixture(scope="module")
def million_draws():
    return _draw(_seed_state(20240611), N_DRAWS)


def test_reference_by_hand():
    # Hand-worked first two steps from [1, 2, 3, 4], checking the reference itself:
    # step 1: result = 1 + 4 = 5 -> (5 >> 12) = 0 -> u = 0.5 * 2**-52 = 2**-53;
    #   t = 2 << 17 = 262144; s2 = 3^1 = 2; s3 = 4^2 = 6; s1 = 2^2 = 0; s0 = 1^6 = 7; s2 = 2^262144 = 262146;
    #   s3 = rotl(6, 45) = 6 << 45.
    # step 2: result = 7 + (6 << 45) -> >> 12 gives 6 << 33 (7 >> 12 = 0).
    (u1, u2), (st1, _) = _reference_sequence([1, 2, 3, 4], 2)
    assert u1 == 2.0**-53
    assert st1 == [7, 0, 262146, 6 << 45]
    assert u2 == ((6 << 33) + 0.5) * 2.0**-52


def test_first_values_match_reference_implementation():
    state = np.array([1, 2, 3, 4], dtype=np.uint64)
    ref_u, ref_states = _reference_sequence([1, 2, 3, 4], 64)
    for k in range(64):
        u = next_uniform(state)
        assert u == ref_u[k]  # bitwise: same integer arithmetic and the same single rounding
        assert [int(v) for v in state] == ref_states[k]


def test_matches_reference_from_seeded_state():
    # a state with all 64 bits in use, so that the additions wrap and the rotation carries high bits
    seed = _seed_state(12345)
    ref_u, ref_states = _reference_sequence(seed, 200)
    state = seed.copy()
    got = _draw(state, 200)
    np.testing.assert_array_equal(got, np.array(ref_u))
    assert [int(v) for v in state] == ref_states[-1]


def test_same_state_same_sequence_and_state_advances():
    seed = _seed_state(777)
    a, b = seed.copy(), seed.copy()
    np.testing.assert_array_equal(_draw(a, 1000), _draw(b, 1000))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, seed)  # updated in place
    # scalar calls from Python give the same stream as the jitted loop
    c = seed.copy()
    np.testing.assert_array_equal([next_uniform(c) for _ in range(10)], _draw(seed.copy(), 10))
    # a different state gives a different stream
    other = _seed_state(778)
    assert not np.array_equal(_draw(other, 10), _draw(seed.copy(), 10))


def test_open_interval_over_a_million_draws(million_draws):
    u = million_draws
    assert u.min() > 0.0
    assert u.max() < 1.0


def test_mean_and_variance_over_a_million_draws(million_draws):
    u = million_draws
    se_mean = math.sqrt(1.0 / 12.0 / N_DRAWS)
    se_var = math.sqrt((1.0 / 80.0 - 1.0 / 144.0) / N_DRAWS)
    assert abs(u.mean() - 0.5) <= 5.0 * se_mean
    assert abs(u.var() - 1.0 / 12.0) <= 5.0 * se_var


def test_histogram_and_serial_correlation(million_draws):
    u = million_draws
    # Pearson chi-square on 100 equal bins (99 dof): reject only at p < 1e-6 (about 5 sigma one-sided).
    counts = np.bincount((u * 100).astype(np.int64), minlength=100)
    chi2 = ((counts - N_DRAWS / 100) ** 2 / (N_DRAWS / 100)).sum()
    assert stats.chi2.sf(chi2, df=99) > 1e-6
    # lag-1 autocorrelation: ~N(0, 1/N) for an i.i.d. sequence; 5 standard errors.
    x = u - u.mean()
    r1 = (x[:-1] * x[1:]).sum() / (x * x).sum()
    assert abs(r1) <= 5.0 / math.sqrt(N_DRAWS)


def test_smallest_output_is_positive():
    # result = s0 + s3 = 0 (state [0, 1, 0, 0]) gives the smallest value, 0.5 * 2**-52 = 2**-53 > 0
    assert next_uniform(np.array([0, 1, 0, 0], dtype=np.uint64)) == 2.0**-53


def test_largest_output_is_below_one():
    # result = s0 + s3 = 2**64 - 1 (state [2**64 - 1, 0, 0, 0]): top 52 bits all set, the largest output,
    # (2**52 - 1 + 0.5) * 2**-52 = 1 - 2**-53 exactly (with 53 bits and + 0.5 it used to round to 1.0)
    u = next_uniform(np.array([MASK64, 0, 0, 0], dtype=np.uint64))
    assert u == 1.0 - 2.0**-53
