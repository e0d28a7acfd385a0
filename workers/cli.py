"""``gamut sweep run|status|resume|verify|list``: distributed sweeps on the command line.

The ``gamut`` console script finds this app through the ``gamut.cli`` entry
point (gamut itself imports neither workers nor api). Bad input -- a spec
field, a store that holds data, a catalog URL that does not parse, an
unknown sweep -- exits 2 with ``error: FIELD: message`` before anything is
written. Runtime failures (a scheduler that cannot be reached, Mitsuba that
cannot load) exit 1; a sweep that ends with failed units exits 1 after
printing its summary, and ``gamut sweep resume ID`` retries them.
``gamut sweep verify ID`` reads every unit recorded done back from the
store and exits 1 if any is missing or damaged; ``--repair`` computes those
again, as a resume does.

Defaults come from the environment: ``GAMUT_DB_URL`` (else
``sqlite:///gamut.db``), ``GAMUT_STORE`` (else ``<spec name>.zarr``) and
``DASK_SCHEDULER_ADDRESS`` (else an embedded LocalCluster).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

from gamut.errors import BackendError, InvalidParameterError

sweep_app = typer.Typer(help="Distributed sweeps of the gamut into Zarr, recorded in the catalog.", no_args_is_help=True)

DEFAULT_DB = "sqlite:///gamut.db"
DbOpt = Annotated[str | None, typer.Option("--db", help="Catalog URL (SQLAlchemy; env GAMUT_DB_URL, "
                                                       "default sqlite:///gamut.db).")]
SchedulerOpt = Annotated[str | None, typer.Option("--scheduler", help="Dask scheduler, tcp://HOST:8786 "
                                                  "(env DASK_SCHEDULER_ADDRESS; default: an embedded LocalCluster).")]
WorkersOpt = Annotated[int | None, typer.Option("--workers", help="Workers of the embedded LocalCluster "
                                                                 "(default: one per core).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]


def _fail(field: str, message: str, code: int = 2) -> NoReturn:
    typer.echo(f"error: {field}: {message}", err=True)
    raise typer.Exit(code)


def _db(db: str | None) -> str:
    return db or os.environ.get("GAMUT_DB_URL") or DEFAULT_DB


def _require_workers_extra() -> None:
    """Exit 1 with the install command if the workers extra is missing; keep Dask's INFO logs out unless ``-v``."""
    missing = [m for m in ("distributed", "zarr", "sqlalchemy", "alembic", "yaml") if importlib.util.find_spec(m) is None]
    if missing:
        _fail("gamut sweep", f"needs {', '.join(missing)}: pip install 'gamut[workers]'", 1)
    quiet_cluster_logs()


def quiet_cluster_logs() -> None:
    """Keep the embedded cluster's INFO records off the console unless the CLI runs verbose (``gamut -v``).

    Dask's ``distributed`` logger logs at INFO by its own configuration (set when it is imported), and a record
    propagates to the root logger's handlers whatever the root logger's level: so its level is raised here, after
    the import, whenever the root logger is quieter than INFO.
    """
    import logging

    if logging.getLogger().getEffectiveLevel() > logging.INFO:
        import distributed  # noqa: F401  (configures its loggers on import)

        logging.getLogger("distributed").setLevel(logging.WARNING)


def _sqlite_path(url: str) -> Path | None:
    """Return the file of a ``sqlite:///`` catalog URL (None for an in-memory or non-SQLite one)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return None
    if parsed.get_backend_name() != "sqlite" or not parsed.database or parsed.database == ":memory:":
        return None
    return Path(parsed.database)


def _open_catalog(url: str, *, existing: bool = False) -> Any:
    """Open the catalog at ``url``; with ``existing``, refuse (exit 2) a SQLite file that does not exist yet.

    Reading commands (list, status, resume) pass ``existing``: opening would create an empty ``gamut.db``
    wherever they run.
    """
    from workers.catalog import Catalog, CatalogError

    path = _sqlite_path(url) if existing else None
    if path is not None and not path.exists():
        _fail("--db", f"no catalog at {path.resolve()} ({url}); give the --db of the sweeps (or set GAMUT_DB_URL), "
                      "or start one with `gamut sweep run`")
    try:
        return Catalog(url)
    except CatalogError as exc:
        _fail("--db", str(exc))


def _get_sweep(catalog: Any, sweep_id: int) -> Any:
    """Return sweep ``sweep_id``'s record; exit 2 naming ID for an unknown sweep."""
    from workers.catalog import NotFoundError

    try:
        return catalog.get_sweep(sweep_id)
    except NotFoundError as exc:
        _fail("ID", str(exc))


