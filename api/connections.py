"""Keep-alive connections handed back after a number of requests, so that ``gamut serve --workers N`` stays balanced.

uvicorn's worker processes share one listening socket, and the worker that
wakes first accepts every connection waiting in the backlog (asyncio drains
it in one go). A client that opens its pool of keep-alive connections at once
(an SDK pool, a load balancer, a benchmark) can so land all of them on one
worker and keep them there, leaving the others idle: measured with 8
connections and 2 workers, 1 start in 3 put all 8 on one worker and served
267 requests/s instead of 440-480.

:class:`RecycleConnections` answers every ``every``-th request of a connection
with ``Connection: close`` (RFC 9112 section 9.6): the client finishes reading
that answer and opens a new connection, which the worker then blocked in
``accept`` (an idle one, since a busy worker is computing) takes. HTTP/1.1
clients do this without being told (httpx, the SDK, browsers); the cost is
one TCP handshake per ``every`` requests: under 1 % at the default 25, since a
match takes milliseconds, and a skewed pool is evened out within about a
second (with 100, 1 start in 4 was still skewed 2 to 1 after 8 s). A connection is recognised by its
client address and port (the ASGI scope's ``client``), which stay the same for
the connection's life; the last :data:`TRACKED` are remembered.
"""

from __future__ import annotations

from collections import OrderedDict

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from gamut.errors import InvalidParameterError

#: requests a keep-alive connection serves before it is closed (``GAMUT_KEEPALIVE_REQUESTS``)
DEFAULT_EVERY = 25
#: connections whose request counts are kept (the least recently seen are forgotten)
TRACKED = 4096


class RecycleConnections:
    """Close each keep-alive connection after ``every`` requests (module docstring).

    Parameters
    ----------
    app : ASGI app
    every : int
        Requests per connection, >= 1.
    """

    def __init__(self, app: ASGIApp, every: int = DEFAULT_EVERY) -> None:
        if not (isinstance(every, int) and not isinstance(every, bool) and every >= 1):
            raise InvalidParameterError("keepalive_requests", f"must be an integer >= 1 (0 turns recycling off), got {every!r}")
        self.app = app
        self.every = every
        self._counts: OrderedDict[tuple[str, int], int] = OrderedDict()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Pass the request on; on a connection's ``every``-th, add ``Connection: close`` to the answer."""
        client = scope.get("client") if scope["type"] == "http" else None
        if client is None:
            await self.app(scope, receive, send)
            return
        key = (str(client[0]), int(client[1]))
        n = self._counts.pop(key, 0) + 1
        if n < self.every:
            self._counts[key] = n
            while len(self._counts) > TRACKED:
                self._counts.popitem(last=False)
            await self.app(scope, receive, send)
            return

        async def closing(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"connection"]
                message = {**message, "headers": [*headers, (b"connection", b"close")]}
            await send(message)

        await self.app(scope, receive, closing)  # the count starts again on the client's next connection
