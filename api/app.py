"""The gamut HTTP service: a FastAPI app over the catalog.

============================  ==============================================================
endpoint                      answer
============================  ==============================================================
``GET /health``               ``{"status": "ok", "version": ..., "db": "ok"}``; 503 with
                              ``catalog unreachable`` (the reason is logged)
``GET /v1/sweeps``            every sweep with its progress, newest first
``GET /v1/sweeps/{sweep_id}`` one sweep: status, shard counts, tables done, fraction done,
                              failed shards with their errors, timings (404 if unknown)
``GET /v1/health``            ``{"status": "ok" | "degraded", "version", "gamut", "reason"}``;
                              ``gamut`` (the summary) and ``reason`` only with the API key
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
handed to them as FastAPI dependencies (:mod:`api.deps`), the API key among
them (a security scheme, required on every route but the health routes
wherever one is set). Every error has the one body of :mod:`api.errors`,
documented on every route; the guards of :mod:`api.guards` (body limit, rate
limit) sit in front of everything. Operation ids are chosen (``match``,
``upload_target``, ``recipe``...; elsewhere the route function's name). The
OpenAPI documentation is at ``/docs``.

Run it with ``uvicorn api.app:app`` or ``uvicorn api.app:app_from_environment
--factory`` (settings from ``GAMUT_*`` variables, read once, see
:mod:`api.settings`), or ``gamut serve`` (:mod:`api.cli`). Building the app
opens no database: the catalog is
opened at the first request that needs it (and again after a failure). In the
embedded mode that first request also migrates the schema; a deployed service
expects it migrated (``python -m workers.catalog URL``).

With ``preload`` (``gamut serve``, the factory) the objects alive once the
gamut is read (the modules, the matcher, about 170,000 objects) are taken out
of the garbage collector's scans (:func:`gc.freeze`) until shutdown: a full
collection over them took 105-161 ms, a pause of every request in the
process, and the objects the answers leave behind triggered one about once
a process in a benchmark run of 34,000 requests over two processes.
"""

from __future__ import annotations

import gc
import logging
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.concurrency import run_in_threadpool
from threadpoolctl import threadpool_limits

from api.connections import RecycleConnections
from api.deps import ApiKeyDep, LazyCatalog, Services
from api.errors import ErrorBody, install_error_handlers, responses
from api.guards import HEALTH_PATHS, BodyLimitMiddleware, RateLimit, RateLimitMiddleware
from api.matching import BLAS_THREADS, MatchService
from api.recipes import RecipeStore
from api.routers import gamut, health, match, svbrdf, sweeps
from api.routers import recipes as recipes_router
from api.schemas import MatchRequest
from api.settings import Settings, get_settings
from api.svbrdf import JobStore
from gamut import __version__

logger = logging.getLogger(__name__)

_UNSET: Any = object()


def process_rate(settings: Settings) -> RateLimit | None:
    """Return one process's token bucket: ``rate / processes`` per second, bursts of ``ceil(burst / processes)``.

    ``None`` when ``settings.rate`` is 0 (no limit). See :mod:`api.settings` for what the limit counts.
    """
    if settings.rate <= 0:
        return None
    n = settings.processes
    return RateLimit(per_second=settings.rate / n, burst=max(1, math.ceil(settings.rate_burst / n)))


