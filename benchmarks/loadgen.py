"""A lean HTTP/1.1 load generator for the benchmarks: asyncio streams over keep-alive connections, bodies made in advance.

The HTTP benchmark shares this machine's cores with the service it measures,
so what the client spends per request is taken from the service. httpx costs
about 1.5 ms of CPU per match request here (building the request, h11 parsing
the 175 kB answer); this client writes prepared bytes and reads the answer by
its ``Content-Length``, a few tens of microseconds, as a compiled tool (wrk,
hey) would. Only what a benchmark needs: ``POST``/``GET`` with a JSON body,
answers with ``Content-Length`` (what uvicorn sends for these routes),
``Connection: keep-alive``; an answer with ``Connection: close`` (older
versions of the service recycled connections) is followed by a new
connection, its handshake counted in that request's latency.

Two drivers, both returning ``(latencies [s], non-200 count, wall [s])``:

* :func:`closed_loop`: ``connections`` connections, each sending its next
  request as soon as the last is answered.
* :func:`open_loop`: request ``i`` due at ``t0 + i / rate``, sent on an idle
  connection (a new one is opened while fewer than ``max_connections`` exist);
  its latency runs from when it was due, so a service that falls behind is
  charged for the wait (no coordinated omission).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Sequence

import numpy as np

Request = bytes
"""A whole HTTP/1.1 request as sent (request line, headers, body)."""


def post_json(host: str, port: int, path: str, body: bytes) -> Request:
    """Return the bytes of a keep-alive ``POST path`` with a JSON ``body``."""
    head = (f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\nConnection: keep-alive\r\n\r\n")
    return head.encode() + body


def get(host: str, port: int, path: str) -> Request:
    """Return the bytes of a keep-alive ``GET path``."""
    return f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nConnection: keep-alive\r\n\r\n".encode()


class Connection:
    """One keep-alive connection: send a prepared request, read the whole answer; return its status.

    An answer with ``Connection: close`` is read whole, then the connection is opened again, as any HTTP/1.1 client
    would.
    """

    def __init__(self, host: str, port: int, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.host, self.port = host, port
        self.reader, self.writer = reader, writer
        self.reopened = 0

    @classmethod
    async def open(cls, host: str, port: int) -> Connection:
        reader, writer = await asyncio.open_connection(host, port, limit=1 << 20)
        return cls(host, port, reader, writer)

    async def send(self, request: Request) -> int:
        self.writer.write(request)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        length = -1
        close = False
        for line in head.split(b"\r\n")[1:]:
            name = line[:16].lower()
            if name.startswith(b"content-length:"):
                length = int(line[15:])
            elif name.startswith(b"connection:"):
                close = b"close" in line[11:].lower()
        if length < 0:
            raise RuntimeError(f"an answer without Content-Length: {head[:200]!r}")
        await self.reader.readexactly(length)
        if close:
            self.writer.close()
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port, limit=1 << 20)
            self.reopened += 1
        return status

    def close(self) -> None:
        self.writer.close()


def closed_loop(host: str, port: int, seconds: float, connections: int, requests: Callable[[int], Sequence[Request]]
                ) -> tuple[np.ndarray, int, float]:
    """Send requests back to back on ``connections`` connections for ``seconds``.

    ``requests(i)`` gives connection ``i``'s requests, sent in turn (cycled). Returns (latencies [s], non-200, wall [s]).
    """

    async def run() -> tuple[np.ndarray, int, float]:
        conns = [await Connection.open(host, port) for _ in range(connections)]
        latencies: list[float] = []
        failures = 0
        stop = time.perf_counter() + seconds

        async def one(i: int) -> None:
            nonlocal failures
            mine = requests(i)
            n = 0
            while time.perf_counter() < stop:
                t0 = time.perf_counter()
                status = await conns[i].send(mine[n % len(mine)])
                latencies.append(time.perf_counter() - t0)
                failures += status != 200
                n += 1

        t0 = time.perf_counter()
        await asyncio.gather(*(one(i) for i in range(connections)))
        wall = time.perf_counter() - t0
        for c in conns:
            c.close()
        return np.asarray(latencies), failures, wall

    return asyncio.run(run())


def open_loop(host: str, port: int, seconds: float, rate: float, requests: Sequence[Request], max_connections: int = 64
              ) -> tuple[np.ndarray, int, float]:
    """Send ``requests`` (cycled) at ``rate`` per second, evenly spaced, for ``seconds`` (module docstring).

    Returns (latencies from each request's due time [s], non-200, wall [s]).
    """

    async def run() -> tuple[np.ndarray, int, float]:
        idle: asyncio.Queue[Connection] = asyncio.Queue()
        opened = 0
        latencies: list[float] = []
        failures = 0
        total = int(seconds * rate)
        for _ in range(min(8, max_connections)):
            idle.put_nowait(await Connection.open(host, port))
            opened += 1

        async def one(request: Request, due: float) -> None:
            nonlocal opened, failures
            if idle.empty() and opened < max_connections:
                opened += 1
                conn = await Connection.open(host, port)
            else:
                conn = await idle.get()
            status = await conn.send(request)
            latencies.append(time.perf_counter() - due)
            failures += status != 200
            idle.put_nowait(conn)

        t0 = time.perf_counter() + 0.05
        tasks = []
        for n in range(total):
            due = t0 + n / rate
            pause = due - time.perf_counter()
            if pause > 0:
                await asyncio.sleep(pause)
            tasks.append(asyncio.ensure_future(one(requests[n % len(requests)], due)))
        await asyncio.gather(*tasks)
        wall = time.perf_counter() - t0
        while not idle.empty():
            idle.get_nowait().close()
        return np.asarray(latencies), failures, wall

    return asyncio.run(run())
