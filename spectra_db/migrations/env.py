"""Alembic environment of the spectra chain: migrations run on the engine handed over in ``config.attributes``.

Only the spectra tables are compared (:func:`spectra_db.migrate.own_tables`): the service's jobs tables in the same
database belong to its own chain (``service/migrations``).
"""

from alembic import context

from spectra_db.migrate import VERSION_TABLE, own_tables
from spectra_db.models import Base

config = context.config
target_metadata = Base.metadata


def run_migrations_online() -> None:
    """Run migrations with the engine given by :func:`spectra_db.migrate.upgrade`."""
    engine = config.attributes["engine"]
    with engine.begin() as connection:
        context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True,
                          version_table=VERSION_TABLE, include_name=own_tables(target_metadata))
        context.run_migrations()


run_migrations_online()
