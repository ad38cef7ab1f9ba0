"""What the routes share: :class:`ServiceState` (settings, the database once migrated, the worker pool, caches)
and the small :class:`LRU` cache of immutable responses.

Its own module, below both the application (:mod:`service.app`, which creates the state and starts the database
and the pool) and the typed dependencies (:mod:`service.deps`, which hand the state to the routes).
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict
from collections.abc import Hashable
from threading import Lock
from typing import Generic, TypeVar

from sqlalchemy import Engine

from spectra_db import SpectraRepository

from .pool import WorkerPool
from .settings import Settings
from .store import JobStore

V = TypeVar("V")


class LRU(Generic[V]):
    """A small thread-safe least-recently-used cache (bytes of immutable responses)."""

    def __init__(self, size: int):
        self.size = size
        self.data: OrderedDict[Hashable, V] = OrderedDict()
        self.lock = Lock()

    def get(self, key: Hashable) -> V | None:
        """The cached value, or None."""
        with self.lock:
            v = self.data.get(key)
            if v is not None:
                self.data.move_to_end(key)
            return v

    def put(self, key: Hashable, value: V) -> None:
        """Store ``value``, dropping the least recently used entries beyond the size."""
        with self.lock:
            self.data[key] = value
            self.data.move_to_end(key)
            while len(self.data) > self.size:
                self.data.popitem(last=False)


class ServiceState:
    """What the routes share: settings, the database (once migrated), the worker pool, caches."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.engine: Engine | None = None
        self.store: JobStore | None = None
        self.repo: SpectraRepository | None = None
        self.pool: WorkerPool | None = None
        self.db_ready = False
        self.db_error: str | None = None
        self.recovered: dict[str, int] = {}
        self.stopping = False
        self.spectra_cache: LRU[bytes] = LRU(512)
        self.latest_versions: dict[str, tuple[int, float]] = {}
        """Newest version of a record id, and when it was looked up (``service.routes.dyes.LATEST_TTL_S``)."""
        self.plot_cache: LRU[bytes] = LRU(64)
        self.tasks: list[asyncio.Task] = []

    @property
    def ready(self) -> bool:
        """The database is migrated and every worker has warmed up."""
        return self.db_ready and self.pool is not None and self.pool.started_ready
