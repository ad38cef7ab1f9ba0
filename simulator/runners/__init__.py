"""Where the chunks of a run execute: this process's numba threads (:class:`LocalRunner`, the default) or a Dask
cluster (:class:`~simulator.runners.dask.DaskRunner`, needs the ``dask`` extra).

The estimators do not know which. A run binds its kernel once, with the arguments every chunk shares (the
lowered scene and other broadcast arrays) and a :data:`PER_CHUNK` placeholder for each argument that has one row
per chunk; each batch of chunks is then mapped over the bound kernel, which yields the kernel's raw output for
consecutive sub-ranges of the batch, in chunk order, each chunk exactly once::

    kernel = runner.bind(run_chunks, ki, PER_CHUNK, PER_CHUNK)      # once per run (a cluster scatters ki here)
    for part, raw in kernel.map(states, sizes):                     # per batch; part is a slice of the batch
        tally.add_chunks(raw, sizes[part])                          # add in chunk order, one part after another

The local runner calls the kernel once per batch (``part`` is the whole batch); a cluster runner cuts the batch
into tasks. Because tallies are added chunk by chunk in chunk order, the result is bit-identical either way.

:meth:`Runner.call_each` runs independent calls (a calibration's design simulations) and returns their results in
order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, Self

__all__ = ["PER_CHUNK", "BoundKernel", "LocalRunner", "Runner", "RunnerUnavailable", "Submitted",
           "resolve_runner"]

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


from .local import LocalRunner


def resolve_runner(runner: Any, threads: int | None = None) -> tuple[Runner, bool]:
    """The runner meant by ``runner``, and whether the caller owns it (must close it).

    Parameters
    ----------
    runner : None, "local", Runner, distributed.Client or str
        None or ``"local"``: this process's numba threads (``threads`` of them). A :class:`Runner` is used as it
        is. A ``distributed.Client``, or a scheduler address (``"tcp://HOST:PORT"``; the client is then opened
        here and owned by the caller), runs on that Dask cluster.

    Raises
    ------
    RunnerUnavailable
        A cluster was asked for and dask.distributed is not installed.
    """
    if runner is None or (isinstance(runner, str) and runner == "local"):
        return LocalRunner(threads), True
    if isinstance(runner, Runner):
        return runner, False
    if isinstance(runner, str):
        from .dask import DaskRunner

        return DaskRunner.connect(runner), True
    try:
        from distributed import Client
    except ImportError:
        raise RunnerUnavailable(INSTALL_HINT) from None
    if isinstance(runner, Client):
        from .dask import DaskRunner

        return DaskRunner(runner), False
    raise TypeError(f"runner must be 'local', a distributed.Client, a scheduler address or a Runner "
                    f"(got {type(runner).__name__})")
