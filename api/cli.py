"""``gamut serve`` (the HTTP service) and ``gamut quickstart`` (the main job), added to the ``gamut`` CLI by entry point.

``gamut serve --store PATH|URL --db URL [--host H] [--port N] [--recipes-dir DIR]``
serves :mod:`api.app` with uvicorn until interrupted. Defaults come from
``GAMUT_STORE``, ``GAMUT_DB_URL`` (else ``gamut.zarr``, ``sqlite:///gamut.db``)
and 127.0.0.1:8000. A store that is not a gamut exits 2 before the server
starts.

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
    recipes_dir: Annotated[Path | None, typer.Option("--recipes-dir", help="Where issued recipes and their files are kept "
                                                                           "(default: a temporary folder).")] = None,
) -> None:
    """Serve the matching API (FastAPI + uvicorn; OpenAPI at /docs) until interrupted."""
    import uvicorn

    from api.app import create_app
    from api.settings import Settings
    from workers.store import FORMAT, store_attrs

    location = store or os.environ.get("GAMUT_STORE") or "gamut.zarr"
    attrs = store_attrs(location)
    if attrs is None or attrs.get("format") != FORMAT:
        fail("--store", f"{location} is not a gamut store ({FORMAT}); build one with `gamut sweep run --preset small "
                        f"--store {location}`")
    if not 0 < port < 65536:
        fail("--port", f"must be in 1..65535, got {port}")
    try:
        settings = Settings(store=location, db_url=db or os.environ.get("GAMUT_DB_URL") or "sqlite:///gamut.db")
    except ValueError as exc:
        typer.echo(f"error: settings: {exc}", err=True)
        raise typer.Exit(2) from exc
    app = create_app(settings, store=location, recipes_dir=recipes_dir)
    uvicorn.run(app, host=host, port=port, log_level="info")


def quickstart_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for the gamut, catalog, recipes, files and plots.")] = Path("out"),
    workers: Annotated[int | None, typer.Option("--workers", help="Embedded cluster's workers (default: one per core).")] = None,
) -> None:
    """Build the small gamut, match example targets on both printers, write their recipes, files and lobe plots."""
    from api.quickstart import run_quickstart

    if workers is not None and workers < 1:
        fail("--workers", f"must be >= 1, got {workers}")
    if out.exists() and not out.is_dir():
        fail("--out", f"{out} is not a folder")
    run_quickstart(out, workers=workers)
