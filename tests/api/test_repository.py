"""The catalog repository: round trips, shard transitions, atomicity and the database's own refusals."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from sqlalchemy import select, text
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

import workers.catalog.repository as repository
from tests.api.sample import PROFILES, SEED, SHARDS, new_sweep, row_counts
from workers.catalog import Catalog, CatalogError, NotFoundError, ProfileInfo, ShardPlan, SweepRecord
from workers.catalog.models import Printer, Profile, Sweep

ROOT = Path(__file__).resolve().parents[2]
NO_ROWS = {"printers": 0, "profiles": 0, "sweeps": 0, "sweep_profiles": 0, "shards": 0, "recipes": 0}


def _recent(t: datetime | None) -> bool:
    return t is not None and t.tzinfo is not None and t.utcoffset() == timedelta(0) and \
        abs(datetime.now(UTC) - t) < timedelta(minutes=1)


# -- round trip ------------------------------------------------------------------------------------


def test_create_sweep_round_trip(catalog):
    sweep_id = new_sweep(catalog, "first")
    s = catalog.get_sweep(sweep_id)
    assert isinstance(s, SweepRecord)
    assert (s.id, s.name, s.status) == (sweep_id, "first", "pending")
    assert s.spec == {"families": ["polyjet_isotropic", "dlp_noise"], "m": [1, 10, 100]}
    assert s.spec_hash == "a" * 64
    assert s.seed == SEED
    assert s.store_url == "file:///tmp/gamut.zarr"
    assert s.driver is None and s.started_at is None and s.finished_at is None and s.error is None
    assert _recent(s.created_at)
    assert s.profiles == ["resin-default", "vero-tango"]
    assert s.counts == {"pending": 4, "running": 0, "done": 0, "failed": 0}
    assert s.total_shards == 4
    assert (s.tables, s.tables_done, s.seconds, s.fraction_done) == (16, 0, 0.0, 0.0)


def test_shards_are_pending_and_ordered_by_family_then_index(catalog):
    sweep_id = new_sweep(catalog)
    shards = catalog.shards(sweep_id)
    assert [(r.family, r.index, r.tables) for r in shards] == [
        ("dlp_noise", 0, 6), ("polyjet_isotropic", 0, 4), ("polyjet_isotropic", 1, 4), ("polyjet_isotropic", 2, 2)]
    for r in shards:
        assert (r.sweep_id, r.status, r.attempts, r.error, r.worker) == (sweep_id, "pending", 0, None, None)
        assert (r.started_at, r.finished_at, r.seconds) == (None, None, None)


def test_profiles_and_printers_are_upserted_by_name(catalog, raw):
    new_sweep(catalog, "one")
    changed = ProfileInfo(name="vero-tango", printer="polyjet", measured=False, data={"dome_radius_mm": 1.5})
    second = new_sweep(catalog, "two", profiles=[changed])
    counts = row_counts(raw)
    assert (counts["printers"], counts["profiles"], counts["sweeps"], counts["sweep_profiles"]) == (2, 2, 2, 3)
    with Session(raw) as session:
        profile = session.scalars(select(Profile).where(Profile.name == "vero-tango")).one()
        assert (profile.data, profile.measured, profile.printer.name) == ({"dome_radius_mm": 1.5}, False, "polyjet")
        assert sorted(session.scalars(select(Printer.name))) == ["dlp", "polyjet"]
    assert catalog.get_sweep(second).profiles == ["vero-tango"]


def test_profiles_with_a_content_hash_get_a_row_per_content_and_each_sweep_keeps_its_own(catalog, raw):
    from gamut.profiles import load_profile

    black = load_profile("polyjet-black")
    edited = black.to_dict()
    edited["layer_um"] = 14.0

    def info(data, content_hash, measured=False):
        return ProfileInfo(name="lab", printer="polyjet", measured=measured, data=data, content_hash=content_hash,
                           source="/lab/lab.json", provenance={"materials.dome": {"measured": measured, "source": "x.csv"}})

    first = new_sweep(catalog, "first", profiles=[info(black.to_dict(), black.content_hash)])
    second = new_sweep(catalog, "second", profiles=[info(edited, "e" * 64, measured=True)])
    again = new_sweep(catalog, "again", profiles=[info(black.to_dict(), black.content_hash)])
    assert row_counts(raw)["profiles"] == 2  # two contents of one name; "again" reuses the first row
    (a,), (b,), (c,) = (catalog.sweep_profiles(s) for s in (first, second, again))
    assert (a.content_hash, a.data["layer_um"], a.measured) == (black.content_hash, 16.0, False)
    assert (b.content_hash, b.data["layer_um"], b.measured) == ("e" * 64, 14.0, True)
    assert c == a and a.source == "/lab/lab.json" and a.printer == "polyjet"
    assert a.materials_measured() == {"base": False, "dome": False} and b.materials_measured() == {"base": True, "dome": True}
    assert [catalog.get_sweep(s).profiles for s in (first, second)] == [["lab"], ["lab"]]
    with pytest.raises(CatalogError, match="content_hash"):
        new_sweep(catalog, "bad", profiles=[info({}, "not-a-hash")])
    with pytest.raises(NotFoundError):
        catalog.sweep_profiles(10_000)


def test_list_sweeps_newest_first(catalog):
    ids = [new_sweep(catalog, f"s{i}") for i in range(3)]
    listed = catalog.list_sweeps()
    assert [s.id for s in listed] == ids[::-1]
    assert [s.name for s in listed] == ["s2", "s1", "s0"]
    assert all(s.counts["pending"] == 4 and s.profiles == ["resin-default", "vero-tango"] for s in listed)


def test_list_sweeps_of_an_empty_catalog(catalog):
    assert catalog.list_sweeps() == []


# -- transitions -----------------------------------------------------------------------------------


def test_shards_dispatched_increments_attempts(catalog):
    sweep_id = new_sweep(catalog)
    catalog.shards_dispatched(sweep_id, [("polyjet_isotropic", 0), ("dlp_noise", 0)])
    catalog.shards_dispatched(sweep_id, [("polyjet_isotropic", 0)])
    by_key = {(r.family, r.index): r for r in catalog.shards(sweep_id)}
    assert by_key["polyjet_isotropic", 0].attempts == 2
    assert by_key["dlp_noise", 0].attempts == 1
    assert by_key["polyjet_isotropic", 1].attempts == 0
    assert by_key["polyjet_isotropic", 1].status == "pending"
    assert _recent(by_key["polyjet_isotropic", 0].started_at)
    assert catalog.get_sweep(sweep_id).counts == {"pending": 2, "running": 2, "done": 0, "failed": 0}
    running = [(r.family, r.index) for r in catalog.shards(sweep_id, status="running")]
    assert running == [("dlp_noise", 0), ("polyjet_isotropic", 0)]


def test_shards_dispatched_with_an_unknown_key_changes_nothing(catalog):
    sweep_id = new_sweep(catalog)
    with pytest.raises(NotFoundError, match=r"polyjet_isotropic\[7\]"):
        catalog.shards_dispatched(sweep_id, [("polyjet_isotropic", 0), ("polyjet_isotropic", 7)])
    assert [r.attempts for r in catalog.shards(sweep_id)] == [0, 0, 0, 0]
    assert catalog.get_sweep(sweep_id).counts["running"] == 0


def test_done_and_failed_transitions(catalog):
    sweep_id = new_sweep(catalog)
    keys = [("polyjet_isotropic", 0), ("polyjet_isotropic", 1), ("dlp_noise", 0)]
    catalog.shards_dispatched(sweep_id, keys)
    catalog.shard_done(sweep_id, "polyjet_isotropic", 0, seconds=1.5, worker="tcp://10.0.0.2:4001")
    catalog.shard_done(sweep_id, "dlp_noise", 0, seconds=2.25, worker=None)
    catalog.shard_failed(sweep_id, "polyjet_isotropic", 1, error="SolverError: dome did not converge", worker="w2")

    s = catalog.get_sweep(sweep_id)
    assert s.counts == {"pending": 1, "running": 0, "done": 2, "failed": 1}
    assert (s.tables, s.tables_done) == (16, 4 + 6)
    assert s.seconds == pytest.approx(3.75)
    assert s.fraction_done == pytest.approx(10 / 16)

    done = catalog.shards(sweep_id, status="done")
    assert [(r.family, r.index, r.seconds, r.worker) for r in done] == [
        ("dlp_noise", 0, 2.25, None), ("polyjet_isotropic", 0, 1.5, "tcp://10.0.0.2:4001")]
    assert all(_recent(r.finished_at) and r.finished_at >= r.started_at for r in done)
    (failed,) = catalog.shards(sweep_id, status="failed")
    assert (failed.index, failed.error, failed.worker, failed.seconds, failed.attempts) == (
        1, "SolverError: dome did not converge", "w2", None, 1)

    # a failed shard dispatched again: second attempt, error and end cleared
    catalog.shards_dispatched(sweep_id, [("polyjet_isotropic", 1)])
    (again,) = [r for r in catalog.shards(sweep_id) if (r.family, r.index) == ("polyjet_isotropic", 1)]
    assert (again.status, again.attempts, again.error, again.finished_at) == ("running", 2, None, None)


def test_reopened_shards_are_pending_with_the_reason_and_their_sweep_failed(catalog):
    sweep_id = new_sweep(catalog)
    keys = [("polyjet_isotropic", 0), ("dlp_noise", 0)]
    catalog.shards_dispatched(sweep_id, keys)
    for family, index in keys:
        catalog.shard_done(sweep_id, family, index, seconds=1.0, worker="w")
    catalog.finish_sweep(sweep_id, "completed")
    with pytest.raises(NotFoundError, match=r"dlp_noise\[7\]"):
        catalog.reopen_shards(sweep_id, [("dlp_noise", 0), ("dlp_noise", 7)], "damaged")
    assert catalog.get_sweep(sweep_id).counts["done"] == 2  # nothing changed
    catalog.reopen_shards(sweep_id, [("dlp_noise", 0)], "damaged: checksum")
    s = catalog.get_sweep(sweep_id)
    assert (s.status, s.error, s.counts["done"], s.counts["pending"]) == ("failed", "1 units to compute again: damaged: "
                                                                          "checksum", 1, 3)
    (row,) = [r for r in catalog.shards(sweep_id) if (r.family, r.index) == ("dlp_noise", 0)]
    assert (row.status, row.error, row.seconds, row.worker, row.finished_at, row.attempts) == (
        "pending", "damaged: checksum", None, None, None, 1)


def test_delete_sweep_removes_its_rows_and_keeps_profiles(catalog, raw):
    keep, gone = new_sweep(catalog, "keep"), new_sweep(catalog, "gone")
    before = row_counts(raw)
    catalog.delete_sweep(gone)
    after = row_counts(raw)
    assert after == before | {"sweeps": before["sweeps"] - 1, "shards": before["shards"] - len(SHARDS),
                              "sweep_profiles": before["sweep_profiles"] - len(PROFILES)}
    assert [r.id for r in catalog.list_sweeps()] == [keep]
    with pytest.raises(NotFoundError):
        catalog.delete_sweep(gone)


def test_sweep_start_finish_and_restart(catalog):
    sweep_id = new_sweep(catalog)
    catalog.start_sweep(sweep_id, "host-a:101")
    first = catalog.get_sweep(sweep_id)
    assert (first.status, first.driver) == ("running", "host-a:101")
    assert _recent(first.started_at)
    catalog.finish_sweep(sweep_id, "interrupted", error="driver stopped by SIGTERM")
    stopped = catalog.get_sweep(sweep_id)
    assert (stopped.status, stopped.error) == ("interrupted", "driver stopped by SIGTERM")
    assert stopped.finished_at is not None and stopped.finished_at >= first.started_at

    catalog.start_sweep(sweep_id, "host-b:202")
    resumed = catalog.get_sweep(sweep_id)
    assert (resumed.status, resumed.driver, resumed.error, resumed.finished_at) == ("running", "host-b:202", None, None)
    assert resumed.started_at == first.started_at
    catalog.finish_sweep(sweep_id, "completed")
    assert catalog.get_sweep(sweep_id).status == "completed"


@pytest.mark.parametrize("status", ["done", "running", "pending", "Completed", ""])
def test_finish_sweep_refuses_a_non_final_status(catalog, status):
    sweep_id = new_sweep(catalog)
    with pytest.raises(CatalogError, match=repr(status)):
        catalog.finish_sweep(sweep_id, status)
    assert catalog.get_sweep(sweep_id).status == "pending"


def test_shards_refuses_an_unknown_status(catalog):
    sweep_id = new_sweep(catalog)
    with pytest.raises(CatalogError, match="'complete'"):
        catalog.shards(sweep_id, status="complete")


def test_shard_done_refuses_negative_seconds(catalog):
    sweep_id = new_sweep(catalog)
    with pytest.raises(CatalogError, match="seconds"):
        catalog.shard_done(sweep_id, "dlp_noise", 0, seconds=-1.0, worker=None)
    assert catalog.get_sweep(sweep_id).counts["done"] == 0


def test_create_sweep_refuses_an_unknown_printer(catalog, raw):
    with pytest.raises(CatalogError, match="'sla'"):
        new_sweep(catalog, profiles=[ProfileInfo(name="x", printer="sla", measured=False, data={})])
    assert row_counts(raw) == NO_ROWS


@pytest.mark.parametrize(("field", "value", "message"), [
    ("seed", 2**64, "64-bit"), ("spec_hash", "f" * 65, "spec_hash"), ("name", "", "sweep name")])
def test_create_sweep_refuses_what_a_backend_would_refuse(catalog, raw, field, value, message):
    args = {"name": "s", "spec": {}, "spec_hash": "0" * 64, "seed": 1, "store_url": "x.zarr", "profiles": PROFILES,
            "shards": SHARDS, field: value}
    with pytest.raises(CatalogError, match=message):
        catalog.create_sweep(**args)
    assert row_counts(raw) == NO_ROWS


# -- not found, unreachable, malformed -------------------------------------------------------------


def test_unknown_sweep_raises_not_found(catalog):
    new_sweep(catalog)
    with pytest.raises(NotFoundError) as info:
        catalog.get_sweep(999)
    assert isinstance(info.value, KeyError) and isinstance(info.value, CatalogError)
    assert str(info.value) == f"no sweep 999 in {catalog.url}"
    for call in (lambda: catalog.shards(999), lambda: catalog.start_sweep(999, "h:1"),
                 lambda: catalog.finish_sweep(999, "failed"), lambda: catalog.shards_dispatched(999, [("dlp_noise", 0)]),
                 lambda: catalog.shard_done(999, "dlp_noise", 0, seconds=1.0, worker=None)):
        with pytest.raises(NotFoundError, match="no sweep 999"):
            call()


def test_unknown_shard_raises_not_found(catalog):
    sweep_id = new_sweep(catalog)
    with pytest.raises(NotFoundError, match=r"no shard dlp_noise\[5\] in sweep"):
        catalog.shard_failed(sweep_id, "dlp_noise", 5, error="x")


def test_unreachable_postgres_names_the_url_with_the_password_masked():
    t0 = time.monotonic()
    with pytest.raises(CatalogError) as info:
        Catalog("postgresql+psycopg://gamut:s3cret-pw@127.0.0.1:1/gamut")
    message = str(info.value)
    assert "s3cret-pw" not in message
    assert "postgresql+psycopg://gamut:***@127.0.0.1:1/gamut" in message
    assert "running" in message  # says what to check
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize("url", ["not a url", "postgresql+psycopg://gamut:s3cret-pw@db:notaport/gamut", "nosuchdb://gamut:s3cret-pw@h/x"])
def test_malformed_url_is_refused_with_the_password_masked(url):
    with pytest.raises(CatalogError) as info:
        Catalog(url)
    message = str(info.value)
    assert "s3cret-pw" not in message
    assert "sqlite:///gamut.db" in message  # shows a valid example


def test_bare_postgresql_url_uses_psycopg():
    catalog = Catalog("postgresql://gamut:pw@127.0.0.1:1/gamut", migrate=False)
    try:
        assert catalog.url == "postgresql+psycopg://gamut:***@127.0.0.1:1/gamut"
        with pytest.raises(CatalogError, match="Connection refused"):
            catalog.ping()
    finally:
        catalog.dispose()


def test_sqlite_in_a_missing_directory_is_created(tmp_path):
    """The embedded default makes the catalog's folder (``--db sqlite:///out/gamut.db`` on a fresh clone)."""
    catalog = Catalog(f"sqlite:///{tmp_path / 'missing' / 'deeper' / 'gamut.db'}")
    try:
        assert catalog.list_sweeps() == []
    finally:
        catalog.dispose()
    assert (tmp_path / "missing" / "deeper" / "gamut.db").is_file()


