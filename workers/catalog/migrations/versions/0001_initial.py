"""Initial catalog schema: printers, profiles, sweeps, their profiles, shards.

Revision ID: 0001
Revises:
Create Date: 2025-01-01

Written by hand. Constraint names are wrapped in ``op.f`` because the
metadata's naming convention would otherwise prefix CHECK names a second time.
The status lists are spelt out here rather than imported from
the models, so that this revision keeps meaning what it meant when a later one
changes them.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

_SWEEP_STATUSES = ("pending", "running", "completed", "failed", "interrupted")
_SHARD_STATUSES = ("pending", "running", "done", "failed")


def _in(statuses: tuple[str, ...]) -> str:
    return "status IN (" + ", ".join(f"'{s}'" for s in statuses) + ")"


def upgrade() -> None:
    """Create the five catalog tables."""
    op.create_table(
        "printers",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(32), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_printers"),
        sa.UniqueConstraint("name", name="uq_printers_name"),
    )
    op.create_table(
        "profiles",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(128), nullable=False),
        sa.Column("printer_id", sa.Integer(), nullable=False),
        sa.Column("measured", sa.Boolean(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(["printer_id"], ["printers.id"], name="fk_profiles_printer_id_printers"),
        sa.PrimaryKeyConstraint("id", name="pk_profiles"),
        sa.UniqueConstraint("name", name="uq_profiles_name"),
    )
    op.create_table(
        "sweeps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("spec_hash", sa.String(64), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("store_url", sa.Text(), nullable=False),
        sa.Column("driver", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.CheckConstraint(_in(_SWEEP_STATUSES), name=op.f("ck_sweeps_status")),
        sa.PrimaryKeyConstraint("id", name="pk_sweeps"),
    )
    op.create_table(
        "sweep_profiles",
        sa.Column("sweep_id", sa.Integer(), nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["sweep_id"], ["sweeps.id"], name="fk_sweep_profiles_sweep_id_sweeps", ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["profile_id"], ["profiles.id"], name="fk_sweep_profiles_profile_id_profiles"),
        sa.PrimaryKeyConstraint("sweep_id", "profile_id", name="pk_sweep_profiles"),
    )
    op.create_table(
        "shards",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("sweep_id", sa.Integer(), nullable=False),
        sa.Column("family", sa.String(64), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("tables", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("worker", sa.Text(), nullable=True),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("seconds", sa.Float(), nullable=True),
        sa.CheckConstraint(_in(_SHARD_STATUSES), name=op.f("ck_shards_status")),
        sa.CheckConstraint("attempts >= 0", name=op.f("ck_shards_attempts")),
        sa.CheckConstraint("tables >= 0", name=op.f("ck_shards_tables")),
        sa.ForeignKeyConstraint(["sweep_id"], ["sweeps.id"], name="fk_shards_sweep_id_sweeps", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name="pk_shards"),
        sa.UniqueConstraint("sweep_id", "family", "index", name="uq_shards_sweep_id_family_index"),
    )
    op.create_index("ix_shards_sweep_id_status", "shards", ["sweep_id", "status"])


def downgrade() -> None:
    """Drop the five catalog tables."""
    op.drop_index("ix_shards_sweep_id_status", table_name="shards")
    op.drop_table("shards")
    op.drop_table("sweep_profiles")
    op.drop_table("sweeps")
    op.drop_table("profiles")
    op.drop_table("printers")
