"""Alembic migrations, run programmatically (no alembic.ini needed)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from .errors import DatabaseTooNew

__all__ = ["MIGRATIONS", "DatabaseTooNew", "alembic_config", "upgrade"]

MIGRATIONS = Path(__file__).with_name("migrations")


def alembic_config(engine: Engine) -> Config:
    """An Alembic config pointing at the packaged migrations and at ``engine``."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    cfg.attributes["engine"] = engine
    return cfg


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate the database behind ``engine`` to ``revision``.

    A database migrated by a newer fluorosim (a revision these migrations do not know) is refused with a clear
    error instead of being touched: nothing already stored is changed.
    """
    cfg = alembic_config(engine)
    known = {s.revision for s in ScriptDirectory.from_config(cfg).walk_revisions()}
    with engine.connect() as conn:
        current = MigrationContext.configure(conn).get_current_heads()
    unknown = [r for r in current if r not in known]
    if unknown:
        url = engine.url.render_as_string(hide_password=True)
        raise DatabaseTooNew(
            f"the spectra database at {url} is at revision {', '.join(unknown)}, newer than this fluorosim knows "
            f"({', '.join(sorted(known))}): upgrade fluorosim, or set FLUOROSIM_DATABASE_URL to another database"
        )
    command.upgrade(cfg, revision)
