"""Keep-alive connections are closed after GAMUT_KEEPALIVE_REQUESTS answers (api.connections), over real HTTP."""

from __future__ import annotations

import socket

import pytest
from pydantic import ValidationError

from api.app import create_app
from api.connections import RecycleConnections
from api.settings import Settings
from gamut.errors import InvalidParameterError
from tests.api.test_app import serve


def answers_on_one_socket(base_url: str, n: int) -> list[tuple[bool, bool]]:
    """Send up to ``n`` GET /v1/health on one socket; per answer: (it says ``Connection: close``, the server closed).

    Stops after the answer the server closed the socket on.
    """
    host, port = base_url.removeprefix("http://").split(":")
    out = []
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        for _ in range(n):
            sock.sendall(f"GET /v1/health HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
            data = b""
            while b"\r\n\r\n" not in data:
                data += sock.recv(65536)
            head, body = data.split(b"\r\n\r\n", 1)
            lines = head.lower().split(b"\r\n")
            length = next(int(line.split(b":")[1]) for line in lines if line.startswith(b"content-length:"))
            while len(body) < length:
                body += sock.recv(65536)
            close = b"connection: close" in lines
            sock.settimeout(1.0 if close else 0.05)  # a closed socket reads b"" at once; an open one times out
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
def test_the_nth_answer_of_a_connection_closes_it_and_clients_reconnect(tmp_path, every):
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}", keepalive_requests=every), store=None,
                     recipes_dir=tmp_path / "r", rate=None)
    with serve(app) as client:
        assert answers_on_one_socket(str(client.base_url), 5) == [(False, False)] * (every - 1) + [(True, True)]
        assert answers_on_one_socket(str(client.base_url), 5)[-1] == (True, True)  # a new connection counts anew
        assert all(client.get("/v1/health").status_code == 200 for _ in range(10))  # httpx reconnects by itself


def test_zero_keeps_connections_open(tmp_path):
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}", keepalive_requests=0), store=None,
                     recipes_dir=tmp_path / "r", rate=None)
    with serve(app) as client:
        assert answers_on_one_socket(str(client.base_url), 40) == [(False, False)] * 40


def test_the_default_closes_a_connection_after_25_answers(tmp_path, monkeypatch):
    monkeypatch.delenv("GAMUT_KEEPALIVE_REQUESTS", raising=False)
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"), store=None, recipes_dir=tmp_path / "r", rate=None)
    with serve(app) as client:
        assert answers_on_one_socket(str(client.base_url), 30) == [(False, False)] * 24 + [(True, True)]


def test_bad_values_are_refused_naming_the_setting(monkeypatch):
    monkeypatch.setenv("GAMUT_KEEPALIVE_REQUESTS", "-1")
    with pytest.raises(ValidationError, match="keepalive_requests"):
        Settings()

    async def app(scope, receive, send):  # never called
        raise AssertionError

    for bad in (0, -3, 2.5, True):
        with pytest.raises(InvalidParameterError, match="keepalive_requests"):
            RecycleConnections(app, every=bad)
