"""Keep-alive connections handed back after a number of answers, so that ``gamut serve --workers N`` stays balanced.

uvicorn's worker processes share one listening socket; whichever process
wakes first accepts every connection waiting in the backlog. A client that
opens its pool of keep-alive connections at once (an SDK pool, a reverse
proxy, a benchmark) can so land most of them on one process and keep them
there for their whole life: that process queues while the other idles. Each
process runs one match at a time, so this halves the capacity and multiplies
the queueing delay (measured with 8 connections and 2 processes: one
process's connection answered 434 requests while each of the other seven
answered 73).

:class:`RecycleConnections` answers a connection's ``every``-th request with
``Connection: close`` (RFC 9112 section 9.6): the client reads that answer
whole and opens a new connection, which the process waiting in ``accept``
takes (an idle one, since a busy one is matching). HTTP/1.1 clients do so
without being told (httpx, the SDK, browsers, reverse proxies). The cost is
one TCP handshake per ``every`` requests, a fraction of a millisecond against
the milliseconds of a match. A connection is told by its client address and
port (the ASGI scope's ``client``), which are the same for its whole life;
the counts of the last :data:`TRACKED` connections are kept.
"""

from __future__ import annotations

from collections import OrderedDict

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from gamut.errors import InvalidParameterError

#: answers a keep-alive connection gets before the answer closes it (``GAMUT_KEEPALIVE_REQUESTS``)
DEFAULT_EVERY = 25
#: connections whose answer counts are kept (the least recently seen are forgotten)
TRACKED = 4096


class RecycleConnections:
    """ASGI middleware: close each keep-alive connection after ``every`` answers (module docstring).

    Parameters
    ----------
    app : ASGI app
        The app answering the requests.
    every : int
        Answers per connection, >= 1.

    Raises
    ------
    gamut.errors.InvalidParameterError
        For ``every`` < 1 or not an integer.
    """

    def __init__(self, app: ASGIApp, every: int = DEFAULT_EVERY) -> None:
        if not (isinstance(every, int) and not isinstance(every, bool) and every >= 1):
            raise InvalidParameterError("keepalive_requests", f"must be an integer >= 1 (0 in the settings turns "
                                                              f"recycling off), got {every!r}")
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
            if len(self._counts) > TRACKED:
                self._counts.popitem(last=False)
            await self.app(scope, receive, send)
            return

        async def closing(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"connection"]
                message = {**message, "headers": [*headers, (b"connection", b"close")]}
            await send(message)

        await self.app(scope, receive, closing)  # the client's next connection starts a new count
