"""``GET /v1/printers`` and ``GET /v1/gamut``: what the gamut holds and where its printer profiles come from."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter

from api.deps import MatchingDep, ServicesDep
from api.matching import MatchService
from api.routers.common import ERRORS
from api.schemas import FamilyInfo, MaterialProvenance, PrinterInfo, PrintersResponse, ProfileProvenance
from gamut.errors import InvalidParameterError
from gamut.match.gamut import Gamut
from workers.catalog import Catalog, CatalogError, ProfileRecord

logger = logging.getLogger(__name__)

router = APIRouter(prefix="/v1", tags=["gamut"])


def _printers(gamut: Gamut, profiles: list[ProfileProvenance] | None = None) -> PrintersResponse:
    out = []
    for printer in gamut.printers:
        fams = [f for f in gamut.families if f.printer == printer]
        out.append(PrinterInfo(printer=printer, profiles=list(dict.fromkeys(f.profile for f in fams)),
                               families=[FamilyInfo(family=f.family, profile=f.profile, axes=list(f.axis_names)) for f in fams]))
    return PrintersResponse(printers=out, profiles=profiles or [])


def profile_provenance(gamut: Gamut, service: MatchService, catalog: Callable[[], Catalog]) -> list[ProfileProvenance]:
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


@router.get("/printers", operation_id="printers", response_model=PrintersResponse, responses={503: ERRORS[503]})
def printers(services: ServicesDep) -> PrintersResponse:
    """List the printers of the gamut with their profiles and families, and the profiles' provenance."""
    gamut = services.matching.gamut()
    cache = services.provenance
    key = id(gamut)
    if key not in cache:
        found = profile_provenance(gamut, services.matching, services.catalog.get)
        if len(found) < len(gamut.printers):  # something did not answer: ask again next time
            return _printers(gamut, found)
        cache.clear()
        cache[key] = found
    return _printers(gamut, cache[key])


@router.get("/gamut", operation_id="gamut", responses={503: ERRORS[503]})
def gamut_summary(service: MatchingDep) -> dict[str, Any]:
    """Describe the gamut: per family its printer, profile, axes, tables and missing ones (Gamut.summary())."""
    return service.gamut().summary()