def create_app(settings: Settings | None = None, *, store: str | None = _UNSET, recipes_dir: str | Path | None = None,
               max_body_bytes: int | None = None, rate: RateLimit | None = _UNSET, preload: bool = False) -> FastAPI:
    """Build the gamut HTTP service from one settings object.

    Parameters
    ----------
    settings : Settings, optional
        Its settings; the process's (:func:`api.settings.get_settings`) by default. Rate limit, body limit, store
        and recipes folder all come from here.
    store, recipes_dir, max_body_bytes, rate : optional
        Overrides of the settings fields of the same meaning, for tests and embedding: ``store`` (``None``: no
        store, matching answers 503), ``recipes_dir``, ``max_body_bytes`` [bytes], ``rate`` (one process's token
        bucket; ``None`` turns the limit off).
    preload : bool
        Read the gamut and build the log matcher and the printers' reach at startup (before the first request is
        served), not lazily (:meth:`api.matching.MatchService.preload`).

    Returns
    -------
    fastapi.FastAPI
        The app. No database is touched until a request needs it, and no store unless ``preload``.
    """
    settings = settings or get_settings()
    update: dict[str, Any] = {}
    if store is not _UNSET:
        update["store"] = store
    if recipes_dir is not None:
        update["recipes_dir"] = str(recipes_dir)
    if max_body_bytes is not None:
        update["max_body_bytes"] = max_body_bytes
    if rate is not _UNSET:
        update.update({"rate": 0.0} if rate is None else {"rate": rate.per_second, "rate_burst": rate.burst, "processes": 1})
    if update:
        settings = settings.model_copy(update=update)
    lazy = LazyCatalog(settings)
    recipes = RecipeStore(settings.recipes_dir, catalog=lazy.get)
    service = MatchService(settings.store, uploads_dir=lambda: recipes.folder / "targets", table_cache=settings.table_cache)
    services = Services(settings=settings, catalog=lazy, matching=service, recipes=recipes, jobs=JobStore(recipes))

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        # one BLAS thread while serving (module docstring of api.matching, BLAS_THREADS); restored at shutdown
        limits = threadpool_limits(limits=BLAS_THREADS, user_api="blas")
        try:
            if preload:
                await run_in_threadpool(service.preload)
                gc.collect()
                gc.freeze()  # module notes: no full collection scans what lives for the whole process
            yield
        finally:
            if preload:
                gc.unfreeze()
            recipes.close()
            lazy.close()
            limits.restore_original_limits()

    app = FastAPI(title="gamut", version=__version__, summary="The realisable BRDF gamut of 3D printers", lifespan=lifespan,
                  docs_url="/docs", generate_unique_id_function=lambda route: route.name)
    app.state.services = services
    install_error_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.keepalive_requests:
        app.add_middleware(RecycleConnections, every=settings.keepalive_requests)
    limit = process_rate(settings)
    if limit is not None:
        app.add_middleware(RateLimitMiddleware, rate=limit)
    app.include_router(health.router, responses=responses(429, 500))  # open: probes call them without a key
    for router in (sweeps.router, gamut.router, match.router, recipes_router.router, svbrdf.router):
        app.include_router(router, dependencies=[ApiKeyDep], responses=responses(401, 429, 500))
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """Return the app's OpenAPI schema (made once): FastAPI's, with what it cannot know.

    The body of ``POST /v1/match`` is validated by the route itself (in a worker thread), so its schema
    (:class:`~api.schemas.MatchRequest`) is added to the components here; and every error answer a route documents
    without a body (``responses=`` of a router not written with :func:`api.errors.responses`) gets the one error
    body, :class:`~api.errors.ErrorBody`.
    """
    if app.openapi_schema is not None:
        return app.openapi_schema
    schema = get_openapi(title=app.title, version=app.version, summary=app.summary, routes=app.routes)
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    ref = "#/components/schemas/{model}"
    for model in (MatchRequest, ErrorBody):
        found = model.model_json_schema(ref_template=ref)
        components.update(found.pop("$defs", {}))
        components.setdefault(model.__name__, found)
    error = {"application/json": {"schema": {"$ref": ref.format(model="ErrorBody")}}}
    for path, operations in schema.get("paths", {}).items():
        for operation in operations.values():
            if path in HEALTH_PATHS and "security" in operation:  # the key is optional there: it shows more
                operation["security"] = [{}, *operation["security"]]
            for status, answer in operation.get("responses", {}).items():
                validation = answer.get("content", {}).get("application/json", {}).get("schema", {}).get("$ref", "")
                if status[:1] in ("4", "5") and ("content" not in answer or validation.endswith("/HTTPValidationError")):
                    answer["content"] = error  # FastAPI's own 422 body is not what the service answers
    for unused in ("HTTPValidationError", "ValidationError"):
        components.pop(unused, None)
    app.openapi_schema = schema
    return schema


def app_from_environment() -> FastAPI:
    """Return the app of ``uvicorn api.app:app_from_environment --factory``: settings from ``GAMUT_*``, gamut read at startup."""
    return create_app(get_settings(), preload=True)


#: ``uvicorn api.app:app``'s app: declared only (no value), so the first access goes to :func:`__getattr__`, which binds it
app: FastAPI


def __getattr__(name: str) -> Any:
    """``api.app.app`` (what ``uvicorn api.app:app`` serves): built from the process's settings at the first access."""
    if name == "app":
        global app
        app = create_app()
        return app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
