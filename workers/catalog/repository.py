"""The catalog repository: the one interface the rest of gamut uses to read and write sweeps and issued recipes.

:class:`Catalog` hides SQLAlchemy behind plain frozen dataclasses
(:class:`ProfileInfo`, :class:`ShardPlan`, :class:`IssuedRecipe` going in;
:class:`SweepRecord`, :class:`ShardRecord` coming out). Every method is one short transaction: it
commits as a whole or not at all, so a caller killed mid-call (SIGKILL
included) never leaves half a write; the database rolls the open transaction
back.

The sweep driver writes sweeps (one process); the API and the CLI read them.
Every API worker process writes the recipes it issues; the same id from two
workers is stored once (:meth:`Catalog.add_recipes`). Statuses are
checked here (a :class:`CatalogError` naming the value) and again by the
database's CHECK constraints.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from alembic.util import CommandError
from sqlalchemy import Engine, func, insert, select, tuple_, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import InterfaceError, OperationalError, ProgrammingError, SQLAlchemyError
from sqlalchemy.orm import Session
from sqlalchemy.sql.dml import ReturningInsert

from workers.catalog import migrate as _migrate
from workers.catalog.engine import create_catalog_engine, database_error, driver_message, mask_url, parse_url, writer
from workers.catalog.errors import CatalogError, NotFoundError
from workers.catalog.models import (
    SHARD_STATUSES,
    SWEEP_FINAL_STATUSES,
    Base,
    Printer,
    Profile,
    Recipe,
    Shard,
    Sweep,
    utc_now,
)
from workers.catalog.records import IssuedRecipe, ProfileInfo, ProfileRecord, ShardPlan, ShardRecord, SweepRecord

__all__ = [
    "Catalog",
    "CatalogError",
    "IssuedRecipe",
    "NotFoundError",
    "ProfileInfo",
    "ProfileRecord",
    "ShardPlan",
    "ShardRecord",
    "SweepRecord",
]

logger = logging.getLogger(__name__)

#: The printer kinds the catalog knows, with the description stored in ``printers``.
PRINTERS: dict[str, str] = {
    "polyjet": "PolyJet multi-material printer: glossy faceted domes on a matte base (Rouiller et al. 2013)",
    "dlp": "DLP resin printer: greyscale exposure of the top layer as sub-voxel relief (Luongo et al. 2020)",
}


def _check_status(status: str, valid: tuple[str, ...], what: str) -> None:
    if status not in valid:
        raise CatalogError(f"{what} status {status!r} is not one of {', '.join(valid)}")


class Catalog:
    """The gamut catalog: printers, profiles, sweeps and their shards in a SQL database.

    Parameters
    ----------
    url : str
        SQLAlchemy URL of the database (see :mod:`workers.catalog.engine`):
        SQLite by default, PostgreSQL in deployment.
    migrate : bool
        Upgrade the schema to the newest revision on opening (idempotent).
        Without it, no connection is opened until the first call.

    Attributes
    ----------
    url : str
        The URL with its password masked.

    Raises
    ------
    CatalogError
        If the URL is malformed, or (with ``migrate``) the database cannot be
        reached or migrated; the message names the masked URL and what to check.
    """

    def __init__(self, url: str = "sqlite:///gamut.db", *, migrate: bool = True) -> None:
        self.url: str = mask_url(parse_url(url))
        self._engine: Engine = create_catalog_engine(url)
        self._writer: Engine = writer(self._engine)  # the same pool; its transactions begin as writes
        if migrate:
            try:
                _migrate.upgrade(self._engine)
            except SQLAlchemyError as exc:
                self._engine.dispose()
                raise database_error(exc, self.url, "open the catalog") from exc
            except CommandError as exc:  # e.g. the database is at a revision this code does not know
                self._engine.dispose()
                raise CatalogError(f"cannot migrate the catalog {self.url}: {exc}; is gamut older than the database?") from exc

    def __repr__(self) -> str:
        return f"Catalog({self.url!r})"

    # -- plumbing ------------------------------------------------------------------------------

    @contextmanager
    def _transaction(self, doing: str, hint: str = "", *, write: bool = False) -> Iterator[Session]:
        """Yield a session inside one transaction, committed on success, rolled back on any error.

        ``write``: the transaction writes, so on SQLite it takes the write lock when it begins
        (:func:`workers.catalog.engine.writer`) and waits for it up to the busy timeout.

        Errors from the database become :class:`CatalogError`: an unreachable
        database, a missing schema or missing rights with what to check, a
        refused statement (constraint violation...) with the driver's reason
        and ``hint``.
        """
        try:
            engine = self._writer if write else self._engine
            with Session(engine, expire_on_commit=False) as session, session.begin():
                yield session
        except (OperationalError, InterfaceError, ProgrammingError) as exc:
            raise database_error(exc, self.url, doing) from exc
        except SQLAlchemyError as exc:
            reason = driver_message(exc)
            raise CatalogError(f"cannot {doing} in {self.url}: {reason}; the transaction was rolled back{hint}") from exc

    def _sweep(self, session: Session, sweep_id: int) -> Sweep:
        sweep = session.get(Sweep, sweep_id)
        if sweep is None:
            raise NotFoundError(f"no sweep {sweep_id} in {self.url}")
        return sweep

    def _shard(self, session: Session, sweep_id: int, family: str, index: int) -> Shard:
        self._sweep(session, sweep_id)
        shard = session.scalars(
            select(Shard).where(Shard.sweep_id == sweep_id, Shard.family == family, Shard.index == index)
        ).one_or_none()
        if shard is None:
            raise NotFoundError(f"no shard {family}[{index}] in sweep {sweep_id} in {self.url}")
        return shard

    def _shard_ids(self, session: Session, sweep_id: int, keys: set[tuple[str, int]]) -> list[int]:
        """Return the row ids of a sweep's shards ``(family, index)``; NotFoundError naming any the sweep lacks."""
        found = session.execute(
            select(Shard.id, Shard.family, Shard.index).where(
                Shard.sweep_id == sweep_id, tuple_(Shard.family, Shard.index).in_(sorted(keys))
            )
        ).all()
        missing = keys - {(family, index) for _, family, index in found}
        if missing:
            listed = ", ".join(f"{f}[{i}]" for f, i in sorted(missing))
            raise NotFoundError(f"no shard {listed} in sweep {sweep_id} in {self.url}")
        return [shard_id for shard_id, _, _ in found]

    def ping(self) -> None:
        """Check that the database answers and holds the catalog's tables.

        Raises
        ------
        CatalogError
            If it does not (the message says why).
        """
        with self._transaction("reach the catalog") as session:
            session.execute(select(func.count()).select_from(Sweep))

    def dispose(self) -> None:
        """Close the engine's pooled connections (the catalog can still be used; it reconnects)."""
        self._engine.dispose()

    # -- writes ---------------------------------------------------------------------------------

    def create_sweep(
        self,
        *,
        name: str,
        spec: dict[str, Any],
        spec_hash: str,
        seed: int,
        store_url: str,
        profiles: list[ProfileInfo],
        shards: list[ShardPlan],
    ) -> int:
        """Create a pending sweep and its pending shards, in one transaction.

        Printers are upserted by name; a profile with a ``content_hash`` is
        found by (name, content_hash) and added when new, so every sweep keeps
        the very profile it simulated (a profile without a hash is updated in
        place by name: its printer, ``measured`` flag and data). Any failure rolls everything
        back: no printer, profile, sweep or shard row of this call remains.

        Parameters
        ----------
        name : str
            The sweep's name.
        spec : dict
            The sweep specification (JSON-serialisable).
        spec_hash : str
            Hash of the canonical spec (at most 64 characters).
        seed : int
            The sweep's root seed (64-bit signed).
        store_url : str
            Where its Zarr store lives.
        profiles : list of ProfileInfo
            The profiles it simulates (distinct names).
        shards : list of ShardPlan
            Its shards; (family, index) must be unique.

        Returns
        -------
        int
            The new sweep's id.

        Raises
        ------
        CatalogError
            For an unknown printer, a repeated profile name, a negative index or
            table count, a repeated (family, index) or any database error.
        """
        _check_plan(name, spec_hash, seed, profiles, shards)
        with self._transaction(f"create sweep {name!r}", hint=_duplicate_hint(shards), write=True) as session:
            rows = _upsert_profiles(session, profiles)
            sweep = Sweep(name=name, status="pending", spec=spec, spec_hash=spec_hash, seed=seed, store_url=store_url)
            sweep.profiles = rows
            session.add(sweep)
            session.flush()
            _insert_shards(session, sweep.id, shards)
            sweep_id = sweep.id
        logger.info("catalog %s: created sweep %d %r with %d shards", self.url, sweep_id, name, len(shards))
        return sweep_id

    def delete_sweep(self, sweep_id: int) -> None:
        """Delete a sweep with its shards and profile links (its profiles and printers stay), in one transaction.

        For a sweep whose recording could not be completed (:func:`workers.driver.record_sweep`).

        Raises
        ------
        NotFoundError
            For an unknown sweep.
        """
        with self._transaction(f"delete sweep {sweep_id}", write=True) as session:
            session.delete(self._sweep(session, sweep_id))
        logger.info("catalog %s: deleted sweep %d", self.url, sweep_id)

    def start_sweep(self, sweep_id: int, driver: str) -> None:
        """Mark a sweep running under a driver (a restart keeps the first ``started_at``).

        Parameters
        ----------
        sweep_id : int
            The sweep.
        driver : str
            ``host:pid`` of the driver process.

        Raises
        ------
        NotFoundError
            For an unknown sweep.
        """
        with self._transaction(f"start sweep {sweep_id}", write=True) as session:
            sweep = self._sweep(session, sweep_id)
            sweep.status = "running"
            sweep.driver = driver
            if sweep.started_at is None:
                sweep.started_at = utc_now()
            sweep.finished_at = None
            sweep.error = None

    def shards_dispatched(self, sweep_id: int, keys: list[tuple[str, int]]) -> None:
        """Mark shards running, in one transaction: attempts + 1, ``started_at`` now, last error and end cleared.

        Parameters
        ----------
        sweep_id : int
            The sweep.
        keys : list of (str, int)
            The (family, index) of each dispatched shard.

        Raises
        ------
        NotFoundError
            For an unknown sweep or shard (then no shard is changed).
        """
        wanted = set(keys)
        with self._transaction(f"dispatch shards of sweep {sweep_id}", write=True) as session:
            self._sweep(session, sweep_id)
            if not wanted:
                return
            ids = self._shard_ids(session, sweep_id, wanted)
            session.execute(
                update(Shard)
                .where(Shard.id.in_(ids))
                .values(
                    status="running",
                    attempts=Shard.attempts + 1,
                    started_at=utc_now(),
                    finished_at=None,
                    seconds=None,
                    error=None,
                ),
                execution_options={"synchronize_session": False},
            )

    def shard_done(self, sweep_id: int, family: str, index: int, *, seconds: float, worker: str | None) -> None:
        """Mark a shard done (its tables are written), ``finished_at`` now.

        Parameters
        ----------
        sweep_id, family, index
            The shard.
        seconds : float
            The worker's compute time [s], finite and >= 0.
        worker : str or None
            The worker that wrote it.

        Raises
        ------
        NotFoundError
            For an unknown sweep or shard.
        CatalogError
            For a negative or non-finite ``seconds``.
        """
        if not (math.isfinite(seconds) and seconds >= 0):
            raise CatalogError(f"shard {family}[{index}]: seconds must be finite and >= 0 (got {seconds!r})")
        with self._transaction(f"mark shard {family}[{index}] of sweep {sweep_id} done", write=True) as session:
            shard = self._shard(session, sweep_id, family, index)
            shard.status = "done"
            shard.finished_at = utc_now()
            shard.seconds = float(seconds)
            shard.worker = worker
            shard.error = None

    def shard_failed(self, sweep_id: int, family: str, index: int, *, error: str, worker: str | None = None) -> None:
        """Mark a shard failed with its error, ``finished_at`` now.

        Parameters
        ----------
        sweep_id, family, index
            The shard.
        error : str
            What went wrong (shown in the sweep's progress).
        worker : str or None
            The worker it failed on, if known.

        Raises
        ------
        NotFoundError
            For an unknown sweep or shard.
        """
        with self._transaction(f"mark shard {family}[{index}] of sweep {sweep_id} failed", write=True) as session:
            shard = self._shard(session, sweep_id, family, index)
            shard.status = "failed"
            shard.finished_at = utc_now()
            shard.seconds = None
            shard.error = error
            shard.worker = worker

    def reopen_shards(self, sweep_id: int, keys: list[tuple[str, int]], reason: str) -> None:
        """Mark shards pending again with ``reason`` as their error, and their sweep failed, in one transaction.

        For shards recorded done whose data turned out missing or damaged (``gamut sweep verify --repair``):
        a resume computes them again. A sweep being run is left running.

        Raises
        ------
        NotFoundError
            For an unknown sweep or shard (then nothing is changed).
        """
        wanted = set(keys)
        with self._transaction(f"reopen shards of sweep {sweep_id}", write=True) as session:
            sweep = self._sweep(session, sweep_id)
            if not wanted:
                return
            ids = self._shard_ids(session, sweep_id, wanted)
            session.execute(
                update(Shard)
                .where(Shard.id.in_(ids))
                .values(status="pending", finished_at=None, seconds=None, worker=None, error=reason),
                execution_options={"synchronize_session": False},
            )
            if sweep.status != "running":
                sweep.status = "failed"
                sweep.error = f"{len(ids)} units to compute again: {reason}"

    def finish_sweep(self, sweep_id: int, status: str, error: str | None = None) -> None:
        """End a sweep: ``completed``, ``failed`` or ``interrupted``, ``finished_at`` now.

        Parameters
        ----------
        sweep_id : int
            The sweep.
        status : str
            One of :data:`workers.catalog.models.SWEEP_FINAL_STATUSES`.
        error : str or None
            Why it failed or was interrupted.

        Raises
        ------
        CatalogError
            For another status.
        NotFoundError
            For an unknown sweep.
        """
        _check_status(status, SWEEP_FINAL_STATUSES, "final sweep")
        with self._transaction(f"finish sweep {sweep_id}", write=True) as session:
            sweep = self._sweep(session, sweep_id)
            sweep.status = status
            sweep.finished_at = utc_now()
            sweep.error = error

    def add_recipes(self, rows: Iterable[IssuedRecipe]) -> int:
        """Record issued recipes in one transaction; an id the catalog holds already is left as it is.

        Safe against another process adding the same ids at the same time
        (``INSERT ... ON CONFLICT DO NOTHING`` on SQLite and PostgreSQL): the
        first write of an id wins, and since an id is the hash of its request,
        every write of it holds the same request.

        Parameters
        ----------
        rows : iterable of IssuedRecipe
            The recipes; an id repeated among them is stored once (its first row).

        Returns
        -------
        int
            How many of them were new to the catalog.

        Raises
        ------
        CatalogError
            For an id, printer or family too long for its column (then nothing
            is written), a database other than SQLite or PostgreSQL, or any
            database error (nothing is written; the caller may retry the rows).
        """
        values: dict[str, dict[str, Any]] = {}
        for row in rows:
            printer, family = str(row.request["printer"]), str(row.request["family"])
            _check_length("recipe id", row.recipe_id, 64)
            _check_length(f"recipe {row.recipe_id} printer", printer, 32)
            _check_length(f"recipe {row.recipe_id} family", family, 64)
            values.setdefault(row.recipe_id, {"recipe_id": row.recipe_id, "printer": printer, "family": family,
                                              "request": row.request, "created_at": row.created_at})
        if not values:
            return 0
        with self._transaction(f"record {len(values)} issued recipes", write=True) as session:
            statement = _insert_new_recipes(session.get_bind().dialect.name, self.url)
            added = len(session.execute(statement, list(values.values())).all())
        logger.debug("catalog %s: %d of %d issued recipes were new", self.url, added, len(values))
        return added

    # -- reads ----------------------------------------------------------------------------------

    def recipe_request(self, recipe_id: str) -> dict[str, Any] | None:
        """Return the request that builds an issued recipe (:class:`IssuedRecipe`), ``None`` for an unknown id.

        Parameters
        ----------
        recipe_id : str
            The recipe's id.

        Returns
        -------
        dict or None
            ``{"printer", "family", "params", "options"}`` as issued.
        """
        with self._transaction(f"read recipe {recipe_id!r}") as session:
            request: dict[str, Any] | None = session.scalar(select(Recipe.request).where(Recipe.recipe_id == recipe_id))
            return request

    def get_sweep(self, sweep_id: int) -> SweepRecord:
        """Return a sweep with its progress.

        Parameters
        ----------
        sweep_id : int
            The sweep.

        Returns
        -------
        SweepRecord
            The sweep, its profiles and its shard counts.

        Raises
        ------
        NotFoundError
            For an unknown sweep.
        """
        with self._transaction(f"read sweep {sweep_id}") as session:
            sweep = self._sweep(session, sweep_id)
            return self._records(session, [sweep])[0]

    def sweep_profiles(self, sweep_id: int) -> list[ProfileRecord]:
        """Return the profiles sweep ``sweep_id`` simulated, by name, with their content hash and provenance.

        Raises
        ------
        NotFoundError
            For an unknown sweep.
        """
        with self._transaction(f"read the profiles of sweep {sweep_id}") as session:
            sweep = self._sweep(session, sweep_id)
            return [ProfileRecord(name=p.name, printer=p.printer.name, measured=p.measured, data=p.data,
                                  content_hash=p.content_hash, source=p.source, provenance=p.provenance)
                    for p in sweep.profiles]

    def list_sweeps(self) -> list[SweepRecord]:
        """Return every sweep with its progress, newest first.

        Returns
        -------
        list of SweepRecord
            Ordered by creation time, then id, descending.
        """
        with self._transaction("list sweeps") as session:
            sweeps = list(session.scalars(select(Sweep).order_by(Sweep.created_at.desc(), Sweep.id.desc())))
            return self._records(session, sweeps)

    def shards(self, sweep_id: int, status: str | None = None) -> list[ShardRecord]:
        """Return a sweep's shards, ordered by (family, index).

        Parameters
        ----------
        sweep_id : int
            The sweep.
        status : str, optional
            Only shards in this status (one of :data:`workers.catalog.models.SHARD_STATUSES`).

        Returns
        -------
        list of ShardRecord
            The shards.

        Raises
        ------
        NotFoundError
            For an unknown sweep.
        CatalogError
            For an unknown status.
        """
        if status is not None:
            _check_status(status, SHARD_STATUSES, "shard")
        with self._transaction(f"read shards of sweep {sweep_id}") as session:
            self._sweep(session, sweep_id)
            query = select(Shard).where(Shard.sweep_id == sweep_id).order_by(Shard.family, Shard.index)
            if status is not None:
                query = query.where(Shard.status == status)
            return [_shard_record(s) for s in session.scalars(query)]

    def _records(self, session: Session, sweeps: list[Sweep]) -> list[SweepRecord]:
        """Build the records of some sweeps with two grouped queries (shard statistics, profile names)."""
        if not sweeps:
            return []
        ids = [s.id for s in sweeps]
        stats: dict[int, dict[str, tuple[int, int, float]]] = {i: {} for i in ids}
        rows = session.execute(
            select(Shard.sweep_id, Shard.status, func.count(), func.coalesce(func.sum(Shard.tables), 0),
                   func.coalesce(func.sum(Shard.seconds), 0.0))
            .where(Shard.sweep_id.in_(ids))
            .group_by(Shard.sweep_id, Shard.status)
        ).all()
        for sweep_id, status, count, tables, seconds in rows:
            stats[sweep_id][status] = (int(count), int(tables), float(seconds))
        names: dict[int, list[str]] = {i: [] for i in ids}
        for sweep_id, profile in session.execute(
            select(Sweep.id, Profile.name).join(Sweep.profiles).where(Sweep.id.in_(ids)).order_by(Profile.name)
        ):
            names[sweep_id].append(profile)
        records = []
        for s in sweeps:
            by_status = stats[s.id]
            done = by_status.get("done", (0, 0, 0.0))
            records.append(
                SweepRecord(
                    id=s.id,
                    name=s.name,
                    status=s.status,
                    spec=s.spec,
                    spec_hash=s.spec_hash,
                    seed=s.seed,
                    store_url=s.store_url,
                    driver=s.driver,
                    created_at=s.created_at,
                    started_at=s.started_at,
                    finished_at=s.finished_at,
                    error=s.error,
                    profiles=names[s.id],
                    counts={status: by_status.get(status, (0, 0, 0.0))[0] for status in SHARD_STATUSES},
                    tables=sum(t for _, t, _ in by_status.values()),
                    tables_done=done[1],
                    seconds=done[2],
                )
            )
        return records


