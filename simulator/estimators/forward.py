"""The forward (analog photon-tracing) estimator: drives the chunk-parallel kernel and accumulates tallies.

Chunks are run in batches (so progress can be reported and a run cancelled between batches); the kernel's
per-chunk tallies are added in chunk order, so the result does not depend on the batch size or thread count.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..kernels.transport import run_chunks
from ..lower import KernelInputs
from ..result import Tally
from ..seeding import chunk_sizes, chunk_states

Progress = Callable[[int, int], None]
"""Callback ``progress(photons_done, photons_total)``, called after every batch of chunks."""


def run_forward(ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, batch_chunks: int,
                progress: Progress | None = None) -> Tally:
    """Trace ``photons`` photons of the lowered scene ``ki`` and return the summed tallies.

    Parameters
    ----------
    ki : KernelInputs
        Lowered scene.
    photons, seed, chunk_photons : int
        Run size, scene seed and chunk size (see :mod:`simulator.seeding`).
    batch_chunks : int
        Chunks per kernel call (does not change the result).
    progress : callable, optional
        ``progress(done, total)`` after each batch.
    """
    sizes = chunk_sizes(photons, chunk_photons)
    tally = Tally(n_detectors=ki.det_face.shape[0], n_bins=ki.source_cdf.shape[0],
                  n_fluorophores=ki.quantum_yield.shape[0])
    for first in range(0, sizes.size, batch_chunks):
        n = sizes[first:first + batch_chunks]
        states = chunk_states(seed, first, n.size)
        raw = run_chunks(ki, states, np.ascontiguousarray(n))
        tally.add_chunks(raw, n)
        if progress is not None:
            progress(tally.photons, photons)
    return tally
