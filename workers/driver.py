"""The sweep driver: plan, record, dispatch to Dask, collect; and resume (DESIGN sections 2 and 7).

Recording and executing are apart. :func:`record_sweep` validates
everything first (spec, shard alignment, the store location), claims the new
store (:func:`workers.store.claim_store`: of two sweeps into one new store,
one wins and the other is refused before it records anything), records the
sweep and all its units in the catalog in one transaction, creates the
store's arrays and returns the sweep's id. :func:`resume_sweep` executes a
recorded sweep by id: it submits one Dask task per unit not recorded as
done (every unit of a new sweep). :func:`run_sweep` is the two in a row;
the HTTP service records in the request and executes in the background.

As each task finishes the driver -- never a worker -- commits the unit's
catalog row: "done" is a row committed after the write, never the
existence of a chunk. A task that raises is retried ``spec.retries`` times
by Dask; one whose worker dies is rescheduled by Dask up to
``distributed.scheduler.allowed-failures`` times, then ends as
``KilledWorker``; either way the unit is recorded as failed with the error
and the other units go on. The metadata is consolidated at the end.

:func:`resume_sweep` computes only the units not recorded as done (after
a crash, an interrupt, or failures), into the same store; since tasks are
idempotent, a unit that was written but not recorded is simply written again
with the same bytes.

Clusters: ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``) connects to a
running one; without it an embedded ``LocalCluster`` of ``workers``
processes (default: one per core) with one task slot each is started and
closed. Workers only need the store; the catalog is the driver's.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from gamut.errors import GamutError
from workers.layout import WorkUnit, check_units_own_shards, work_units
from workers.spec import SweepSpec, parse_spec
from workers.store import (
    FORMAT,
    absolute_location,
    check_new_store,
    claim_store,
    consolidate_store,
    create_gamut,
    release_claim,
    remove_partials,
    store_attrs,
)

log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]
WAIT_FOR_WORKERS_S = 120


class SweepError(GamutError):
    """A sweep cannot be started or resumed (the message says why and what to do)."""


@dataclass(frozen=True)
class SweepOutcome:
    """The result of running or resuming a sweep.

    Attributes
    ----------
    sweep_id : int
    status : str
        ``completed`` (every unit done) or ``failed`` (some failed; resume to retry them).
    computed : int
        Units computed by this call.
    failed : list of (family, index, error)
    tables : int
        Tables computed by this call.
    seconds : float [s]
        Wall time of the dispatch, from the first submit to the last result.
    task_seconds : float [s]
        Sum of the tasks' own wall times on their workers.
    workers : int
        Workers of the cluster at the start.
    store : str
    """

    sweep_id: int
    status: str
    computed: int
    failed: list[tuple[str, int, str]]
    tables: int
    seconds: float
    task_seconds: float
    workers: int
    store: str
    results: list[Any] = field(default_factory=list, repr=False)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (what the CLI prints)."""
        return {
            "sweep_id": self.sweep_id, "status": self.status, "store": self.store, "units_computed": self.computed,
            "tables_computed": self.tables, "failed": [{"family": f, "index": i, "error": e} for f, i, e in self.failed],
            "seconds": round(self.seconds, 3), "task_seconds": round(self.task_seconds, 3), "workers": self.workers,
            "tables_per_second": round(self.tables / self.seconds, 4) if self.seconds > 0 else None,
        }


def _catalog(db_url: str) -> Any:
    from workers.catalog import Catalog

    return Catalog(db_url)


