"""``/v1/sweeps``: list sweeps, follow one, start one (:mod:`api.sweeps`)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException
from fastapi import Path as PathParam

from api.deps import CatalogDep, SettingsDep
from api.routers.common import ERRORS
from api.schemas import FailedShard, SweepProgress, SweepSummary, SweepTimings
from api.sweeps import SweepRequest, SweepStarted, start_sweep
from workers.catalog import NotFoundError, ShardRecord, SweepRecord
from workers.catalog.models import utc_now

router = APIRouter(prefix="/v1/sweeps", tags=["sweeps"])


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
    return FailedShard(family=shard.family, index=shard.index, attempts=shard.attempts, error=shard.error,
                       worker=shard.worker, finished_at=shard.finished_at)


@router.get("", response_model=list[SweepSummary])
def list_sweeps(catalog: CatalogDep) -> list[SweepSummary]:
    """List every sweep with its progress, newest first."""
    return [SweepSummary(**_summary_fields(r)) for r in catalog.list_sweeps()]


@router.get("/{sweep_id}", response_model=SweepProgress, responses={404: {"description": "no such sweep"}})
def get_sweep(sweep_id: Annotated[int, PathParam(ge=1, le=2**31 - 1, description="the sweep's id (GET /v1/sweeps)")],
              catalog: CatalogDep) -> SweepProgress:
    """Return one sweep's progress: shard counts, fraction done, failed shards with their errors, timings."""
    try:
        record = catalog.get_sweep(sweep_id)
        failed = catalog.shards(sweep_id, status="failed")
    except NotFoundError:
        detail = f"no sweep with sweep_id {sweep_id}; GET /v1/sweeps lists the sweeps"
        raise HTTPException(status_code=404, detail=detail) from None
    return SweepProgress(**_summary_fields(record), spec=record.spec, spec_hash=record.spec_hash, seed=record.seed,
                         store_url=record.store_url, driver=record.driver, failed=[_failed_shard(s) for s in failed])


@router.post("", response_model=SweepStarted, status_code=202,
             responses={422: ERRORS[422], 409: {"description": "the store name is taken under the store root"},
                        429: {"description": "as many sweeps as the service runs at once (max_sweeps) are running"},
                        503: {"description": "the catalog could not record the sweep"}})
def post_sweep(query: SweepRequest, settings: SettingsDep) -> SweepStarted:
    """Record a sweep of a spec (or preset) into a new store named under the store root, and run it in the background.

    Answers with the new sweep's id as soon as it is recorded; follow it with GET /v1/sweeps/{id}.
    """
    return start_sweep(query, db_url=settings.db_url, store_root=settings.store_root, max_sweeps=settings.max_sweeps,
                       max_workers=settings.sweep_workers)
