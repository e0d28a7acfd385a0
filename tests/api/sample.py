"""A sample sweep for the catalog and API tests: two profiles, four shards out of order, a 64-bit seed."""

from __future__ import annotations

from sqlalchemy import Engine, func, select

from workers.catalog import Catalog, ProfileInfo, ShardPlan
from workers.catalog.models import Base

PROFILES = [
    ProfileInfo(name="vero-tango", printer="polyjet", measured=True, data={"dome_radius_mm": 2.0, "facets": 1000}),
    ProfileInfo(name="resin-default", printer="dlp", measured=False, data={"layer_um": 18.0, "alpha_um": 17.71}),
]
# deliberately out of (family, index) order
SHARDS = [
    ShardPlan(family="polyjet_isotropic", index=1, tables=4),
    ShardPlan(family="dlp_noise", index=0, tables=6),
    ShardPlan(family="polyjet_isotropic", index=0, tables=4),
    ShardPlan(family="polyjet_isotropic", index=2, tables=2),
]
SEED = 2**40 + 3  # needs a 64-bit column


def new_sweep(catalog: Catalog, name: str = "sweep", shards: list[ShardPlan] | None = None,
              profiles: list[ProfileInfo] | None = None) -> int:
    return catalog.create_sweep(
        name=name,
        spec={"families": ["polyjet_isotropic", "dlp_noise"], "m": [1, 10, 100]},
        spec_hash="a" * 64,
        seed=SEED,
        store_url="file:///tmp/gamut.zarr",
        profiles=PROFILES if profiles is None else profiles,
        shards=SHARDS if shards is None else shards,
    )


def row_counts(engine: Engine) -> dict[str, int]:
    """Rows in every catalog table."""
    with engine.connect() as conn:
        return {name: conn.execute(select(func.count()).select_from(table)).scalar_one()
                for name, table in Base.metadata.tables.items()}
