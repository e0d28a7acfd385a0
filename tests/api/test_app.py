"""The HTTP service over real HTTP: uvicorn on a loopback port in a thread, httpx as the client."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
from fastapi import FastAPI

import gamut
from api.app import create_app
from api.quickstart import running_service
from api.settings import Settings
from tests.api.sample import new_sweep
from workers.catalog import Catalog, ShardPlan

ROOT = Path(__file__).resolve().parents[2]
SHARDS = [ShardPlan("polyjet_isotropic", 0, 2), ShardPlan("polyjet_isotropic", 1, 3),
          ShardPlan("polyjet_isotropic", 2, 5), ShardPlan("dlp_noise", 0, 10)]


@contextmanager
def serve(app: FastAPI) -> Iterator[httpx.Client]:
    """Run the app with uvicorn on a free loopback port (:func:`api.quickstart.running_service`); yield a client for it."""
    with running_service(app) as url, httpx.Client(base_url=url, timeout=10) as client:
        yield client


@pytest.fixture
def client(db_url) -> Iterator[httpx.Client]:
    with serve(create_app(Settings(db_url=db_url))) as c:
        yield c


@pytest.fixture
def sweeps(catalog) -> dict[str, int]:
    """Two sweeps: 'old' untouched, 'busy' running with two done, one failed and one pending shard."""
    old = new_sweep(catalog, "old")
    busy = new_sweep(catalog, "busy", shards=SHARDS)
    catalog.start_sweep(busy, "node-1:4242")
    catalog.shards_dispatched(busy, [(s.family, s.index) for s in SHARDS[:3]])
    catalog.shard_done(busy, "polyjet_isotropic", 0, seconds=1.5, worker="w1")
    catalog.shard_done(busy, "polyjet_isotropic", 1, seconds=2.5, worker="w2")
    catalog.shard_failed(busy, "polyjet_isotropic", 2, error="GeometryError: empty polytope", worker="w1")
    return {"old": old, "busy": busy}


def test_health_ok(client):
    r = client.get("/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": gamut.__version__, "db": "ok"}


def test_health_503_when_the_catalog_is_unreachable(caplog):
    """The answer says only that the catalog is unreachable; the reason (with the URL) goes to the log."""
    app = create_app(Settings(db_url="postgresql+psycopg://gamut:s3cret-pw@127.0.0.1:1/gamut"))
    with caplog.at_level("WARNING"), serve(app) as client:
        r = client.get("/health")
        assert r.status_code == 503
        assert r.json() == {"status": "unavailable", "version": gamut.__version__, "db": "catalog unreachable"}
        r = client.get("/v1/sweeps")
        assert r.status_code == 503 and r.json()["error"]["code"] == "unavailable"
        assert "127.0.0.1" not in r.text and "s3cret-pw" not in r.text and "postgresql" not in r.text
    logged = "\n".join(rec.getMessage() for rec in caplog.records)
    assert "127.0.0.1:1" in logged and "Connection refused" in logged and "s3cret-pw" not in logged


def test_list_sweeps(client, sweeps):
    r = client.get("/v1/sweeps")
    assert r.status_code == 200
    listed = r.json()
    assert [s["id"] for s in listed] == [sweeps["busy"], sweeps["old"]]
    busy = listed[0]
    assert (busy["name"], busy["status"], busy["total_shards"]) == ("busy", "running", 4)
    assert (busy["tables"], busy["tables_done"], busy["fraction_done"]) == (20, 5, 0.25)
    assert busy["profiles"] == ["resin-default", "vero-tango"]
    assert listed[1]["counts"] == {"pending": 4, "running": 0, "done": 0, "failed": 0}


def test_sweep_progress(client, sweeps):
    r = client.get(f"/v1/sweeps/{sweeps['busy']}")
    assert r.status_code == 200
    p = r.json()
    assert (p["id"], p["status"], p["driver"]) == (sweeps["busy"], "running", "node-1:4242")
    assert p["counts"] == {"pending": 1, "running": 0, "done": 2, "failed": 1}
    assert p["total_shards"] == 4
    assert (p["tables"], p["tables_done"]) == (20, 5)
    assert p["fraction_done"] == pytest.approx(0.25)
    assert p["failed"] == [{"family": "polyjet_isotropic", "index": 2, "attempts": 1, "error": "GeometryError: empty polytope",
                            "worker": "w1", "finished_at": p["failed"][0]["finished_at"]}]
    assert p["failed"][0]["finished_at"] is not None
    t = p["timings"]
    assert t["shard_seconds"] == pytest.approx(4.0)
    assert t["mean_shard_seconds"] == pytest.approx(2.0)
    assert t["started_at"] is not None and t["finished_at"] is None
    assert 0 <= t["elapsed_s"] < 60
    assert p["spec"]["m"] == [1, 10, 100]
    assert p["seed"] == 2**40 + 3


def test_unknown_sweep_is_404_naming_it(client, sweeps):
    r = client.get("/v1/sweeps/987654")
    assert r.status_code == 404
    assert "sweep_id 987654" in r.json()["error"]["message"] and "detail" not in r.json()


def test_non_integer_sweep_id_is_422(client):
    r = client.get("/v1/sweeps/abc")
    assert r.status_code == 422
    assert r.json()["error"]["field"] == "sweep_id"


def test_first_request_migrates_an_embedded_catalog(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    with serve(create_app(Settings(db_url=url))) as client:
        assert not (tmp_path / "fresh.db").exists()  # building and starting the app opened nothing
        assert client.get("/v1/sweeps").json() == []
    catalog = Catalog(url, migrate=False)
    try:
        assert catalog.list_sweeps() == []
    finally:
        catalog.dispose()


def test_importing_the_module_touches_no_database(tmp_path):
    r = subprocess.run([sys.executable, "-c", "import api.app; print(api.app.app.title)"], cwd=tmp_path,
                       capture_output=True, text=True, check=False, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "gamut"
    assert list(tmp_path.iterdir()) == []


def test_the_service_runs_with_one_blas_thread_and_restores_the_process_setting(tmp_path):
    # a match's small BLAS calls left OpenBLAS's other threads spinning: twice the CPU for the same wall time
    from concurrent.futures import ThreadPoolExecutor

    from threadpoolctl import threadpool_info

    from api.matching import BLAS_THREADS

    def blas_threads() -> set[int]:  # as a new thread sees it (the matches run in worker threads)
        with ThreadPoolExecutor(1) as pool:
            return pool.submit(lambda: {int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"}).result()

    before = blas_threads()
    if before == {1}:
        pytest.skip("BLAS runs one thread here already")
    with serve(create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"))) as c:
        assert c.get("/health").status_code == 200
        assert blas_threads() == {BLAS_THREADS} == {1}
    assert blas_threads() == before
