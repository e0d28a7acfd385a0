"""Profiles recorded by content: a content hash, a source and per-section provenance; one row per (name, content).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18

Written by hand. Until this revision a profile row was updated in place by
name, so a sweep pointed at whatever its profile's name held last. From here
on a profile is identified by its name and ``content_hash`` (the SHA-256 of
its canonical JSON) and a changed profile gets a new row; rows recorded
before keep a NULL hash (their full content was never stored, so it cannot
be hashed now). SQLite rebuilds the table (batch mode) to swap the unique
constraint; since ``sweep_profiles`` points at its rows (and SQLite's
foreign keys cannot be switched off inside the migration's transaction),
those links are set aside while the table is copied and put back after.

Downgrading keeps, per name, the newest row (highest id), points the sweeps
of the older rows of that name at it, deletes the older rows, and drops the
new columns: what revision 0002 could hold.
"""

from __future__ import annotations

from collections.abc import Callable

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def _rebuild_profiles(change: Callable[[], None]) -> None:
    """Run ``change`` (a batch alteration of ``profiles``); on SQLite with the sweeps' links set aside meanwhile."""
    bind = op.get_bind()
    if bind.dialect.name != "sqlite":
        change()
        return
    links = bind.execute(sa.text("SELECT sweep_id, profile_id FROM sweep_profiles")).all()
    op.execute("DELETE FROM sweep_profiles")
    change()
    if links:
        bind.execute(sa.text("INSERT INTO sweep_profiles (sweep_id, profile_id) VALUES (:s, :p)"),
                     [{"s": s, "p": p} for s, p in links])


def upgrade() -> None:
    """Add ``content_hash``, ``source`` and ``provenance``; unique (name, content_hash) instead of name."""
    def change() -> None:
        with op.batch_alter_table("profiles") as batch:
            batch.add_column(sa.Column("content_hash", sa.String(64), nullable=True))
            batch.add_column(sa.Column("source", sa.Text(), nullable=True))
            batch.add_column(sa.Column("provenance", sa.JSON(), nullable=True))
            batch.drop_constraint("uq_profiles_name", type_="unique")
            batch.create_unique_constraint("uq_profiles_name_content_hash", ["name", "content_hash"])

    _rebuild_profiles(change)


def downgrade() -> None:
    """Keep the newest row per profile name (sweeps re-pointed to it) and drop the new columns."""
    op.execute(
        "UPDATE sweep_profiles SET profile_id = (SELECT MAX(newer.id) FROM profiles newer JOIN profiles own "
        "ON newer.name = own.name WHERE own.id = sweep_profiles.profile_id)"
    )
    op.execute("DELETE FROM profiles WHERE id NOT IN (SELECT keep.id FROM (SELECT MAX(id) AS id FROM profiles "
               "GROUP BY name) keep)")

    def change() -> None:
        with op.batch_alter_table("profiles") as batch:
            batch.drop_constraint("uq_profiles_name_content_hash", type_="unique")
            batch.create_unique_constraint("uq_profiles_name", ["name"])
            batch.drop_column("provenance")
            batch.drop_column("source")
            batch.drop_column("content_hash")

    _rebuild_profiles(change)