def test_sqlite_under_a_file_is_refused(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(CatalogError):
        Catalog(f"sqlite:///{tmp_path / 'file' / 'gamut.db'}")


def test_catalog_without_migration_reports_the_missing_schema(db_url):
    catalog = Catalog(db_url, migrate=False)
    try:
        with pytest.raises(CatalogError, match=r"python -m workers\.catalog URL"):
            catalog.list_sweeps()
    finally:
        catalog.dispose()


# -- atomicity -------------------------------------------------------------------------------------


def test_duplicate_shard_leaves_no_rows(catalog, raw):
    shards = [*SHARDS, ShardPlan(family="dlp_noise", index=0, tables=1)]
    with pytest.raises(CatalogError, match=r"rolled back; shards repeat: dlp_noise\[0\]") as info:
        new_sweep(catalog, shards=shards)
    assert isinstance(info.value.__cause__, IntegrityError)  # refused by the database, not by a Python pre-check
    assert row_counts(raw) == NO_ROWS
    assert catalog.list_sweeps() == []


def test_failure_between_two_writes_leaves_no_rows(catalog, raw, monkeypatch):
    seen = {}

    def insert_then_fail(session, sweep_id, shards):
        # the printers, profiles, sweep and its profile links are written (flushed) in this transaction...
        seen["sweeps"] = session.execute(text("SELECT count(*) FROM sweeps")).scalar_one()
        seen["profiles"] = session.execute(text("SELECT count(*) FROM profiles")).scalar_one()
        raise RuntimeError("worker lost mid-write")

    monkeypatch.setattr(repository, "_insert_shards", insert_then_fail)
    with pytest.raises(RuntimeError, match="mid-write"):
        new_sweep(catalog)
    assert seen == {"sweeps": 1, "profiles": 2}
    assert row_counts(raw) == NO_ROWS  # ...and all rolled back


def test_failure_keeps_earlier_sweeps_intact(catalog, raw):
    first = new_sweep(catalog, "good")
    before = row_counts(raw)
    changed = ProfileInfo(name="vero-tango", printer="polyjet", measured=False, data={"changed": True})
    with pytest.raises(CatalogError):
        new_sweep(catalog, "bad", profiles=[changed], shards=[SHARDS[0], SHARDS[0]])
    assert row_counts(raw) == before
    with Session(raw) as session:  # the profile update of the failed call is rolled back too
        assert session.scalars(select(Profile.data).where(Profile.name == "vero-tango")).one() == PROFILES[0].data
    assert catalog.get_sweep(first).name == "good"


_KILLED_WRITER = """
import sys, time, pathlib
import workers.catalog.repository as repository
from tests.api.sample import new_sweep

def hang(session, sweep_id, shards):
    session.execute(repository.insert(repository.Shard), [{"sweep_id": sweep_id, "family": "f", "index": 0, "tables": 1,
                                                          "status": "pending", "attempts": 0}])
    pathlib.Path(sys.argv[2]).write_text("written")
    time.sleep(60)

repository._insert_shards = hang
new_sweep(repository.Catalog(sys.argv[1]))
"""


def test_sigkilled_writer_leaves_no_rows(catalog, db_url, raw, tmp_path):
    marker = tmp_path / "marker"
    child = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, db_url, str(marker)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        while not marker.exists():
            assert child.poll() is None, child.stdout.read().decode() if child.stdout else ""
            assert time.monotonic() < deadline, "the writer never reached the middle of its transaction"
            time.sleep(0.02)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        if child.stdout:
            child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    assert row_counts(raw) == NO_ROWS
    # the dead writer's locks are gone: a new sweep (same profiles) goes through
    sweep_id = new_sweep(catalog)
    assert catalog.get_sweep(sweep_id).total_shards == len(SHARDS)
    assert row_counts(raw)["sweeps"] == 1


# -- the database's own refusals -------------------------------------------------------------------


@pytest.mark.parametrize(("sql", "constraint"), [
    ("UPDATE shards SET status = 'bogus'", "ck_shards_status"),
    ("UPDATE shards SET status = 'completed'", "ck_shards_status"),  # a sweep status, not a shard one
    ("UPDATE sweeps SET status = 'done'", "ck_sweeps_status"),  # a shard status, not a sweep one
    ("UPDATE shards SET attempts = -1", "ck_shards_attempts"),
    ("INSERT INTO shards (sweep_id, family, \"index\", tables, status, attempts) VALUES (12345, 'f', 0, 1, 'pending', 0)",
     "foreign key"),
])
def test_database_refuses_bad_rows_written_around_the_repository(catalog, raw, sql, constraint):
    sweep_id = new_sweep(catalog)
    with pytest.raises(IntegrityError) as info, raw.begin() as conn:
        conn.execute(text(sql))
    assert constraint in str(info.value.orig).lower()
    assert catalog.get_sweep(sweep_id).counts == {"pending": 4, "running": 0, "done": 0, "failed": 0}


def test_database_refuses_a_bad_status_set_through_the_orm(catalog, raw):
    sweep_id = new_sweep(catalog)
    with pytest.raises(IntegrityError), Session(raw) as session, session.begin():
        session.get_one(Sweep, sweep_id).status = "finished"
    assert catalog.get_sweep(sweep_id).status == "pending"
