"""`gamut match` against a real service on loopback: an 80-column terminal gets whole recipe ids and readable limits."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from api.app import create_app
from api.quickstart import running_service
from api.settings import Settings
from tests.api.gamut_fixture import write_store


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("match-cli")
    store = write_store(str(tmp / "g.zarr"))
    app = create_app(Settings(db_url=f"sqlite:///{tmp / 'c.db'}"), store=store, recipes_dir=tmp / "r", rate=None)
    with running_service(app) as url:
        yield url


def _match(url: str, *args: str, columns: int = 80) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAMUT_")} | {"COLUMNS": str(columns),
                                                                               "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", "gamut.cli.main", "match", "--url", url, *args], capture_output=True,
                          text=True, timeout=120, env=env, check=False)


def test_80_columns_whole_recipe_ids_and_limits_on_their_own_lines(service: str, tmp_path: Path) -> None:
    target = "blinn-phong:kd=0.6,ks=0.35,m=5000"  # far outside the gamut: every match has limits
    as_json = _match(service, "--target", target, "--k", "5", "--json")
    assert as_json.returncode == 0, as_json.stderr
    matches = json.loads(as_json.stdout)
    assert len(matches) == 5 and all(m["limits"] for m in matches)
    r = _match(service, "--target", target, "--k", "5")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    for m in matches:
        assert sum(m["recipe_id"] in line for line in lines) == 1  # whole, on one line
        ranks = [line.split(": ", 1)[0].split(", ") for line in lines if ": " in line and line[0].isdigit()]
        assert any(str(m["rank"]) in r for r in ranks)  # its limits follow the table
    table_rows = [line for line in lines if any(m["recipe_id"] in line for m in matches)]
    assert len(table_rows) == 5  # one line a match, not 17
