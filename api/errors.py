"""The one error body of the HTTP service, and the handlers that turn every failure into it.

Every error answer, whatever raised it, has the body :class:`ErrorBody`::

    {"error": {"status": 422, "code": "validation_error", "message": "...", "field": "target.m"}}

``field`` names the request field at fault (dotted, list indices in brackets:
``target.samples[0].wi``) or is ``null``; ``message`` says what is wrong and
what to do next. Every route documents the statuses it may answer with this
schema in OpenAPI (:func:`responses`). Whatever the service raises to answer
an error is an :class:`ApiError`; the handlers below turn the library's and
the framework's exceptions into the same body.

=========  ======================  ==============================================================
status     code                    raised by
=========  ======================  ==============================================================
401        ``unauthorized``        :func:`api.deps.require_api_key` (no or a wrong ``X-API-Key``)
404        ``not_found``           an unknown route, sweep, recipe, recipe file or uploaded target
405        ``method_not_allowed``  a known route with another method
413        ``payload_too_large``   :mod:`api.guards` (the request body limit)
422        ``validation_error``    a request that does not fit its schema (pydantic), or a body that is not
                                   JSON text (FastAPI's 400)
422        ``invalid_parameter``   a value the library refuses (:class:`gamut.errors.InvalidParameterError`)
                                   or a file it cannot read
422        ``no_candidates``       no computed table for the printer asked
429        ``rate_limited``        :mod:`api.guards` (with ``Retry-After`` seconds)
503        ``unavailable``         the catalog or the gamut store cannot be reached or read (the reason is
                                   logged, never answered: it may hold a URL or a password)
500        ``internal_error``      anything else; logged with its traceback, answered without internals
=========  ======================  ==============================================================
"""

from __future__ import annotations

import json
import logging
from collections.abc import Awaitable, Callable, Iterable, Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.formparsers import MultiPartException

from gamut.errors import GamutError, InvalidParameterError
from gamut.match.gamut import NoCandidatesError
from workers.catalog import CatalogError

logger = logging.getLogger(__name__)

#: status -> code for errors that carry no code of their own
STATUS_CODES = {400: "bad_request", 401: "unauthorized", 404: "not_found", 405: "method_not_allowed", 413: "payload_too_large",
                422: "validation_error", 429: "rate_limited", 500: "internal_error", 503: "unavailable"}

#: tags of the target union (:mod:`api.schemas`): pydantic puts them in an error's location; a field name never has them
UNION_TAGS = frozenset({"blinn-phong", "ashikhmin-shirley", "ggx", "beckmann", "tabulated", "uploaded"})


#: what each status means on every route that documents it (:func:`responses`)
DESCRIPTIONS = {401: "no or a wrong API key in the X-API-Key header", 404: "an unknown id or file, named in the message",
                409: "a conflict with what exists, named in the message", 413: "the request body is over the limit",
                422: "an invalid request, naming the field", 429: "the client's rate limit is spent; retry after Retry-After s",
                503: "the catalog or the gamut store cannot be reached (a transient failure: retry)",
                500: "an internal error (logged by the service)"}


class ErrorDetail(BaseModel):
    """What went wrong."""

    status: int = Field(description="the HTTP status")
    code: str = Field(description="machine-readable: validation_error, invalid_parameter, not_found, rate_limited...")
    message: str = Field(description="what is wrong and what to do next")
    field: str | None = Field(description="the request field at fault (dotted: target.samples[0].wi), or null")


class ErrorBody(BaseModel):
    """The one body of every error answer."""

    error: ErrorDetail


def responses(*statuses: int, **described: str) -> dict[int | str, dict[str, Any]]:
    """Return the ``responses=`` of a route: each status with :class:`ErrorBody` and its description.

    ``described`` overrides a description by status (``_404="unknown recipe"``).
    """
    out: dict[int | str, dict[str, Any]] = {}
    for status in statuses:
        out[status] = {"model": ErrorBody, "description": described.get(f"_{status}", DESCRIPTIONS[status])}
    return out


