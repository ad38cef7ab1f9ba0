"""Initial tables: records, spectra, meta.

Revision ID: 0001
Revises:
Create Date: 2026-12-14
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Create the tables."""
    op.create_table(
        "records",
        sa.Column("pk", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("record_id", sa.String(100), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("kind", sa.String(20), nullable=False),
        sa.Column("solvent", sa.String(200), nullable=True),
        sa.Column("extinction_peak_per_M_per_cm", sa.Float(), nullable=True),
        sa.Column("extinction_peak_nm", sa.Float(), nullable=True),
        sa.Column("quantum_yield", sa.Float(), nullable=True),
        sa.Column("excitation_max_nm", sa.Float(), nullable=True),
        sa.Column("emission_max_nm", sa.Float(), nullable=True),
        sa.Column("origin", sa.Text(), nullable=False),
        sa.Column("license", sa.Text(), nullable=False),
        sa.Column("reference", sa.Text(), nullable=True),
        sa.Column("notes", sa.Text(), nullable=True),
        sa.Column("shipped", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.UniqueConstraint("record_id", "version", name="uq_record_version"),
    )
    op.create_index("ix_records_record_id", "records", ["record_id"])
    op.create_table(
        "spectra",
        sa.Column("pk", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("record_pk", sa.Integer(), sa.ForeignKey("records.pk", ondelete="CASCADE"), nullable=False),
        sa.Column("role", sa.String(40), nullable=False),
        sa.Column("variant", sa.String(100), nullable=False),
        sa.Column("is_default", sa.Boolean(), nullable=False),
        sa.Column("units", sa.String(40), nullable=False),
        sa.Column("n_points", sa.Integer(), nullable=False),
        sa.Column("wavelength_nm", sa.LargeBinary(), nullable=False),
        sa.Column("values", sa.LargeBinary(), nullable=False),
        sa.Column("quantity", sa.Text(), nullable=False),
        sa.Column("origin", sa.Text(), nullable=False),
        sa.Column("repository", sa.Text(), nullable=False),
        sa.Column("path", sa.Text(), nullable=False),
        sa.Column("commit", sa.String(64), nullable=False),
        sa.Column("license", sa.Text(), nullable=False),
        sa.Column("transformation", sa.Text(), nullable=False),
        sa.Column("source_file", sa.Text(), nullable=False),
        sa.UniqueConstraint("record_pk", "role", "variant", name="uq_spectrum_role_variant"),
    )
    op.create_index("ix_spectra_record_pk", "spectra", ["record_pk"])
    op.create_table(
        "meta",
        sa.Column("key", sa.String(100), primary_key=True),
        sa.Column("value", sa.Text(), nullable=False),
    )


def downgrade() -> None:
    """Drop the tables."""
    op.drop_table("meta")
    op.drop_index("ix_spectra_record_pk", table_name="spectra")
    op.drop_table("spectra")
    op.drop_index("ix_records_record_id", table_name="records")
    op.drop_table("records")
