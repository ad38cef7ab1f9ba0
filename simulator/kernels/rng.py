"""xoshiro256+ pseudo-random generator for numba kernels.

The state is a ``uint64`` array of length 4 owned by one chunk of photons, so a chunk's stream does not depend
on which thread runs it. The chunk states are generated in Python from ``numpy.random.SeedSequence`` (see
:mod:`simulator.seeding`).

References
----------
Blackman & Vigna, "Scrambled linear pseudorandom number generators", ACM TOMS 47:36 (2021).
"""

import numpy as np
from numba import njit

from .flags import JIT

_SHIFT_A = np.uint64(17)
_ROT = np.uint64(45)
_ROT_C = np.uint64(64 - 45)
_SHIFT_52 = np.uint64(12)
_TWO_M52 = 1.0 / 4503599627370496.0


@njit(**JIT)
def next_uniform(state):
    """Return a uniform double in the open interval (0, 1) and advance ``state``.

    Parameters
    ----------
    state : ndarray of uint64, shape (4,)
        Generator state, updated in place; must not be all zero.

    Returns
    -------
    float
        ``((x >> 12) + 0.5) * 2**-52`` where ``x`` is the xoshiro256+ output: the top 52 bits centred in their
        cell, exactly representable, so the result lies in [2**-53, 1 - 2**-53], never 0 or 1, and ``log(u)``
        is safe. (With 53 bits, ``(2**53 - 1) + 0.5`` would round to ``2**53`` and give exactly 1.)
    """
    s0 = state[0]
    s1 = state[1]
    s2 = state[2]
    s3 = state[3]
    result = s0 + s3
    t = s1 << _SHIFT_A
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = (s3 << _ROT) | (s3 >> _ROT_C)
    state[0] = s0
    state[1] = s1
    state[2] = s2
    state[3] = s3
    return (float(result >> _SHIFT_52) + 0.5) * _TWO_M52