def _insert_new_recipes(backend: str, url: str) -> ReturningInsert[tuple[str]]:
    """Return ``INSERT INTO recipes ... ON CONFLICT (recipe_id) DO NOTHING RETURNING recipe_id`` for the backend.

    A Core statement on the table (not the ORM entity): a batch of 256 rows costs half the time.
    """
    table = Base.metadata.tables[Recipe.__tablename__]
    if backend == "postgresql":
        return postgresql.insert(table).on_conflict_do_nothing(index_elements=["recipe_id"]).returning(table.c.recipe_id)
    if backend == "sqlite":
        return sqlite.insert(table).on_conflict_do_nothing(index_elements=["recipe_id"]).returning(table.c.recipe_id)
    raise CatalogError(f"cannot record recipes in a {backend} catalog ({url}); use SQLite or PostgreSQL")


def _check_plan(name: str, spec_hash: str, seed: int, profiles: list[ProfileInfo], shards: list[ShardPlan]) -> None:
    """Refuse, before writing anything, what either backend would refuse (SQLite does not enforce lengths)."""
    _check_length("sweep name", name, 200)
    _check_length("spec_hash", spec_hash, 64)
    if not -(2**63) <= seed < 2**63:
        raise CatalogError(f"seed {seed} does not fit a signed 64-bit column; reduce it, e.g. seed % 2**63")
    names = [p.name for p in profiles]
    if len(set(names)) != len(names):
        raise CatalogError(f"profile names repeat in {names}; give each profile once")
    for p in profiles:
        _check_length("profile name", p.name, 128)
        if p.content_hash is not None and (len(p.content_hash) != 64 or any(c not in "0123456789abcdef" for c in p.content_hash)):
            raise CatalogError(f"profile {p.name!r}: content_hash must be 64 lower-case hex digits, got {p.content_hash!r}")
        if p.printer not in PRINTERS:
            raise CatalogError(f"profile {p.name!r}: printer {p.printer!r} is not one of {', '.join(PRINTERS)}")
    for plan in shards:
        _check_length("shard family", plan.family, 64)
        if plan.index < 0 or plan.tables < 0:
            got = f"got {plan.index}, {plan.tables}"
            raise CatalogError(f"shard {plan.family}[{plan.index}]: index and tables must be >= 0 ({got})")


