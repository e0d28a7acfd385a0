"""The catalog under concurrent writers: no "database is locked", no lost update, one migration at a time.

Real SQLite files (and PostgreSQL when GAMUT_TEST_POSTGRES_URL is set), real threads and processes: a driver
marking shards done beside a service that reads and writes the same catalog must finish every call.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.api.sample import PROFILES
from tests.pg import POSTGRES_URL, SKIP_REASON, postgres_schema
from workers.catalog import Catalog, IssuedRecipe, ShardPlan
from workers.catalog.engine import create_catalog_engine
from workers.catalog.migrate import current_revision

ROOT = Path(__file__).resolve().parents[2]
SHARDS = 150


def _sweep(catalog: Catalog, name: str) -> int:
    return catalog.create_sweep(name=name, spec={"name": name}, spec_hash="b" * 64, seed=1, store_url=f"file:///stores/{name}.zarr",
                                profiles=PROFILES, shards=[ShardPlan("dlp_noise", i, 1) for i in range(SHARDS)])


def test_shard_done_beside_concurrent_readers_and_writers_loses_no_update(tmp_path: Path) -> None:
    """A driver's shard_done calls (read the row, then write it) beside readers and two other writers.

    Before writes began with BEGIN IMMEDIATE, a deferred transaction that had read was refused at once
    ("database is locked", SQLITE_BUSY without waiting for the busy timeout) when another connection wrote first.
    """
    from datetime import UTC, datetime

    url = f"sqlite:///{tmp_path / 'catalog.db'}"
    setup = Catalog(url)
    driven, other = _sweep(setup, "driven"), _sweep(setup, "other")
    setup.dispose()
    stop = threading.Event()
    errors: list[str] = []
    calls = {"done": 0, "reads": 0, "writes": 0}

    def driver() -> None:
        catalog = Catalog(url, migrate=False)
        try:
            for i in range(SHARDS):
                try:
                    catalog.shard_done(driven, "dlp_noise", i, seconds=0.01, worker="w")
                    calls["done"] += 1
                except Exception as exc:  # counted: the test asserts there are none
                    errors.append(f"shard_done {i}: {exc}")
        finally:
            catalog.dispose()
            stop.set()

    def reader() -> None:
        catalog = Catalog(url, migrate=False)
        try:
            while not stop.is_set():
                try:
                    catalog.get_sweep(driven)
                    catalog.list_sweeps()
                    calls["reads"] += 1
                except Exception as exc:
                    errors.append(f"read: {exc}")
        finally:
            catalog.dispose()

    def writer(k: int) -> None:
        catalog = Catalog(url, migrate=False)
        n = 0
        try:
            while not stop.is_set():
                try:
                    catalog.shards_dispatched(other, [("dlp_noise", (n * 7 + k) % SHARDS)])
                    catalog.add_recipes([IssuedRecipe(f"r_{k}_{n}", {"printer": "dlp", "family": "dlp_noise",
                                                                     "params": {}, "options": {}},
                                                      datetime.now(UTC))])
                    calls["writes"] += 1
                except Exception as exc:
                    errors.append(f"write: {exc}")
                n += 1
        finally:
            catalog.dispose()

    threads = [threading.Thread(target=driver), threading.Thread(target=reader), threading.Thread(target=reader),
               threading.Thread(target=writer, args=(0,)), threading.Thread(target=writer, args=(1,))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=240)
    assert not any(t.is_alive() for t in threads)
    assert errors == [], f"{len(errors)} failed calls, e.g. {errors[:3]}"
    check = Catalog(url, migrate=False)
    try:
        assert check.get_sweep(driven).counts["done"] == SHARDS == calls["done"]
    finally:
        check.dispose()
    assert calls["reads"] > 0 and calls["writes"] > 0  # they did run beside the driver


def _migrate_twice_at_once(url: str) -> list[subprocess.CompletedProcess[str]]:
    """Start two ``python -m workers.catalog URL`` on an empty database at once; return both finished processes."""
    procs = [subprocess.Popen([sys.executable, "-m", "workers.catalog", url], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=120)
        out.append(subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr))
    return out


def _assert_both_migrated(url: str, runs: list[subprocess.CompletedProcess[str]]) -> None:
    assert [r.returncode for r in runs] == [0, 0], [r.stderr[-500:] for r in runs]
    engine = create_catalog_engine(url)
    try:
        from workers.catalog.migrate import schema_differences

        assert current_revision(engine) == HEAD and schema_differences(engine) == []
    finally:
        engine.dispose()


HEAD = "0003"


@pytest.mark.parametrize("attempt", range(3))
def test_two_first_migrations_of_a_sqlite_catalog_at_once_both_succeed(tmp_path: Path, attempt: int) -> None:
    url = f"sqlite:///{tmp_path / 'catalog.db'}"
    _assert_both_migrated(url, _migrate_twice_at_once(url))


@pytest.mark.parametrize("attempt", range(3))
def test_two_first_migrations_of_a_postgresql_catalog_at_once_both_succeed(attempt: int) -> None:
    if not POSTGRES_URL:
        pytest.skip(SKIP_REASON)
    with postgres_schema(POSTGRES_URL) as url:
        _assert_both_migrated(url, _migrate_twice_at_once(url))


@pytest.mark.slow  # an embedded cluster's start and four units: about 20 s on a shared 2-core machine
def test_a_sweep_beside_a_loaded_catalog_runs_to_completion(tmp_path: Path) -> None:
    """A real sweep (embedded cluster, four units) while four threads read and write its catalog as a service does."""
    from datetime import UTC, datetime

    from workers.driver import run_sweep
    from workers.spec import parse_spec

    url = f"sqlite:///{tmp_path / 'catalog.db'}"
    Catalog(url).dispose()
    spec = parse_spec({"name": "beside", "seed": 3, "incidence_deg": [0], "paths": 2000, "bins": 8,
                       "dlp": {"size_mm": [0.3, 0.3]},
                       "families": {"dlp_noise": {"A": [1.0, 1.5, 2.0, 2.5], "B": [32]}}})
    stop = threading.Event()
    errors: list[str] = []
    work = {"calls": 0}

    def service(k: int) -> None:
        catalog = Catalog(url, migrate=False)
        n = 0
        try:
            while not stop.is_set():
                try:
                    catalog.list_sweeps()
                    if k % 2:
                        catalog.add_recipes([IssuedRecipe(f"r_{k}_{n}", {"printer": "dlp", "family": "dlp_noise",
                                                                         "params": {}, "options": {}},
                                                          datetime.now(UTC))])
                    work["calls"] += 1
                except Exception as exc:  # counted: the test asserts there are none
                    errors.append(str(exc))
                n += 1
        finally:
            catalog.dispose()

    threads = [threading.Thread(target=service, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("GAMUT_RENDER_THREADS", "1")
            outcome = run_sweep(spec, store=str(tmp_path / "g.zarr"), db_url=url, workers=1)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=60)
    assert errors == [], errors[:3]
    assert (outcome.status, outcome.computed) == ("completed", 4) and work["calls"] > 0
    check = Catalog(url, migrate=False)
    try:
        assert check.get_sweep(outcome.sweep_id).counts["done"] == 4
    finally:
        check.dispose()
