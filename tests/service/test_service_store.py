"""The job store (all SQL of the jobs) on SQLite: the state machine of claims, reports, guarded finishes,
cancellation, cache lookups and restart recovery (the same checks run on PostgreSQL in
test_service_postgres.py)."""

from __future__ import annotations

import threading

from service_support import exercise_store

from service.migrate import open_engine
from service.store import JobStore


def test_store_state_machine_on_sqlite(tmp_path):
    exercise_store(open_engine(f"sqlite:///{tmp_path / 'jobs.db'}"))


def test_concurrent_claims_give_each_job_to_one_worker(tmp_path):
    engine = open_engine(f"sqlite:///{tmp_path / 'claims.db'}")
    store = JobStore(engine)
    ids = {store.create("simulation", "{}", cache_key=None, code_version="1").id for _ in range(30)}
    taken: list[str] = []
    lock = threading.Lock()

    def worker(name: str) -> None:
        while (c := store.claim(name)) is not None:
            with lock:
                taken.append(c.id)

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(taken) == sorted(ids)  # every job once, none twice
