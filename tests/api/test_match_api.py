"""POST /v1/match, /v1/targets, /v1/printers, /v1/gamut and /v1/health over real HTTP on a synthetic gamut store.

Targets built from gamut entries (tests.api.gamut_fixture) must come back first with their parameters:
the tables are exact Eq. 1 mixtures, so the entry is at distance ~0 (float32 storage) and a density between
sweep points is recovered by the continuous solve.
"""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import numpy as np
import pytest

import gamut
from gamut.io.merl import write_merl
from gamut.simulate import HemisphereGrid
from tests.api.gamut_fixture import ALPHA_SPACING, assert_error, dlp_entry, gamut_client, polyjet_entry, write_store

KD_LAMBERT = 0.3


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> str:
    return write_store(str(tmp_path_factory.mktemp("gamut") / "store"))


@pytest.fixture(scope="module")
def client(store, tmp_path_factory) -> Iterator[httpx.Client]:
    with gamut_client(store, tmp_path_factory.mktemp("app")) as c:
        yield c


def match(client: httpx.Client, target: dict, **query) -> list[dict]:
    r = client.post("/v1/match", json={"target": target, **query})
    assert r.status_code == 200, r.text
    return list(r.json()["matches"])


def test_a_polyjet_entry_between_sweep_points_comes_back_first(client):
    matches = match(client, polyjet_entry(30.0, 0.4), k=3)
    assert [m["rank"] for m in matches] == [1, 2, 3]
    best = matches[0]
    assert (best["printer"], best["family"], best["profile"]) == ("polyjet", "polyjet_isotropic", "polyjet-black")
    assert set(best["params"]) == {"m", "alpha"} and best["params"]["m"] == 30.0
    assert abs(best["params"]["alpha"] - 0.4) < ALPHA_SPACING
    assert best["params"]["alpha"] == pytest.approx(0.4, abs=1e-2)  # interpolation of exact mixtures: solved, not looked up
    assert best["error"] < 1e-4 and best["metric"] == "log"
    errors = [m["error"] for m in matches]
    assert errors == sorted(errors) and errors[1] > 100 * errors[0]
    assert len({m["recipe_id"] for m in matches}) == 3


def test_the_prediction_is_on_the_gamut_grid(client):
    (best,) = match(client, polyjet_entry(100.0, 0.7), k=1)
    p = best["predicted"]
    grid = HemisphereGrid(16)
    wi, wo, brdf = np.array(p["wi"]), np.array(p["wo"]), np.array(p["brdf"])
    assert wi.shape == (3, 3) and wo.shape == (grid.size, 3) and brdf.shape == (3, grid.size)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-9)
    assert sum(p["wo_solid_angle"]) == pytest.approx(2 * np.pi)  # equal-area bins cover the hemisphere
    assert np.all(brdf >= 0.0)
    assert isinstance(best["limits"], list)
    # the exit directions and solid angles (encoded once per grid) are the grid's, exactly
    assert wo.tolist() == grid.centres.tolist() and p["wo_solid_angle"] == [grid.solid_angle] * grid.size
    again = match(client, polyjet_entry(90.0, 0.6), k=2)  # another answer: the same arrays, the same numbers
    assert all(m["predicted"]["wo"] == p["wo"] and m["predicted"]["wo_solid_angle"] == p["wo_solid_angle"] for m in again)


def test_a_dlp_entry_with_the_printer_filter(client):
    matches = match(client, dlp_entry(3.0, 50.0), printer="dlp", k=4, metric="cuberoot")
    assert all(m["printer"] == "dlp" and m["family"] == "dlp_noise" for m in matches)
    assert matches[0]["params"] == {"A": 3.0, "B": 50.0}
    assert matches[0]["metric"] == "cuberoot" and matches[0]["error"] < 1e-3
    only_polyjet = match(client, dlp_entry(3.0, 50.0), printer="polyjet", k=5)
    assert {m["printer"] for m in only_polyjet} == {"polyjet"}


def test_k_defaults_to_five(client):
    assert len(match(client, {"model": "ashikhmin-shirley", "kd": 0.2, "ks": 0.5, "nu": 50, "nv": 50})) == 5


