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

Every error has the one body of :mod:`api.errors`; the guards of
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
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from datetime import datetime
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import orjson
from fastapi import Depends, FastAPI, HTTPException, Request, Response
from fastapi import Path as PathParam
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from workers.catalog import Catalog, CatalogError, NotFoundError, ProfileRecord, ShardRecord, SweepRecord
from workers.catalog.models import utc_now
from api.connections import RecycleConnections
from api.errors import ApiError, install_error_handlers
from api.guards import DEFAULT_MAX_BODY_BYTES, DEFAULT_RATE, ApiKeyMiddleware, BodyLimitMiddleware, RateLimit, RateLimitMiddleware
from api.matching import MatchService, to_target, upload_content
from api.recipes import RecipeStore, recipe_options
from api.schemas import (
    AshikhminShirleySpec,
    BlinnPhongSpec,
    FamilyInfo,
    HealthV1,
    MatchOut,
    MatchRequest,
    MatchResponse,
    MaterialProvenance,
    MicrofacetSpec,
    Predicted,
    PrinterInfo,
    PrintersResponse,
    ProfileProvenance,
    RecipeOut,
    UploadedTarget,
)
from api.settings import Settings, get_settings
from api.svbrdf import JobStore, SVJobOut, SVRegionOut, form_parts, make_job, parse_request
from api.sweeps import SweepRequest, SweepStarted, start_sweep
from gamut import __version__
from gamut.errors import InvalidParameterError
from gamut.match.gamut import Gamut, Match
from gamut.match.targets import Target
from gamut.simulate.bins import HemisphereGrid

logger = logging.getLogger(__name__)


class _LazyCatalog:
    """The app's catalog, opened on first use by whichever request thread comes first."""

    def __init__(self, settings: Settings) -> None:
        self._settings = settings
        self._lock = threading.Lock()
        self._catalog: Catalog | None = None

    def get(self) -> Catalog:
        with self._lock:
            if self._catalog is None:
                self._catalog = Catalog(self._settings.db_url, migrate=self._settings.environment == "embedded")
            return self._catalog

    def close(self) -> None:
        with self._lock:
            if self._catalog is not None:
                self._catalog.dispose()
                self._catalog = None


def _catalog(request: Request) -> Catalog:
    lazy: _LazyCatalog = request.app.state.catalog
    return lazy.get()


CatalogDep = Annotated[Catalog, Depends(_catalog)]


# -- response models ---------------------------------------------------------------------------


class Health(BaseModel):
    """Liveness of the service and reachability of its catalog."""

    status: str = Field(description="`ok`, or `unavailable` when the catalog cannot be reached")
    version: str = Field(description="gamut's version")
    db: str = Field(description="`ok`, or why the catalog cannot be reached")


class SweepTimings(BaseModel):
    """When a sweep ran and how much compute its done shards took."""

    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    elapsed_s: float | None = Field(description="wall time since the start (to the end if finished) [s]")
    shard_seconds: float = Field(description="summed compute time of the done shards [s]")
    mean_shard_seconds: float | None = Field(description="mean compute time per done shard [s]")


class SweepSummary(BaseModel):
    """A sweep and its progress."""

    id: int
    name: str
    status: str = Field(description="pending, running, completed, failed or interrupted")
    profiles: list[str]
    counts: dict[str, int] = Field(description="shards per status (pending, running, done, failed)")
    total_shards: int
    tables: int = Field(description="BRDF tables over all shards")
    tables_done: int = Field(description="BRDF tables in done shards")
    fraction_done: float = Field(description="tables_done / tables (0 without tables)")
    error: str | None
    timings: SweepTimings


class FailedShard(BaseModel):
    """A shard whose last attempt failed."""

    family: str
    index: int
    attempts: int
    error: str | None
    worker: str | None
    finished_at: datetime | None


class SweepProgress(SweepSummary):
    """A sweep with its spec, its driver and its failed shards."""

    spec: dict[str, Any]
    spec_hash: str
    seed: int
    store_url: str
    driver: str | None = Field(description="host:pid of the driver that ran it last")
    failed: list[FailedShard]


