"""Box geometry and interfaces for the kernels: distances to a box's faces, snapping onto a face, Fresnel
reflection or refraction at a face, and a uniform azimuth.

Shared by the analog (:mod:`.transport`), weighted (:mod:`.weighted`) and path-fluorescence kernels and their
steps (:mod:`.steps`). Boxes are axis-aligned, given by their low and high corners ``lo``, ``hi``; a face code is
``2 * axis + (1 if on the high side else 0)``.
"""

import math

from numba import njit

from .flags import JIT
from .rng import next_uniform
from .sampling import disk_point_to_azimuth, fresnel_reflectance


@njit(**JIT)
def exit_distance(p, d, lo, hi):
    """Distance from ``p`` (inside the box) along ``d`` to the box surface, and the axis hit (-1: never)."""
    tmin = math.inf
    amin = -1
    for a in range(3):
        if d[a] > 0.0:
            t = (hi[a] - p[a]) / d[a]
        elif d[a] < 0.0:
            t = (lo[a] - p[a]) / d[a]
        else:
            continue
        if t < tmin:
            tmin = t
            amin = a
    if tmin < 0.0:
        tmin = 0.0
    return tmin, amin


@njit(**JIT)
def move_to_exit_plane(p, d, t, axis, lo, hi):
    """Move ``p`` by ``t`` along ``d`` onto the box face it leaves through (snapped exactly); return the face code."""
    for a in range(3):
        p[a] += t * d[a]
    if d[axis] > 0.0:
        p[axis] = hi[axis]
        return 2 * axis + 1
    p[axis] = lo[axis]
    return 2 * axis


@njit(**JIT)
def entry_distance(p, d, lo, hi):
    """Distance from ``p`` (outside the box) along ``d`` to where it enters the box, and the axis (-1: misses)."""
    t_near = -math.inf
    t_far = math.inf
    a_near = -1
    for a in range(3):
        if d[a] == 0.0:
            if p[a] < lo[a] or p[a] > hi[a]:
                return math.inf, -1
            continue
        t1 = (lo[a] - p[a]) / d[a]
        t2 = (hi[a] - p[a]) / d[a]
        if t1 > t2:
            t1, t2 = t2, t1
        if t1 > t_near:
            t_near = t1
            a_near = a
        if t2 < t_far:
            t_far = t2
    if a_near < 0 or not (t_near < t_far) or not (t_far > 0.0) or t_near < 0.0:
        return math.inf, -1
    return t_near, a_near


@njit(**JIT)
def sample_azimuth(state):
    """Cosine and sine of a uniform azimuth, from a point drawn uniformly in the unit disk by rejection."""
    while True:
        x = 2.0 * next_uniform(state) - 1.0
        y = 2.0 * next_uniform(state) - 1.0
        r2 = x * x + y * y
        if 0.0 < r2 <= 1.0:
            return disk_point_to_azimuth(x, y)


@njit(**JIT)
def interface(d, axis, n1, n2, state):
    """Reflect or refract direction ``d`` (in place) at a plane of normal ``axis``.

    Returns whether the photon crossed. A random number is drawn only when 0 < R < 1.
    """
    cos_i = abs(d[axis])
    r, cos_t = fresnel_reflectance(n1, n2, cos_i)
    if r >= 1.0:
        d[axis] = -d[axis]
        return False
    if r > 0.0 and next_uniform(state) < r:
        d[axis] = -d[axis]
        return False
    if n1 != n2:
        ratio = n1 / n2
        for a in range(3):
            if a != axis:
                d[a] *= ratio
        d[axis] = cos_t if d[axis] > 0.0 else -cos_t
    return True
