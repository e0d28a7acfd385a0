"""The service's contract: the OpenAPI schema (errors, security, operation ids), the API key, the event loop kept free."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from api.app import create_app
from api.settings import Settings
from gamut.io.merl import write_merl
from tests.api.gamut_fixture import gamut_client, polyjet_entry, write_store

OPEN = {"/health", "/v1/health"}


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    return write_store(str(tmp_path_factory.mktemp("contract") / "gamut.zarr"))


@pytest.fixture(scope="module")
def schema() -> dict:
    return create_app(Settings(db_url="sqlite://"), store=None, rate=None).openapi()


def operations(schema: dict):
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            yield path, method, op


def test_every_error_answer_is_documented_with_the_one_error_body(schema):
    body = schema["components"]["schemas"]["ErrorBody"]
    assert body["required"] == ["error"]
    detail = schema["components"]["schemas"]["ErrorDetail"]
    assert set(detail["properties"]) == {"status", "code", "message", "field"}
    for path, method, op in operations(schema):
        errors = {s: r for s, r in op["responses"].items() if s[0] in "45"}
        assert {"429", "500"} <= set(errors), (method, path)
        if path not in OPEN:
            assert "401" in errors, (method, path)
        for status, answer in errors.items():
            if path == "/health" and status == "503":
                continue  # the liveness answer itself, with status unavailable
            ref = answer["content"]["application/json"]["schema"]["$ref"]
            assert ref == "#/components/schemas/ErrorBody", (method, path, status)


def test_the_api_key_is_a_security_scheme_on_every_protected_route(schema):
    assert schema["components"]["securitySchemes"] == {"ApiKey": {
        "type": "apiKey", "in": "header", "name": "X-API-Key",
        "description": "The service's secret (GAMUT_API_KEY); required when the service sets one."}}
    for path, method, op in operations(schema):
        if path == "/health":
            assert "security" not in op
        elif path == "/v1/health":
            assert op["security"] == [{}, {"ApiKey": []}]  # optional: it shows more with the key
        else:
            assert op["security"] == [{"ApiKey": []}], (method, path)


def test_operation_ids_are_chosen(schema):
    ids = {(method, path): op["operationId"] for path, method, op in operations(schema)}
    assert ids[("post", "/v1/match")] == "match"
    assert ids[("post", "/v1/targets")] == "upload_target"
    assert ids[("get", "/v1/health")] == "health" and ids[("get", "/health")] == "liveness"
    assert ids[("get", "/v1/recipes/{recipe_id}")] == "recipe"
    assert ids[("get", "/v1/gamut")] == "gamut" and ids[("get", "/v1/printers")] == "printers"
    for name in ids.values():  # no generated names: path and method are not part of any
        assert name.isidentifier() and "_v1_" not in name and not name.endswith(("_get", "_post")), name
    assert len(set(ids.values())) == len(ids)


def test_the_match_body_schema_is_the_request_model(schema):
    body = schema["paths"]["/v1/match"]["post"]["requestBody"]
    assert body["required"] is True
    assert body["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/MatchRequest"}
    request = schema["components"]["schemas"]["MatchRequest"]
    assert request["required"] == ["target"] and set(request["properties"]) == {"target", "printer", "k", "metric", "predicted"}
    sample = schema["components"]["schemas"]["Sample"]["properties"]["value"]
    assert (sample["minimum"], sample["maximum"]) == (0.0, 1.0e5)
    upload = schema["paths"]["/v1/targets"]["post"]["requestBody"]["content"]
    assert set(upload) == {"multipart/form-data", "application/octet-stream"}


def test_a_set_api_key_is_required_in_every_environment(store, tmp_path):
    """Embedded with GAMUT_API_KEY set: every protected route wants the key; health says no more without it."""
    settings = Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}", api_key="k3y-from-the-vault")
    assert settings.environment == "embedded"
    with gamut_client(store, tmp_path, settings=settings) as c:
        for given in ({}, {"X-API-Key": "wrong"}):
            r = c.get("/v1/gamut", headers=given)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "ApiKey"
            assert r.json()["error"]["code"] == "unauthorized"
            assert c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4)}, headers=given).status_code == 401
        key = {"X-API-Key": "k3y-from-the-vault"}
        summary = c.get("/v1/gamut", headers=key).json()
        assert summary["tables"] == 23
        assert c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4), "k": 1}, headers=key).status_code == 200
        assert c.get("/health").json()["status"] == "ok"
        assert c.get("/v1/health").json() == {"status": "ok", "version": summary_version(c), "gamut": None, "reason": None}
        assert c.get("/v1/health", headers=key).json()["gamut"] == summary


def summary_version(client: httpx.Client) -> str:
    return str(client.get("/health").json()["version"])


def test_the_placeholder_key_leaves_an_embedded_service_open(store, tmp_path):
    with gamut_client(store, tmp_path) as c:
        assert c.get("/v1/gamut").status_code == 200
        assert c.get("/v1/health").json()["gamut"]["tables"] == 23


def test_health_answers_while_a_large_body_is_validated(store, tmp_path):
    """A tabulated body of 50,000 samples is parsed and validated in a worker thread: the loop keeps answering."""
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(50_000, 3))
    wi[:, 2] = np.abs(wi[:, 2]) + 0.1
    samples = [{"wi": a, "wo": a, "value": 0.2} for a in wi.round(6).tolist()]
    body = json.dumps({"target": {"model": "tabulated", "samples": samples}, "k": 1}).encode()
    assert len(body) > 4 * 2**20
    tries = []
    with gamut_client(store, tmp_path) as c, httpx.Client(base_url=str(c.base_url), timeout=30) as probe:
        assert c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4), "k": 1}).status_code == 200  # gamut read
        assert probe.get("/health").status_code == 200  # the probe's client is made and connected before the body
        for _ in range(3):  # another try only where this one waited too long or probed too little (below)
            done: list[float] = []

            def big(done: list[float] = done) -> None:
                start = time.perf_counter()
                r = c.post("/v1/match", content=body, headers={"content-type": "application/json"}, timeout=120)
                done.append(time.perf_counter() - start)
                assert r.status_code in (200, 422), r.text[:300]

            thread = threading.Thread(target=big)
            thread.start()
            waits = []
            time.sleep(0.1)  # the body is on its way (the request takes about 1 s: enough probes after it)
            while thread.is_alive() and len(waits) < 200:
                start = time.perf_counter()
                assert probe.get("/health").status_code == 200
                waits.append(time.perf_counter() - start)
                time.sleep(0.02)
            thread.join()
            assert done, "the large request did not finish"
            tries.append((max(waits, default=0.0), len(waits), done[0]))
            if len(waits) >= 3 and max(waits) < min(1.0, max(0.6, done[0] / 3)):
                break
    # what is left is one JSON parse of the body (orjson: under 0.1 s for 4.5 MB on an idle core, the GIL held);
    # validating on the loop, as before, held it for most of the request's time. The bound is 1 s, not 0.5 s: with
    # the other test process on the second core one wait reached 0.59 s (twice in parallel runs), the GIL's
    # hand-over between the server's threads slowed by the contention; the loop blocked, as before, waits seconds.
    # A third of the request's time, but not under 0.6 s: once the match got fast (the request in 0.9-1.0 s) a
    # third of it, 0.30 s, was within the single parse's own wait under load (0.33 s and 0.51 s seen; 2 runs in 10
    # failed so, also at 369fdf8); validating on the loop holds it for the parse and the validation, 0.4-0.5 s of
    # CPU on an idle core for this body, more under load. Up to three tries: on a loaded CI machine one wait of the
    # parse alone reached 0.72 s of a 2.06 s request, and a try whose request ended after two probes shows too little;
    # a loop blocked by the validation waits that long on every try
    assert any(n >= 3 and w < min(1.0, max(0.6, d / 3)) for w, n, d in tries), tries


def test_a_match_body_over_its_limit_is_413(store, tmp_path):
    from api.routers.match import MAX_MATCH_BODY_BYTES

    with gamut_client(store, tmp_path) as c:
        pad = b" " * (MAX_MATCH_BODY_BYTES + 1)
        r = c.post("/v1/match", content=pad, headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["error"]["code"] == "payload_too_large"


def test_uploads_take_the_form_field_and_the_raw_body(store, tmp_path):
    """python-multipart through UploadFile: a filename with a semicolon is kept whole; the raw body works too."""
    path = write_merl(tmp_path / "my;merl.binary", lambda wi, wo: np.full((len(wi), 3), 0.2 / np.pi))
    data = Path(path).read_bytes()
    with gamut_client(store, tmp_path) as c:
        form = c.post("/v1/targets", files={"file": ("my;merl.binary", data, "application/octet-stream")})
        assert form.status_code == 201, form.text
        assert (form.json()["format"], form.json()["name"]) == ("merl", "my;merl")
        raw = c.post("/v1/targets", content=data, headers={"content-type": "application/octet-stream"})
        assert raw.status_code == 201 and raw.json()["format"] == "merl"
        bad = c.post("/v1/targets", content=b"not a brdf", headers={"content-type": "application/octet-stream"})
        assert bad.status_code == 422 and bad.json()["error"]["field"] == "file"
        nofile = c.post("/v1/targets", files={"other": ("x.binary", data)})
        assert nofile.status_code == 422 and nofile.json()["error"]["field"] == "file"


def test_an_upload_is_reduced_once_at_upload_and_matches_under_either_metric(store, tmp_path):
    """The uploaded file is evaluated on the gamut and reduced (Matcher.prepare) before the upload is answered."""
    from api.app import create_app as make
    from gamut.match.gamut import PreparedTarget
    from tests.api.test_app import serve

    app = make(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"), store=store, recipes_dir=tmp_path / "r", rate=None)
    path = write_merl(tmp_path / "grey.binary", lambda wi, wo: np.full((len(wi), 3), 0.3 / np.pi))
    with serve(app) as c:
        up = c.post("/v1/targets", content=Path(path).read_bytes(), headers={"content-type": "application/octet-stream"})
        assert up.status_code == 201, up.text
        held = app.state.services.matching.uploaded(up.json()["target_id"])
        assert isinstance(held, PreparedTarget) and held.metric == "log"
        for metric in ("log", "cuberoot"):
            r = c.post("/v1/match", json={"target": {"target_id": up.json()["target_id"]}, "k": 2, "metric": metric})
            assert r.status_code == 200, r.text
            assert [m["metric"] for m in r.json()["matches"]] == [metric, metric]
