"""Change notifications for event streams: one poll of the database serves every open stream.

Before (issue 17) every stream read its job four times a second: 50 streams cost 31% of a core. A
:class:`JobWatcher` runs one task while streams are open: every ``interval`` seconds it reads the followed jobs in
one query (``WHERE id IN (...)``) and wakes the streams whose job changed (``updated_at``); a stream sleeps on
its :class:`asyncio.Event` in between.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from .store import JobRow, JobStore

log = logging.getLogger("fluorosim.service")


class Subscription:
    """One stream's wake-up."""

    def __init__(self) -> None:
        self.event = asyncio.Event()

    async def wait(self, timeout: float) -> bool:
        """Wait until the job changed (True) or ``timeout`` seconds passed (False)."""
        try:
            await asyncio.wait_for(self.event.wait(), timeout)
        except TimeoutError:
            return False
        self.event.clear()
        return True


class JobWatcher:
    """Follows the jobs of open event streams (see the module docstring)."""

    def __init__(self, store: JobStore, interval: float):
        self.store = store
        self.interval = interval
        self.subs: dict[str, set[Subscription]] = {}
        self.rows: dict[str, JobRow | None] = {}
        self.task: asyncio.Task | None = None
        self.polls = 0

    def subscribe(self, job_id: str, row: JobRow) -> Subscription:
        """Follow ``job_id`` (its state now: ``row``)."""
        sub = Subscription()
        self.subs.setdefault(job_id, set()).add(sub)
        self.rows.setdefault(job_id, row)
        if self.task is None or self.task.done():
            self.task = asyncio.create_task(self._run())
        return sub

    def unsubscribe(self, job_id: str, sub: Subscription) -> None:
        """Stop following (the last stream of a job drops it)."""
        subs = self.subs.get(job_id)
        if subs is None:
            return
        subs.discard(sub)
        if not subs:
            del self.subs[job_id]
            self.rows.pop(job_id, None)

    def latest(self, job_id: str) -> JobRow | None:
        """The job as last read; None once it was deleted."""
        return self.rows.get(job_id)

    async def _run(self) -> None:
        while self.subs:
            await asyncio.sleep(self.interval)
            ids = list(self.subs)
            if not ids:
                break
            try:
                found = await asyncio.to_thread(self.store.get_many, ids)
            except Exception:  # the database briefly unavailable: next round
                log.warning("event streams: reading the jobs failed", exc_info=True)
                continue
            self.polls += 1
            for job_id in ids:
                row = found.get(job_id)
                old = self.rows.get(job_id)
                if job_id not in self.subs:
                    continue
                if row is None or old is None or row.updated_at != old.updated_at or row.status != old.status:
                    self.rows[job_id] = row
                    for sub in self.subs.get(job_id, ()):
                        sub.event.set()

    async def stop(self) -> None:
        """Stop the polling task."""
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self.task
