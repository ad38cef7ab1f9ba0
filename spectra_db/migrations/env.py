"""Alembic environment of the spectra chain: migrations run on the engine handed over in ``config.attributes``.

Only the spectra tables are compared (:func:`spectra_db.migrate.own_tables`): the service's jobs tables in the same
database belong to its own chain (``service/migrations``).
"""

from spectra_db.migrate import VERSION_TABLE, run_online_migrations
from spectra_db.models import Base

run_online_migrations(Base.metadata, VERSION_TABLE)
