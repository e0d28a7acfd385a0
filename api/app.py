"""The gamut HTTP service: a FastAPI app over the catalog.

============================  ==============================================================
endpoint                      answer
============================  ==============================================================
``GET /health``               ``{"status": "ok", "version": ..., "db": "ok"}``; 503 with the
                              reason when the catalog cannot be reached
``GET /v1/sweeps``            every sweep with its progress, newest first
``GET /v1/sweeps/{sweep_id}`` one sweep: status, shard counts, tables done, fraction done,
                              failed shards with their errors, timings (404 if unknown)
============================  ==============================================================

Run it with ``uvicorn api.app:app`` (settings from ``GAMUT_*`` variables, see
:mod:`api.settings`). Building the app opens no database: the catalog is
opened at the first request that needs it (and again after a failure). In the
embedded mode that first request also migrates the schema; a deployed service
expects it migrated (``python -m api.catalog URL``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from datetime import datetime
from typing import Annotated, Any

from fastapi import Depends, FastAPI, HTTPException, Request, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from api.catalog import Catalog, CatalogError, NotFoundError, ShardRecord, SweepRecord
from api.catalog.models import utc_now
from api.settings import Settings, get_settings
from gamut import __version__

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


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the gamut HTTP service.

    Parameters
    ----------
    settings : Settings, optional
        Its settings; the process's (:func:`api.settings.get_settings`) by default.

    Returns
    -------
    fastapi.FastAPI
        The app. No database is touched until a request needs the catalog.
    """
    settings = settings or get_settings()
    lazy = _LazyCatalog(settings)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        yield
        lazy.close()

    app = FastAPI(title="gamut", version=__version__, summary="The realisable BRDF gamut of 3D printers", lifespan=lifespan)
    app.state.catalog = lazy
    app.state.settings = settings

    @app.exception_handler(CatalogError)
    async def _catalog_unavailable(_request: Request, exc: CatalogError) -> JSONResponse:
        logger.warning("catalog error: %s", exc)
        return JSONResponse(status_code=503, content={"detail": str(exc)})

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
    def get_sweep(sweep_id: int, catalog: CatalogDep) -> SweepProgress:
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

    return app


app = create_app()
