"""Heavy work of requests off the HTTP process: CSV and PNG of results and fluorophore imports run in one
separate process (a ``spawn`` ProcessPoolExecutor, started at first use, niced like the workers), behind a
bounded queue: while ``max_pending`` are waiting, further requests get 503 with ``Retry-After``.

Measured before (issue 17): a CSV of a 200k-bin result cost 1.1 s of the HTTP process's CPU and a 6 MB import
3.5 s, during which ``/health`` p50 went from 4 to 41 ms. In a thread they would still hold the GIL.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from spectra_db.schemas import RecordCreate

from .errors import Busy, InputError
from .imports import build_record
from .plot import result_csv, result_png
from .schemas import DyeCreate

MAX_PENDING = 4
"""Renders and imports waiting or running at once; more get 503."""


def _init(nice: int) -> None:
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass


def _import(body: DyeCreate) -> tuple[str, Any, Any]:
    """:func:`service.imports.build_record` with its :class:`InputError` returned, not raised (its items would not
    survive pickling)."""
    try:
        return "ok", build_record(body), None
    except InputError as exc:
        return "error", exc.detail, exc.errors


class Renderer:
    """The render process and its bounded queue."""

    def __init__(self, nice: int = 0, retry_after_s: int = 5, max_pending: int = MAX_PENDING):
        self.nice = nice
        self.retry_after_s = retry_after_s
        self.max_pending = max_pending
        self.pending = 0
        self.executor: ProcessPoolExecutor | None = None

    def _pool(self) -> ProcessPoolExecutor:
        if self.executor is None:
            self.executor = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=_init,
                                                initargs=(self.nice,))
        return self.executor

    async def run(self, fn, *args):
        """``fn(*args)`` in the render process; 503 while the queue is full."""
        if self.pending >= self.max_pending:
            raise Busy(f"{self.pending} renders or imports are in progress (at most {self.max_pending}); try "
                       "again shortly", status_code=503, headers={"Retry-After": str(self.retry_after_s)})
        self.pending += 1
        try:
            loop = asyncio.get_running_loop()
            try:
                return await loop.run_in_executor(self._pool(), fn, *args)
            except BrokenProcessPool:  # the render process died (memory): a new one next time
                self.executor = None
                raise
        finally:
            self.pending -= 1

    async def csv(self, body: str) -> bytes:
        """:func:`service.plot.result_csv`."""
        return await self.run(result_csv, body)

    async def png(self, job_id: str, body: str) -> bytes:
        """:func:`service.plot.result_png`."""
        return await self.run(result_png, job_id, body)

    async def record(self, body: DyeCreate) -> RecordCreate:
        """:func:`service.imports.build_record`; raises its :class:`InputError`."""
        status, value, errors = await self.run(_import, body)
        if status == "error":
            raise InputError(value, errors)
        return value

    def stop(self) -> None:
        """Stop the render process."""
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=True)
            self.executor = None
