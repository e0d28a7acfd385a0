"""Recipes issued by matches: one row per recipe id with the request that builds it.

Revision ID: 0002
Revises: 0001
Create Date: 2025-06-01

Written by hand. Until this revision the API kept each issued recipe as a
``<recipes folder>/<id>/request.json`` file; those files are not imported
here (the API still reads them for ids it does not find in this table).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Create the ``recipes`` table."""
    op.create_table(
        "recipes",
        sa.Column("recipe_id", sa.String(64), nullable=False),
        sa.Column("printer", sa.String(32), nullable=False),
        sa.Column("family", sa.String(64), nullable=False),
        sa.Column("request", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("recipe_id", name="pk_recipes"),
    )


def downgrade() -> None:
    """Drop the ``recipes`` table (the issued recipe ids stop resolving unless a request.json file holds them)."""
    op.drop_table("recipes")
