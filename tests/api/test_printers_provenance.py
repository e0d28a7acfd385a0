"""GET /v1/printers says which profiles the gamut was simulated with, their content hash, and what is measured."""

from __future__ import annotations

import json
from pathlib import Path

from gamut.profiles import load_profile
from tests.api.gamut_fixture import SPEC, gamut_client, write_store
from tests.match.test_gamut import synthetic_gamut
from workers.catalog import Catalog, ShardPlan
from workers.driver import _profiles
from workers.spec import parse_spec
from workers.store import consolidate_store, create_gamut, write_block


def lab_profile(folder: Path) -> Path:
    """A polyjet-black profile whose dome material is measured (as gamut profile new writes it)."""
    d = load_profile("polyjet-black").to_dict()
    d["name"] = "lab-polyjet"
    d["materials"]["dome"] = {"name": "veroblack-lab", "kd": 0.012, "lobes": [[0.045, 2500.0], [0.018, 120.0]],
                              "note": "measured"}
    d["provenance"]["materials.dome"] = {"measured": True, "source": "veroblack.csv (sha256 " + "ab" * 32 + ")",
                                         "rms_log_error": 0.03}
    path = folder / "lab-polyjet.json"
    path.write_text(json.dumps(d))
    return path


def write_recorded_store(store: str, db_url: str, spec_raw: dict) -> int:
    """Record a sweep of ``spec_raw`` in the catalog as the driver does, and write its store; return the sweep id."""
    spec = parse_spec(spec_raw)
    catalog = Catalog(db_url)
    try:
        sweep_id = catalog.create_sweep(name=spec.name, spec=spec.to_dict(), spec_hash=spec.spec_hash, seed=spec.seed,
                                        store_url=store, profiles=_profiles(spec),
                                        shards=[ShardPlan(f.name, 0, f.tables) for f in spec.families])
    finally:
        catalog.dispose()
    create_gamut(store, spec, sweep_id)
    for fam in synthetic_gamut().families:
        if fam.family in spec_raw["families"]:
            write_block(store, fam.family, (0,) * (fam.tables.ndim - 2), fam.tables.shape[:-2], fam.tables, 0.01 * fam.tables)
    consolidate_store(store)
    return sweep_id


def test_a_lab_profile_by_path_is_shown_as_the_sweep_recorded_it(tmp_path):
    path = lab_profile(tmp_path)
    store = str(tmp_path / "gamut.zarr")
    write_recorded_store(store, f"sqlite:///{tmp_path / 'catalog.db'}", {**SPEC, "profiles": {"polyjet": str(path)}})
    profile = load_profile(path)
    with gamut_client(store, tmp_path) as client:
        body = client.get("/v1/printers").json()
    assert [p["printer"] for p in body["printers"]] == ["polyjet", "dlp"]
    by_printer = {p["printer"]: p for p in body["profiles"]}
    lab = by_printer["polyjet"]
    assert lab["name"] == "lab-polyjet" and lab["recorded_in"] == "catalog"
    assert lab["content_hash"] == profile.content_hash and lab["reference"] == profile.reference
    assert lab["source"] == str(path.resolve())
    assert {k: v["measured"] for k, v in lab["materials"].items()} == {"base": False, "dome": True}
    assert "veroblack.csv" in lab["materials"]["dome"]["source"] and "TangoBlack+" in lab["materials"]["base"]["source"]
    assert lab["measured"] is False  # the base is still the illustrative one
    assert by_printer["dlp"]["content_hash"] == load_profile("dlp").content_hash
    assert body["printers"][0]["families"][0]["profile"] == profile.reference


def test_without_the_sweep_in_the_catalog_the_profiles_answer_themselves(tmp_path):
    store = write_store(str(tmp_path / "gamut.zarr"))  # says sweep 1, which this catalog does not hold
    with gamut_client(store, tmp_path) as client:
        body = client.get("/v1/printers").json()
    by_printer = {p["printer"]: p for p in body["profiles"]}
    black = by_printer["polyjet"]
    assert black["recorded_in"] == "profile" and black["name"] == "polyjet-black"
    assert black["content_hash"] == load_profile("polyjet-black").content_hash
    assert black["measured"] is False and {v["measured"] for v in black["materials"].values()} == {False}
    assert all("illustrative" in v["source"] for v in black["materials"].values())


def test_a_recorded_profile_file_edited_since_is_shown_as_recorded(tmp_path):
    path = lab_profile(tmp_path)
    store = str(tmp_path / "gamut.zarr")
    write_recorded_store(store, f"sqlite:///{tmp_path / 'catalog.db'}", {**SPEC, "profiles": {"polyjet": str(path)}})
    recorded_hash = load_profile(path).content_hash
    d = json.loads(path.read_text())
    d["layer_um"] = 14.0
    path.write_text(json.dumps(d))  # the gamut was simulated with the old content: that is what counts
    with gamut_client(store, tmp_path) as client:
        body = client.get("/v1/printers").json()
    (lab,) = [p for p in body["profiles"] if p["printer"] == "polyjet"]
    assert lab["content_hash"] == recorded_hash and lab["recorded_in"] == "catalog"