def _summary_fields(record: SweepRecord) -> dict[str, Any]:
    end = record.finished_at or utc_now()
    done = record.counts.get("done", 0)
    timings = SweepTimings(
        created_at=record.created_at,
        started_at=record.started_at,
        finished_at=record.finished_at,
        elapsed_s=(end - record.started_at).total_seconds() if record.started_at else None,
        shard_seconds=record.seconds,
        mean_shard_seconds=record.seconds / done if done else None,
    )
    return {
        "id": record.id,
        "name": record.name,
        "status": record.status,
        "profiles": record.profiles,
        "counts": record.counts,
        "total_shards": record.total_shards,
        "tables": record.tables,
        "tables_done": record.tables_done,
        "fraction_done": record.fraction_done,
        "error": record.error,
        "timings": timings,
    }


def _failed_shard(shard: ShardRecord) -> FailedShard:
    return FailedShard(
        family=shard.family,
        index=shard.index,
        attempts=shard.attempts,
        error=shard.error,
        worker=shard.worker,
        finished_at=shard.finished_at,
    )


# -- the app -----------------------------------------------------------------------------------


_DEFAULT_STORE = object()

#: error answers documented on every /v1 route
_ERRORS: dict[int | str, dict[str, Any]] = {422: {"description": "invalid request, naming the field"},
                                            503: {"description": "the gamut store cannot be read"}}
