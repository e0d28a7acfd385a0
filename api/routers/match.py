"""``POST /v1/match`` (the k printable settings nearest a target) and ``POST /v1/targets`` (upload a measured BRDF).

Both read their body on the event loop (bounded: :data:`MAX_MATCH_BODY_BYTES`, and the app's body limit) and do
everything else in a worker thread behind the matcher's limiter (:meth:`api.matching.MatchService.run`): a match
request is parsed and validated there (:func:`parse_match_request`), matched, its recipes recorded and its answer
encoded, so that a large tabulated body never holds the loop that answers the other connections.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated, Any

import numpy as np
import orjson
from fastapi import APIRouter, File, Request, Response, UploadFile
from fastapi.exceptions import RequestValidationError
from pydantic import TypeAdapter, ValidationError

from api.deps import MatchingDep, RecipesDep
from api.errors import ApiError, responses
from api.matching import MatchService, to_target
from api.recipes import RecipeStore, recipe_options
from api.schemas import (
    MAX_SAMPLES,
    MatchOut,
    MatchRequest,
    MatchResponse,
    Predicted,
    Sample,
    TabulatedSpec,
    UploadedTarget,
)
from gamut.match.gamut import Gamut, Match
from gamut.simulate import HemisphereGrid

router = APIRouter(prefix="/v1", tags=["match"])

#: the largest ``POST /v1/match`` body [bytes]: 50,000 tabulated samples (MAX_SAMPLES) with every float written out
#: in full are about 5.5 MB
MAX_MATCH_BODY_BYTES = 8 * 1024 * 1024

#: bodies up to this size [bytes] are also kept as answer-cache keys as they came, so that the same request again is
#: answered on the event loop without waiting behind the matches in progress (an analytic target's body is ~100 B)
RAW_KEY_BYTES = 4096

#: tabulated samples validated in one call (:func:`parse_match_request`): about 20 ms of CPU, the GIL held
SAMPLE_BATCH = 500
_SAMPLES = TypeAdapter(list[Sample])

#: the body of ``POST /v1/match`` in the OpenAPI schema (the route validates it itself, in a worker thread)
_MATCH_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"$ref": "#/components/schemas/MatchRequest"}}}}}
#: ``POST /v1/targets`` also takes the file as the raw body
_RAW_UPLOAD = {"requestBody": {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}}


def match_out(match: Match, gamut: Gamut, recipe_id: str) -> MatchOut:
    """Return one match as the answer's model (built with ``model_construct``: its values are typed already)."""
    d = match_json(match, gamut, recipe_id)
    predicted = Predicted.model_construct(**{k: v.tolist() for k, v in d.pop("predicted").items()})
    return MatchOut.model_construct(**d, predicted=predicted)


def match_json(match: Match, gamut: Gamut, recipe_id: str, predicted: bool = True, *,
               encoded_grid: bool = False) -> dict[str, Any]:
    """Return one match of ``POST /v1/match`` as :class:`MatchOut` lays it out, its arrays as numpy (for orjson).

    ``predicted``: include the predicted table (the request's field of that name). ``encoded_grid``: its ``wo`` and
    ``wo_solid_angle`` as the grid's JSON fragments (:func:`grid_json`, for ``orjson.dumps``), not as arrays.
    """
    params = {k: (bool(v) if isinstance(v, bool | np.bool_) else float(v)) for k, v in match.params.items()}
    out = {"rank": int(match.rank), "printer": str(match.printer), "family": str(match.family),
           "profile": str(match.profile), "params": params, "error": float(match.error), "metric": str(match.metric),
           "recipe_id": recipe_id, "limits": [str(x) for x in match.limits]}
    if predicted:
        wo, solid_angle = grid_json(gamut.grid) if encoded_grid else grid_arrays(gamut.grid)
        out["predicted"] = {"wi": np.ascontiguousarray(match.wi_dir, float), "wo": wo, "wo_solid_angle": solid_angle,
                            "brdf": np.ascontiguousarray(match.table, float)}
    return out


def grid_arrays(grid: HemisphereGrid) -> tuple[np.ndarray, np.ndarray]:
    """Return the predicted table's ``wo`` (n_wo, 3) and ``wo_solid_angle`` (n_wo,) [sr] on ``grid``."""
    return np.ascontiguousarray(grid.centres, float), np.full(grid.size, float(grid.solid_angle))


@lru_cache(maxsize=8)
def grid_json(grid: HemisphereGrid) -> tuple[orjson.Fragment, orjson.Fragment]:
    """Return :func:`grid_arrays` as JSON, encoded once.

    Every match on the grid has the same: on a 64 x 64 grid at 6 incidences they are 16,384 of a match's 40,960
    numbers. Spliced in as fragments (the same bytes), a five-match answer of the ``small`` preset (3.2 MB) is
    encoded in 1.9 ms instead of 4.3 ms.
    """
    wo, solid_angle = grid_arrays(grid)
    return (orjson.Fragment(orjson.dumps(wo, option=orjson.OPT_SERIALIZE_NUMPY)),
            orjson.Fragment(orjson.dumps(solid_angle, option=orjson.OPT_SERIALIZE_NUMPY)))


def _invalid(exc: ValidationError, *prefix: str | int, offset: int = 0) -> RequestValidationError:
    """Return pydantic's errors as FastAPI's, located in the body (``prefix``, the first index shifted by ``offset``)."""
    errors = []
    for e in exc.errors(include_url=False, include_context=True):
        loc = list(e["loc"])
        if offset and loc and isinstance(loc[0], int):
            loc[0] += offset
        errors.append({**e, "loc": ("body", *prefix, *loc)})
    return RequestValidationError(errors)


