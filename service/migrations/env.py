"""Alembic environment of the service's chain (the jobs tables; version table ``alembic_version_service``).

Only the service's tables are compared (:func:`spectra_db.migrate.own_tables`): the spectra tables in the same
database belong to the spectra chain (``spectra_db/migrations``).
"""

from service.migrate import VERSION_TABLE
from service.models import Base
from spectra_db.migrate import run_online_migrations

run_online_migrations(Base.metadata, VERSION_TABLE)
