"""Empty: the service's jobs tables, which this revision used to create, belong to the service's own chain now.

Databases migrated before are at this revision (with the ``jobs`` and ``job_results`` tables); it stays in the
chain so that they remain at a revision this code knows, and :func:`service.migrate.upgrade` adopts their jobs
tables into the service's chain (``service/migrations``, version table ``alembic_version_service``) by stamping
instead of creating them. The spectra chain itself never touches those tables again: its autogenerate compares
only the spectra tables (``spectra_db/migrations/env.py``).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-20
"""

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Nothing: the jobs tables are the service's (``service/migrations/versions/service_0001_jobs.py``)."""


def downgrade() -> None:
    """Nothing: the jobs tables are the service's."""
