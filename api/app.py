"""The gamut HTTP service: a FastAPI app over the catalog.

============================  ==============================================================
endpoint                      answer
============================  ==============================================================
``GET /health``               ``{"status": "ok", "version": ..., "db": "ok"}``; 503 with the
                              reason when the catalog cannot be reached
``GET /v1/sweeps``            every sweep with its progress, newest first
``GET /v1/sweeps/{sweep_id}`` one sweep: status, shard counts, tables done, fraction done,
                              failed shards with their errors, timings (404 if unknown)
``GET /v1/health``            ``{"status", "version", "gamut": Gamut.summary() or null, "reason"}``
``GET /v1/printers``          the gamut's printers with their profiles and families
``GET /v1/gamut``             ``Gamut.summary()`` (503 without a readable store)
``POST /v1/match``            the ``k`` printable settings nearest a target (:mod:`api.schemas`),
                              each with its predicted BRDF, error, limits and a ``recipe_id``
``POST /v1/targets``          upload a MERL ``.binary`` or RGL ``.bsdf`` (multipart field ``file``
                              or the raw body) -> ``{"target_id", "format", ...}``
``GET /v1/recipes/{id}``      the recipe (``to_dict()``) and its ``files``
``GET /v1/recipes/{id}/...``  ``files/{name}``: one file, with its media type
``POST /v1/svbrdf``           a label map PNG and per-label targets (multipart) -> the best match per label and
                              one print job (:mod:`api.svbrdf`)
``GET /v1/jobs/{id}/...``     ``files/{name}``: one file of a spatially varying job
``POST /v1/sweeps``           ``{"preset"}`` or ``{"spec"}`` -> 202 ``{"sweep_id", "status_url"}``; the sweep runs in
                              the background (:mod:`api.sweeps`)
============================  ==============================================================

The routes live in :mod:`api.routers`, one router per resource; what they
depend on (settings, catalog, matcher, recipes, jobs) is built here once and
handed to them as FastAPI dependencies (:mod:`api.deps`). Every error has the
one body of :mod:`api.errors`; the guards of
:mod:`api.guards` (body limit, API key when deployed, rate limit) sit in
front of everything. The OpenAPI documentation is at ``/docs``.

Run it with ``uvicorn api.app:app`` (settings from ``GAMUT_*`` variables, see
:mod:`api.settings`). Building the app opens no database: the catalog is
opened at the first request that needs it (and again after a failure). In the
embedded mode that first request also migrates the schema; a deployed service
expects it migrated (``python -m workers.catalog URL``).
"""

from __future__ import annotations

import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from api.connections import RecycleConnections
from api.deps import LazyCatalog, Services
from api.errors import install_error_handlers
from api.guards import DEFAULT_MAX_BODY_BYTES, DEFAULT_RATE, ApiKeyMiddleware, BodyLimitMiddleware, RateLimit, RateLimitMiddleware
from api.matching import MatchService
from api.recipes import RecipeStore
from api.routers import gamut, health, match, svbrdf, sweeps
from api.routers import recipes as recipes_router
from api.settings import Settings, get_settings
from api.svbrdf import JobStore
from gamut import __version__

logger = logging.getLogger(__name__)

_DEFAULT_STORE = object()


def create_app(settings: Settings | None = None, *, store: str | object | None = _DEFAULT_STORE,
               recipes_dir: str | Path | None = None, max_body_bytes: int = DEFAULT_MAX_BODY_BYTES,
               rate: RateLimit | None = DEFAULT_RATE, preload: bool = False) -> FastAPI:
    """Build the gamut HTTP service.

    Parameters
    ----------
    settings : Settings, optional
        Its settings; the process's (:func:`api.settings.get_settings`) by default.
    store : str or None, optional
        The gamut store to match against (default ``settings.store``); ``None``: no store (matching answers 503).
    recipes_dir : path, optional
        Where issued recipes and their files live (default a temporary folder, removed at shutdown).
    max_body_bytes : int
        Request body limit [bytes] (:class:`api.guards.BodyLimitMiddleware`).
    rate : RateLimit or None
        Token bucket per client address (:class:`api.guards.RateLimitMiddleware`); ``None`` turns it off.
    preload : bool
        Read the gamut and build the log matcher at startup (before the first request is served), not lazily.

    Returns
    -------
    fastapi.FastAPI
        The app. No database is touched until a request needs it, and no store unless ``preload``.
    """
    settings = settings or get_settings()
    lazy = LazyCatalog(settings)
    recipes = RecipeStore(recipes_dir if recipes_dir is not None else settings.recipes_dir, catalog=lazy.get)
    service = MatchService(settings.store if store is _DEFAULT_STORE else store if isinstance(store, str) else None,
                           uploads_dir=lambda: recipes.folder / "targets")
    services = Services(settings=settings, catalog=lazy, matching=service, recipes=recipes, jobs=JobStore(recipes))

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        if preload:
            await run_in_threadpool(service.preload)
            # what startup made (the gamut, its matcher, the modules) lives as long as the process: out of the
            # collector's sight, so that its full collections walk only what requests leave behind
            gc.freeze()
        yield
        recipes.close()  # first: it writes its queue of issued recipes to the catalog
        lazy.close()

    app = FastAPI(title="gamut", version=__version__, summary="The realisable BRDF gamut of 3D printers", lifespan=lifespan,
                  docs_url="/docs")
    app.state.services = services
    install_error_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=max_body_bytes)
    if settings.environment == "deployed":
        app.add_middleware(ApiKeyMiddleware, api_key=settings.api_key.get_secret_value())
    if rate is not None:
        app.add_middleware(RateLimitMiddleware, rate=rate)
    if settings.keepalive_requests:  # outermost: every answer counts, a 429 or 413 too
        app.add_middleware(RecycleConnections, every=settings.keepalive_requests)
    for router in (health.router, sweeps.router, gamut.router, match.router, recipes_router.router, svbrdf.router):
        app.include_router(router)
    return app


def app_from_environment() -> FastAPI:
    """Return the app as ``gamut serve --workers N`` starts it in each worker process.

    Settings, rate limit and recipes folder come from the ``GAMUT_*`` environment (:mod:`api.settings`); the gamut is
    read at startup.
    """
    settings = get_settings()
    rate = RateLimit(per_second=settings.rate, burst=settings.rate_burst) if settings.rate > 0 else None
    return create_app(settings, rate=rate, preload=True)


app = create_app()