PLAIN_PROGRESS_SECONDS = 5.0
"""How often a progress line is printed when stderr is not a terminal (a log file, CI)."""


def with_progress(label: str, work: Callable[[Any], Any]) -> Any:
    """Run ``work(progress)`` with progress on stderr; return its result.

    On a terminal: a rich progress bar of units. Otherwise (a log file, a pipe, CI) one plain line
    ``label: done/total units, elapsed, ~remaining`` every :data:`PLAIN_PROGRESS_SECONDS` and at the end,
    so that a log of a long sweep shows it advancing.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        return work(_plain_progress(label))
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("units"), TimeElapsedColumn(),
               TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task(label, total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        return work(progress)


def _plain_progress(label: str, every: float | None = None) -> Callable[[int, int], None]:
    """Return a progress callback printing a plain line to stderr at most every ``every`` seconds, and at completion."""
    import sys
    import time

    start = time.monotonic()
    last = [-math.inf]
    period = PLAIN_PROGRESS_SECONDS if every is None else every

    def progress(done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] < period and done < total:
            return
        last[0] = now
        elapsed = now - start
        left = f", ~{_duration(elapsed * (total - done) / done)} left" if 0 < done < total else ""
        print(f"{label}: {done}/{total} units, {_duration(elapsed)} elapsed{left}", file=sys.stderr, flush=True)

    return progress


def _duration(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


def _db_flag(url: str) -> str:
    """`` --db URL`` for a hint, unless ``url`` is what a bare command would use anyway."""
    return "" if url == _db(None) else f" --db {url}"


def _preset_names() -> str:
    """Return the shipped presets (``workers/presets/*.yaml``) as a list for the help of ``--preset``."""
    from importlib.resources import files

    return ", ".join(sorted(p.name.removesuffix(".yaml") for p in files("workers.presets").iterdir()
                            if p.name.endswith(".yaml")))


def _run_and_report(work: Callable[[Any], Any], label: str, db_url: str) -> None:
    from workers.catalog import CatalogError, NotFoundError
    from workers.driver import SweepError
    from workers.spec import SpecError
    from workers.store import StoreError

    try:
        outcome = with_progress(label, work)
    except KeyboardInterrupt:
        flag = _db_flag(db_url)
        typer.echo(f"interrupted: the units done so far are recorded; `gamut sweep list{flag}` shows the sweep, "
                   f"`gamut sweep resume ID{flag}` finishes it", err=True)
        raise typer.Exit(130) from None
    except SpecError as exc:
        _fail(exc.name, exc.message)
    except StoreError as exc:
        _fail("--store", str(exc))
    except NotFoundError as exc:
        _fail("ID", str(exc))
    except CatalogError as exc:
        _fail("--db", str(exc))
    except (SweepError, BackendError) as exc:
        _fail("sweep", str(exc), 1)
    typer.echo(json.dumps(outcome.summary(), indent=2))
    if outcome.failed:
        flag = _db_flag(db_url)
        typer.echo(f"{len(outcome.failed)} units failed: `gamut sweep status {outcome.sweep_id}{flag}` shows their "
                   f"errors, `gamut sweep resume {outcome.sweep_id}{flag}` retries them", err=True)
        raise typer.Exit(1)


@sweep_app.command("run")
def run_command(
    spec_file: Annotated[Path | None, typer.Argument(help="Sweep spec (YAML).", show_default=False)] = None,
    preset: Annotated[str | None, typer.Option("--preset", help=f"A shipped spec instead of a file: {_preset_names()}.")
                      ] = None,
    store: Annotated[str | None, typer.Option("--store", help="Zarr store: a new folder or an s3:// URL "
                                                             "(env GAMUT_STORE; default <name>.zarr).")] = None,
    db: DbOpt = None,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
) -> None:
    """Run a new sweep: validate, record, simulate every unit on Dask, write the store."""
    _require_workers_extra()
    from workers.driver import run_sweep
    from workers.spec import SpecError, load_preset, load_spec

    if (spec_file is None) == (preset is None):
        _fail("SPEC", "give a spec file or --preset NAME (not both)")
    if workers is not None and workers < 1:
        _fail("--workers", f"must be >= 1, got {workers}")
    try:
        spec = load_preset(preset) if preset is not None else load_spec(spec_file)  # type: ignore[arg-type]
    except SpecError as exc:
        _fail("--preset" if exc.name == "preset" else f"{spec_file}: {exc.name}", exc.message)
    location = store or os.environ.get("GAMUT_STORE") or f"{spec.name}.zarr"
    url = _db(db)
    _open_catalog(url).dispose()  # a bad URL is refused before anything is written
    _run_and_report(lambda progress: run_sweep(spec, store=location, db_url=url, scheduler=scheduler, workers=workers,
                                               progress=progress), f"sweep {spec.name}", url)


@sweep_app.command("resume")
def resume_command(
    sweep_id: Annotated[int, typer.Argument(metavar="ID", help="The sweep to resume.")],
    db: DbOpt = None,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
) -> None:
    """Compute the units of a sweep that are not recorded as done (after a crash, an interrupt or failures)."""
    _require_workers_extra()
    from workers.driver import resume_sweep

    if workers is not None and workers < 1:
        _fail("--workers", f"must be >= 1, got {workers}")
    url = _db(db)
    _open_catalog(url, existing=True).dispose()
    _run_and_report(lambda progress: resume_sweep(sweep_id, db_url=url, scheduler=scheduler, workers=workers,
                                                  progress=progress), f"resume {sweep_id}", url)


def _record_dict(r: Any, shards: list[Any] | None = None) -> dict[str, Any]:
    d = {
        "id": r.id, "name": r.name, "status": r.status, "store": r.store_url, "spec_hash": r.spec_hash, "seed": r.seed,
        "profiles": r.profiles, "driver": r.driver, "error": r.error, "units": r.counts, "units_total": r.total_shards,
        "tables": r.tables, "tables_done": r.tables_done, "task_seconds": round(r.seconds, 3),
        "created_at": r.created_at.isoformat(), "started_at": r.started_at.isoformat() if r.started_at else None,
        "finished_at": r.finished_at.isoformat() if r.finished_at else None,
    }
    if shards is not None:
        d["failed"] = [{"family": s.family, "index": s.index, "attempts": s.attempts, "error": s.error}
                       for s in shards if s.status == "failed"]
    return d


@sweep_app.command("status")
def status_command(
    sweep_id: Annotated[int, typer.Argument(metavar="ID", help="The sweep.")],
    db: DbOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Show a sweep's state: units by status, tables done, failed units with their errors."""
    _require_workers_extra()
    from rich.console import Console
    from rich.table import Table

    url = _db(db)
    catalog = _open_catalog(url, existing=True)
    try:
        record = _get_sweep(catalog, sweep_id)
        shards = catalog.shards(sweep_id)
    finally:
        catalog.dispose()
    d = _record_dict(record, shards)
    missing = _missing_units(record, shards)
    if missing:
        gone = {(f, i) for f, i, _ in missing}
        gone_rows = [s for s in shards if (s.family, s.index) in gone]
        d["units"] = d["units"] | {"done": d["units"]["done"] - len(gone_rows), "missing": len(gone_rows)}
        d["tables_done"] -= sum(s.tables for s in gone_rows)
        d["missing"] = [{"family": f, "index": i, "problem": p} for f, i, p in missing]
        if d["status"] == "completed":
            d["status"] = "incomplete"
    import socket

    from workers.driver import driver_alive

    on_this_host = bool(record.driver) and record.driver.rpartition(":")[0] == socket.gethostname()
    if record.status == "running" and on_this_host and not driver_alive(record.driver):
        d["note"] = f"its driver {record.driver} is gone: `gamut sweep resume {record.id}{_db_flag(url)}` finishes it"
    if as_json:
        typer.echo(json.dumps(d, indent=2))
        return
    console = Console()
    console.print(f"sweep {d['id']} [bold]{d['name']}[/bold]: {d['status']}  store {d['store']}")
    console.print(f"tables {d['tables_done']}/{d['tables']}  units " + ", ".join(f"{k} {v}" for k, v in d["units"].items()))
    if "note" in d:
        console.print(d["note"], markup=False)
    if missing:
        console.print(f"{len(missing)} units recorded done have no data in the store: `gamut sweep verify {record.id}"
                      f"{_db_flag(url)} --repair` computes them again", markup=False)
    absent = {(f, i) for f, i, _ in missing}
    families = Table("family", "done", "failed", "pending/running", "missing", "tables")
    for fam in sorted({s.family for s in shards}):
        rows = [s for s in shards if s.family == fam]
        n_missing = sum((s.family, s.index) in absent for s in rows)
        families.add_row(fam, str(sum(s.status == "done" for s in rows) - n_missing),
                         str(sum(s.status == "failed" for s in rows)),
                         str(sum(s.status in ("pending", "running") for s in rows)), str(n_missing),
                         str(sum(s.tables for s in rows)))
    console.print(families)
    for f in d["failed"]:
        console.print(f"failed {f['family']}/{f['index']} (attempts {f['attempts']}): {f['error']}", markup=False)


def _units_by_key(record: Any) -> dict[tuple[str, int], Any]:
    from workers.layout import work_units
    from workers.spec import parse_spec

    return {u.key: u for u in work_units(parse_spec(record.spec))}


def _missing_units(record: Any, shards: list[Any]) -> list[tuple[str, int, str]]:
    """Units recorded done whose shard objects the store lacks: ``(family, index, what is missing)``.

    One listing of the store, no data read (``gamut sweep verify`` reads the data).
    """
    from workers.store import missing_objects, store_attrs, stored_objects

    done = [s for s in shards if s.status == "done"]
    if not done:
        return []
    if store_attrs(record.store_url) is None:
        return [(s.family, s.index, f"the store {record.store_url} is gone") for s in done]
    units, present = _units_by_key(record), stored_objects(record.store_url)
    out = []
    for s in done:
        u = units[(s.family, s.index)]
        try:
            lost = missing_objects(record.store_url, u.family, u.start, u.stop, present)
        except Exception as exc:  # the array's metadata is gone or unreadable
            lost = [f"{u.family} ({type(exc).__name__})"]
        if lost:
            out.append((s.family, s.index, "missing: " + ", ".join(lost)))
    return out


@sweep_app.command("verify")
def verify_command(
    sweep_id: Annotated[int, typer.Argument(metavar="ID", help="The sweep.")],
    repair: Annotated[bool, typer.Option("--repair", help="Compute the missing and damaged units again (as resume "
                                                          "does, with the sweep's own spec).")] = False,
    db: DbOpt = None,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
) -> None:
    """Read every unit recorded done back from the store; report missing and damaged ones (exit 1 if any).

    A unit is bad when a shard object is missing, fails to decode (its checksum or header) or holds a value
    that is not finite. With --repair those units are marked pending, their shard objects deleted, and the
    sweep resumed; the exit status is then the resume's.
    """
    _require_workers_extra()
    from workers.driver import resume_sweep
    from workers.store import check_unit, delete_unit, store_attrs, stored_objects

    if workers is not None and workers < 1:
        _fail("--workers", f"must be >= 1, got {workers}")
    url = _db(db)
    catalog = _open_catalog(url, existing=True)
    try:
        record = _get_sweep(catalog, sweep_id)
        done = catalog.shards(sweep_id, status="done")
        store = record.store_url
        if store_attrs(store) is None:
            bad = [(s.family, s.index, f"missing: the store {store} is gone") for s in done]
        else:
            units, present = _units_by_key(record), stored_objects(store)
            bad = []
            for s in done:
                u = units[(s.family, s.index)]
                problem = check_unit(store, u.family, u.start, u.stop, present)
                if problem:
                    bad.append((s.family, s.index, problem))
        report = {"sweep_id": sweep_id, "store": store, "units_checked": len(done),
                  "bad": [{"family": f, "index": i, "problem": p} for f, i, p in bad]}
        typer.echo(json.dumps(report, indent=2))
        if not bad:
            return
        if not repair:
            typer.echo(f"{len(bad)} of {len(done)} units recorded done are missing or damaged: `gamut sweep verify "
                       f"{sweep_id}{_db_flag(url)} --repair` computes them again", err=True)
            raise typer.Exit(1)
        catalog.reopen_shards(sweep_id, [(f, i) for f, i, _ in bad], "gamut sweep verify found it missing or damaged")
        if store_attrs(store) is not None:
            for f, i, _ in bad:
                u = units[(f, i)]
                delete_unit(store, u.family, u.start, u.stop)
    finally:
        catalog.dispose()
    typer.echo(f"repairing {len(bad)} units of sweep {sweep_id}", err=True)
    _run_and_report(lambda progress: resume_sweep(sweep_id, db_url=url, scheduler=scheduler, workers=workers,
                                                  progress=progress), f"repair {sweep_id}", url)


@sweep_app.command("list")
def list_command(db: DbOpt = None, as_json: JsonOpt = False) -> None:
    """List the sweeps in the catalog, newest first."""
    _require_workers_extra()
    from rich.console import Console
    from rich.table import Table

    catalog = _open_catalog(_db(db), existing=True)
    try:
        records = [_record_dict(r) for r in catalog.list_sweeps()]
    finally:
        catalog.dispose()
    if as_json:
        typer.echo(json.dumps(records, indent=2))
        return
    table = Table("id", "name", "status", "tables", "units done/failed/total", "store", "created")
    for r in records:
        u = r["units"]
        table.add_row(str(r["id"]), r["name"], r["status"], f"{r['tables_done']}/{r['tables']}",
                      f"{u.get('done', 0)}/{u.get('failed', 0)}/{r['units_total']}", r["store"], r["created_at"][:19])
    Console().print(table)


__all__ = ["InvalidParameterError", "sweep_app"]
