"""The gamut catalog (DESIGN section 7): printers, profiles, sweeps, shards and issued recipes in SQL.

SQLite by default, PostgreSQL by URL; the schema is kept by Alembic migrations
shipped in this package (:mod:`workers.catalog.migrate`). The rest of gamut uses
only :class:`Catalog` and its records.
"""

from workers.catalog.repository import (
    Catalog,
    CatalogError,
    IssuedRecipe,
    NotFoundError,
    ProfileInfo,
    ProfileRecord,
    ShardPlan,
    ShardRecord,
    SweepRecord,
)

__all__ = [
    "Catalog", "CatalogError", "IssuedRecipe", "NotFoundError", "ProfileInfo", "ProfileRecord", "ShardPlan", "ShardRecord",
    "SweepRecord",
]
