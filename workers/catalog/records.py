"""The catalog's records: the plain frozen dataclasses that go into and come out of :class:`workers.catalog.Catalog`.

:class:`ProfileInfo` and :class:`ShardPlan` describe what a new sweep needs;
:class:`SweepRecord`, :class:`ShardRecord` and :class:`ProfileRecord` are what the catalog holds, with
timestamps as aware UTC datetimes; :class:`IssuedRecipe` is a recipe issued by
a match, going in. None of them refers to SQLAlchemy.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any


@dataclass(frozen=True)
class ProfileInfo:
    """A printer profile as the catalog stores it.

    Parameters
    ----------
    name : str
        Unique profile name (the catalog updates the profile of that name).
    printer : str
        The printer kind, ``"polyjet"`` or ``"dlp"``.
    measured : bool
        Whether the materials were fitted to measurements (else illustrative defaults).
    data : dict
        The profile definition (JSON-serialisable).
    content_hash : str or None
        SHA-256 (64 hex digits) of the profile's canonical JSON; the catalog keeps one row per
        (name, content_hash). None: a profile without a hash, updated in place by name.
    source : str or None
        Where the profile comes from (a file's path, or the package).
    provenance : dict or None
        Per section (``materials.dome``...): ``{"measured": bool, "source": str, ...}``.
    """

    name: str
    printer: str
    measured: bool
    data: dict[str, Any]
    content_hash: str | None = None
    source: str | None = None
    provenance: dict[str, Any] | None = None


@dataclass(frozen=True)
class ProfileRecord:
    """A profile a sweep simulated, as the catalog holds it (:meth:`workers.catalog.Catalog.sweep_profiles`).

    Parameters
    ----------
    name, printer, measured, data, content_hash, source, provenance
        As in :class:`ProfileInfo` (``content_hash`` None for rows recorded before hashes were kept).
    """

    name: str
    printer: str
    measured: bool
    data: dict[str, Any]
    content_hash: str | None
    source: str | None
    provenance: dict[str, Any] | None

    def materials_measured(self) -> dict[str, bool]:
        """Whether each material is measured: its provenance entry's ``measured``, else the profile's flag."""
        mats = self.data.get("materials", {}) if isinstance(self.data, dict) else {}
        prov = self.provenance or {}
        return {key: bool(prov.get(f"materials.{key}", {}).get("measured", self.measured)) for key in mats}


@dataclass(frozen=True)
class ShardPlan:
    """A shard to create with a sweep.

    Parameters
    ----------
    family : str
        The gamut family (Zarr array) it belongs to, e.g. ``"polyjet_isotropic"``.
    index : int
        Shard index within the family (>= 0); (family, index) is unique in a sweep.
    tables : int
        How many BRDF tables the shard holds (>= 0).
    """

    family: str
    index: int
    tables: int


@dataclass(frozen=True)
class ShardRecord:
    """A shard as the catalog holds it.

    Parameters
    ----------
    sweep_id : int
        The sweep it belongs to.
    family, index, tables
        As in :class:`ShardPlan`.
    status : str
        One of :data:`workers.catalog.models.SHARD_STATUSES`.
    attempts : int
        How many times it was dispatched.
    error : str or None
        The last failure's message (cleared when dispatched again).
    worker : str or None
        The worker that finished or failed it last.
    started_at, finished_at : datetime or None
        Aware UTC timestamps of the last dispatch and of its end.
    seconds : float or None
        The worker's compute time of the completed attempt [s].
    """

    sweep_id: int
    family: str
    index: int
    tables: int
    status: str
    attempts: int
    error: str | None
    worker: str | None
    started_at: datetime | None
    finished_at: datetime | None
    seconds: float | None


@dataclass(frozen=True)
class SweepRecord:
    """A sweep with its progress, as the catalog holds it.

    Parameters
    ----------
    id : int
        The sweep id.
    name : str
        Its name (not unique: a sweep can be run again under the same name).
    status : str
        One of :data:`workers.catalog.models.SWEEP_STATUSES`.
    spec : dict
        The sweep specification.
    spec_hash : str
        Hash of the canonical spec (64 hex digits).
    seed : int
        The sweep's root seed.
    store_url : str
        Where its Zarr store lives.
    driver : str or None
        ``host:pid`` of the driver that ran it last.
    created_at : datetime
        Aware UTC creation time.
    started_at, finished_at : datetime or None
        Aware UTC times of the first start and of the last end (cleared on a restart).
    error : str or None
        Why it failed or was interrupted.
    profiles : list of str
        Names of the profiles it simulates, sorted.
    counts : dict of str to int
        Number of shards per status, every status of
        :data:`workers.catalog.models.SHARD_STATUSES` present.
    tables : int
        BRDF tables over all shards.
    tables_done : int
        BRDF tables in done shards.
    seconds : float
        Summed compute time of the done shards [s].
    """

    id: int
    name: str
    status: str
    spec: dict[str, Any]
    spec_hash: str
    seed: int
    store_url: str
    driver: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    error: str | None
    profiles: list[str]
    counts: dict[str, int]
    tables: int
    tables_done: int
    seconds: float

    @property
    def total_shards(self) -> int:
        """Return the number of shards over all statuses."""
        return sum(self.counts.values())

    @property
    def fraction_done(self) -> float:
        """Return the fraction of the sweep's BRDF tables that are done, in [0, 1] (0 for a sweep without tables)."""
        return self.tables_done / self.tables if self.tables else 0.0


@dataclass(frozen=True)
class IssuedRecipe:
    """A recipe issued by a match, as the catalog stores it (:meth:`workers.catalog.Catalog.add_recipes`).

    Parameters
    ----------
    recipe_id : str
        ``r_`` and 24 hex digits (:meth:`api.recipes.RecipeStore.issue`), at most 64 characters.
    request : dict
        What builds it: ``{"printer", "family", "params", "options"}`` (JSON-serialisable), ``printer`` at most 32
        and ``family`` at most 64 characters.
    created_at : datetime
        Aware time it was issued (stored in UTC).
    """

    recipe_id: str
    request: dict[str, Any]
    created_at: datetime
