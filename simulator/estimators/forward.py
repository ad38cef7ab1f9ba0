"""The forward (analog photon-tracing) estimator: drives the chunk-parallel kernel and accumulates tallies.

Chunks are run in batches (so progress can be reported and a run cancelled between batches); the kernel's
per-chunk tallies are added in chunk order, so the result does not depend on the batch size or thread count.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numba
import numpy as np

from ..kernels.transport import run_chunks
from ..lower import KernelInputs
from ..result import Tally
from ..seeding import chunk_sizes, chunk_states

Progress = Callable[[int, int], None]
"""Callback ``progress(photons_done, photons_total)``, called after every batch of chunks."""


BATCH_SECONDS = 1.0
"""Target duration of one kernel call: the granularity of progress reports (and, later, cancellation)."""
MAX_BATCH_BYTES = 64 * 2**20
"""Cap on the per-chunk detector tallies one kernel call may allocate."""


def run_forward(ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, threads: int = 1,
                batch_chunks: int | None = None, progress: Progress | None = None) -> Tally:
    """Trace ``photons`` photons of the lowered scene ``ki`` and return the summed tallies.

    Parameters
    ----------
    ki : KernelInputs
        Lowered scene.
    photons, seed, chunk_photons : int
        Run size, scene seed and chunk size (see :mod:`simulator.seeding`).
    threads : int
        Numba threads in use. Batches start at four chunks per thread and grow (up to 64 per thread, and within
        ``MAX_BATCH_BYTES``) to last about ``BATCH_SECONDS``: more chunks per call balance the threads better
        (numba splits a ``prange`` statically). The batch size does not change the result.
    batch_chunks : int, optional
        A fixed number of chunks per kernel call instead (tests use it to show that it does not matter).
    progress : callable, optional
        ``progress(done, total)`` after each batch.
    """
    sizes = chunk_sizes(photons, chunk_photons)
    cells = int(sum(int(np.prod(s)) for s in ki.cam_shape))
    tally = Tally(n_detectors=ki.det_face.shape[0], n_bins=ki.source_cdf.shape[0],
                  n_fluorophores=ki.quantum_yield.shape[0], camera_cells=cells)
    bytes_per_chunk = (16 * max(1, ki.det_face.shape[0]) * ki.source_cdf.shape[0] + 1024
                       + 8 * chunk_photons * ki.cam_pos.shape[0])
    max_batch = max(threads, min(64 * threads, MAX_BATCH_BYTES // bytes_per_chunk))
    batch = batch_chunks or min(4 * threads, max_batch)
    first = 0
    while first < sizes.size:
        n = sizes[first:first + batch]
        states = chunk_states(seed, first, n.size)
        t0 = time.perf_counter()
        with numba.parallel_chunksize(1):  # threads take chunks as they finish (chunk costs vary widely)
            raw = run_chunks(ki, states, np.ascontiguousarray(n))
        dt = time.perf_counter() - t0
        tally.add_chunks(raw, n)
        first += n.size
        if progress is not None:
            progress(tally.photons, photons)
        if batch_chunks:
            continue
        per_chunk = dt / n.size
        wanted = int(BATCH_SECONDS / per_chunk) if per_chunk > 0 else max_batch
        batch = max(threads, min(max_batch, (wanted // threads) * threads, 2 * batch))
    return tally