def test_a_tabulated_target_of_a_gamut_entry(client):
    """Samples of the entry's own Blinn-Phong BRDF at the grid's bin centres and incidences bin back onto it."""
    from gamut.match.targets import BlinnPhongTarget
    from gamut.simulate import incidence_directions

    grid = HemisphereGrid(16)
    target = BlinnPhongTarget(**{k: v for k, v in polyjet_entry(10.0, 0.5).items() if k != "model"})
    wi = np.repeat(incidence_directions([0.0, 30.0, 60.0]), grid.size, axis=0)
    wo = np.tile(grid.centres, (3, 1))
    values = target.brdf(wi, wo)
    samples = [{"wi": a.tolist(), "wo": b.tolist(), "value": float(v)} for a, b, v in zip(wi, wo, values, strict=True)]
    best = match(client, {"model": "tabulated", "samples": samples}, k=1)[0]
    assert (best["family"], best["params"]["m"]) == ("polyjet_isotropic", 10.0)
    assert abs(best["params"]["alpha"] - 0.5) < ALPHA_SPACING


@pytest.mark.parametrize(("target", "query", "field"), [
    ({"model": "phong", "kd": 0.1, "ks": 0.1, "m": 10}, {}, "target.model"),
    ({"kd": 0.1}, {}, "target"),
    ({"model": "blinn-phong", "kd": 0.1, "ks": 0.1}, {}, "target.m"),
    ({"model": "blinn-phong", "kd": -1, "ks": 0.1, "m": 10}, {}, "target.kd"),
    ({"model": "blinn-phong", "kd": 0.1, "ks": 0.1, "m": 10, "colour": 1}, {}, "target.colour"),
    ({"model": "blinn-phong", "kd": 0.5, "ks": 0.9, "m": 10}, {}, "target.ks"),  # the library: energy
    ({"model": "ggx", "kd": 0.1, "ks": 0.1}, {}, "target.alpha"),
    ({"model": "ggx", "kd": 0.1, "ks": 0.1, "alpha_u": 0.1}, {}, "target.alpha"),
    ({"model": "beckmann", "kd": 0.1, "ks": 0.1, "alpha": 2.0}, {}, "target.alpha"),
    ({"model": "tabulated", "samples": [{"wi": [0, 0], "wo": [0, 0, 1], "value": 0.3}]}, {}, "target.samples[0].wi"),
    ({"model": "tabulated", "samples": [{"wi": [0, 0, -1], "wo": [0, 0, 1], "value": 0.3}]}, {}, "target.samples"),
    ({"model": "tabulated", "samples": []}, {}, "target.samples"),
    ({"model": "blinn-phong", "kd": 0.1, "ks": 0.1, "m": 10}, {"k": 0}, "k"),
    ({"model": "blinn-phong", "kd": 0.1, "ks": 0.1, "m": 10}, {"k": 51}, "k"),
    ({"model": "blinn-phong", "kd": 0.1, "ks": 0.1, "m": 10}, {"printer": "fdm"}, "printer"),
    ({"model": "blinn-phong", "kd": 0.1, "ks": 0.1, "m": 10}, {"metric": "l2"}, "metric"),
])
def test_invalid_queries_are_422_naming_the_field(client, target, query, field):
    err = assert_error(client.post("/v1/match", json={"target": target, **query}), 422, field)
    assert err["code"] in ("validation_error", "invalid_parameter")
    assert field.split(".")[-1].split("[")[0] in err["message"]


def test_a_body_that_is_not_json_is_422(client):
    r = client.post("/v1/match", content=b"{not json", headers={"content-type": "application/json"})
    assert "not valid JSON" in assert_error(r, 422, None)["message"]


def test_an_unknown_target_id_is_404_naming_it(client):
    err = assert_error(client.post("/v1/match", json={"target": {"target_id": "t_nope"}}), 404, "target.target_id")
    assert "t_nope" in err["message"]


def test_uploads(client):
    garbage = client.post("/v1/targets", files={"file": ("mystery.binary", b"\x00\x01 not a brdf" * 10)})
    assert "neither an RGL .bsdf" in assert_error(garbage, 422, "file")["message"]
    truncated = np.array([90, 90, 180], "<i4").tobytes() + b"\x00" * 64
    err = assert_error(client.post("/v1/targets", files={"file": ("short.binary", truncated)}), 422, "file")
    assert "truncated" in err["message"] and "gamut-upload-" not in err["message"]  # the reader's message, naming the upload
    rgl = assert_error(client.post("/v1/targets", content=b"tensor_file\0\x01\x00garbage"), 422, "file")
    assert rgl["code"] == "invalid_parameter"


