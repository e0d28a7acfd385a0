"""`gamut sweep` reading commands and progress: no stray catalog files, hints that work as printed, progress in logs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.workers.conftest import cli_env, run_cli
from workers import cli


@pytest.mark.parametrize("args", [("sweep", "list"), ("sweep", "status", "1"), ("sweep", "resume", "1")])
def test_reading_commands_create_no_catalog(tmp_path: Path, args: tuple[str, ...]) -> None:
    env = {k: v for k, v in cli_env().items() if k != "GAMUT_DB_URL"}
    r = run_cli(*args, env=env, cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "--db" in r.stderr and "no catalog at" in r.stderr
    assert str(tmp_path / "gamut.db") in r.stderr
    assert list(tmp_path.iterdir()) == []  # no ./gamut.db left behind


def test_hints_carry_the_catalog_they_need() -> None:
    default = cli._db(None)
    assert cli._db_flag(default) == ""
    assert cli._db_flag("sqlite:////data/lab.db") == " --db sqlite:////data/lab.db"


def test_plain_progress_prints_lines_with_counts_and_time(capsys: pytest.CaptureFixture[str]) -> None:
    progress = cli._plain_progress("sweep small", every=0.0)
    for done in (0, 5, 10):
        progress(done, 10)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("sweep small: 0/10 units") and "elapsed" in lines[0]
    assert re.match(r"sweep small: 5/10 units, \d+s elapsed, ~\d+s left", lines[1])
    assert lines[2].startswith("sweep small: 10/10 units") and "left" not in lines[2]


def test_plain_progress_is_throttled_but_always_reports_the_end(capsys: pytest.CaptureFixture[str]) -> None:
    progress = cli._plain_progress("resume 3", every=3600.0)
    for done in range(0, 51):
        progress(done, 50)
    lines = capsys.readouterr().err.splitlines()
    assert [line.split(":")[1].split(",")[0].strip() for line in lines] == ["0/50 units", "50/50 units"]


def test_with_progress_off_a_terminal_writes_plain_lines(capsys: pytest.CaptureFixture[str]) -> None:
    def work(progress):
        for done in range(4):
            progress(done, 3)
        return "ok"

    assert cli.with_progress("sweep x", work) == "ok"
    err = capsys.readouterr().err
    assert "sweep x: 0/3 units" in err and "sweep x: 3/3 units" in err and "\x1b[" not in err  # no terminal escapes


@pytest.mark.slow
def test_a_relative_store_is_recorded_absolute_and_found_from_another_folder(tmp_path: Path) -> None:
    """Run from one folder with ``--store g.zarr``; `gamut sweep status` from another finds the store (no "is gone")."""
    import json

    from tests.workers.conftest import write_spec

    here, elsewhere = tmp_path / "here", tmp_path / "elsewhere"
    here.mkdir()
    elsewhere.mkdir()
    spec = write_spec(here / "one.yaml", families={"dlp_noise": {"A": [1.0], "B": [16]}})
    db = f"sqlite:///{tmp_path / 'c.db'}"
    r = run_cli("sweep", "run", str(spec), "--store", "g.zarr", "--db", db, "--workers", "1", cwd=here)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["store"] == str(here / "g.zarr")
    st = run_cli("sweep", "status", "1", "--db", db, "--json", cwd=elsewhere)
    record = json.loads(st.stdout)
    assert record["store"] == str(here / "g.zarr") and record["status"] == "completed" and "note" not in record
    again = run_cli("sweep", "resume", "1", "--db", db, "--workers", "1", cwd=elsewhere)  # nothing lost, nothing to do
    assert again.returncode == 0 and json.loads(again.stdout)["units_computed"] == 0


def test_absolute_location_leaves_urls_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from workers.store import absolute_location

    monkeypatch.chdir(tmp_path)
    assert absolute_location("s3://bucket/g.zarr") == "s3://bucket/g.zarr"
    assert absolute_location("g.zarr") == str(tmp_path / "g.zarr")
    assert absolute_location("file://g.zarr") == str(tmp_path / "g.zarr")