class ApiError(GamutError):
    """An error answered with :func:`error_body`: its status, code, message and the field at fault.

    Parameters
    ----------
    status : int
        HTTP status.
    message : str
        What is wrong and what to do next.
    code : str, optional
        Machine-readable code (default from :data:`STATUS_CODES`).
    field : str, optional
        The request field at fault (dotted path).
    headers : mapping, optional
        Extra response headers (``Retry-After``...).
    """

    def __init__(self, status: int, message: str, *, code: str | None = None, field: str | None = None,
                 headers: Mapping[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.code = code or STATUS_CODES.get(status, "error")
        self.field = field
        self.headers = dict(headers or {})


def error_body(status: int, code: str, message: str, field: str | None = None) -> dict[str, Any]:
    """Return the one error body (module docstring, :class:`ErrorBody`)."""
    return {"error": {"status": status, "code": code, "message": message, "field": field}}


def error_response(status: int, message: str, *, code: str | None = None, field: str | None = None,
                   headers: Mapping[str, str] | None = None) -> JSONResponse:
    """Return a JSON response with the one error body."""
    body = error_body(status, code or STATUS_CODES.get(status, "error"), message, field)
    return JSONResponse(status_code=status, content=body, headers=dict(headers or {}))


def error_bytes(status: int, message: str, *, code: str | None = None, field: str | None = None) -> bytes:
    """Return the one error body encoded as JSON, for ASGI middleware that answers without FastAPI."""
    return json.dumps(error_body(status, code or STATUS_CODES.get(status, "error"), message, field)).encode()


async def send_error(send: Callable[[dict[str, Any]], Awaitable[None]], status: int, message: str, *, code: str | None = None,
                     headers: Iterable[tuple[str, str]] = ()) -> None:
    """Send a whole error response on an ASGI ``send`` (headers and body)."""
    body = error_bytes(status, message, code=code)
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in headers]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


def field_path(loc: Sequence[str | int], prefix: str | None = None) -> str | None:
    """Return the dotted field name of a pydantic location, dropping ``body``/``query``/``path`` and union tags.

    ``("body", "target", "tabulated", "samples", 0, "wi")`` gives ``target.samples[0].wi``; ``prefix`` is put
    in front of a library parameter's name (``target`` + ``m``).
    """
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    out = prefix or ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif p in UNION_TAGS:
            continue
        else:
            out = f"{out}.{p}" if out else str(p)
    return out or None


def install_error_handlers(app: FastAPI) -> None:
    """Answer every error of ``app`` with the one error body (module table)."""

    @app.exception_handler(ApiError)
    async def _api_error(_request: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.message, code=exc.code, field=exc.field, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = list(exc.errors())
        first: dict[str, Any] = dict(errors[0]) if errors else {"loc": (), "msg": "invalid request"}
        if first.get("type") == "json_invalid":
            field = None
            ctx = first.get("ctx") or {}
            message = f"the request body is not valid JSON ({ctx.get('error', 'parse error') if isinstance(ctx, dict) else ctx})"
        else:
            field = field_path(first.get("loc", ()))
            given = first.get("input")
            if first.get("type") == "invalid_target" and isinstance(given, dict) and "model" in given:
                field = f"{field}.model" if field else "model"  # an unknown model: the tag is the field at fault
            message = f"{field}: {first.get('msg')}" if field else str(first.get("msg"))
        if len(errors) > 1:
            message += f" (and {len(errors) - 1} more error{'s' if len(errors) > 2 else ''})"
        return error_response(422, message, field=field)

    @app.exception_handler(InvalidParameterError)
    async def _invalid(_request: Request, exc: InvalidParameterError) -> JSONResponse:
        return error_response(422, str(exc), code="invalid_parameter", field=exc.name)

    @app.exception_handler(NoCandidatesError)
    async def _no_candidates(_request: Request, exc: NoCandidatesError) -> JSONResponse:
        return error_response(422, str(exc), code="no_candidates", field="printer")

    @app.exception_handler(CatalogError)
    async def _catalog(request: Request, exc: CatalogError) -> JSONResponse:
        logger.warning("catalog error on %s %s: %s", request.method, request.url.path, exc)
        return error_response(503, "the catalog cannot be reached; retry later (the service log says why)")

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and isinstance(exc.__context__, MultiPartException):
            # python-multipart through Starlette: a form that cannot be read (a field over Starlette's part limit,
            # too many fields, a broken boundary) is an invalid request, not a JSON body
            return error_response(422, f"the multipart form cannot be read: {exc.detail}")
        if exc.status_code == 400:
            # FastAPI's answer to a body it cannot parse before validation (JSON that is not UTF-8 text): a request
            # that does not fit its schema, answered 422 as every other one
            cause = exc.__cause__
            reason = f"not UTF-8 text: {cause.reason} at byte {cause.start}" if isinstance(cause, UnicodeDecodeError) else (
                str(cause or exc.detail))
            return error_response(422, f"the request body is not valid JSON ({reason})")
        message = exc.detail if isinstance(exc.detail, str) else STATUS_CODES.get(exc.status_code, "error").replace("_", " ")
        return error_response(exc.status_code, message, headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        logger.error("internal error on %s %s", request.method, request.url.path, exc_info=exc)
        return error_response(500, "internal error; the service logged it (see the server log)")
