"""``gamut serve`` (the HTTP service) and ``gamut quickstart`` (the main job), added to the ``gamut`` CLI by entry point.

``gamut serve --store PATH|URL --db URL [--host H] [--port N] [--recipes-dir DIR] [--workers N] [--rate R]``
serves :mod:`api.app` with uvicorn until interrupted. The settings are read
once (:class:`api.settings.Settings`: ``GAMUT_*`` variables, the options given
on top; default store ``gamut.zarr``, catalog ``sqlite:///gamut.db``, address
127.0.0.1:8000) and handed to every worker process as that object
(:func:`uvicorn_config`). A store that is not a gamut exits 2 before the
server starts, and so does a ``--host`` that is not a loopback address while
no API key is set (``GAMUT_API_KEY``). The gamut is read and the log matcher
built before the first request is served. ``--workers N`` starts N uvicorn
worker processes, each with the gamut in memory and ``rate / N`` of the rate
limit; they share the catalog (migrated once before they start), the store and
one recipes folder, where uploaded targets and print jobs live too, so any
worker resolves any id.

``gamut quickstart --out out`` is the main job (:mod:`api.quickstart`).
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from gamut.cli.errors import fail

if TYPE_CHECKING:
    import uvicorn

    from api.settings import Settings


def serve_command(
    store: Annotated[str | None, typer.Option("--store", help="The gamut store (env GAMUT_STORE; default gamut.zarr).")] = None,
    db: Annotated[str | None, typer.Option("--db", help="Catalog URL (env GAMUT_DB_URL; default sqlite:///gamut.db).")] = None,
    host: Annotated[str, typer.Option("--host", help="Interface to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="TCP port.")] = 8000,
    recipes_dir: Annotated[Path | None, typer.Option("--recipes-dir", help="Where issued recipes, their files, print jobs and "
                                                                           "uploaded targets are kept (env GAMUT_RECIPES_DIR; "
                                                                           "default: a temporary folder).")] = None,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes (each holds the gamut in memory and runs one "
                                                                  "match at a time: one per core).")] = 1,
    rate: Annotated[float | None, typer.Option("--rate", help="Requests per second per client over all workers, each "
                                                              "allowing rate / workers (env GAMUT_RATE; default 20; 0: "
                                                              "no limit).")] = None,
    access_log: Annotated[bool, typer.Option("--access-log/--no-access-log", help="Log every request.")] = True,
) -> None:
    """Serve the matching API (FastAPI + uvicorn; OpenAPI at /docs) until interrupted."""
    import shutil
    import tempfile

    from pydantic import ValidationError

    from api.settings import Settings
    from workers.catalog import Catalog, CatalogError
    from workers.store import FORMAT, store_attrs

    if not 0 < port < 65536:
        fail("--port", f"must be in 1..65535, got {port}")
    if workers < 1:
        fail("--workers", f"must be >= 1, got {workers}")
    if rate is not None and not rate >= 0:
        fail("--rate", f"must be >= 0 requests per second (0: no limit), got {rate}")
    given: dict[str, Any] = {"store": store, "db_url": db, "rate": rate,
                             "recipes_dir": None if recipes_dir is None else str(recipes_dir)}
    try:  # the process's one settings object: GAMUT_* variables, the options given here on top
        settings = Settings(**{k: v for k, v in given.items() if v is not None}, processes=workers)
    except ValidationError as exc:
        typer.echo(f"error: settings: {exc}", err=True)
        raise typer.Exit(2) from exc
    if not settings.requires_key and not is_loopback(host):
        fail("--host", f"{host} is not a loopback address and no API key is set: every route would answer anyone who "
                       "can reach it; set GAMUT_API_KEY to a secret (then X-API-Key is required), or serve on 127.0.0.1")
    location = settings.store or "gamut.zarr"
    attrs = store_attrs(location)
    if attrs is None or attrs.get("format") != FORMAT:
        fail("--store", f"{location} is not a gamut store ({FORMAT}); build one with `gamut sweep run --preset small "
                        f"--store {location}`")
    if workers == 1:
        _run(settings, host=host, port=port, workers=1, access_log=access_log)
        return
    # several processes: they share the catalog (migrated once, here), the gamut store and one recipes folder
    if settings.environment == "embedded":
        try:
            Catalog(settings.db_url, migrate=True).dispose()
        except CatalogError as exc:
            fail("--db", str(exc))
    if settings.recipes_dir is not None:
        _run(settings, host=host, port=port, workers=workers, access_log=access_log)
        return
    shared = tempfile.mkdtemp(prefix="gamut-recipes-")  # one folder for all workers, removed when they stop
    try:
        _run(settings.model_copy(update={"recipes_dir": shared}), host=host, port=port, workers=workers,
             access_log=access_log)
    finally:
        shutil.rmtree(shared, ignore_errors=True)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is a loopback interface, reachable only from this machine."""
    import ipaddress

    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to any interface