def parse_match_request(body: bytes) -> MatchRequest:
    """Validate a ``POST /v1/match`` body; a ``RequestValidationError`` (422 naming the field) when it does not fit.

    A tabulated target's samples are validated :data:`SAMPLE_BATCH` at a time: pydantic holds the GIL for the whole of
    one call, so one call over all samples would keep the event loop from running meanwhile although it runs in a
    worker thread; between batches the loop gets its turn. The JSON parse is one call (orjson), bounded by
    :data:`MAX_MATCH_BODY_BYTES`.
    """
    try:
        data = orjson.loads(body)
    except orjson.JSONDecodeError as exc:
        raise RequestValidationError([{"type": "json_invalid", "loc": ("body",), "msg": "JSON decode error",
                                       "ctx": {"error": str(exc)}}]) from None
    target = data.get("target") if isinstance(data, dict) else None
    samples = target.get("samples") if isinstance(target, dict) and target.get("model") == "tabulated" else None
    if isinstance(target, dict) and isinstance(samples, list) and len(samples) <= MAX_SAMPLES:
        checked: list[Sample] = []
        for start in range(0, len(samples), SAMPLE_BATCH):
            try:
                checked += _SAMPLES.validate_python(samples[start:start + SAMPLE_BATCH])
            except ValidationError as exc:
                raise _invalid(exc, "target", "tabulated", "samples", offset=start) from None
        target["samples"] = checked  # models already: not validated again below
    try:
        return MatchRequest.model_validate(data)
    except ValidationError as exc:
        raise _invalid(exc) from None


def answer(body: bytes, service: MatchService, recipes: RecipeStore) -> bytes:
    """Answer a ``POST /v1/match`` body: validate, then the kept answer, or match, record the recipes and encode."""
    query = parse_match_request(body)
    key = None if isinstance(query.target, TabulatedSpec) else query.model_dump_json()
    kept = service.answers.get(key) if key is not None else None
    if kept is not None:
        return kept
    target = to_target(query.target, service.uploaded)
    gamut = service.gamut()
    found = service.match(target, query.printer, query.k, query.metric)
    spec = service.spec()
    ids = recipes.issue_many([(m.printer, m.family, m.params, recipe_options(m.printer, m.family, m.params, spec))
                              for m in found])
    matches = [match_json(m, gamut, rid, query.predicted, encoded_grid=True) for m, rid in zip(found, ids, strict=True)]
    # orjson writes the float64 arrays directly (non-finite values as null, as pydantic would)
    out = orjson.dumps({"matches": matches}, option=orjson.OPT_SERIALIZE_NUMPY)
    if key is not None:
        service.answers.put(key, out)
        if len(body) <= RAW_KEY_BYTES:
            service.answers.put(body, out)  # the same bytes again are answered on the event loop (match)
    return out


async def read_body(request: Request, limit: int) -> bytes:
    """Return the request body, 413 as soon as it passes ``limit`` bytes."""
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise ApiError(413, f"the body is over the {limit} bytes this route takes; send fewer samples, or upload a "
                                "measured file with POST /v1/targets")
        chunks.append(chunk)
    return b"".join(chunks)


@router.post("/match", operation_id="match", response_model=MatchResponse, openapi_extra=_MATCH_BODY,
             responses=responses(404, 413, 422, 503, _404="unknown target_id",
                                 _503="no readable gamut store, or too many matches waiting (Retry-After)"))
async def match(request: Request, service: MatchingDep, recipes: RecipesDep) -> Response:
    """Return the k printable settings nearest the target, best first, each with a recipe id."""
    body = await read_body(request, MAX_MATCH_BODY_BYTES)
    kept = service.answers.get(body) if len(body) <= RAW_KEY_BYTES else None  # a dict lookup: no thread, no queue
    if kept is not None:
        return Response(kept, media_type="application/json")
    target_id = uploaded_id(body) if len(body) <= RAW_KEY_BYTES else None
    if target_id is not None:  # another worker's upload is read back on the upload thread, not the match thread
        await service.load_upload(target_id)
    return Response(await service.run(answer, body, service, recipes), media_type="application/json")


def uploaded_id(body: bytes) -> str | None:
    """Return the ``target_id`` of a body that matches an uploaded target, else None (the match validates the body)."""
    try:
        data = orjson.loads(body)
    except orjson.JSONDecodeError:
        return None
    target = data.get("target") if isinstance(data, dict) else None
    if isinstance(target, dict) and target.get("model") == "uploaded" and isinstance(target.get("target_id"), str):
        return str(target["target_id"])
    return None


@router.post("/targets", operation_id="upload_target", response_model=UploadedTarget, status_code=201,
             openapi_extra=_RAW_UPLOAD, responses=responses(413, 422, 503, _422="not a MERL or RGL file, or a malformed one",
                                                            _503="too many uploads waiting (Retry-After)"))
async def upload_target(request: Request, service: MatchingDep,
                        file: Annotated[UploadFile | None, File(description="a MERL .binary or RGL .bsdf")] = None,
                        ) -> UploadedTarget:
    """Upload a MERL .binary or RGL .bsdf (told by content) as the form field ``file`` or the raw body."""
    if file is not None:
        data, filename = await file.read(), file.filename or ""
    else:
        if request.headers.get("content-type", "").startswith("multipart/form-data"):
            raise ApiError(422, "the form has no file: send the BRDF file as the form field 'file'", field="file")
        data, filename = await request.body(), ""
    if not data:
        raise ApiError(422, "the file is empty: send a MERL .binary or RGL .bsdf", field="file")
    up = await service.run_upload(service.upload, data, filename)
    return UploadedTarget(target_id=up.target_id, format=up.format, name=up.name,  # type: ignore[arg-type]
                          missing_fraction=up.missing_fraction)
