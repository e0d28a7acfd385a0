"""POST /v1/sweeps over real HTTP: the spec validated first (422 naming its field), stores are names under the
service's store root and nothing else (422 for URLs and paths, whatever exists there), a taken name is refused (409),
at most max_sweeps run at once (429), and one real tiny sweep recorded in the request and run in the background,
followed with GET /v1/sweeps/{id} to completion."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest

from api.settings import Settings
from tests.api.gamut_fixture import assert_error, gamut_client

TINY = {"name": "tiny", "seed": 3, "incidence_deg": [0], "paths": 2000, "bins": 8, "dome": {"facets": 40},
        "dlp": {"size_mm": [0.3, 0.3]}, "families": {"dlp_noise": {"A": [1.0, 2.0], "B": [32]}}}


def _settings(tmp_path: Path, **changes: object) -> Settings:
    return Settings(db_url=f"sqlite:///{tmp_path / 'catalog.db'}", store=str(tmp_path / "gamut.zarr"),
                    store_root=tmp_path / "root", **changes)


def _tree(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def test_a_bad_spec_names_its_field(tmp_path):
    with gamut_client(None, tmp_path, settings=_settings(tmp_path)) as client:
        bad = {**TINY, "families": {"dlp_noise": {"A": [1.0]}}}
        assert_error(client.post("/v1/sweeps", json={"spec": bad}), 422, "spec.families.dlp_noise.B")
        # ground noise is the profile's: a spec that still sweeps it is told so
        old = {**TINY, "families": {"dlp_noise": {"A": [1.0], "B": [32], "ground": [True, False]}}}
        err = assert_error(client.post("/v1/sweeps", json={"spec": old}), 422, "spec.families.dlp_noise.ground")
        assert "profile" in err["message"]
        assert_error(client.post("/v1/sweeps", json={"spec": {**TINY, "paths": -5}}), 422, "spec.paths")
        assert_error(client.post("/v1/sweeps", json={"preset": "nope"}), 422, "preset")
        assert_error(client.post("/v1/sweeps", json={}), 422, "preset")


@pytest.fixture
def listener():
    """A TCP port on loopback that counts the connections made to it (an SSRF target)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.2)
    hits: list[int] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            hits.append(1)
            conn.close()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1], hits
    finally:
        stop.set()
        thread.join(timeout=5)
        server.close()


def test_a_store_is_a_name_under_the_store_root_and_nothing_else(tmp_path, listener):
    port, hits = listener
    ssh = Path.home() / ".ssh"
    ssh_before = _tree(ssh) if ssh.is_dir() else None
    refused = [
        f"http://127.0.0.1:{port}/gamut.zarr",  # the service must not become a client of this port
        f"s3://bucket-{port}/gamut.zarr",
        str(tmp_path / "outside.zarr"),  # an absolute path that does not exist
        "/etc/passwd",  # one that does: the same answer, so no answer tells what exists
        "/etc",
        "../x",
        "..",
        "a/../../x",
        "~/.ssh/gamut.zarr",
        str(ssh / "gamut.zarr"),
        ".hidden",
        "a/b",
        "",
        "x" * 65,
    ]
    before = _tree(tmp_path)
    with gamut_client(None, tmp_path, settings=_settings(tmp_path)) as client:
        messages = set()
        for store in refused:
            err = assert_error(client.post("/v1/sweeps", json={"spec": TINY, "store": store}), 422, "store")
            messages.add(err["message"])
    assert len(messages) == 1  # one message, whatever the name names
    assert hits == []  # no connection to the port named in a URL
    created = _tree(tmp_path) - before
    assert all(p.startswith(("recipes", "catalog.db")) for p in created), created  # the app's own files only
    assert not (tmp_path / "root").exists() and not (tmp_path / "outside.zarr").exists() and not (tmp_path.parent / "x").exists()
    assert (_tree(ssh) if ssh.is_dir() else None) == ssh_before


def test_a_spec_over_http_names_shipped_profiles_only(tmp_path):
    """A profile is a file the service would read: over HTTP only shipped names, the same answer for any path."""
    with gamut_client(None, tmp_path, settings=_settings(tmp_path)) as client:
        messages = set()
        for profile in ("/etc/passwd", str(tmp_path / "missing.json"), "../gamut/profiles/data/dlp.json"):
            r = client.post("/v1/sweeps", json={"spec": {**TINY, "profiles": {"dlp": profile}}})
            messages.add(assert_error(r, 422, "spec.profiles.dlp")["message"])
        assert len(messages) == 1 and "dlp, polyjet-black, polyjet-clear" in messages.pop()
        r = client.post("/v1/sweeps", json={"spec": {**TINY, "profiles": ["dlp", "/etc/hostname"]}})
        assert_error(r, 422, "spec.profiles[1]")


def test_a_taken_name_is_refused_without_saying_where_the_root_is(tmp_path):
    root = tmp_path / "root"
    (root / "taken.zarr").mkdir(parents=True)
    (root / "taken.zarr" / "zarr.json").write_text("{}")
    (root / "file.zarr").write_text("not a store")
    (root / "link.zarr").symlink_to(tmp_path / "elsewhere.zarr")  # a link planted in the root leads nowhere
    with gamut_client(None, tmp_path, settings=_settings(tmp_path)) as client:
        for name in ("taken.zarr", "file.zarr", "link.zarr"):
            err = assert_error(client.post("/v1/sweeps", json={"spec": TINY, "store": name}), 409, "store")
            assert name in err["message"] and str(root) not in err["message"]
        err = assert_error(client.post("/v1/sweeps", json={"spec": TINY, "workers": 2}), 422, "workers")
        assert "sweep_workers" in err["message"]
    assert not (tmp_path / "elsewhere.zarr").exists()
    assert (root / "file.zarr").read_text() == "not a store"


def test_a_tiny_sweep_is_recorded_at_once_and_runs_in_the_background_one_at_a_time(tmp_path, monkeypatch):
    monkeypatch.setenv("GAMUT_RENDER_THREADS", "1")
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    settings = _settings(tmp_path, max_sweeps=1, sweep_workers=1)
    with gamut_client(None, tmp_path, settings=settings) as client:
        r = client.post("/v1/sweeps", json={"spec": TINY}, timeout=90)
        assert r.status_code == 202, r.text
        body = r.json()
        assert body["status_url"] == f"/v1/sweeps/{body['sweep_id']}" and body["store"] == "tiny.zarr"
        first = client.get(body["status_url"]).json()
        # recorded when the answer came, executing in the background (the embedded cluster takes seconds to start)
        assert first["status"] in ("pending", "running") and first["store_url"] == str(tmp_path / "root" / "tiny.zarr")
        # one sweep at a time: a second is refused while the first runs
        busy = client.post("/v1/sweeps", json={"spec": {**TINY, "seed": 4}, "store": "second.zarr"})
        err = assert_error(busy, 429, None)
        assert err["code"] == "too_many_sweeps" and "max_sweeps" in err["message"] and busy.headers["retry-after"]
        assert not (tmp_path / "root" / "second.zarr").exists()
        deadline = time.monotonic() + 120
        while True:
            progress = client.get(body["status_url"]).json()
            if progress["status"] in ("completed", "failed", "interrupted") or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert progress["status"] == "completed", progress
        assert progress["tables"] == 2 and progress["tables_done"] == progress["tables"]
        # the slot is free again once the sweep ended: the next request gets as far as the store (now taken)
        deadline = time.monotonic() + 10
        while (again := client.post("/v1/sweeps", json={"spec": TINY})).status_code == 429 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert_error(again, 409, "store")