def test_a_merl_upload_matches_like_its_analytic_brdf(client, tmp_path):
    """A Lambert MERL file (no lobe) is matched as the analytic Lambert target is: same settings, same errors."""
    path = write_merl(tmp_path / "lambert.binary", lambda wi, wo: np.full((len(wi), 3), KD_LAMBERT / np.pi))
    with open(path, "rb") as fh:
        r = client.post("/v1/targets", files={"file": ("lambert.binary", fh, "application/octet-stream")})
    assert r.status_code == 201, r.text
    up = r.json()
    assert (up["format"], up["name"]) == ("merl", "lambert") and up["target_id"].startswith("t_")
    assert 0.0 <= up["missing_fraction"] < 0.5  # cells whose centre is below the horizon are written missing
    measured = match(client, {"target_id": up["target_id"]}, k=3)
    analytic = match(client, {"model": "blinn-phong", "kd": KD_LAMBERT, "ks": 0.0, "m": 1}, k=3)
    assert len(measured) == len(analytic) == 3
    for a, b in zip(measured, analytic, strict=True):
        assert a["family"] == b["family"]
        assert a["params"] == pytest.approx(b["params"], abs=1e-3)
    np.testing.assert_allclose([m["error"] for m in measured], [m["error"] for m in analytic], rtol=1e-4, atol=1e-6)


def test_printers_gamut_and_health(client):
    printers = client.get("/v1/printers").json()["printers"]
    assert printers == [
        {"printer": "polyjet", "profiles": ["polyjet-black"],
         "families": [{"family": "polyjet_isotropic", "profile": "polyjet-black", "axes": ["m", "alpha"]}]},
        {"printer": "dlp", "profiles": ["dlp"],
         "families": [{"family": "dlp_noise", "profile": "dlp", "axes": ["A", "B"]}]},
    ]
    summary = client.get("/v1/gamut").json()
    assert (summary["bins"], summary["tables"], summary["complete"], summary["missing"]) == (16, 15 + 8, 23, 0)
    health = client.get("/v1/health").json()
    assert (health["status"], health["version"], health["gamut"]) == ("ok", gamut.__version__, summary)
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/v1/match", "/v1/targets", "/v1/recipes/{recipe_id}", "/v1/recipes/{recipe_id}/files/{name}"} <= set(paths)


def test_without_a_store(tmp_path):
    with gamut_client(str(tmp_path / "absent"), tmp_path) as c:
        health = c.get("/v1/health").json()
        assert (health["status"], health["gamut"]) == ("degraded", None) and "absent" in health["reason"]
        assert_error(c.get("/v1/gamut"), 503)
        assert_error(c.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4)}), 503)
    with gamut_client(None, tmp_path) as c:
        assert c.get("/v1/health").json()["gamut"] is None
        assert "GAMUT_STORE" in assert_error(c.get("/v1/printers"), 503)["message"]


def test_unknown_routes_and_methods_have_the_error_body(client):
    assert_error(client.get("/v1/nothing-here"), 404)
    assert_error(client.get("/v1/match"), 405)


def test_predicted_false_answers_the_settings_alone(client):
    """The same matches and recipe ids, without the tables: what a client that prints, rather than plots, asks for."""
    target = polyjet_entry(30.0, 0.4)
    full = client.post("/v1/match", json={"target": target, "k": 3})
    lean = client.post("/v1/match", json={"target": target, "k": 3, "predicted": False})
    assert full.status_code == lean.status_code == 200
    a, b = full.json()["matches"], lean.json()["matches"]
    assert all("predicted" not in m for m in b) and all("predicted" in m for m in a)
    assert [{k: v for k, v in m.items() if k != "predicted"} for m in a] == b
    assert len(lean.content) * 20 < len(full.content)
    assert_error(client.post("/v1/match", json={"target": target, "predicted": "no"}), 422, "predicted")


def test_the_same_body_again_is_answered_from_the_cache_on_the_event_loop(client):
    """A repeated small body is looked up as it came, before the queue: the very bytes of the first answer."""
    body = b'{"target": {"model": "blinn-phong", "kd": 0.07, "ks": 0.3, "m": 55}, "k": 2}'
    first = client.post("/v1/match", content=body, headers={"content-type": "application/json"})
    again = client.post("/v1/match", content=body, headers={"content-type": "application/json"})
    spaced = client.post("/v1/match", content=body.replace(b", ", b",  "), headers={"content-type": "application/json"})
    assert first.status_code == again.status_code == spaced.status_code == 200
    assert again.content == first.content == spaced.content  # the normalised key finds it too


