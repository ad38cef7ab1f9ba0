"""The face detector's acceptance test, shared by every kernel (inlined: no call cost in the transport loops)."""

from numba import njit

from .flags import JIT


@njit(**JIT, inline="always")
def detector_sees(p, d, face, k, det_face, det_centre, det_r2, det_cos_min):
    """Whether face detector ``k`` records light leaving the outer surface at ``p`` through ``face`` in direction
    ``d``: the detector's face, inside its aperture (squared radius ``det_r2``, about ``det_centre``), inside its
    acceptance cone (``|d . n| >= det_cos_min``)."""
    if det_face[k] != face:
        return False
    axis = face >> 1
    r2 = 0.0
    for a in range(3):
        if a != axis:
            r2 += (p[a] - det_centre[k, a]) ** 2
    return r2 <= det_r2[k] and abs(d[axis]) >= det_cos_min[k]
