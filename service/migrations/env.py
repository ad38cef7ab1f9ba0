"""Alembic environment of the service's chain (the jobs tables; version table ``alembic_version_service``).

Only the service's tables are compared (:func:`spectra_db.migrate.own_tables`): the spectra tables in the same
database belong to the spectra chain (``spectra_db/migrations``).
"""

from alembic import context

from service.migrate import VERSION_TABLE
from service.models import Base
from spectra_db.migrate import own_tables

config = context.config
target_metadata = Base.metadata


def run_migrations_online() -> None:
    """Run migrations with the engine given by :func:`service.migrate.upgrade`."""
    engine = config.attributes["engine"]
    with engine.begin() as connection:
        context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True,
                          version_table=VERSION_TABLE, include_name=own_tables(target_metadata))
        context.run_migrations()


run_migrations_online()