def test_a_full_queue_is_answered_503_at_once_and_loses_nothing():
    """Two threads busy and the queue full: the next request is refused with Retry-After in milliseconds; the queued
    ones still run when the threads free up (the real limiter, threads blocked on events)."""
    import threading
    import time

    import anyio

    from api.errors import ApiError
    from api.matching import MatchService

    service = MatchService(None, threads=2, queue=1)
    release = threading.Event()
    done: list[int] = []

    def work(i: int) -> int:
        release.wait(10.0)
        done.append(i)
        return i

    async def main() -> tuple[float, ApiError | None, list[int]]:
        results: list[int] = []
        refused: ApiError | None = None
        async with anyio.create_task_group() as tg:
            async def one(i: int) -> None:
                results.append(await service.run(work, i))
            for i in range(3):  # two running, one waiting
                tg.start_soon(one, i)
            await anyio.sleep(0.2)
            t0 = time.perf_counter()
            try:
                await service.run(work, 99)
            except ApiError as exc:
                refused = exc
            elapsed = time.perf_counter() - t0
            release.set()
        return elapsed, refused, sorted(results)

    elapsed, refused, results = anyio.run(main)
    assert refused is not None and refused.status == 503 and refused.headers == {"Retry-After": "1"}
    assert elapsed < 0.05 and service.refused == 1
    assert results == [0, 1, 2] and 99 not in done


def test_uploads_being_prepared_hold_no_match(store, tmp_path):
    """Matches are answered at once while uploads are prepared: the uploads run on a thread of their own, not on the
    match thread (one per process), where every match would queue behind them."""
    import threading
    import time

    from api.app import create_app
    from api.settings import Settings
    from gamut.simulate.fit import blinn_phong_brdf
    from tests.api.test_app import serve

    glossy = write_merl(tmp_path / "glossy.binary",
                        lambda wi, wo: np.repeat(blinn_phong_brdf(wi, wo, 0.05, 0.5, 300.0)[:, None], 3, axis=1)).read_bytes()
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'catalog.db'}", table_cache=str(tmp_path / "tables")),
                     store=store, recipes_dir=tmp_path / "recipes", rate=None)
    service = app.state.services.matching
    with serve(app) as client:
        assert match(client, polyjet_entry(30.0, 0.4))  # the matcher is built
        for i in range(5):  # and the lobe tables' nodes of the timed targets (the same m, other weights) integrated
            assert match(client, polyjet_entry(20.0 + i, 0.9))
        statuses: list[int] = []

        def upload() -> None:
            with httpx.Client(base_url=client.base_url, timeout=60) as other:
                statuses.append(other.post("/v1/targets", content=glossy).status_code)

        uploads = [threading.Thread(target=upload) for _ in range(4)]
        for t in uploads:
            t.start()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # one upload prepared, at least one more waiting for the upload thread
            lim = service.upload_limiter
            if lim.borrowed_tokens == 1 and lim.statistics().tasks_waiting >= 1:
                break
            time.sleep(0.005)
        else:
            pytest.fail("no two uploads were ever prepared and waiting together")
        t0 = time.perf_counter()
        for i in range(5):
            assert match(client, polyjet_entry(20.0 + i, 0.3 + 0.1 * i))
        took = time.perf_counter() - t0
        waiting = service.upload_limiter.statistics().tasks_waiting
        for t in uploads:
            t.join()
        spent = time.perf_counter() - t0
    assert statuses == [201] * 4
    assert waiting >= 1, "the uploads ended before the matches: the test shows nothing"
    assert took < 0.5 * spent, f"5 matches took {took:.2f} s of the uploads' {spent:.2f} s"


def test_preload_builds_the_matcher_and_every_printers_reach(tmp_path) -> None:
    """After preload the first match of either printer builds nothing: the reach (3.5 s of CPU on a 10^4-table gamut)
    is built at startup, not by the first request and those queued behind it."""
    from api.matching import MatchService

    service = MatchService(write_store(str(tmp_path / "store")))
    service.preload()
    matcher = service.matcher("log")
    assert sorted(matcher._reach) == sorted(matcher.gamut.printers) == ["dlp", "polyjet"]
    assert MatchService(None).preload() is None  # no store: nothing to read, no error


def test_a_preloaded_service_keeps_what_it_read_at_startup_out_of_the_collector(tmp_path) -> None:
    """With preload the startup's objects (modules, matcher) are frozen while serving (a full collection over them
    pauses every request for 0.1 s) and handed back to the collector at shutdown."""
    import gc

    from api.app import create_app
    from api.settings import Settings
    from tests.api.test_app import serve

    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"), store=write_store(str(tmp_path / "store")),
                     recipes_dir=tmp_path / "r", rate=None, preload=True)
    assert gc.get_freeze_count() == 0
    with serve(app) as client:
        assert gc.get_freeze_count() > 10_000  # the matcher's and the modules' objects
        target = polyjet_entry(30.0, 0.4)
        assert client.post("/v1/match", json={"target": target, "k": 1}).status_code == 200
    assert gc.get_freeze_count() == 0
