"""Accumulating camera events (from :func:`simulator.kernels.transport.run_chunks`) into an integer image."""

from numba import njit

from .flags import JIT


@njit(**JIT)
def add_camera_events(image, events, counts):
    """Add one count per event code to ``image`` (in place).

    Parameters
    ----------
    image : ndarray of int64, shape (2 * cells,)
        Counts by event code ``2 * cell + fluoresced``.
    events : ndarray of int64, shape (n_chunks, slots)
        Event codes of each chunk; only the first ``counts[c, 0]`` of row ``c`` are events.
    counts : ndarray of int64, shape (n_chunks, 1)
        Number of events of each chunk.

    Integer additions commute, so the image does not depend on the order of chunks or events.
    """
    for c in range(events.shape[0]):
        for j in range(counts[c, 0]):
            image[events[c, j]] += 1
