"""``gamut serve`` (the HTTP service) and ``gamut quickstart`` (the main job), added to the ``gamut`` CLI by entry point.

``gamut serve --store PATH|URL --db URL [--host H] [--port N] [--recipes-dir DIR] [--workers N] [--rate R]``
serves :mod:`api.app` with uvicorn until interrupted. Defaults come from
``GAMUT_STORE``, ``GAMUT_DB_URL`` (else ``gamut.zarr``, ``sqlite:///gamut.db``)
and 127.0.0.1:8000. A store that is not a gamut exits 2 before the server
starts. The gamut is read and the log matcher built before the first request
is served. ``--workers N`` starts N uvicorn worker processes
(:func:`api.app.app_from_environment`), each with the gamut in memory and its
own answer cache and rate limit; they share the catalog (migrated once before
they start), the store and one recipes folder, where uploaded targets and print
jobs live too, so any worker resolves any id.

``gamut quickstart --out out`` is the main job (:mod:`api.quickstart`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from gamut.cli.errors import fail


def serve_command(
    store: Annotated[str | None, typer.Option("--store", help="The gamut store (env GAMUT_STORE; default gamut.zarr).")] = None,
    db: Annotated[str | None, typer.Option("--db", help="Catalog URL (env GAMUT_DB_URL; default sqlite:///gamut.db).")] = None,
    host: Annotated[str, typer.Option("--host", help="Interface to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="TCP port.")] = 8000,
    recipes_dir: Annotated[Path | None, typer.Option("--recipes-dir", help="Where issued recipes, their files, print jobs and "
                                                                           "uploaded targets are kept (env GAMUT_RECIPES_DIR; "
                                                                           "default: a temporary folder).")] = None,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes (each holds the gamut in memory).")] = 1,
    rate: Annotated[float | None, typer.Option("--rate", help="Requests per second per client and worker (env GAMUT_RATE; "
                                                              "default 20; 0: no limit).")] = None,
    access_log: Annotated[bool, typer.Option("--access-log/--no-access-log", help="Log every request.")] = True,
) -> None:
    """Serve the matching API (FastAPI + uvicorn; OpenAPI at /docs) until interrupted."""
    import shutil
    import tempfile

    import uvicorn

    from api.app import create_app
    from workers.catalog import Catalog, CatalogError
    from api.guards import RateLimit
    from api.settings import Settings
    from workers.store import FORMAT, store_attrs

    location = store or os.environ.get("GAMUT_STORE") or "gamut.zarr"
    attrs = store_attrs(location)
    if attrs is None or attrs.get("format") != FORMAT:
        fail("--store", f"{location} is not a gamut store ({FORMAT}); build one with `gamut sweep run --preset small "
                        f"--store {location}`")
    if not 0 < port < 65536:
        fail("--port", f"must be in 1..65535, got {port}")
    if workers < 1:
        fail("--workers", f"must be >= 1, got {workers}")
    if rate is not None and not rate >= 0:
        fail("--rate", f"must be >= 0 requests per second (0: no limit), got {rate}")
    overrides: dict[str, object] = {"store": location, "db_url": db or os.environ.get("GAMUT_DB_URL") or "sqlite:///gamut.db"}
    if recipes_dir is not None:
        overrides["recipes_dir"] = str(recipes_dir)
    if rate is not None:
        overrides["rate"] = rate
    try:
        settings = Settings(**overrides)  # type: ignore[arg-type]
    except ValueError as exc:
        typer.echo(f"error: settings: {exc}", err=True)
        raise typer.Exit(2) from exc
    if workers == 1:
        limit = RateLimit(per_second=settings.rate, burst=settings.rate_burst) if settings.rate > 0 else None
        app = create_app(settings, store=location, recipes_dir=recipes_dir, rate=limit, preload=True)
        uvicorn.run(app, host=host, port=port, log_level="info", access_log=access_log)
        return
    # several processes: they share the catalog (migrated once, here), the gamut store and one recipes folder
    if settings.environment == "embedded":
        try:
            Catalog(settings.db_url, migrate=True).dispose()
        except CatalogError as exc:
            fail("--db", str(exc))
    shared = settings.recipes_dir or tempfile.mkdtemp(prefix="gamut-recipes-")
    env = {"GAMUT_STORE": location, "GAMUT_DB_URL": settings.db_url, "GAMUT_RECIPES_DIR": shared,
           "GAMUT_RATE": repr(settings.rate), "GAMUT_RATE_BURST": str(settings.rate_burst),
           "GAMUT_ENVIRONMENT": settings.environment}
    os.environ.update(env)
    try:
        uvicorn.run("api.app:app_from_environment", factory=True, workers=workers, host=host, port=port, log_level="info",
                    access_log=access_log)
    finally:
        if settings.recipes_dir is None:
            shutil.rmtree(shared, ignore_errors=True)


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
