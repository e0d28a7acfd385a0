"""POST /v1/sweeps over real HTTP: the spec validated first (422 naming its field), an existing store refused (409),
and one real tiny sweep run in the background and followed with GET /v1/sweeps/{id} to completion."""

from __future__ import annotations

import time

from api.settings import Settings
from tests.api.gamut_fixture import assert_error, gamut_client

TINY = {"name": "tiny", "seed": 3, "incidence_deg": [0], "paths": 2000, "bins": 8, "dome": {"facets": 40},
        "dlp": {"size_mm": [0.3, 0.3]}, "families": {"dlp_noise": {"A": [1.0, 2.0], "B": [32]}}}


def test_a_bad_spec_names_its_field(tmp_path):
    with gamut_client(None, tmp_path) as client:
        bad = {**TINY, "families": {"dlp_noise": {"A": [1.0]}}}
        assert_error(client.post("/v1/sweeps", json={"spec": bad}), 422, "spec.families.dlp_noise.B")
        # ground noise is the profile's: a spec that still sweeps it is told so
        old = {**TINY, "families": {"dlp_noise": {"A": [1.0], "B": [32], "ground": [True, False]}}}
        err = assert_error(client.post("/v1/sweeps", json={"spec": old}), 422, "spec.families.dlp_noise.ground")
        assert "profile" in err["message"]
        assert_error(client.post("/v1/sweeps", json={"spec": {**TINY, "paths": -5}}), 422, "spec.paths")
        assert_error(client.post("/v1/sweeps", json={"preset": "nope"}), 422, "preset")
        assert_error(client.post("/v1/sweeps", json={}), 422, "preset")


def test_an_existing_store_is_refused(tmp_path):
    (tmp_path / "taken.zarr").mkdir()
    (tmp_path / "taken.zarr" / "zarr.json").write_text("{}")
    with gamut_client(None, tmp_path) as client:
        err = assert_error(client.post("/v1/sweeps", json={"spec": TINY, "store": str(tmp_path / "taken.zarr")}), 409, "store")
        assert "taken.zarr" in err["message"]


def test_a_tiny_sweep_runs_in_the_background_to_completion(tmp_path, monkeypatch):
    monkeypatch.setenv("GAMUT_RENDER_THREADS", "1")
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    settings = Settings(db_url=f"sqlite:///{tmp_path / 'catalog.db'}", store=str(tmp_path / "gamut.zarr"))
    with gamut_client(None, tmp_path, settings=settings) as client:
        r = client.post("/v1/sweeps", json={"spec": TINY, "workers": 1}, timeout=90)
        assert r.status_code == 202, r.text
        body = r.json()
        assert body["status_url"] == f"/v1/sweeps/{body['sweep_id']}"
        assert body["store"] == str(tmp_path / "tiny.zarr")  # next to settings.store
        deadline = time.monotonic() + 120
        while True:
            progress = client.get(body["status_url"]).json()
            if progress["status"] in ("completed", "failed", "interrupted") or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert progress["status"] == "completed", progress
        assert progress["tables"] == 2 and progress["tables_done"] == progress["tables"]
        assert progress["store_url"] == body["store"]
        assert_error(client.post("/v1/sweeps", json={"spec": TINY}), 409, "store")  # the store now exists
