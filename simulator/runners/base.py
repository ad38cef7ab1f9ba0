"""What every runner implements (:class:`Runner`, :class:`BoundKernel`, :class:`Submitted`), the
:data:`PER_CHUNK` placeholder and the error of a missing extra; see :mod:`simulator.runners`."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, Self

INSTALL_HINT = "running on a Dask cluster needs dask.distributed: pip install 'fluorosim[dask]'"


class _PerChunk:
    """Placeholder for a kernel argument that has one row per chunk (see :meth:`Runner.bind`)."""

    _instance = None

    def __new__(cls):
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "PER_CHUNK"

    def __reduce__(self):
        return (_PerChunk, ())


PER_CHUNK = _PerChunk()
"""Marks, in :meth:`Runner.bind`, the kernel arguments given per batch to :meth:`BoundKernel.map`."""


class RunnerUnavailable(ImportError):
    """The runner asked for cannot be used here (for a cluster: dask.distributed is not installed)."""


class Submitted:
    """One batch of chunks handed to a runner (:meth:`BoundKernel.submit`): its results, or its cancellation."""

    def results(self) -> Iterator[tuple[slice, tuple]]:
        """The batch's output in chunk order (see :meth:`BoundKernel.map`); waits for it."""
        raise NotImplementedError

    def cancel(self) -> None:
        """Drop the batch (a batch fetched ahead that the run no longer needs); its results are never used."""


class BoundKernel:
    """A chunk kernel with its shared arguments bound, for one run (see the module docstring)."""

    def submit(self, *per_chunk: Any) -> Submitted:
        """Hand one batch to the runner and return at once (a cluster starts computing it; the local runner computes
        it when its results are asked for). Arguments as :meth:`map`."""
        raise NotImplementedError

    def map(self, *per_chunk: Any) -> Iterator[tuple[slice, tuple]]:
        """Run the kernel on one batch of chunks.

        Parameters
        ----------
        *per_chunk : ndarray
            The arguments marked :data:`PER_CHUNK` in :meth:`Runner.bind`, in order, each with one row per chunk
            of the batch (the same number of rows).

        Yields
        ------
        part : slice
            Consecutive sub-ranges of the batch's chunks, in order, covering the batch exactly once.
        raw : tuple
            The kernel's output for those chunks (first axis: the chunk).
        """
        yield from self.submit(*per_chunk).results()

    def close(self) -> None:
        """Release what the run holds (a cluster's scattered arguments); also done when the object is dropped."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Runner:
    """Runs chunk kernels and independent calls.

    Attributes
    ----------
    name : str
        What the provenance records: ``"local"`` or ``"dask:ADDRESS (N workers, T threads)"``.
    threads : int
        Numba threads working at once (all workers' together): batches are sized by it.
    """

    name: str = "local"
    threads: int = 1
    pipelined: bool = False
    """Whether the driver should submit the next batch before it takes the current one's results (a cluster: its
    workers then never wait for the client between batches; locally there is nothing to overlap)."""

    def bind(self, kernel: Callable, *args: Any) -> BoundKernel:
        """Bind a module-level chunk kernel to its arguments; those marked :data:`PER_CHUNK` come per batch.

        Parameters
        ----------
        kernel : callable
            A module-level (numba) function ``kernel(*args) -> tuple of arrays`` whose outputs have one row per
            chunk; a cluster runner imports it by name on the workers.
        *args
            Its positional arguments: shared values (sent to a cluster once per run), and :data:`PER_CHUNK` for
            each per-chunk array.
        """
        raise NotImplementedError

    def call_each(self, fn: Callable[..., Any], calls: Iterable[dict],
                  progress: Callable[[int, int], None] | None = None) -> list:
        """``[fn(**kw) for kw in calls]``, each call with the runner's numba threads; ``progress(done, total)``
        after each result (it may raise to stop: calls not yet done are cancelled)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the runner's resources (a client it opened itself)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
