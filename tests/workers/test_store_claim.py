"""Two sweeps started into one new store at once: exactly one records and writes it, the other is refused.

Real threads racing through the real driver on a real Dask cluster and a real SQLite catalog, with two specs
that differ only in their seed (the case that used to leave one spec's arrays under the other's attributes).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr

from workers.driver import record_sweep, run_sweep
from workers.spec import parse_spec
from workers.store import CLAIM, StoreError, check_new_store, store_attrs

pytestmark = pytest.mark.timeout(300)

TINY: dict[str, Any] = {"name": "tiny", "seed": 3, "incidence_deg": [0], "paths": 2000, "bins": 8,
                        "dome": {"facets": 40}, "dlp": {"size_mm": [0.3, 0.3]},
                        "families": {"dlp_noise": {"A": [1.0], "B": [32]}}}
ATTEMPTS = 6


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """The address of one embedded cluster shared by the test's sweeps (one worker, one Dr.Jit thread)."""
    from distributed import LocalCluster

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAMUT_RENDER_THREADS", "1")
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False}) as cluster:
            yield cluster.scheduler_address


def _race(store: str, db: str, scheduler: str) -> list[Any]:
    """Run two sweeps of TINY (seeds 3 and 4) into ``store`` at the same instant; return their outcome or error."""
    specs = [parse_spec({**TINY, "seed": seed}) for seed in (3, 4)]
    barrier = threading.Barrier(2)
    results: list[Any] = [None, None]

    def run(k: int) -> None:
        barrier.wait()
        try:
            results[k] = run_sweep(specs[k], store=store, db_url=db, scheduler=scheduler)
        except Exception as exc:  # the loser's refusal, examined below
            results[k] = exc

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=240)
    return [(specs[k], results[k]) for k in range(2)]


def test_two_sweeps_into_one_new_store_one_wins_the_other_is_refused(tmp_path: Path, scheduler: str) -> None:
    from workers.catalog import Catalog

    db = f"sqlite:///{tmp_path / 'catalog.db'}"
    for attempt in range(ATTEMPTS):
        store = str(tmp_path / f"g{attempt}.zarr")
        results = _race(store, db, scheduler)
        won = [(spec, r) for spec, r in results if not isinstance(r, BaseException)]
        lost = [(spec, r) for spec, r in results if isinstance(r, BaseException)]
        assert len(won) == 1 and len(lost) == 1, f"attempt {attempt}: {results}"
        spec, outcome = won[0]
        assert outcome.status == "completed"
        error = lost[0][1]
        assert isinstance(error, StoreError) and "was claimed by" in str(error), repr(error)
        attrs = store_attrs(store)
        assert attrs is not None and (attrs["sweep_id"], attrs["spec_hash"]) == (outcome.sweep_id, spec.spec_hash)
        assert attrs["spec"]["seed"] == spec.seed
        catalog = Catalog(db, migrate=False)
        try:
            rows = [r for r in catalog.list_sweeps() if r.store_url == store]
        finally:
            catalog.dispose()
        # the loser left no sweep row, not even a pending one
        assert [(r.id, r.spec_hash, r.status) for r in rows] == [(outcome.sweep_id, spec.spec_hash, "completed")]
        tables = np.asarray(zarr.open_group(store, mode="r")["dlp_noise"][...])
        assert np.all(np.isfinite(tables))
        assert not list(tmp_path.glob(".*.claim-*"))  # neither claim left its staged copy beside the store


def test_a_claim_without_a_sweep_is_named_and_a_refused_recording_leaves_no_row(tmp_path: Path) -> None:
    from workers.catalog import Catalog, CatalogError

    store = tmp_path / "g.zarr"
    spec = parse_spec(TINY)
    # a catalog that cannot be opened (its folder is a file): refused after the store was claimed
    (tmp_path / "file").write_text("")
    with pytest.raises(CatalogError):
        record_sweep(spec, store=str(store), db_url=f"sqlite:///{tmp_path / 'file' / 'c.db'}")
    assert not (store / "zarr.json").exists()  # the claim was released: nothing else had been written
    catalog = Catalog(f"sqlite:///{tmp_path / 'c.db'}")
    try:
        assert catalog.list_sweeps() == []
    finally:
        catalog.dispose()
    # a claim whose driver died before recording: the store is refused, naming the claimant
    store.mkdir(exist_ok=True)
    claim = {CLAIM: {"name": "gone", "driver": "elsewhere:1", "claimed_at": "2026-01-01T00:00:00+00:00"}}
    zarr.open_group(str(store), mode="w", zarr_format=3, attributes=claim)
    with pytest.raises(StoreError, match="'gone' of elsewhere:1 at 2026-01-01T00:00:00\\+00:00, which recorded no sweep"):
        check_new_store(str(store))
    with pytest.raises(StoreError, match="was claimed by"):
        record_sweep(spec, store=str(store), db_url=f"sqlite:///{tmp_path / 'c.db'}")
    assert os.listdir(store) == ["zarr.json"]


def test_a_claim_being_written_is_named_as_a_claim(tmp_path: Path) -> None:
    """The instant between a winner's exclusive create of zarr.json and its content: the loser is told the store is
    claimed (what the race test met once as the generic "exists and is not empty"), not that it holds data."""
    from workers.store import StoreClaimedError

    for content in (b"", b'{"zarr_format": 3, "node_ty'):  # created, half written
        store = tmp_path / f"g{len(content)}.zarr"
        store.mkdir()
        (store / "zarr.json").write_bytes(content)
        with pytest.raises(StoreClaimedError, match="was claimed by a sweep whose claim is being written"):
            check_new_store(str(store))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "data.bin").write_bytes(b"x")
    with pytest.raises(StoreError, match="exists and is not empty") as err:  # anything else is not a claim
        check_new_store(str(tmp_path / "other"))
    assert not isinstance(err.value, StoreClaimedError)


def test_an_s3_store_is_claimed_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """On S3 the claim is a conditional PUT (If-None-Match: *): the second claim of one URL is refused."""
    pytest.importorskip("s3fs")
    import socket

    import boto3
    from moto.server import ThreadedMotoServer

    from workers.store import StoreClaimedError, claim_store

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port)
    server.start()
    try:
        endpoint = f"http://127.0.0.1:{port}"
        for k, v in {"AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test", "AWS_DEFAULT_REGION": "us-east-1",
                     "GAMUT_S3_ENDPOINT_URL": endpoint}.items():
            monkeypatch.setenv(k, v)
        boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1").create_bucket(Bucket="gamut")
        claim_store("s3://gamut/g.zarr", parse_spec(TINY))
        with pytest.raises(StoreClaimedError, match="was claimed by another sweep first"):
            claim_store("s3://gamut/g.zarr", parse_spec({**TINY, "seed": 4}))
        assert store_attrs("s3://gamut/g.zarr")[CLAIM]["spec_hash"] == parse_spec(TINY).spec_hash
    finally:
        server.stop()