#: how long uvicorn waits for a worker's answer to its health ping before it restarts the worker [s]
WORKER_HEALTHCHECK_S = 60


class WorkerApp:
    """The app factory of ``gamut serve``'s worker processes: the parent's settings object, built into an app on call.

    uvicorn starts its workers with ``multiprocessing``'s spawn, which pickles this factory with the rest of its
    configuration; the settings travel pickled inside it (secret included), and the heavy imports wait for the call,
    which comes after the worker answers uvicorn's health pings.
    """

    def __init__(self, settings: Settings) -> None:
        self._settings = pickle.dumps(settings)

    @property
    def settings(self) -> Settings:
        """The settings the app is built from."""
        settings: Settings = pickle.loads(self._settings)  # noqa: S301 - written by this class, in the parent process
        return settings

    def __call__(self) -> Any:
        """Build the app (:func:`api.app.create_app`), reading the gamut before the first request."""
        from api.app import create_app

        return create_app(self.settings, preload=True)


def uvicorn_config(settings: Settings, *, host: str, port: int, workers: int, access_log: bool = True) -> uvicorn.Config:
    """Return the uvicorn configuration that serves ``settings`` with ``workers`` processes (:class:`WorkerApp`).

    Nothing is passed through the environment: every worker builds its app from the very settings this process read.
    """
    import uvicorn

    # a worker answers uvicorn's health pings from a thread while it imports and reads the gamut: on a loaded
    # machine that takes longer than uvicorn's 5 s, after which a starting worker is killed and started again
    return uvicorn.Config(WorkerApp(settings), factory=True, host=host, port=port, workers=workers, log_level="info",
                          access_log=access_log, timeout_worker_healthcheck=WORKER_HEALTHCHECK_S)


def _run(settings: Settings, *, host: str, port: int, workers: int, access_log: bool) -> None:
    """Serve until interrupted: in this process for one worker, else under uvicorn's process supervisor."""
    import uvicorn
    from uvicorn.supervisors import Multiprocess

    config = uvicorn_config(settings, host=host, port=port, workers=workers, access_log=access_log)
    if workers == 1:
        uvicorn.Server(config).run()
        return
    # what uvicorn.run does for --workers N; uvicorn.run itself wants an import string, which cannot carry settings
    Multiprocess(config, sockets=[config.bind_socket()]).run()


def quickstart_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for the gamut, catalog, recipes, files and plots.")] = Path("out"),
    workers: Annotated[int | None, typer.Option("--workers", help="Embedded cluster's workers (default: one per core).")] = None,
) -> None:
    """Build the quickstart gamut, match example targets on both printers, write their recipes, files and lobe plots."""
    from api.quickstart import run_quickstart

    if workers is not None and workers < 1:
        fail("--workers", f"must be >= 1, got {workers}")
    if out.exists() and not out.is_dir():
        fail("--out", f"{out} is not a folder")
    from workers.store import StoreError

    try:
        run_quickstart(out, workers=workers)
    except StoreError as exc:  # e.g. out/ holds a store of another spec: nothing is overwritten
        fail("--out", f"{str(exc).split('; choose')[0]}: give another --out folder, or remove that store")
