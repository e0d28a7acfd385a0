"""Guards in front of the HTTP service: a request body limit and a rate limit per client address.

Both are plain ASGI middleware, so they answer before FastAPI reads or
parses anything, with the one error body of :mod:`api.errors`:

================  =================================================================  ==========================================
guard             rule                                                               setting (:mod:`api.settings`)
================  =================================================================  ==========================================
body limit        413 as soon as ``Content-Length`` exceeds the limit, or the        ``max_body_bytes`` (64 MiB: a MERL
                  streamed (chunked) body passes it: the body is never read whole    ``.binary`` is 35 MB)
rate limit        a token bucket per client address: ``burst`` requests at once,     ``rate``, ``rate_burst`` and
                  refilled at ``per_second``; 429 with ``Retry-After`` [s] when       ``processes`` (each process meters
                  empty; the health paths are not counted                            ``rate / processes``); 0 turns it off
================  =================================================================  ==========================================

The API key is not a guard here but a FastAPI security dependency
(:func:`api.deps.require_api_key`), declared in the OpenAPI schema.

The client address is the socket's peer (``scope["client"]``); behind a proxy
run uvicorn with ``--proxy-headers`` and ``--forwarded-allow-ips`` so that it
is the real client's. The API never proxies to the Dask scheduler: nothing
here or in :mod:`api.app` opens a connection to it.
"""

from __future__ import annotations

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

#: paths not rate limited (liveness probes)
HEALTH_PATHS = frozenset({"/health", "/v1/health"})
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


class BodyLimitMiddleware:
    """Answer 413 for a request body over ``max_bytes``, declared (``Content-Length``) or streamed, before it is read whole.

    Parameters
    ----------
    app : ASGI app
    max_bytes : int
        The limit [bytes], >= 0.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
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
