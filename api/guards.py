"""Guards in front of the HTTP service: a request body limit, API keys when deployed, a rate limit per client.

All three are plain ASGI middleware, so they answer before FastAPI reads or
parses anything, with the one error body of :mod:`api.errors`:

================  =================================================================  ==========================================
guard             rule                                                               default
================  =================================================================  ==========================================
body limit        413 as soon as ``Content-Length`` exceeds the limit, or the        :data:`DEFAULT_MAX_BODY_BYTES` (64 MiB: a
                  streamed (chunked) body passes it: the body is never read whole    MERL ``.binary`` is 35 MB)
API key           deployed (``settings.environment == "deployed"``): the header      on when deployed, off when embedded
                  ``X-API-Key`` must equal ``settings.api_key``, else 401;
                  :data:`OPEN_PATHS` stay open
rate limit        a token bucket per client address: ``burst`` requests at once,     on in both modes: :data:`DEFAULT_RATE`
                  refilled at ``per_second``; 429 with ``Retry-After`` [s] when       (20 per second, bursts of 200); ``None``
                  empty; the health paths are not counted                            turns it off
================  =================================================================  ==========================================

The client address is the socket's peer (``scope["client"]``); behind a proxy
run uvicorn with ``--proxy-headers`` and ``--forwarded-allow-ips`` so that it
is the real client's. The API never proxies to the Dask scheduler: nothing
here or in :mod:`api.app` opens a connection to it.
"""

from __future__ import annotations

import hmac
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass
from typing import Any

from api.errors import send_error
from gamut.errors import InvalidParameterError

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

#: largest request body by default [bytes]
DEFAULT_MAX_BODY_BYTES = 64 * 1024 * 1024
#: paths open without an API key and not rate limited (liveness probes), and the API's documentation
HEALTH_PATHS = frozenset({"/health", "/v1/health"})
OPEN_PATHS = HEALTH_PATHS | {"/docs", "/docs/oauth2-redirect", "/openapi.json"}
#: header that carries the API key
API_KEY_HEADER = "x-api-key"
#: client buckets kept (least recently seen dropped first: a full bucket is what a new client gets anyway)
MAX_CLIENTS = 10_000


@dataclass(frozen=True)
class RateLimit:
    """A token bucket's parameters.

    Parameters
    ----------
    per_second : float [1/s]
        Refill rate: sustained requests per second per client, > 0.
    burst : int
        Bucket size: requests a client may make at once, >= 1.
    """

    per_second: float
    burst: int

    def __post_init__(self) -> None:
        if not (isinstance(self.per_second, int | float) and math.isfinite(self.per_second) and self.per_second > 0):
            raise InvalidParameterError("per_second", f"must be a rate > 0 [1/s], got {self.per_second!r}")
        if not (isinstance(self.burst, int) and not isinstance(self.burst, bool) and self.burst >= 1):
            raise InvalidParameterError("burst", f"must be an integer >= 1, got {self.burst!r}")


#: the default rate limit: generous for people and scripts, a brake on floods
DEFAULT_RATE = RateLimit(per_second=20.0, burst=200)


class _TooLarge(Exception):
    pass


class BodyLimitMiddleware:
    """Answer 413 for a request body over ``max_bytes``, declared (``Content-Length``) or streamed, before it is read whole.

    Parameters
    ----------
    app : ASGI app
    max_bytes : int
        The limit [bytes], >= 0.
    """

    def __init__(self, app: ASGIApp, max_bytes: int = DEFAULT_MAX_BODY_BYTES) -> None:
        if not (isinstance(max_bytes, int) and not isinstance(max_bytes, bool) and max_bytes >= 0):
            raise InvalidParameterError("max_body_bytes", f"must be an integer >= 0 [bytes], got {max_bytes!r}")
        self.app = app
        self.max_bytes = max_bytes

    def _message(self) -> str:
        return (f"request body exceeds the limit of {self.max_bytes} bytes; send a smaller body (large BRDF files: "
                "a MERL .binary or RGL .bsdf as POST /v1/targets)")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Pass the request on, or answer 413 (declared or streamed body over the limit)."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for key, value in scope.get("headers", ()):
            if key == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.max_bytes:
                    await send_error(send, 413, self._message(), headers=[("connection", "close")])
                    return
        seen = 0
        started = rejected = False

        async def limited_receive() -> Message:
            nonlocal seen, rejected
            if rejected:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    rejected = True
                    if not started:
                        await send_error(send, 413, self._message(), headers=[("connection", "close")])
                    # the app sees a client that went away: it stops reading, and what it answers is dropped
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if rejected:
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        await self.app(scope, limited_receive, guarded_send)


