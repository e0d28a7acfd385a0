"""The catalog's tables as SQLAlchemy 2 declarative models (DESIGN section 7).

========================  ==========================================================
table                     rows
========================  ==========================================================
``printers``              one per printer kind (``polyjet``, ``dlp``)
``profiles``              a printer profile: its definition as JSON, content hash, provenance
``sweeps``                a sweep: spec, status, seed, Zarr store, the driver running it
``sweep_profiles``        which profiles a sweep simulates
``shards``                one unit of work of a sweep: status, attempts, error, timings
``recipes``               a recipe issued by a match: its id and the request that builds it
========================  ==========================================================

The status columns carry CHECK constraints, so the database itself refuses a
status outside :data:`SWEEP_STATUSES` / :data:`SHARD_STATUSES`, whoever writes
it. Timestamps are timezone-aware UTC datetimes on every backend (SQLite keeps
no zone, so :class:`UTCDateTime` stores UTC and hands back aware values).

The schema is created by the Alembic revisions in ``migrations/versions``, not
by ``metadata.create_all``; a test checks that the two agree.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    Column,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: The statuses a sweep goes through: pending -> running -> completed | failed | interrupted (a resume runs it again).
SWEEP_STATUSES: tuple[str, ...] = ("pending", "running", "completed", "failed", "interrupted")
#: The statuses a sweep ends in.
SWEEP_FINAL_STATUSES: tuple[str, ...] = ("completed", "failed", "interrupted")
#: The statuses of a shard: pending -> running -> done | failed (a failed or interrupted shard is dispatched again).
SHARD_STATUSES: tuple[str, ...] = ("pending", "running", "done", "failed")

#: Constraint and index names, so that migrations (and SQLite's batch mode, which rebuilds tables) can refer to them.
NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def status_check(statuses: tuple[str, ...]) -> str:
    """Return the SQL condition that admits exactly these values of the ``status`` column.

    Parameters
    ----------
    statuses : tuple of str
        The valid values (plain lower-case words).

    Returns
    -------
    str
        ``status IN ('a', 'b', ...)``.
    """
    return "status IN (" + ", ".join(f"'{s}'" for s in statuses) + ")"


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp stored in UTC and returned timezone-aware (UTC) on every backend.

    PostgreSQL stores ``timestamp with time zone``; SQLite has no zone, so the
    UTC wall time is stored and the zone put back on reading. Naive datetimes
    are refused when writing: say which zone you mean.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        """Convert an aware datetime to UTC (naive UTC for SQLite)."""
        if value is None:
            return None
        if value.tzinfo is None or value.utcoffset() is None:
            raise ValueError(f"naive datetime {value!r} for a catalog timestamp; use an aware one, e.g. datetime.now(UTC)")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        """Return the stored timestamp as an aware UTC datetime."""
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def utc_now() -> datetime:
    """Return the current time as an aware UTC datetime."""
    return datetime.now(UTC)


class Base(DeclarativeBase):
    """Declarative base of the catalog's models; its ``metadata`` is the schema the migrations build."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {datetime: UTCDateTime(), dict[str, Any]: JSON()}


class Printer(Base):
    """A printer kind: ``polyjet`` (dome microgeometry) or ``dlp`` (greyscale microstructure)."""

    __tablename__ = "printers"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(32), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")

    profiles: Mapped[list[Profile]] = relationship(back_populates="printer")


class Profile(Base):
    """A printer profile: the printer's materials and process parameters (the profile definition as JSON).

    One row per (name, content): ``content_hash`` is the SHA-256 of the
    profile's canonical JSON (:attr:`gamut.profiles.Profile.content_hash`),
    so a profile edited between two sweeps gets a row of its own and each
    sweep keeps the very profile it simulated. ``provenance`` holds, per
    section (``materials.dome``...), whether its numbers are measured and
    where they come from; ``source`` where the profile comes from (a file's
    path, or the package). Rows recorded before revision 0003 have no hash.
    """

    __tablename__ = "profiles"
    __table_args__ = (UniqueConstraint("name", "content_hash"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    printer_id: Mapped[int] = mapped_column(ForeignKey("printers.id"))
    measured: Mapped[bool] = mapped_column(default=False)
    data: Mapped[dict[str, Any]] = mapped_column(JSON)
    content_hash: Mapped[str | None] = mapped_column(String(64))
    source: Mapped[str | None] = mapped_column(Text)
    provenance: Mapped[dict[str, Any] | None] = mapped_column(JSON)

    printer: Mapped[Printer] = relationship(back_populates="profiles")


sweep_profiles = Table(
    "sweep_profiles",
    Base.metadata,
    Column("sweep_id", ForeignKey("sweeps.id", ondelete="CASCADE"), primary_key=True),
    Column("profile_id", ForeignKey("profiles.id"), primary_key=True),
)


class Sweep(Base):
    """A sweep over microgeometry settings, simulated shard by shard into one Zarr store."""

    __tablename__ = "sweeps"
    __table_args__ = (CheckConstraint(status_check(SWEEP_STATUSES), name="status"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), default="pending")
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    spec_hash: Mapped[str] = mapped_column(String(64))
    seed: Mapped[int] = mapped_column(BigInteger)
    store_url: Mapped[str] = mapped_column(Text)
    driver: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utc_now)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    error: Mapped[str | None] = mapped_column(Text)

    profiles: Mapped[list[Profile]] = relationship(secondary=sweep_profiles, order_by=Profile.name)
    shards: Mapped[list[Shard]] = relationship(back_populates="sweep", cascade="all, delete-orphan", passive_deletes=True)


class Shard(Base):
    """One shard of a sweep: a block of ``tables`` BRDF tables of one family, written by one task."""

    __tablename__ = "shards"
    __table_args__ = (
        UniqueConstraint("sweep_id", "family", "index"),
        Index(None, "sweep_id", "status"),
        CheckConstraint(status_check(SHARD_STATUSES), name="status"),
        CheckConstraint("attempts >= 0", name="attempts"),
        CheckConstraint("tables >= 0", name="tables"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    sweep_id: Mapped[int] = mapped_column(ForeignKey("sweeps.id", ondelete="CASCADE"))
    family: Mapped[str] = mapped_column(String(64))
    index: Mapped[int] = mapped_column(Integer)
    tables: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text)
    worker: Mapped[str | None] = mapped_column(Text)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    seconds: Mapped[float | None] = mapped_column(Float)

    sweep: Mapped[Sweep] = relationship(back_populates="shards")


class Recipe(Base):
    """A recipe issued by a match (:mod:`api.recipes`): its id and the request that builds it.

    ``request`` is ``{"printer", "family", "params", "options"}`` as
    :func:`gamut.recipes.make_recipe` takes it; ``recipe_id`` is ``r_`` and
    24 hex digits of its hash, so a row is written once and never changed.
    ``printer`` and ``family`` repeat the request's, for queries.
    """

    __tablename__ = "recipes"

    recipe_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    printer: Mapped[str] = mapped_column(String(32))
    family: Mapped[str] = mapped_column(String(64))
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utc_now)
