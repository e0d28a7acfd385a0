"""``gamut sweep status`` and ``gamut sweep verify [--repair]`` on a real sweep whose store was damaged afterwards.

A real CLI, a real Dask cluster, a real catalog: one unit's shard object deleted, another's bytes flipped. Status
must not call the sweep complete, verify must name both units and exit 1, and --repair must compute them again into
the very bytes of the clean run (tasks are seeded from the spec).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
import zarr

from tests.workers.conftest import run_cli

pytestmark = pytest.mark.timeout(300)

TINY = {"name": "tiny", "seed": 3, "incidence_deg": [0], "paths": 2000, "bins": 8, "dome": {"facets": 40},
        "dlp": {"size_mm": [0.3, 0.3]}, "families": {"dlp_noise": {"A": [1.0, 2.0], "B": [32]}}}


def _arrays(store: Path) -> dict[str, np.ndarray]:
    group = zarr.open_group(str(store), mode="r")
    return {name: np.asarray(group[name][...]) for name in ("dlp_noise", "dlp_noise_stderr")}


@pytest.mark.slow  # two sweeps on an embedded cluster and six CLI runs: about 45 s
def test_status_and_verify_find_a_deleted_and_a_damaged_unit_and_repair_rewrites_them(tmp_path: Path) -> None:
    spec = tmp_path / "tiny.yaml"
    spec.write_text(yaml.safe_dump(TINY), encoding="utf-8")
    store, db = tmp_path / "g.zarr", f"sqlite:///{tmp_path / 'cat.db'}"
    r = run_cli("sweep", "run", str(spec), "--store", str(store), "--db", db, "--workers", "1")
    assert r.returncode == 0, r.stderr
    clean = _arrays(store)
    assert all(np.all(np.isfinite(v)) for v in clean.values())
    ok = run_cli("sweep", "verify", "1", "--db", db)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout) == {"sweep_id": 1, "store": str(store), "units_checked": 2, "bad": []}

    (store / "dlp_noise" / "c" / "0" / "0" / "0" / "0").unlink()  # unit 0 (A = 1): its BRDF shard deleted
    damaged = store / "dlp_noise_stderr" / "c" / "1" / "0" / "0" / "0"  # unit 1 (A = 2): bytes of its stderr flipped
    data = bytearray(damaged.read_bytes())
    for k in range(64):
        data[len(data) // 3 + k] ^= 0xFF
    damaged.write_bytes(bytes(data))

    status = run_cli("sweep", "status", "1", "--db", db, "--json")
    assert status.returncode == 0, status.stderr
    d = json.loads(status.stdout)
    # a deleted shard is not complete: one unit missing (a listing of the store; the flip needs verify's read)
    assert d["status"] == "incomplete" and d["units"]["done"] == 1 and d["units"]["missing"] == 1
    assert d["tables_done"] == 1 and [(m["family"], m["index"]) for m in d["missing"]] == [("dlp_noise", 0)]
    table = run_cli("sweep", "status", "1", "--db", db)
    assert "gamut sweep verify 1" in table.stdout and "--repair" in table.stdout

    bad = run_cli("sweep", "verify", "1", "--db", db)
    assert bad.returncode == 1 and "--repair" in bad.stderr
    problems = {(b["family"], b["index"]): b["problem"] for b in json.loads(bad.stdout)["bad"]}
    assert problems.keys() == {("dlp_noise", 0), ("dlp_noise", 1)}
    assert problems[("dlp_noise", 0)].startswith("missing: dlp_noise/c/0/0/0/0")
    assert problems[("dlp_noise", 1)].startswith("damaged: dlp_noise_stderr")

    fixed = run_cli("sweep", "verify", "1", "--db", db, "--repair", "--workers", "1")
    assert fixed.returncode == 0, fixed.stderr
    decoder = json.JSONDecoder()
    report, end = decoder.raw_decode(fixed.stdout)  # the findings, then the resume's summary
    assert len(report["bad"]) == 2 and decoder.raw_decode(fixed.stdout[end:].lstrip())[0]["units_computed"] == 2
    again = run_cli("sweep", "verify", "1", "--db", db)
    assert again.returncode == 0 and json.loads(again.stdout)["bad"] == [], again.stdout
    for name, values in _arrays(store).items():
        assert values.tobytes() == clean[name].tobytes(), name  # the same bytes as the clean run
    final = json.loads(run_cli("sweep", "status", "1", "--db", db, "--json").stdout)
    assert final["status"] == "completed" and final["units"]["done"] == 2 and "missing" not in final


def test_run_help_lists_every_shipped_preset() -> None:
    presets = sorted(p.stem for p in (Path(__file__).resolve().parents[2] / "workers" / "presets").glob("*.yaml"))
    assert len(presets) >= 3
    r = run_cli("sweep", "run", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert all(name in text for name in presets), (presets, text)