_UPLOAD_BODY = {"requestBody": {"required": True, "content": {
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"],
                                       "properties": {"file": {"type": "string", "format": "binary"}}}},
    "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}}


def _printers(gamut: Gamut, profiles: list[ProfileProvenance] | None = None) -> PrintersResponse:
    out = []
    for printer in gamut.printers:
        fams = [f for f in gamut.families if f.printer == printer]
        out.append(PrinterInfo(printer=printer, profiles=list(dict.fromkeys(f.profile for f in fams)),
                               families=[FamilyInfo(family=f.family, profile=f.profile, axes=list(f.axis_names)) for f in fams]))
    return PrintersResponse(printers=out, profiles=profiles or [])


def _profile_provenance(gamut: Gamut, service: MatchService, catalog: Callable[[], Catalog]) -> list[ProfileProvenance]:
    """Return the provenance of the gamut's profiles: as its sweep recorded them in the catalog, else from the profiles.

    The sweep is the one named by the store's ``sweep_id`` attribute; a catalog that cannot be reached or does not
    know it leaves the profiles themselves (a shipped name, or a file checked against its content hash) to answer.
    A profile that neither knows is left out.
    """
    from gamut.profiles import load_profile
    from workers.store import StoreError, store_attrs

    references: dict[str, str] = {}
    for fam in gamut.families:
        references.setdefault(fam.printer, fam.profile)
    recorded: dict[str, ProfileRecord] = {}
    try:
        sweep_id = (store_attrs(service.store) or {}).get("sweep_id") if service.store else None
        if isinstance(sweep_id, int) and not isinstance(sweep_id, bool):
            recorded = {r.printer: r for r in catalog().sweep_profiles(sweep_id)}
    except (CatalogError, StoreError) as exc:  # NotFoundError is a CatalogError
        logger.info("profile provenance from the profiles themselves: %s", exc)
    out = []
    for printer, reference in references.items():
        rec = recorded.get(printer)
        if rec is not None and rec.content_hash is not None:
            prov = rec.provenance or {}
            out.append(ProfileProvenance(
                name=rec.name, printer=printer, reference=reference, content_hash=rec.content_hash, measured=rec.measured,
                materials={k: MaterialProvenance(measured=v, source=prov.get(f"materials.{k}", {}).get("source"))
                           for k, v in rec.materials_measured().items()},
                source=rec.source, recorded_in="catalog"))
            continue
        try:
            p = load_profile(reference)
        except InvalidParameterError as exc:
            logger.warning("profile %s of the gamut cannot be read: %s", reference, exc)
            continue
        out.append(ProfileProvenance(
            name=p.name, printer=printer, reference=reference, content_hash=p.content_hash, measured=p.measured,
            materials={k: MaterialProvenance(measured=v, source=p.section_provenance(f"materials.{k}").get("source"))
                       for k, v in p.materials_measured().items()},
            source=p.path or p.source, recorded_in="profile"))
    return out


def _match_out(match: Match, gamut: Gamut, recipe_id: str) -> MatchOut:
    """Return :func:`_match_json` as the answer's model, built with ``model_construct``.

    The values are typed already; validating thousands of floats cost more than the match.
    """
    d = _match_json(match, gamut, recipe_id)
    predicted = Predicted.model_construct(**{k: v.tolist() for k, v in d.pop("predicted").items()})
    return MatchOut.model_construct(**d, predicted=predicted)


@lru_cache(maxsize=8)
def _grid_json(grid: HemisphereGrid) -> tuple[orjson.Fragment, orjson.Fragment]:
    """Return the JSON of a grid's exit directions and solid angles, made once: the same in every match of a gamut."""
    wo = orjson.dumps(np.ascontiguousarray(grid.centres, float), option=orjson.OPT_SERIALIZE_NUMPY)
    omega = orjson.dumps(np.full(grid.size, float(grid.solid_angle)), option=orjson.OPT_SERIALIZE_NUMPY)
    return orjson.Fragment(wo), orjson.Fragment(omega)


def _match_json(match: Match, gamut: Gamut, recipe_id: str, *, fragments: bool = False) -> dict[str, Any]:
    """Return one match of ``POST /v1/match`` as :class:`MatchOut` lays it out, its arrays as numpy (for orjson).

    ``fragments``: ``wo`` and ``wo_solid_angle`` as the grid's JSON made once (:func:`_grid_json`; orjson only).
    """
    grid = gamut.grid
    params = {k: (bool(v) if isinstance(v, bool | np.bool_) else float(v)) for k, v in match.params.items()}
    wo, omega = _grid_json(grid) if fragments else (np.ascontiguousarray(grid.centres, float),
                                                     np.full(grid.size, float(grid.solid_angle)))
    predicted = {"wi": np.ascontiguousarray(match.wi_dir, float), "wo": wo, "wo_solid_angle": omega,
                 "brdf": np.ascontiguousarray(match.table, float)}
    return {"rank": int(match.rank), "printer": str(match.printer), "family": str(match.family),
            "profile": str(match.profile), "params": params, "error": float(match.error), "metric": str(match.metric),
            "recipe_id": recipe_id, "predicted": predicted, "limits": [str(x) for x in match.limits]}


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
    lazy = _LazyCatalog(settings)
    recipes = RecipeStore(recipes_dir if recipes_dir is not None else settings.recipes_dir, catalog=lazy.get)
    service = MatchService(settings.store if store is _DEFAULT_STORE else store if isinstance(store, str) else None,
                           uploads_dir=lambda: recipes.folder / "targets")
    jobs = JobStore(recipes)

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
    app.state.catalog = lazy
    app.state.settings = settings
    app.state.matching = service
    app.state.recipes = recipes
    install_error_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=max_body_bytes)
    if settings.environment == "deployed":
        app.add_middleware(ApiKeyMiddleware, api_key=settings.api_key.get_secret_value())
    if rate is not None:
        app.add_middleware(RateLimitMiddleware, rate=rate)
    if settings.keepalive_requests:  # outermost: every answer counts, a 429 or 413 too
        app.add_middleware(RecycleConnections, every=settings.keepalive_requests)

    @app.get("/health", response_model=Health, responses={503: {"model": Health, "description": "catalog unreachable"}})
    def health(request: Request, response: Response) -> Health:
        """Report the version and whether the catalog answers."""
        try:
            _catalog(request).ping()
        except CatalogError as exc:
            logger.warning("health: %s", exc)
            response.status_code = 503
            return Health(status="unavailable", version=__version__, db=str(exc))
        return Health(status="ok", version=__version__, db="ok")

    @app.get("/v1/sweeps", response_model=list[SweepSummary])
    def list_sweeps(catalog: CatalogDep) -> list[SweepSummary]:
        """List every sweep with its progress, newest first."""
        return [SweepSummary(**_summary_fields(r)) for r in catalog.list_sweeps()]

    @app.get("/v1/sweeps/{sweep_id}", response_model=SweepProgress, responses={404: {"description": "no such sweep"}})
    def get_sweep(sweep_id: Annotated[int, PathParam(ge=1, le=2**31 - 1, description="the sweep's id (GET /v1/sweeps)")],
                  catalog: CatalogDep) -> SweepProgress:
        """Return one sweep's progress: shard counts, fraction done, failed shards with their errors, timings."""
        try:
            record = catalog.get_sweep(sweep_id)
            failed = catalog.shards(sweep_id, status="failed")
        except NotFoundError:
            detail = f"no sweep with sweep_id {sweep_id}; GET /v1/sweeps lists the sweeps"
            raise HTTPException(status_code=404, detail=detail) from None
        return SweepProgress(
            **_summary_fields(record),
            spec=record.spec,
            spec_hash=record.spec_hash,
            seed=record.seed,
            store_url=record.store_url,
            driver=record.driver,
            failed=[_failed_shard(s) for s in failed],
        )

    @app.get("/v1/health", response_model=HealthV1)
    def health_v1() -> HealthV1:
        """Report the version and the gamut's summary (null, with the reason, when the store cannot be read)."""
        try:
            summary = service.gamut().summary()
        except ApiError as exc:
            return HealthV1(status="degraded", version=__version__, gamut=None, reason=exc.message)
        return HealthV1(status="ok", version=__version__, gamut=summary, reason=None)

    profile_provenance: dict[int, list[ProfileProvenance]] = {}  # per gamut object: what its profiles were

    @app.get("/v1/printers", response_model=PrintersResponse, responses={503: _ERRORS[503]})
    def printers() -> PrintersResponse:
        """List the printers of the gamut with their profiles and families, and the profiles' provenance."""
        gamut = service.gamut()
        key = id(gamut)
        if key not in profile_provenance:
            found = _profile_provenance(gamut, service, lazy.get)
            if len(found) < len(gamut.printers):  # something did not answer: ask again next time
                return _printers(gamut, found)
            profile_provenance.clear()
            profile_provenance[key] = found
        return _printers(gamut, profile_provenance[key])

    @app.get("/v1/gamut", responses={503: _ERRORS[503]})
    def gamut_summary() -> dict[str, Any]:
        """Describe the gamut: per family its printer, profile, axes, tables and missing ones (Gamut.summary())."""
        return service.gamut().summary()

    @app.post("/v1/match", response_model=MatchResponse, responses={**_ERRORS, 404: {"description": "unknown target_id"}})
    async def match(query: MatchRequest) -> Response:
        """Return the k printable settings nearest the target, best first, each with a recipe id."""
        if isinstance(query.target, AshikhminShirleySpec | BlinnPhongSpec | MicrofacetSpec):  # cheap to build, and a
            target = to_target(query.target, service.uploaded)  # repeated query is answered here, without the threads
            body = service.answers.get((target, query.printer, query.k, query.metric))
            if body is not None:
                return Response(body, media_type="application/json")
            if service.on_loop(query.metric):  # a match of a few ms: on the loop, with no thread hand-off
                return answer(query, target, here=True)
            return await run_in_threadpool(answer, query, target)
        return await run_in_threadpool(answer, query, None)

    def answer(query: MatchRequest, target: Target | None, here: bool = False) -> Response:
        """Match ``query`` (its ``target`` when the cache was already asked for it) and keep the answer.

        ``here``: on the calling thread (the event loop) without waiting for a turn (:meth:`MatchService.match_here`).
        """
        body = None
        if target is None:
            target = to_target(query.target, service.uploaded)  # an uploaded one may be read back from disk
            body = service.answers.get((target, query.printer, query.k, query.metric))
        key = (target, query.printer, query.k, query.metric)
        if body is None:
            gamut = service.gamut()
            find = service.match_here if here else service.match
            found = find(target, query.printer, query.k, query.metric)
            spec = service.spec()
            out = []
            for m in found:
                options = recipe_options(m.printer, m.family, m.params, spec)
                out.append(_match_json(m, gamut, recipes.issue(m.printer, m.family, m.params, options), fragments=True))
            # orjson writes the float64 arrays directly (non-finite values as null, as pydantic would)
            body = orjson.dumps({"matches": out}, option=orjson.OPT_SERIALIZE_NUMPY)
            service.answers.put(key, body)
        return Response(body, media_type="application/json")

    @app.post("/v1/targets", response_model=UploadedTarget, status_code=201, openapi_extra=_UPLOAD_BODY,
              responses={422: {"description": "not a MERL or RGL file, or a malformed one"},
                         413: {"description": "over the body limit"}})
    async def upload_target(request: Request) -> UploadedTarget:
        """Upload a MERL .binary or RGL .bsdf (detected by content) as a target for POST /v1/match."""
        body = await request.body()
        filename, data = upload_content(request.headers.get("content-type", ""), body)
        up = await run_in_threadpool(service.upload, data, filename)
        return UploadedTarget(target_id=up.target_id, format=up.format, name=up.name,  # type: ignore[arg-type]
                              missing_fraction=up.missing_fraction)

    @app.get("/v1/recipes/{recipe_id}", response_model=RecipeOut, responses={404: {"description": "unknown recipe"}})
    def get_recipe(recipe_id: str) -> RecipeOut:
        """Return the recipe (printer, family, parameters, geometry or pattern, profile) and the names of its files."""
        data = recipes.recipe(recipe_id).to_dict()
        data["recipe_id"] = recipe_id
        return RecipeOut(**data)

    @app.get("/v1/recipes/{recipe_id}/files/{name}", response_class=FileResponse,
             responses={404: {"description": "unknown recipe or file"},
                        200: {"content": {t: {} for t in ("model/stl", "model/3mf", "image/png", "application/zip",
                                                          "application/json")}}})
    def get_recipe_file(recipe_id: str, name: str) -> FileResponse:
        """Download one file of a recipe (STL, 3MF, PNG, layer archive, JSON), written at the first request."""
        path, media_type = recipes.file(recipe_id, name)
        return FileResponse(path, media_type=media_type, filename=name)

    @app.head("/v1/recipes/{recipe_id}/files/{name}", response_class=FileResponse,
              responses={404: {"description": "unknown recipe or file"}})
    def head_recipe_file(recipe_id: str, name: str) -> FileResponse:
        """Return the headers of a recipe file's download (type, length) without its body."""
        path, media_type = recipes.file(recipe_id, name)
        return FileResponse(path, media_type=media_type, filename=name)

    @app.post("/v1/sweeps", response_model=SweepStarted, status_code=202,
              responses={422: _ERRORS[422], 409: {"description": "the store already exists"}})
    def post_sweep(query: SweepRequest) -> SweepStarted:
        """Validate a sweep spec (or preset) and run it in the background; follow it with GET /v1/sweeps/{id}."""
        return start_sweep(query, settings)

    @app.post("/v1/svbrdf", response_model=SVJobOut, responses={**_ERRORS, 404: {"description": "unknown target_id"}},
              openapi_extra={"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
                  "type": "object", "required": ["labels", "targets", "printer", "size_mm"],
                  "properties": {"labels": {"type": "string", "format": "binary"}, "targets": {"type": "string"},
                                 "printer": {"type": "string", "enum": ["polyjet", "dlp"]}, "size_mm": {"type": "string"}}}}}}})
    async def post_svbrdf(request: Request) -> SVJobOut:
        """Match every label of a label map to its target and return one print job with a recipe per region."""
        parts = form_parts(request.headers.get("content-type", ""), await request.body())
        query = parse_request(parts)
        job_id, job, found = await run_in_threadpool(make_job, query, service, recipes, jobs)
        gamut = service.gamut()
        regions = [SVRegionOut(label=label, pixels=job.pixels[label], match=_match_out(m, gamut, rid))
                   for label, (m, rid) in found.items()]
        return SVJobOut(job_id=job_id, printer=job.printer, regions=regions, files=list(job.files))

    @app.get("/v1/jobs/{job_id}/files/{name}", response_class=FileResponse,
             responses={404: {"description": "unknown job or file"}})
    def get_job_file(job_id: str, name: str) -> FileResponse:
        """Download one file of a spatially varying job (PNG, layer archive, STL, JSON)."""
        path, media_type = jobs.file(job_id, name)
        return FileResponse(path, media_type=media_type, filename=name)

    @app.head("/v1/jobs/{job_id}/files/{name}", response_class=FileResponse,
              responses={404: {"description": "unknown job or file"}})
    def head_job_file(job_id: str, name: str) -> FileResponse:
        """Return the headers of a job file's download (type, length) without its body."""
        path, media_type = jobs.file(job_id, name)
        return FileResponse(path, media_type=media_type, filename=name)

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
