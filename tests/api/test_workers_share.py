"""Several service processes share one catalog and recipes folder; repeated queries are answered from the answer cache.

``gamut serve --workers N`` runs N processes with nothing in common but the
catalog (where issued recipes are recorded), the store and the recipes folder. Two apps in one test process, each
with its own memory, over the same folder, stand for two workers
deterministically (which worker the kernel hands a connection to is not up to
the test); a live ``gamut serve --workers 2`` is started too.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from api.app import create_app
from api.matching import AnswerCache
from api.settings import Settings
from gamut.client import Client, RetryPolicy
from gamut.io.merl import write_merl
from gamut.io.png import encode_png
from tests.api.gamut_fixture import dlp_entry, free_port, polyjet_entry, stop, write_store
from tests.api.test_app import serve
from workers.catalog import Catalog

KD = 0.3


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    return write_store(str(tmp_path_factory.mktemp("shared") / "store"))


def test_an_upload_and_a_job_made_by_one_worker_are_served_by_another(store: str, tmp_path: Path) -> None:
    shared = tmp_path / "recipes"  # one folder, two apps that share nothing else
    settings = Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}")
    merl = write_merl(tmp_path / "lambert.binary", lambda wi, wo: np.full((len(wi), 3), KD / np.pi))
    labels = np.full((10, 20), 1, dtype=np.uint8)
    labels[:, 10:] = 2
    app_a = create_app(settings, store=store, recipes_dir=shared, rate=None)
    app_b = create_app(settings, store=store, recipes_dir=shared, rate=None)
    with serve(app_a) as a, serve(app_b) as b:
        up = a.post("/v1/targets", files={"file": ("lambert.binary", merl.read_bytes(), "application/octet-stream")})
        assert up.status_code == 201, up.text
        target_id = up.json()["target_id"]
        on_a = a.post("/v1/match", json={"target": {"target_id": target_id}, "k": 2})
        on_b = b.post("/v1/match", json={"target": {"target_id": target_id}, "k": 2})
        assert on_a.status_code == on_b.status_code == 200, on_b.text
        assert on_a.json() == on_b.json()  # the same file read back: the same matches and recipe ids
        recipe_id = on_a.json()["matches"][0]["recipe_id"]
        assert b.get(f"/v1/recipes/{recipe_id}").status_code == 200
        assert not list(shared.rglob("request.json"))  # issued recipes are in the catalog
        targets = {"1": dlp_entry(1.0, 10.0), "2": dlp_entry(3.0, 50.0)}
        job = a.post("/v1/svbrdf", files={"labels": ("labels.png", encode_png(labels), "image/png")},
                     data={"targets": json.dumps(targets), "printer": "dlp", "size_mm": "1,0.5"}, timeout=120)
        assert job.status_code == 200, job.text
        for name in job.json()["files"]:
            r = b.get(f"/v1/jobs/{job.json()['job_id']}/files/{name}")
            assert r.status_code == 200 and r.content, name
        assert b.post("/v1/match", json={"target": {"target_id": "t_" + "0" * 32}}).status_code == 404
        assert b.get("/v1/jobs/j_nosuch/files/layer.png").status_code == 404


def test_a_recipe_issued_by_one_worker_resolves_on_another_and_after_a_restart(store: str, db_url: str,
                                                                              tmp_path: Path) -> None:
    settings = Settings(db_url=db_url)  # one catalog (SQLite file or PostgreSQL schema); each app its own folder
    app_a = create_app(settings, store=store, recipes_dir=tmp_path / "a", rate=None)
    app_b = create_app(settings, store=store, recipes_dir=tmp_path / "b", rate=None)
    with serve(app_a) as a, serve(app_b) as b:
        matches = a.post("/v1/match", json={"target": polyjet_entry(30.0, 0.4), "k": 5})
        assert matches.status_code == 200, matches.text
        ids = [m["recipe_id"] for m in matches.json()["matches"]]
        recipe = b.get(f"/v1/recipes/{ids[0]}")  # at once: b looks in the catalog until a's write is there
        assert recipe.status_code == 200, recipe.text
        assert recipe.json()["params"] == matches.json()["matches"][0]["params"]
        unknown = b.get("/v1/recipes/r_" + "0" * 24)
        assert unknown.status_code == 404 and "r_000000000000000000000000" in unknown.json()["error"]["message"]
    assert not list(tmp_path.rglob("request.json"))
    catalog = Catalog(db_url)
    try:  # the shutdown wrote every issued id
        assert [(catalog.recipe_request(i) or {}).get("family") for i in ids] == [m["family"] for m in matches.json()["matches"]]
    finally:
        catalog.dispose()
    restarted = create_app(settings, store=store, recipes_dir=tmp_path / "c", rate=None)
    with serve(restarted) as c:
        assert [c.get(f"/v1/recipes/{i}").json()["params"] for i in ids] == [m["params"] for m in matches.json()["matches"]]


def test_a_repeated_query_is_answered_from_the_cache_with_the_same_bytes(store: str, tmp_path: Path) -> None:
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"), store=store, recipes_dir=tmp_path / "r", rate=None)
    service = app.state.services.matching
    with serve(app) as client:
        body = {"target": polyjet_entry(30.0, 0.4), "k": 3}
        first = client.post("/v1/match", json=body)
        hits = service.answers.hits
        again = client.post("/v1/match", json={"k": 3, "target": dict(reversed(list(body["target"].items())))})
        assert first.status_code == again.status_code == 200
        assert again.content == first.content
        assert service.answers.hits == hits + 1
        other = client.post("/v1/match", json={**body, "k": 2})  # another k is another query
        assert len(other.json()["matches"]) == 2 and service.answers.hits == hits + 1


def test_the_answer_cache_holds_at_most_its_bytes_least_recently_used_first() -> None:
    cache = AnswerCache(max_bytes=10)
    cache.put("a", b"1234")
    cache.put("b", b"5678")
    assert cache.get("a") == b"1234"  # a is now the most recently used
    cache.put("c", b"90ab")  # 12 bytes: b goes
    assert cache.get("b") is None and cache.get("a") == b"1234" and cache.get("c") == b"90ab"
    cache.put("big", b"x" * 11)  # larger than the whole cache: not kept, nothing dropped
    assert cache.get("big") is None and len(cache) == 2
    cache.put("a", b"12345678")  # replacing an entry counts its new size
    assert cache.get("c") is None and cache.get("a") == b"12345678" and len(cache) == 1



def test_gamut_serve_with_two_workers_answers_on_every_connection(store: str, tmp_path: Path) -> None:
    port = free_port()
    scratch = tmp_path / "tmp"  # where the shared recipes folder is made (no --recipes-dir), and removed at exit
    scratch.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAMUT_")} | {"PYTHONWARNINGS": "ignore",
                                                                                  "TMPDIR": str(scratch)}
    proc = subprocess.Popen([sys.executable, "-m", "gamut.cli.main", "serve", "--store", store, "--db",
                             f"sqlite:///{tmp_path / 'c.db'}", "--port", str(port), "--workers", "2", "--rate", "0",
                             "--no-access-log"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"http://127.0.0.1:{port}"
        with Client(url, retry=RetryPolicy(retries=80, backoff=0.25, max_backoff=0.25)) as c:  # waits for the start
            assert c.health()["status"] == "ok"
            target_id = c.upload_target(write_merl(tmp_path / "l.binary", lambda wi, wo: np.full((len(wi), 3), KD / np.pi)))
        # the recipes folder, and the memory-mapped tables both workers share (GAMUT_TABLE_CACHE's default)
        tables = scratch / f"gamut-tables-{os.getuid()}"
        assert sorted(p.name[:14] for p in scratch.iterdir()) == ["gamut-recipes-", tables.name[:14]]
        assert len(list(tables.rglob("*.npy"))) == 2  # one copy per family, not one per worker
        assert tables.stat().st_mode & 0o777 == 0o700
        for _ in range(12):  # a new connection each time: the kernel hands them to either worker
            with Client(url) as c:
                assert c.match({"target_id": target_id}, k=1)[0].error >= 0.0
                assert c.match(polyjet_entry(100.0, 0.5), k=1)[0].params["m"] == 100.0
    finally:
        stop(proc)
    assert proc.returncode is not None
    assert not any(p.name.startswith("gamut-recipes-") for p in scratch.iterdir())
