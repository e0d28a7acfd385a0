"""Keep-alive connections are handed back after GAMUT_KEEPALIVE_REQUESTS answers (api.connections), over real HTTP."""

from __future__ import annotations

import socket

import pytest
from pydantic import ValidationError

from api.app import create_app
from api.connections import RecycleConnections
from api.settings import Settings
from gamut.errors import InvalidParameterError
from tests.api.test_app import serve


def raw_requests(base_url: str, n: int) -> list[tuple[bool, bool]]:
    """Send ``n`` GET /health on one socket; per answer: (it says Connection: close, the server closed the socket)."""
    host, port = base_url.removeprefix("http://").split(":")
    out = []
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        for _ in range(n):
            sock.sendall(f"GET /health HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
            data = b""
            while b"\r\n\r\n" not in data:
                data += sock.recv(65536)
            head, body = data.split(b"\r\n\r\n", 1)
            length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n") if line.lower().startswith(b"content-length"))
            while len(body) < length:
                body += sock.recv(65536)
            close = any(line.lower() == b"connection: close" for line in head.split(b"\r\n"))
            sock.settimeout(0.5 if close else 0.05)
            try:
                closed = sock.recv(1) == b""
            except TimeoutError:
                closed = False
            sock.settimeout(10)
            out.append((close, closed))
            if closed:
                break
    return out


@pytest.mark.parametrize("every", [1, 3])
def test_every_nth_answer_closes_the_connection(tmp_path, every):
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}", keepalive_requests=every), store=None,
                     recipes_dir=tmp_path / "r", rate=None)
    with serve(app) as client:
        answers = raw_requests(str(client.base_url), 5)
        assert answers == [(False, False)] * (every - 1) + [(True, True)]
        # an HTTP/1.1 client reconnects by itself: 10 requests on one httpx client all succeed
        assert all(client.get("/health").status_code == 200 for _ in range(10))


def test_zero_keeps_connections_open(tmp_path):
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}", keepalive_requests=0), store=None,
                     recipes_dir=tmp_path / "r", rate=None)
    with serve(app) as client:
        assert raw_requests(str(client.base_url), 40) == [(False, False)] * 40


def test_bad_settings_are_refused_naming_the_field(monkeypatch):
    monkeypatch.setenv("GAMUT_KEEPALIVE_REQUESTS", "-1")
    with pytest.raises(ValidationError, match="keepalive_requests"):
        Settings()
    async def app(scope, receive, send):  # pragma: no cover - never called
        raise AssertionError

    with pytest.raises(InvalidParameterError, match="keepalive_requests"):
        RecycleConnections(app, every=0)