def _check_length(what: str, value: str, limit: int) -> None:
    if not value or len(value) > limit:
        raise CatalogError(f"{what} {value!r} must have 1 to {limit} characters")


def _upsert_profiles(session: Session, profiles: list[ProfileInfo]) -> list[Profile]:
    """Find or add profiles by (name, content_hash), updating hash-less ones by name; return the rows in the given order."""
    printers = {p.name: p for p in session.scalars(select(Printer).where(Printer.name.in_({p.printer for p in profiles})))}
    for kind in sorted({p.printer for p in profiles} - set(printers)):
        printers[kind] = Printer(name=kind, description=PRINTERS[kind])
        session.add(printers[kind])
    existing = {(p.name, p.content_hash): p
                for p in session.scalars(select(Profile).where(Profile.name.in_([p.name for p in profiles])))}
    rows = []
    for info in profiles:
        row = existing.get((info.name, info.content_hash))
        if row is None:
            row = Profile(name=info.name, content_hash=info.content_hash)
            session.add(row)
        elif info.content_hash is not None:  # the same content: nothing to update
            rows.append(row)
            continue
        row.printer = printers[info.printer]
        row.measured = info.measured
        row.data = info.data
        row.source = info.source
        row.provenance = info.provenance
        rows.append(row)
    session.flush()
    return rows


