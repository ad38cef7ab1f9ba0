"""Alembic environment: migrations run on the engine handed over in ``config.attributes``."""

from alembic import context

from spectra_db.models import Base

config = context.config
target_metadata = Base.metadata


def run_migrations_online() -> None:
    """Run migrations with the engine given by :func:`spectra_db.migrate.upgrade`."""
    engine = config.attributes["engine"]
    with engine.begin() as connection:
        context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
        context.run_migrations()


run_migrations_online()