def _profiles(spec: SweepSpec) -> list[Any]:
    """Return the catalog's records of the spec's profiles: the whole profile, its content hash and provenance."""
    from gamut.profiles import load_profile
    from workers.catalog import ProfileInfo

    printers = {f.definition.printer for f in spec.families}
    out = []
    for printer in sorted(printers):
        p = load_profile(spec.profiles[printer])  # a file's reference is checked against its content hash here
        out.append(ProfileInfo(name=p.name, printer=p.printer, measured=p.measured, data=p.to_dict(),
                               content_hash=p.content_hash, source=p.path or p.source,
                               provenance={k: dict(v) for k, v in p.provenance.items()}
                               | {f"materials.{k}": p.section_provenance(f"materials.{k}") for k in p.raw_materials}))
    return out


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[tuple[Any, int | None]]:
    """Yield a Dask client on ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), else on an embedded LocalCluster.

    The value is ``(client, render_threads)``, the latter the Dr.Jit threads each worker should
    use (cores // workers on the embedded cluster, None on a real one).
    """
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        try:
            client = Client(address, timeout="30s")
        except OSError as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {address}: {exc}; start one with `dask scheduler`") from exc
        try:
            try:
                client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
            except TimeoutError as exc:
                raise SweepError(f"no Dask worker joined {address} within {WAIT_FOR_WORKERS_S} s; start some with "
                                 f"`dask worker {address} --nthreads 1`") from exc
            yield client, None
        finally:
            client.close()
        return
    import dask

    cores = os.cpu_count() or 1
    n = workers or cores
    # one task per worker slot, none queued behind it: a worker that dies then takes no innocent task's "suspicious"
    # count with it (Dask's default saturation 1.1 queues a second task on a one-slot worker)
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        # loopback only, and no fixed port: the scheduler's HTTP server (dashboard, /health) would bind 0.0.0.0:8787
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                               silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        yield client, max(1, cores // n)
    finally:
        client.close()
        cluster.close()


def _driver_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def driver_alive(driver: str | None) -> bool:
    """Whether ``host:pid`` names a live process on this host (a driver still running the sweep).

    A driver on another host cannot be checked: False.
    """
    if not driver or ":" not in driver:
        return False
    host, _, pid = driver.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit() or int(pid) == os.getpid():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_sweep(spec: SweepSpec, *, store: str, db_url: str, scheduler: str | None = None, workers: int | None = None,
              progress: Progress | None = None) -> SweepOutcome:
    """Run a new sweep of ``spec`` into a new store at ``store``, recorded in the catalog at ``db_url``.

    :func:`record_sweep`, then :func:`resume_sweep`; a store that holds this very spec's sweep is resumed.

    Raises
    ------
    workers.spec.SpecError
        For a spec whose tasks would not own whole shards (before any write).
    workers.store.StoreError
        If ``store`` already holds data or another sweep claimed it (:class:`~workers.store.StoreClaimedError`).
    SweepError
        If the cluster cannot be reached.
    """
    store = absolute_location(store)
    existing = _same_sweep(spec, store, db_url)
    if existing is not None:
        log.info("%s already holds sweep %d of this spec: resuming it", store, existing)
    sweep_id = existing if existing is not None else record_sweep(spec, store=store, db_url=db_url)
    return resume_sweep(sweep_id, db_url=db_url, scheduler=scheduler, workers=workers, progress=progress)


def record_sweep(spec: SweepSpec, *, store: str, db_url: str) -> int:
    """Validate a new sweep, claim its store, record it and its units in the catalog and create its arrays.

    Nothing is computed: :func:`resume_sweep` executes the recorded sweep. Either the whole sweep is recorded
    (its catalog rows, the store's claim, group and empty arrays) or no catalog row of it remains.

    Parameters
    ----------
    spec : SweepSpec
    store : str
        A new store: a folder that does not exist or is empty, or an object-store URL with nothing under it.
    db_url : str
        The catalog.

    Returns
    -------
    int
        The new sweep's id (``pending``).

    Raises
    ------
    workers.spec.SpecError
        For a spec whose tasks would not own whole shards.
    workers.store.StoreError
        If ``store`` holds anything, or another sweep claimed it first
        (:class:`~workers.store.StoreClaimedError`, raised before any catalog write).
    workers.catalog.CatalogError
        If the catalog refuses the sweep (then the claim is released).
    """
    from workers.catalog import ShardPlan

    store = absolute_location(store)  # the catalog records where the store is, whatever folder a later command runs in
    units = work_units(spec)
    check_units_own_shards(spec, units)
    check_new_store(store)
    profiles = _profiles(spec)  # a profile that does not load is refused before the claim
    claim_store(store, spec)
    try:
        catalog = _catalog(db_url)
    except BaseException:
        release_claim(store)  # nothing but the claim was written
        raise
    try:
        try:
            sweep_id = catalog.create_sweep(name=spec.name, spec=spec.to_dict(), spec_hash=spec.spec_hash,
                                            seed=spec.seed, store_url=store, profiles=profiles,
                                            shards=[ShardPlan(u.family, u.index, u.tables) for u in units])
        except BaseException:
            release_claim(store)
            raise
        try:
            create_gamut(store, spec, sweep_id)
        except BaseException:
            catalog.delete_sweep(sweep_id)  # no half-made sweep row; the store keeps its claim and what was written
            raise
    finally:
        catalog.dispose()
    log.info("recorded sweep %d %r into %s (%d units)", sweep_id, spec.name, store, len(units))
    return sweep_id


def _same_sweep(spec: SweepSpec, store: str, db_url: str) -> int | None:
    """Return the id of the sweep of this very spec that ``store`` holds and the catalog knows, else None.

    Running a spec into the store that already holds its sweep resumes that
    sweep (nothing to do when it is complete), so ``gamut sweep run`` can be
    repeated safely; any other content of the store is refused by
    :func:`~workers.store.check_new_store`.
    """
    from workers.catalog import NotFoundError

    attrs = store_attrs(store)
    if not attrs or attrs.get("format") != FORMAT or attrs.get("spec_hash") != spec.spec_hash:
        return None
    sweep_id = attrs.get("sweep_id")
    if not isinstance(sweep_id, int):
        return None
    catalog = _catalog(db_url)
    try:
        record = catalog.get_sweep(sweep_id)
    except NotFoundError:
        return None
    finally:
        catalog.dispose()
    return record.id if record.spec_hash == spec.spec_hash and record.store_url == store else None


def resume_sweep(sweep_id: int, *, db_url: str, scheduler: str | None = None, workers: int | None = None,
                 progress: Progress | None = None) -> SweepOutcome:
    """Execute a recorded sweep: compute the units of sweep ``sweep_id`` that are not recorded as done.

    Every unit of a sweep just recorded (:func:`record_sweep`); the rest of one interrupted, failed or repaired.

    Raises
    ------
    workers.catalog.NotFoundError
        For an unknown sweep.
    SweepError
        If its driver is still running, or its store is gone or holds another sweep.
    """
    catalog = _catalog(db_url)
    try:
        record = catalog.get_sweep(sweep_id)
        if record.status == "running" and driver_alive(record.driver):
            raise SweepError(f"sweep {sweep_id} is being run by {record.driver}; stop it first or wait")
        spec = parse_spec(record.spec)
        if spec.spec_hash != record.spec_hash:
            raise SweepError(f"sweep {sweep_id}: its recorded spec does not match its hash (the catalog was edited?)")
        units = work_units(spec)
        done = {(s.family, s.index) for s in catalog.shards(sweep_id, status="done")}
        attrs = store_attrs(record.store_url)
        if attrs is None:
            if done:
                raise SweepError(f"sweep {sweep_id}: its store {record.store_url} is gone but {len(done)} units were "
                                 "recorded done; their data is lost: run the spec again as a new sweep")
            create_gamut(record.store_url, spec, sweep_id)
        elif attrs.get("spec_hash") != record.spec_hash:
            raise SweepError(f"sweep {sweep_id}: {record.store_url} holds another sweep (spec {attrs.get('spec_hash')})")
        removed = remove_partials(record.store_url)
        if removed:
            log.warning("removed %d partial files a killed writer left in %s", removed, record.store_url)
        todo = [u for u in units if u.key not in done]
        if not todo and record.status == "completed":
            return SweepOutcome(sweep_id, "completed", 0, [], 0, 0.0, 0.0, 0, record.store_url)
        return _execute(catalog, sweep_id, spec, record.store_url, todo, scheduler, workers, progress)
    finally:
        catalog.dispose()


def _execute(catalog: Any, sweep_id: int, spec: SweepSpec, store: str, units: list[WorkUnit], scheduler: str | None,
             workers: int | None, progress: Progress | None) -> SweepOutcome:
    from distributed import as_completed

    from workers.plugin import MitsubaSetup
    from workers.tasks import run_unit

    catalog.start_sweep(sweep_id, _driver_id())
    failed: list[tuple[str, int, str]] = []
    results = []
    token = uuid.uuid4().hex[:8]
    try:
        if not units:
            consolidate_store(store)
            catalog.finish_sweep(sweep_id, "completed")
            return SweepOutcome(sweep_id, "completed", 0, [], 0, 0.0, 0.0, 0, store)
        with dask_client(scheduler, workers) as (client, render_threads):
            n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
            client.register_plugin(MitsubaSetup(render_threads))
            catalog.shards_dispatched(sweep_id, [u.key for u in units])
            t0 = time.perf_counter()
            futures = {
                client.submit(run_unit, spec, store, u, key=f"gamut-{sweep_id}-{u.family}-{u.index}-{token}",
                              retries=spec.retries, pure=False): u
                for u in units
            }
            if progress is not None:
                progress(0, len(units))
            pending = as_completed(futures)
            for fut in pending:
                unit = futures[fut]
                if fut.status == "error":
                    exc = fut.exception()
                    message = f"{type(exc).__name__}: {exc}"
                    log.error("unit %s/%d failed: %s", unit.family, unit.index, message)
                    catalog.shard_failed(sweep_id, unit.family, unit.index, error=message)
                    failed.append((unit.family, unit.index, message))
                elif fut.status == "finished":
                    r = fut.result()  # if its worker died meanwhile, Dask recomputes it (idempotent) and this waits
                    catalog.shard_done(sweep_id, unit.family, unit.index, seconds=r.seconds, worker=r.worker)
                    results.append(r)
                else:  # finished, then lost with its worker before we looked: Dask recomputes it; wait again
                    pending.add(fut)
                    continue
                fut.release()
                if progress is not None:
                    progress(len(results) + len(failed), len(units))
            seconds = time.perf_counter() - t0
        consolidate_store(store)
    except BaseException as exc:
        catalog.finish_sweep(sweep_id, "interrupted", error=f"{type(exc).__name__}: {exc}")
        raise
    status = "failed" if failed else "completed"
    catalog.finish_sweep(sweep_id, status, error=f"{len(failed)} units failed" if failed else None)
    return SweepOutcome(sweep_id, status, len(results), failed, sum(r.tables for r in results), seconds,
                        sum(r.seconds for r in results), n_workers, store, results)
