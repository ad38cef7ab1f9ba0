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

from typing import Any

from .base import INSTALL_HINT, PER_CHUNK, BoundKernel, Runner, RunnerUnavailable, Submitted

__all__ = ["PER_CHUNK", "BoundKernel", "LocalRunner", "Runner", "RunnerUnavailable", "Submitted",
           "resolve_runner"]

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
        from .dask import DaskRunner  # the dask extra: imported only when a cluster is asked for

        return DaskRunner.connect(runner), True
    try:
        from distributed import Client  # the dask extra
    except ImportError:
        raise RunnerUnavailable(INSTALL_HINT) from None
    if isinstance(runner, Client):
        from .dask import DaskRunner  # the dask extra

        return DaskRunner(runner), False
    raise TypeError(f"runner must be 'local', a distributed.Client, a scheduler address or a Runner "
                    f"(got {type(runner).__name__})")
