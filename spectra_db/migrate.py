"""Alembic migrations, run programmatically (no alembic.ini needed).

Two chains share a database, each with its own version table, so that neither proposes to drop the other's tables:
the spectra database's (``spectra_db/migrations``, version table ``alembic_version``) and the HTTP service's jobs
(``service/migrations``, ``alembic_version_service``; :mod:`service.migrate`). Each chain's ``env.py`` compares
only its own tables (:func:`own_tables`).
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.environment import IncludeNameFn, NameFilterParentNames, NameFilterType
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, MetaData

from .errors import DatabaseTooNew

__all__ = ["MIGRATIONS", "VERSION_TABLE", "DatabaseTooNew", "alembic_config", "current_heads", "own_tables",
           "upgrade"]

MIGRATIONS = Path(__file__).with_name("migrations")
VERSION_TABLE = "alembic_version"
"""The spectra chain's version table (Alembic's default name: databases migrated before the split keep it)."""


def alembic_config(engine: Engine, location: Path = MIGRATIONS) -> Config:
    """An Alembic config pointing at the migrations in ``location`` (default the spectra chain's) and at
    ``engine``."""
    cfg = Config()
    cfg.set_main_option("script_location", str(location))
    cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    cfg.attributes["engine"] = engine
    return cfg


def own_tables(metadata: MetaData) -> IncludeNameFn:
    """An Alembic ``include_name`` hook: autogenerate compares only the tables of ``metadata`` (those of another
    chain in the same database, and its version table, are neither dropped nor altered)."""
    def include_name(name: str | None, type_: NameFilterType, _parents: NameFilterParentNames) -> bool:
        return type_ != "table" or name in metadata.tables

    return include_name


def run_online_migrations(metadata: MetaData, version_table: str) -> None:
    """The body of an Alembic ``env.py`` of this project's chains: migrate on the engine handed over in
    ``config.attributes["engine"]`` (by :func:`upgrade`), with the chain's own version table, comparing only
    ``metadata``'s tables (:func:`own_tables`: the other chain's tables in the same database are left alone)."""
    from alembic import context  # alembic's context exists only while alembic runs an env.py

    engine = context.config.attributes["engine"]
    with engine.begin() as connection:
        context.configure(connection=connection, target_metadata=metadata, render_as_batch=True,
                          version_table=version_table, include_name=own_tables(metadata))
        context.run_migrations()


def current_heads(engine: Engine, version_table: str = VERSION_TABLE) -> tuple[str, ...]:
    """The revisions the database behind ``engine`` is at in the chain of ``version_table`` (empty when none)."""
    with engine.connect() as conn:
        return tuple(MigrationContext.configure(conn, opts={"version_table": version_table}).get_current_heads())


def upgrade(engine: Engine, revision: str = "head", *, location: Path = MIGRATIONS,
            version_table: str = VERSION_TABLE, what: str = "the spectra database") -> None:
    """Migrate the database behind ``engine`` to ``revision`` of the chain in ``location`` (default the spectra
    chain).

    A database migrated by a newer fluorosim (a revision these migrations do not know) is refused with a clear
    error instead of being touched: nothing already stored is changed.
    """
    cfg = alembic_config(engine, location)
    known = {s.revision for s in ScriptDirectory.from_config(cfg).walk_revisions()}
    unknown = [r for r in current_heads(engine, version_table) if r not in known]
    if unknown:
        url = engine.url.render_as_string(hide_password=True)
        raise DatabaseTooNew(
            f"{what} at {url} is at revision {', '.join(unknown)}, newer than this fluorosim knows "
            f"({', '.join(sorted(known))}): upgrade fluorosim, or set FLUOROSIM_DATABASE_URL to another database"
        )
    command.upgrade(cfg, revision)
