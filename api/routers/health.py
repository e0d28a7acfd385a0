"""``GET /health`` (liveness and the catalog) and ``GET /v1/health`` (the gamut the service matches against).

Both are open (no API key: probes call them) and say no more than that to a caller without the key: ``/health``
answers ``catalog unreachable`` and logs the reason (which may hold the catalog's URL); ``/v1/health`` gives the
gamut's summary only to a caller with the key, or where none is required.
"""

from __future__ import annotations

import logging

from fastapi import APIRouter, Response

from api.deps import KeyGivenDep, LazyCatalogDep, MatchingDep
from api.errors import ApiError
from api.schemas import Health, HealthV1
from gamut import __version__
from workers.catalog import CatalogError

logger = logging.getLogger(__name__)

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, operation_id="liveness",
            responses={503: {"model": Health, "description": "catalog unreachable (the service log says why)"}})
def liveness(catalog: LazyCatalogDep, response: Response) -> Health:
    """Report the version and whether the catalog answers."""
    try:
        catalog.get().ping()
    except CatalogError as exc:
        logger.warning("health: the catalog is unreachable: %s", exc)
        response.status_code = 503
        return Health(status="unavailable", version=__version__, db="catalog unreachable")
    return Health(status="ok", version=__version__, db="ok")


@router.get("/v1/health", response_model=HealthV1, operation_id="health")
def health(service: MatchingDep, authorised: KeyGivenDep) -> HealthV1:
    """Report whether the gamut can be read; with the API key (or where none is required) also its summary."""
    try:
        summary = service.gamut().summary()
    except ApiError as exc:
        return HealthV1(status="degraded", version=__version__, gamut=None, reason=exc.message if authorised else None)
    return HealthV1(status="ok", version=__version__, gamut=summary if authorised else None, reason=None)
