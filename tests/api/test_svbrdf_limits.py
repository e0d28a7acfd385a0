"""POST /v1/svbrdf under hostile load, over real HTTP: decompression bombs, a slow job beside other requests, a full
job slot, and the bounded jobs folder.

The bombs go to a service in a subprocess, so that its peak resident memory (``VmHWM`` of /proc) is the service's
alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from api.app import create_app
from api.settings import Settings
from api.svbrdf import JobStore
from gamut.io.png import encode_png
from tests.api.gamut_fixture import assert_error, dlp_entry, free_port, gamut_client, stop, write_store
from tests.api.test_app import serve
from tests.io.test_label_png import bomb

ROOT = Path(__file__).resolve().parents[2]

_SERVER = """
import sys
import uvicorn
from api.app import create_app
from api.settings import Settings
store, db, recipes, port = sys.argv[1:]
app = create_app(Settings(db_url=db), store=store, recipes_dir=recipes, rate=None)
uvicorn.run(app, host="127.0.0.1", port=int(port), log_level="warning")
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> str:
    return write_store(str(tmp_path_factory.mktemp("gamut") / "store"))


def post(client: httpx.Client, png: bytes, targets: dict, printer: str = "dlp", size_mm: str = "2,1.5") -> httpx.Response:
    return client.post("/v1/svbrdf", files={"labels": ("labels.png", png, "image/png")},
                       data={"targets": json.dumps(targets), "printer": printer, "size_mm": size_mm}, timeout=300)


def peak_rss_kib(pid: int) -> int:
    """The process's peak resident set size [KiB] (``VmHWM``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise AssertionError("no VmHWM in /proc/PID/status")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="peak RSS is read from /proc (Linux)")
def test_decompression_bombs_get_a_prompt_422_and_leave_the_service_s_memory_alone(store, tmp_path):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", _SERVER, store, f"sqlite:///{tmp_path / 'c.db'}", str(tmp_path / "r"),
                             str(port)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as client:
            for _ in range(600):
                try:
                    if client.get("/health").status_code == 200:
                        break
                except httpx.TransportError:
                    time.sleep(0.1)
            # warm up: the gamut read, a job built, Pillow loaded; what a bomb costs is measured from here
            small = np.zeros((40, 40), np.uint8)
            assert post(client, encode_png(small), {"0": dlp_entry(1.0, 10.0)}).status_code == 200
            before = peak_rss_kib(proc.pid)
            # 10000 x 10000 8-bit (100 MB of pixels, 800 MB as labels before) and 20000 x 20000 1-bit (50 MB)
            for png in (bomb(10_000, 10_000, 8), bomb(20_000, 20_000, 1)):
                assert len(png) < 200_000
                start = time.perf_counter()
                r = post(client, png, {"0": dlp_entry(1.0, 10.0)})
                took = time.perf_counter() - start
                grown = peak_rss_kib(proc.pid) - before
                assert grown < 64 * 1024, f"the service's peak RSS grew by {grown / 1024:.0f} MiB"
                assert took < 3.0
                err = assert_error(r, 422, "labels")
                assert "more pixels than a label map may have" in err["message"] or "is more than a label map" in err["message"]
            assert client.get("/health").status_code == 200
    finally:
        stop(proc)


def test_a_slow_job_stalls_no_other_request(store, tmp_path):
    # a full DLP frame (19.3 x 12.06 mm at the 1x lens) from a 2560 x 1600 map whose rows are all Paeth-filtered:
    # decoded pixel by pixel in Python on the event loop before (seconds during which nothing else was answered)
    png = bomb(2560, 1600, 8, filter_type=4)
    with gamut_client(store, tmp_path) as client:
        assert client.get("/health").status_code == 200
        answer: dict[str, httpx.Response] = {}

        def job() -> None:
            with httpx.Client(base_url=client.base_url, timeout=300) as other:
                answer["job"] = post(other, png, {"0": dlp_entry(3.0, 50.0)}, size_mm="19.3,12.06")

        worker = threading.Thread(target=job)
        start = time.perf_counter()
        worker.start()
        waits = []
        while worker.is_alive():
            t = time.perf_counter()
            assert client.get("/health").status_code == 200
            waits.append(time.perf_counter() - t)
            time.sleep(0.05)
        took = time.perf_counter() - start
        worker.join()
    assert took > 1.0 and len(waits) >= 5  # the job took a while, and /health was asked all along
    assert max(waits) < 1.0, f"/health waited {max(waits):.2f} s beside a {took:.1f} s job"
    assert answer["job"].status_code == 200, answer["job"].text
    assert answer["job"].json()["label_map"] == {"filename": "labels.png", "mode": "L", "width": 2560, "height": 1600}


@pytest.fixture
def limited(store, tmp_path) -> Iterator[tuple[httpx.Client, JobStore]]:
    """A service whose jobs folder keeps 2 jobs and whose job slot is waited for at most 0.5 s."""
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'catalog.db'}"), store=store, recipes_dir=tmp_path / "recipes",
                     rate=None)
    services = app.state.services
    services.jobs = JobStore(services.recipes, max_jobs=2, wait_s=0.5)
    with serve(app) as client:
        yield client, services.jobs


def test_a_request_that_finds_the_job_slot_taken_gets_503_after_its_wait(limited):
    client, jobs = limited
    answer: dict[str, httpx.Response] = {}

    def slow() -> None:
        with httpx.Client(base_url=client.base_url, timeout=300) as other:
            answer["slow"] = post(other, bomb(2560, 1600, 8), {"0": dlp_entry(3.0, 50.0)}, size_mm="19.3,12.06")

    worker = threading.Thread(target=slow)
    worker.start()
    try:
        deadline = time.monotonic() + 60.0
        while jobs.building == 0 and worker.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert jobs.building == 1  # the slow job holds the slot (for seconds: a full frame's patterns and stack)
        start = time.perf_counter()
        r = post(client, encode_png(np.zeros((4, 4), np.uint8)), {"0": dlp_entry(1.0, 10.0)})
        waited = time.perf_counter() - start
        assert_error(r, 503)
        assert r.headers["retry-after"] == "10"
        assert 0.5 <= waited < 3.0  # its wait, then the answer
    finally:
        worker.join()
    assert answer["slow"].status_code == 200, answer["slow"].text
    assert post(client, encode_png(np.zeros((4, 4), np.uint8)), {"0": dlp_entry(1.0, 10.0)}).status_code == 200


def test_the_jobs_folder_keeps_the_newest_jobs_within_its_bounds(limited):
    client, jobs = limited
    png = encode_png(np.zeros((4, 4), np.uint8))
    ids = []
    for _ in range(3):
        r = post(client, png, {"0": dlp_entry(1.0, 10.0)})
        assert r.status_code == 200, r.text
        ids.append(r.json()["job_id"])
    assert sorted(p.name for p in jobs.folder.iterdir()) == sorted(ids[1:])  # 2 jobs kept: the oldest went
    assert_error(client.get(f"/v1/jobs/{ids[0]}/files/layer.png"), 404)
    assert client.get(f"/v1/jobs/{ids[2]}/files/layer.png").status_code == 200
    jobs.max_bytes = 1  # every job is over: only the newest stays
    r = post(client, png, {"0": dlp_entry(1.0, 10.0)})
    assert [p.name for p in jobs.folder.iterdir()] == [r.json()["job_id"]]
    for name in ("../../catalog.db", "..", "layer.png"):
        assert client.get(f"/v1/jobs/{ids[2]}/files/{name}").status_code == 404
