"""``GET /health`` (liveness and the catalog) and ``GET /v1/health`` (the gamut's summary)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Response

from api.deps import LazyCatalogDep, MatchingDep
from api.errors import ApiError
from api.schemas import Health, HealthV1
from gamut import __version__
from workers.catalog import CatalogError

logger = logging.getLogger(__name__)

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, responses={503: {"model": Health, "description": "catalog unreachable"}})
def health(catalog: LazyCatalogDep, response: Response) -> Health:
    """Report the version and whether the catalog answers."""
    try:
        catalog.get().ping()
    except CatalogError as exc:
        logger.warning("health: %s", exc)
        response.status_code = 503
        return Health(status="unavailable", version=__version__, db=str(exc))
    return Health(status="ok", version=__version__, db="ok")


@router.get("/v1/health", response_model=HealthV1)
def health_v1(service: MatchingDep) -> HealthV1:
    """Report the version and the gamut's summary (null, with the reason, when the store cannot be read)."""
    try:
        summary = service.gamut().summary()
    except ApiError as exc:
        return HealthV1(status="degraded", version=__version__, gamut=None, reason=exc.message)
    return HealthV1(status="ok", version=__version__, gamut=summary, reason=None)