def _insert_shards(session: Session, sweep_id: int, shards: list[ShardPlan]) -> None:
    """Insert a new sweep's shards, pending with no attempts, as one bulk INSERT."""
    if shards:
        session.execute(
            insert(Shard),
            [
                {"sweep_id": sweep_id, "family": p.family, "index": p.index, "tables": p.tables, "status": "pending",
                 "attempts": 0}
                for p in shards
            ],
        )


def _shard_record(shard: Shard) -> ShardRecord:
    return ShardRecord(
        sweep_id=shard.sweep_id,
        family=shard.family,
        index=shard.index,
        tables=shard.tables,
        status=shard.status,
        attempts=shard.attempts,
        error=shard.error,
        worker=shard.worker,
        started_at=shard.started_at,
        finished_at=shard.finished_at,
        seconds=shard.seconds,
    )


def _duplicate_hint(shards: list[ShardPlan]) -> str:
    """Name the (family, index) pairs that repeat in a shard plan, for the message of a refused create_sweep."""
    counts = Counter((s.family, s.index) for s in shards)
    repeated = sorted(key for key, n in counts.items() if n > 1)
    if not repeated:
        return ""
    return "; shards repeat: " + ", ".join(f"{f}[{i}]" for f, i in repeated) + " (give each (family, index) once)"
