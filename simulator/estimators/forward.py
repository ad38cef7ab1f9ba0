"""The forward (analog photon-tracing) estimator: drives the chunk-parallel kernel and accumulates tallies.

Chunks are run in batches (so progress can be reported and a run cancelled between batches); the kernel's
per-chunk tallies are added in chunk order, so the result does not depend on the batch size or thread count.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..kernels.transport import run_chunks
from ..lower import KernelInputs
from ..result import Tally, binomial_stderr
from ..runners import Runner
from ..stopping import StoppingRule
from .driver import BATCH_SECONDS, MAX_BATCH_BYTES, run_photon_chunks

Progress = Callable[[int, int], None]
"""Callback ``progress(photons_done, photons_total)``, called after every batch of chunks."""

__all__ = ["BATCH_SECONDS", "MAX_BATCH_BYTES", "Progress", "run_forward"]


def forward_error(tally: Tally, rule: StoppingRule | None) -> float:
    """Relative error of the stopping rule's signal (binomial errors of the detector counts)."""
    if rule is None or tally.photons == 0 or tally.n_detectors == 0:
        return math.nan
    counts = tally.det_fluor.sum(axis=1) if rule.fluorescence else tally.det_count
    n = tally.photons
    total = counts.sum(axis=1)
    return rule.error(counts / n, binomial_stderr(counts, n), total / n, binomial_stderr(total, n))


def run_forward(ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, threads: int = 1,
                batch_chunks: int | None = None, progress: Progress | None = None,
                rule: StoppingRule | None = None, runner: Runner | None = None) -> Tally:
    """Trace ``photons`` photons of the lowered scene ``ki`` (or fewer: see ``rule``) and return the summed tallies.

    Parameters
    ----------
    ki : KernelInputs
        Lowered scene.
    photons, seed, chunk_photons : int
        Run size (the cap of an adaptive run), scene seed and chunk size (see :mod:`simulator.seeding`).
    threads : int
        Numba threads in use. Batches start at four chunks per thread and grow (up to 64 per thread, and within
        ``MAX_BATCH_BYTES``) to last about a second: more chunks per call balance the threads better
        (numba splits a ``prange`` statically). The batch size does not change the result.
    batch_chunks : int, optional
        A fixed number of chunks per kernel call instead (tests use it to show that it does not matter).
    progress : callable, optional
        ``progress(done, total)`` after each batch.
    rule : StoppingRule, optional
        Adaptive stopping (:mod:`simulator.stopping`); the record is left in ``tally.stopping``.
    runner : Runner, optional
        Where the chunks run (:mod:`simulator.runners`; default this process's ``threads``).
    """
    cells = int(sum(int(np.prod(s)) for s in ki.cam_shape))
    tally = Tally(n_detectors=ki.det_face.shape[0], n_bins=ki.source_cdf.shape[0],
                  n_fluorophores=ki.quantum_yield.shape[0], camera_cells=cells)
    bytes_per_chunk = (16 * max(1, ki.det_face.shape[0]) * ki.source_cdf.shape[0] + 1024
                       + 8 * chunk_photons * ki.cam_pos.shape[0])
    run_photon_chunks(run_chunks, ki, tally, photons=photons, seed=seed, chunk_photons=chunk_photons,
                      threads=threads, bytes_per_chunk=bytes_per_chunk, error=lambda: forward_error(tally, rule),
                      rule=rule, batch_chunks=batch_chunks, progress=progress, runner=runner)
    return tally
