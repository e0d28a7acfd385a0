"""``POST /v1/match`` (the k printable settings nearest a target) and ``POST /v1/targets`` (upload a measured BRDF)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import orjson
from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from api.deps import MatchingDep, RecipesDep
from api.matching import MatchService, to_target, upload_content
from api.recipes import RecipeStore, recipe_options
from api.routers.common import ERRORS
from api.schemas import (
    AshikhminShirleySpec,
    BlinnPhongSpec,
    MatchOut,
    MatchRequest,
    MatchResponse,
    MicrofacetSpec,
    Predicted,
    UploadedTarget,
)
from gamut.match.gamut import Gamut, Match
from gamut.match.targets import Target
from gamut.simulate.bins import HemisphereGrid

router = APIRouter(prefix="/v1", tags=["match"])

_UPLOAD_BODY = {"requestBody": {"required": True, "content": {
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"],
                                       "properties": {"file": {"type": "string", "format": "binary"}}}},
    "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}}


def match_out(match: Match, gamut: Gamut, recipe_id: str) -> MatchOut:
    """Return :func:`match_json` as the answer's model, built with ``model_construct``.

    The values are typed already; validating thousands of floats cost more than the match.
    """
    d = match_json(match, gamut, recipe_id)
    predicted = Predicted.model_construct(**{k: v.tolist() for k, v in d.pop("predicted").items()})
    return MatchOut.model_construct(**d, predicted=predicted)


@lru_cache(maxsize=8)
def _grid_json(grid: HemisphereGrid) -> tuple[orjson.Fragment, orjson.Fragment]:
    """Return the JSON of a grid's exit directions and solid angles, made once: the same in every match of a gamut."""
    wo = orjson.dumps(np.ascontiguousarray(grid.centres, float), option=orjson.OPT_SERIALIZE_NUMPY)
    omega = orjson.dumps(np.full(grid.size, float(grid.solid_angle)), option=orjson.OPT_SERIALIZE_NUMPY)
    return orjson.Fragment(wo), orjson.Fragment(omega)


def match_json(match: Match, gamut: Gamut, recipe_id: str, *, fragments: bool = False) -> dict[str, Any]:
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


def _answer(query: MatchRequest, target: Target | None, service: MatchService, recipes: RecipeStore,
            here: bool = False) -> Response:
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
            out.append(match_json(m, gamut, recipes.issue(m.printer, m.family, m.params, options), fragments=True))
        # orjson writes the float64 arrays directly (non-finite values as null, as pydantic would)
        body = orjson.dumps({"matches": out}, option=orjson.OPT_SERIALIZE_NUMPY)
        service.answers.put(key, body)
    return Response(body, media_type="application/json")


@router.post("/match", response_model=MatchResponse, responses={**ERRORS, 404: {"description": "unknown target_id"}})
async def match(query: MatchRequest, service: MatchingDep, recipes: RecipesDep) -> Response:
    """Return the k printable settings nearest the target, best first, each with a recipe id."""
    if isinstance(query.target, AshikhminShirleySpec | BlinnPhongSpec | MicrofacetSpec):  # cheap to build, and a
        target = to_target(query.target, service.uploaded)  # repeated query is answered here, without the threads
        body = service.answers.get((target, query.printer, query.k, query.metric))
        if body is not None:
            return Response(body, media_type="application/json")
        if service.on_loop(query.metric):  # a match of a few ms: on the loop, with no thread hand-off
            return _answer(query, target, service, recipes, here=True)
        return await run_in_threadpool(_answer, query, target, service, recipes)
    return await run_in_threadpool(_answer, query, None, service, recipes)


@router.post("/targets", response_model=UploadedTarget, status_code=201, openapi_extra=_UPLOAD_BODY,
             responses={422: {"description": "not a MERL or RGL file, or a malformed one"},
                        413: {"description": "over the body limit"}})
async def upload_target(request: Request, service: MatchingDep) -> UploadedTarget:
    """Upload a MERL .binary or RGL .bsdf (detected by content) as a target for POST /v1/match."""
    body = await request.body()
    filename, data = upload_content(request.headers.get("content-type", ""), body)
    up = await run_in_threadpool(service.upload, data, filename)
    return UploadedTarget(target_id=up.target_id, format=up.format, name=up.name,  # type: ignore[arg-type]
                          missing_fraction=up.missing_fraction)