class ApiKeyMiddleware:
    """Answer 401 unless the header ``X-API-Key`` equals ``api_key``; :data:`OPEN_PATHS` stay open.

    Parameters
    ----------
    app : ASGI app
    api_key : str
        The secret (compared in constant time), non-empty.
    """

    def __init__(self, app: ASGIApp, api_key: str) -> None:
        if not api_key:
            raise InvalidParameterError("api_key", "must be a non-empty secret (GAMUT_API_KEY)")
        self.app = app
        self._key = api_key.encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Pass the request on, or answer 401 (no or a wrong key)."""
        if scope["type"] != "http" or scope.get("path") in OPEN_PATHS:
            await self.app(scope, receive, send)
            return
        given = next((v for k, v in scope.get("headers", ()) if k == API_KEY_HEADER.encode()), None)
        if given is None:
            await send_error(send, 401, "missing API key: send it in the X-API-Key header",
                             headers=[("www-authenticate", "ApiKey")])
            return
        if not hmac.compare_digest(given, self._key):
            await send_error(send, 401, "wrong API key in the X-API-Key header", headers=[("www-authenticate", "ApiKey")])
            return
        await self.app(scope, receive, send)


class TokenBuckets:
    """Token buckets per client key, thread-safe, with a clock that tests may replace.

    Parameters
    ----------
    rate : RateLimit
    clock : callable, optional
        Seconds, monotonic (default :func:`time.monotonic`).
    """

    def __init__(self, rate: RateLimit, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate = rate
        self._clock = clock
        self._lock = threading.Lock()
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()  # key -> (tokens, time)

    def take(self, key: str) -> float:
        """Take one token from ``key``'s bucket; return 0 if granted, else the seconds until a token is back."""
        now = self._clock()
        with self._lock:
            tokens, then = self._buckets.pop(key, (float(self.rate.burst), now))
            tokens = min(float(self.rate.burst), tokens + (now - then) * self.rate.per_second)
            wait = 0.0
            if tokens >= 1.0:
                tokens -= 1.0
            else:
                wait = (1.0 - tokens) / self.rate.per_second
            self._buckets[key] = (tokens, now)
            while len(self._buckets) > MAX_CLIENTS:
                self._buckets.popitem(last=False)
            return wait


class RateLimitMiddleware:
    """Answer 429 with ``Retry-After`` [s] when a client address's bucket is empty (:class:`TokenBuckets`).

    Parameters
    ----------
    app : ASGI app
    rate : RateLimit
    """

    def __init__(self, app: ASGIApp, rate: RateLimit) -> None:
        self.app = app
        self.buckets = TokenBuckets(rate)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Pass the request on, or answer 429 (the client's bucket is empty)."""
        if scope["type"] != "http" or scope.get("path") in HEALTH_PATHS:
            await self.app(scope, receive, send)
            return
        client = scope.get("client")
        wait = self.buckets.take(str(client[0]) if client else "unknown")
        if wait > 0.0:
            retry = max(1, math.ceil(wait))
            rate = self.buckets.rate
            await send_error(send, 429, f"rate limit exceeded ({rate.per_second:g} requests/s, bursts of {rate.burst}); "
                                        f"retry after {retry} s", headers=[("retry-after", str(retry))])
            return
        await self.app(scope, receive, send)
