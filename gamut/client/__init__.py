"""The gamut SDK: sync and async clients of the HTTP API (CONVENTIONS item 9).

``from gamut.client import Client, AsyncClient``. Both take the service URL
(default ``GAMUT_URL``, else ``http://127.0.0.1:8000``), an API key
(``X-API-Key``; default ``GAMUT_API_KEY``), a timeout (30 s, 5 s to connect),
a :class:`RetryPolicy` (3 retries with exponential backoff on connection
failures, 429 -- honouring ``Retry-After`` -- and 5xx) and an injectable
httpx transport. Errors are typed (:mod:`gamut.client.errors`). The SDK
needs only httpx: it imports neither Mitsuba, nor Dask, nor the server stack.

The two clients are twins, as httpx's own are: the same methods, one
blocking, one awaited; their shared logic (retries, request bodies,
decoding) is :mod:`gamut.client.core`.
"""

from gamut.client.aio import AsyncClient
from gamut.client.core import DEFAULT_URL, Match, Predicted, RetryPolicy
from gamut.client.errors import (
    APIError,
    AuthenticationError,
    ClientError,
    NotFoundError,
    PayloadTooLargeError,
    RateLimitedError,
    ServerError,
    TransportError,
    ValidationError,
)
from gamut.client.sync import Client
from gamut.client.targets import parse_target

__all__ = [
    "DEFAULT_URL",
    "APIError",
    "AsyncClient",
    "AuthenticationError",
    "Client",
    "ClientError",
    "Match",
    "NotFoundError",
    "PayloadTooLargeError",
    "Predicted",
    "RateLimitedError",
    "RetryPolicy",
    "ServerError",
    "TransportError",
    "ValidationError",
    "parse_target",
]
