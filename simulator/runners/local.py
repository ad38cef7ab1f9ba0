"""The local runner: every chunk of a batch in one call of the parallel numba kernel, in this process."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numba

from .base import PER_CHUNK, BoundKernel, Runner, Submitted


class _LocalBatch(Submitted):
    def __init__(self, kernel: Callable, args: list, n: int):
        self.kernel, self.args, self.n = kernel, args, n

    def results(self) -> Iterator[tuple[slice, tuple]]:
        with numba.parallel_chunksize(1):  # threads take chunks as they finish (chunk costs vary widely)
            raw = self.kernel(*self.args)
        yield slice(0, self.n), raw


class _LocalKernel(BoundKernel):
    def __init__(self, kernel: Callable, args: tuple):
        self.kernel = kernel
        self.args = args
        self.slots = [i for i, a in enumerate(args) if a is PER_CHUNK]

    def submit(self, *per_chunk: Any) -> Submitted:
        if len(per_chunk) != len(self.slots):
            raise TypeError(f"expected {len(self.slots)} per-chunk arguments, got {len(per_chunk)}")
        args = list(self.args)
        for i, a in zip(self.slots, per_chunk, strict=False):
            args[i] = a
        return _LocalBatch(self.kernel, args, len(per_chunk[0]) if per_chunk else 0)


class LocalRunner(Runner):
    """Run chunks with this process's numba threads (the default runner).

    Parameters
    ----------
    threads : int, optional
        Numba threads the caller has set (default: the current ``numba.get_num_threads()``); the runner does not
        change them for :meth:`bind` kernels, and sets them around each :meth:`call_each` call.
    """

    name = "local"

    def __init__(self, threads: int | None = None):
        self.threads = int(threads) if threads is not None else numba.get_num_threads()

    def bind(self, kernel: Callable, *args: Any) -> BoundKernel:
        return _LocalKernel(kernel, args)

    def call_each(self, fn: Callable[..., Any], calls: Iterable[dict],
                  progress: Callable[[int, int], None] | None = None) -> list:
        calls = list(calls)
        out = []
        previous = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            for kw in calls:
                out.append(fn(**kw))
                if progress is not None:
                    progress(len(out), len(calls))
        finally:
            numba.set_num_threads(previous)
        return out
