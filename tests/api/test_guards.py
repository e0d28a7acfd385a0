"""The guards over real HTTP: body limit (declared and streamed), API keys when deployed, the rate limit; one error body."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pydantic import SecretStr

from api.guards import RateLimit, TokenBuckets
from api.settings import Settings
from gamut.errors import InvalidParameterError
from tests.api.gamut_fixture import assert_error, gamut_client, polyjet_entry, write_store
from workers.catalog import Catalog

LIMIT = 4096
KEY = "a-real-secret-of-the-tests"


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> str:
    return write_store(str(tmp_path_factory.mktemp("gamut") / "store"))


def test_a_declared_body_over_the_limit_is_413_before_it_is_read(store, tmp_path):
    with gamut_client(store, tmp_path, max_body_bytes=LIMIT) as c:
        r = c.post("/v1/match", content=b"x" * (LIMIT + 1), headers={"content-type": "application/json"})
        err = assert_error(r, 413)
        assert err["code"] == "payload_too_large" and str(LIMIT) in err["message"]
        ok = c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4), "k": 1})  # under the limit: served
        assert ok.status_code == 200


def test_a_streamed_body_over_the_limit_is_413(store, tmp_path):
    def chunks() -> Iterator[bytes]:
        for _ in range(3):
            yield b" " * (LIMIT // 2)

    with gamut_client(store, tmp_path, max_body_bytes=LIMIT) as c:
        r = c.post("/v1/match", content=chunks(), headers={"content-type": "application/json"})
        assert "content-length" not in r.request.headers and r.request.headers["transfer-encoding"] == "chunked"
        assert_error(r, 413)
        r = c.post("/v1/targets", content=chunks())
        assert_error(r, 413)


def test_a_deployed_service_wants_its_api_key(store, tmp_path):
    url = f"sqlite:///{tmp_path / 'c.db'}"
    Catalog(url).dispose()  # a deployed service expects its catalog migrated
    settings = Settings(db_url=url, environment="deployed", api_key=SecretStr(KEY))
    with gamut_client(store, tmp_path, settings=settings) as c:
        assert c.get("/v1/health").status_code == 200  # probes stay open
        assert c.get("/health").status_code == 200
        missing = assert_error(c.get("/v1/gamut"), 401)
        assert missing["code"] == "unauthorized" and "X-API-Key" in missing["message"]
        wrong = assert_error(c.get("/v1/gamut", headers={"X-API-Key": KEY + "x"}), 401)
        assert KEY not in wrong["message"]
        assert_error(c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4)}), 401)
        r = c.get("/v1/gamut", headers={"X-API-Key": KEY})
        assert r.status_code == 200 and r.json()["bins"] == 16
        r = c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4), "k": 1}, headers={"X-API-Key": KEY})
        assert r.status_code == 200


def test_an_embedded_service_needs_no_key(store, tmp_path):
    with gamut_client(store, tmp_path) as c:
        assert c.get("/v1/gamut").status_code == 200


def test_the_rate_limit_answers_429_with_retry_after(store, tmp_path):
    with gamut_client(store, tmp_path, rate=RateLimit(per_second=0.01, burst=3)) as c:
        assert [c.get("/v1/gamut").status_code for _ in range(3)] == [200, 200, 200]
        r = c.get("/v1/gamut")
        err = assert_error(r, 429)
        assert err["code"] == "rate_limited"
        assert 1 <= int(r.headers["retry-after"]) <= 100  # one token at 0.01/s: 100 s at most
        assert c.get("/v1/health").status_code == 200  # probes are not counted


def test_token_buckets_refill_at_their_rate():
    now = [0.0]
    buckets = TokenBuckets(RateLimit(per_second=2.0, burst=2), clock=lambda: now[0])
    assert [buckets.take("a"), buckets.take("a")] == [0.0, 0.0]
    assert buckets.take("a") == pytest.approx(0.5)  # one token back after 1/2 s
    assert buckets.take("b") == 0.0  # buckets are per client
    now[0] = 0.5
    assert buckets.take("a") == 0.0
    now[0] = 100.0
    assert [buckets.take("a") for _ in range(3)][-1] > 0  # refilled to the burst, not beyond


@pytest.mark.parametrize(("per_second", "burst"), [(0.0, 1), (1.0, 0), (float("inf"), 1)])
def test_a_rate_limit_needs_a_positive_rate_and_burst(per_second, burst):
    with pytest.raises(InvalidParameterError):
        RateLimit(per_second=per_second, burst=burst)
