"""The jobs table (migration 0002) and the job store on a real PostgreSQL server (the throw-away server of
test_postgres.py): the same state machine as on SQLite."""

from __future__ import annotations

from service_support import exercise_store
from test_postgres import pg_url  # noqa: F401  (the server fixture)

from spectra_db import get_engine


def test_store_state_machine_on_postgresql(pg_url):  # noqa: F811
    exercise_store(get_engine(pg_url))
