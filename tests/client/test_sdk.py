"""The SDK's own behaviour through an injected transport: retries, backoff, typed errors, request bodies.

The transport stands in for the network (CONVENTIONS item 9); the SDK against the real app is tested in
``test_sdk_live.py``.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys

import httpx
import pytest

from gamut.client import (
    AsyncClient,
    AuthenticationError,
    Client,
    NotFoundError,
    RateLimitedError,
    RetryPolicy,
    ServerError,
    TransportError,
    ValidationError,
    parse_target,
)
from gamut.errors import InvalidParameterError

MATCH = {"rank": 1, "printer": "polyjet", "family": "polyjet_isotropic", "params": {"m": 100.0, "alpha": 0.5},
         "error": 0.01, "recipe_id": "r1", "limits": [], "predicted": {"wi": [[0, 0, 1]], "wo": [[0, 0, 1]],
                                                                        "wo_solid_angle": [0.1], "brdf": [[0.3]]}}


def _error(status: int, code: str, field: str | None = None, headers: dict[str, str] | None = None) -> httpx.Response:
    return httpx.Response(status, json={"error": {"status": status, "code": code, "message": "m", "field": field}},
                          headers=headers)


class Script:
    """Answers requests with a fixed sequence of responses and records them."""

    def __init__(self, *responses: httpx.Response | Exception) -> None:
        self.responses = list(responses)
        self.requests: list[httpx.Request] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        r = self.responses.pop(0)
        if isinstance(r, Exception):
            raise r
        return r


def _client(script: Script, **kw: object) -> tuple[Client, list[float]]:
    c = Client("http://gamut.test", transport=httpx.MockTransport(script), **kw)  # type: ignore[arg-type]
    waits: list[float] = []
    c._sleep = waits.append  # no real waiting in tests
    return c, waits


def test_match_sends_the_endpoint_body_and_parses_matches() -> None:
    s = Script(httpx.Response(200, json={"matches": [MATCH]}))
    c, _ = _client(s, api_key="k3y")
    out = c.match("blinn-phong:kd=0.05,ks=0.4,m=200", printer="polyjet", k=3)
    assert out[0].params == {"m": 100.0, "alpha": 0.5} and out[0].recipe_id == "r1" and out[0].predicted.brdf == [[0.3]]
    sent = s.requests[0]
    assert sent.method == "POST" and sent.url.path == "/v1/match" and sent.headers["x-api-key"] == "k3y"
    assert json.loads(sent.content) == {"target": {"model": "blinn-phong", "kd": 0.05, "ks": 0.4, "m": 200.0},
                                        "printer": "polyjet", "k": 3, "metric": "log", "predicted": True}


def test_an_uploaded_target_is_matched_by_its_id() -> None:
    s = Script(httpx.Response(200, json={"matches": []}))
    c, _ = _client(s)
    assert c.match("t-42") == []
    assert json.loads(s.requests[0].content)["target"] == {"target_id": "t-42"}


def test_retries_with_exponential_backoff_on_5xx_then_succeeds() -> None:
    s = Script(_error(503, "unavailable"), _error(502, "bad_gateway"), httpx.Response(200, json={"status": "ok"}))
    c, waits = _client(s, retry=RetryPolicy(retries=3, backoff=0.5, max_backoff=8))
    assert c.health() == {"status": "ok"}
    assert waits == [0.5, 1.0] and len(s.requests) == 3


def test_429_waits_for_retry_after_and_gives_up_with_a_typed_error() -> None:
    s = Script(*[_error(429, "rate_limited", headers={"Retry-After": "3"}) for _ in range(3)])
    c, waits = _client(s, retry=RetryPolicy(retries=2, backoff=0.25))
    with pytest.raises(RateLimitedError) as info:
        c.gamut()
    assert info.value.retry_after == 3.0 and info.value.status == 429
    assert waits == [3.0, 3.0]  # the server's Retry-After beats the shorter backoff


def test_4xx_are_not_retried_and_map_to_their_types() -> None:
    for status, code, cls in ((422, "validation_error", ValidationError), (404, "not_found", NotFoundError),
                              (401, "unauthorized", AuthenticationError)):
        s = Script(_error(status, code, field="target.m"))
        c, waits = _client(s)
        with pytest.raises(cls) as info:
            c.recipe("x")
        assert (info.value.status, info.value.code, info.value.field) == (status, code, "target.m")
        assert waits == [] and len(s.requests) == 1


def test_connection_failures_are_retried_then_raise_transport_error() -> None:
    s = Script(*[httpx.ConnectError("refused") for _ in range(3)])
    c, waits = _client(s, retry=RetryPolicy(retries=2, backoff=0.1))
    with pytest.raises(TransportError, match="refused"):
        c.printers()
    assert len(s.requests) == 3 and waits == [0.1, 0.2]


def test_a_non_gamut_error_body_still_gives_a_typed_error() -> None:
    s = Script(httpx.Response(500, text="<html>proxy error</html>"))
    c, _ = _client(s, retry=RetryPolicy(retries=0))
    with pytest.raises(ServerError, match="proxy error"):
        c.gamut()


def test_files_come_back_as_bytes() -> None:
    s = Script(httpx.Response(200, content=b"solid\x00", headers={"content-type": "model/stl"}))
    c, _ = _client(s)
    assert c.recipe_file("r1", "dome.stl") == b"solid\x00"
    assert s.requests[0].url.path == "/v1/recipes/r1/files/dome.stl"


def test_async_client_has_the_same_behaviour() -> None:
    s = Script(_error(503, "unavailable"), httpx.Response(200, json={"matches": [MATCH]}))

    async def run() -> list[float]:
        waits: list[float] = []

        async def sleep(t: float) -> None:
            waits.append(t)

        async with AsyncClient("http://gamut.test", transport=httpx.MockTransport(s),
                               retry=RetryPolicy(backoff=0.5)) as c:
            c._sleep = sleep
            out = await c.match({"model": "ggx", "kd": 0.1, "ks": 0.5, "alpha": 0.2}, k=1)
            assert out[0].family == "polyjet_isotropic"
        return waits

    assert asyncio.run(run()) == [0.5]
    assert json.loads(s.requests[-1].content)["target"]["model"] == "ggx"


@pytest.mark.parametrize(("text", "expected"), [
    ("blinn-phong:kd=0.05,ks=0.4,m=200", {"model": "blinn-phong", "kd": 0.05, "ks": 0.4, "m": 200.0}),
    ("ggx:kd=0,ks=0.5,alpha_u=0.1,alpha_v=0.3", {"model": "ggx", "kd": 0.0, "ks": 0.5, "alpha_u": 0.1, "alpha_v": 0.3}),
    ("ashikhmin-shirley:kd=0.1,ks=0.2,nu=10,nv=1000", {"model": "ashikhmin-shirley", "kd": 0.1, "ks": 0.2, "nu": 10.0,
                                                       "nv": 1000.0}),
])
def test_compact_targets_parse(text: str, expected: dict) -> None:
    assert parse_target(text) == expected


@pytest.mark.parametrize("text", ["phong:kd=1", "blinn-phong", "blinn-phong:kd=0.1,ks=0.2", "blinn-phong:kd=x,ks=1,m=2",
                                  "blinn-phong:kd=0.1,ks=0.2,m=3,m=4", "ggx:kd=0,ks=1,alpha=0.1,alpha_u=0.2",
                                  "blinn-phong:kd=nan,ks=0.2,m=3", "blinn-phong:kd 0.1"])
def test_bad_compact_targets_name_the_target(text: str) -> None:
    with pytest.raises(InvalidParameterError) as info:
        parse_target(text)
    assert info.value.name == "target"


def test_the_sdk_imports_without_mitsuba_dask_or_the_server_stack() -> None:
    code = ("import sys, gamut.client; heavy = [m for m in ('mitsuba', 'drjit', 'dask', 'distributed', 'fastapi', "
            "'sqlalchemy', 'zarr') if m in sys.modules]; print(heavy); raise SystemExit(1 if heavy else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
