"""Typed errors of the gamut HTTP API, one class per kind of failure (the API's one error body shape).

Every error body the service sends is ``{"error": {"status", "code", "message", "field"}}``;
:func:`error_from_response` turns it into the matching subclass of :class:`APIError`.
"""

from __future__ import annotations

from typing import Any

from gamut.errors import GamutError


class ClientError(GamutError):
    """Root of the SDK's errors."""


class TransportError(ClientError):
    """The service could not be reached (connection refused, timeout...), after the retries."""


class APIError(ClientError):
    """The service answered with an error.

    Attributes
    ----------
    status : int
        HTTP status.
    code : str
        The service's error code (``validation_error``, ``not_found``...).
    message : str
    field : str or None
        The request field the error is about (``target.m``), where there is one.
    """

    def __init__(self, status: int, code: str, message: str, field: str | None = None) -> None:
        self.status, self.code, self.message, self.field = status, code, message, field
        where = f" ({field})" if field else ""
        super().__init__(f"HTTP {status} {code}{where}: {message}")


class ValidationError(APIError):
    """422: the request is invalid; ``field`` names what."""


class NotFoundError(APIError):
    """404: unknown recipe, target, file or sweep."""


class AuthenticationError(APIError):
    """401: a deployed service wants a valid API key (``api_key=`` or ``GAMUT_API_KEY``)."""


class PayloadTooLargeError(APIError):
    """413: the request body is over the service's limit."""


class RateLimitedError(APIError):
    """429: too many requests; ``retry_after`` [s] says when to try again."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None, retry_after: float | None = None,
                 ) -> None:
        super().__init__(status, code, message, field)
        self.retry_after = retry_after


class ServerError(APIError):
    """5xx: the service failed (after the retries)."""


_BY_STATUS: dict[int, type[APIError]] = {401: AuthenticationError, 404: NotFoundError, 413: PayloadTooLargeError,
                                         422: ValidationError, 429: RateLimitedError}


def retry_after_seconds(headers: Any) -> float | None:
    """Return the ``Retry-After`` header in seconds (the delta-seconds form), or None."""
    value = headers.get("retry-after") if headers is not None else None
    try:
        return max(0.0, float(value)) if value is not None else None
    except ValueError:
        return None


def error_from_response(status: int, body: Any, headers: Any = None) -> APIError:
    """Build the typed error for an error response (its JSON body, or anything else for a non-gamut server)."""
    err = body.get("error") if isinstance(body, dict) else None
    if isinstance(err, dict):
        code, message, field = str(err.get("code", "error")), str(err.get("message", "")), err.get("field")
    else:
        code, message, field = "http_error", str(body)[:500], None
    cls = _BY_STATUS.get(status, ServerError if status >= 500 else APIError)
    if cls is RateLimitedError:
        return RateLimitedError(status, code, message, field, retry_after_seconds(headers))
    return cls(status, code, message, field)
