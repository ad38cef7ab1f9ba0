"""Transport steps as functions of arrays and scalars, shared by the path-fluorescence and weighted elastic kernels.

The analog forward kernel (:mod:`simulator.kernels.transport`) keeps the same steps inline: as calls they cost
it 25% on the MCML slab (5.7e6 -> 4.4e6 photons/s measured) when they took the KernelInputs tuple, whose ~30
arrays each get a reference-count update per call; these take arrays and scalars.
"""

import math

from numba import njit

from .boxes import entry_distance, exit_distance, interface, move_to_exit_plane
from .flags import JIT
from .rng import next_uniform
from .sampling import sample_disk

STEP_REFLECTED = 0
STEP_CROSSED = 1
STEP_ESCAPED = 2
STEP_LOST = 3


@njit(**JIT, inline="always")
def launch_source_photon(p, d, state, src_pos, src_dir, src_radius, src_u, src_v, entry_face, n_out, n_inside):
    """Start a source photon on the entry face (a uniform disk offset for a beam) and cross the entry surface.

    ``n_inside`` is the index just inside the entry surface (the wall's, or the medium's without walls). Returns
    whether the photon crossed; when it did not, p is on the entry face and d the reflected direction.
    """
    entry_axis = entry_face >> 1
    for a in range(3):
        p[a] = src_pos[a]
        d[a] = src_dir[a]
    if src_radius > 0.0:
        da, db = sample_disk(next_uniform(state), next_uniform(state), src_radius)
        for a in range(3):
            p[a] += da * src_u[a] + db * src_v[a]
        # slide the point along the beam onto the entry face's outer plane
        t = (src_pos[entry_axis] - p[entry_axis]) / d[entry_axis]
        for a in range(3):
            p[a] += t * d[a]
        p[entry_axis] = src_pos[entry_axis]
    return interface(d, entry_axis, n_out[entry_face], n_inside, state)


@njit(**JIT, inline="always")
def leave_medium(p, d, t_b, axis, state, inner_lo, inner_hi, n_medium, n_beyond_or_walls, has_walls, n_out):
    """Move to the medium's boundary (distance t_b, plane normal ``axis``) and reflect or cross there.

    ``n_beyond_or_walls`` is the wall's index (used when ``has_walls``). Returns (STEP_REFLECTED | STEP_CROSSED
    into the glass | STEP_ESCAPED into the ambient, face).
    """
    face = move_to_exit_plane(p, d, t_b, axis, inner_lo, inner_hi)
    n2 = n_beyond_or_walls if has_walls else n_out[face]
    if not interface(d, axis, n_medium, n2, state):
        return STEP_REFLECTED, face
    return (STEP_CROSSED if has_walls else STEP_ESCAPED), face


@njit(**JIT, inline="always")
def glass_step(p, d, state, inner_lo, inner_hi, outer_lo, outer_hi, n_wall, n_medium, n_out):
    """One straight flight in the glass to the next surface, and the reflection or crossing there.

    Returns (STEP_REFLECTED | STEP_CROSSED into the medium | STEP_ESCAPED through ``face`` | STEP_LOST, face).
    """
    t_out, a_out = exit_distance(p, d, outer_lo, outer_hi)
    t_in, a_in = entry_distance(p, d, inner_lo, inner_hi)
    if t_in < t_out:
        for a in range(3):
            p[a] += t_in * d[a]
        p[a_in] = inner_lo[a_in] if d[a_in] > 0.0 else inner_hi[a_in]
        if interface(d, a_in, n_wall, n_medium, state):
            return STEP_CROSSED, -1
        return STEP_REFLECTED, -1
    if a_out < 0 or t_out == math.inf:
        return STEP_LOST, -1
    face = move_to_exit_plane(p, d, t_out, a_out, outer_lo, outer_hi)
    if interface(d, a_out, n_wall, n_out[face], state):
        return STEP_ESCAPED, face
    return STEP_REFLECTED, face
