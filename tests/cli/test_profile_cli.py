"""``gamut profile new``, profiles by path with their content hash, and sweep specs that name a profile file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.profiles import load_profile
from gamut.simulate.materials import fresnel_dielectric
from tests.cli.test_cli import run


def material_file(path, name, kd, lobes, measured=True):
    prov = {"measured": measured, "source": f"{name}.csv", "sha256": "0" * 64, "fit_metric": "rms of ln", "date": "2026-12-18"}
    path.write_text(json.dumps({"name": name, "kd": kd, "lobes": lobes, "rms_log_error": 0.03, "samples": 2731,
                                "provenance": prov}))
    return path


@pytest.fixture
def black(tmp_path):
    """A profile made from polyjet-black with a measured dome and base."""
    dome = material_file(tmp_path / "dome.json", "veroblack-lab", 0.012, [[0.045, 2500.0], [0.018, 120.0]])
    base = material_file(tmp_path / "base.json", "tangoblack-lab", 0.028, [[0.025, 5.0]])
    out = tmp_path / "my-polyjet.json"
    r = run("profile", "new", "--from", "polyjet-black", "--dome", str(dome), "--base", str(base), "--layer-um", "14",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout)


def test_new_profile_carries_the_measured_materials_and_says_so(black):
    out, summary = black
    p = load_profile(out)
    assert p.name == "my-polyjet" and p.printer == "polyjet" and p.layer_um == 14.0
    mats = p.materials()
    assert mats["dome"].kd == 0.012 and mats["dome"].lobes == ((0.045, 2500.0), (0.018, 120.0))
    assert mats["base"].kd == 0.028 and mats["base"].lobes == ((0.025, 5.0),)
    assert p.measured is True and p.materials_measured() == {"base": True, "dome": True}
    dome = p.section_provenance("materials.dome")
    assert "dome.json" in dome["source"] and "veroblack-lab.csv" in dome["source"] and dome["rms_log_error"] == 0.03
    assert p.section_provenance("layer_um")["measured"] is False  # given on the command line
    assert p.dome == load_profile("polyjet-black").dome  # what was not replaced is the base profile's
    assert summary["content_hash"] == p.content_hash and summary["reference"] == f"{out.resolve()}@sha256:{p.content_hash}"


def test_content_hash_ignores_layout_and_follows_every_number(black, tmp_path):
    out, _ = black
    p = load_profile(out)
    d = json.loads(out.read_text())
    relaid = tmp_path / "relaid.json"
    relaid.write_text(json.dumps(dict(reversed(list(d.items()))), indent=7))  # other key order and indentation
    assert load_profile(relaid).content_hash == p.content_hash
    d["materials"]["dome"]["lobes"][0][1] = 2501.0
    relaid.write_text(json.dumps(d))
    assert load_profile(relaid).content_hash != p.content_hash
    assert load_profile(p.reference) == p  # a reference loads the very profile
    out.write_text(json.dumps(d))
    with pytest.raises(InvalidParameterError, match="has changed since it was recorded"):
        load_profile(p.reference)


def test_clear_profile_with_an_index_fitted_to_specular_reflectance(tmp_path):
    theta = np.arange(0.0, 80.0, 10.0)
    reflectance = fresnel_dielectric(np.cos(np.radians(theta)), 1.52)
    rows = ["theta_deg,reflectance"] + [f"{float(t)!r},{float(r)!r}" for t, r in zip(theta, reflectance, strict=True)]
    spec = tmp_path / "specular.csv"
    spec.write_text("\n".join(rows) + "\n")
    out = tmp_path / "clear.json"
    r = run("profile", "new", "--from", "polyjet-clear", "--dome-specular", str(spec), "--base-albedo", "0.4", "--out", str(out))
    assert r.returncode == 0, r.stderr
    p = load_profile(out)
    assert p.base_albedo == 0.4 and p.materials()["dome"].eta == pytest.approx(1.52, abs=1e-4)
    assert p.materials(0.7)["base"].kd == 0.7  # the base colour stays a print setting
    assert p.materials()["dome"].clear is True  # the base profile's clear body, traced through
    assert p.materials_measured() == {"base": False, "dome": True} and p.measured is False
    assert "specular.csv" in p.section_provenance("materials.dome")["source"]


def test_clear_profile_over_a_measured_base_has_no_colour_axis(tmp_path):
    base = material_file(tmp_path / "white.json", "white-lab", 0.8, [[0.05, 10.0]])
    out = tmp_path / "clear-white.json"
    r = run("profile", "new", "--from", "polyjet-clear", "--dome-eta", "1.47", "--base", str(base), "--out", str(out))
    assert r.returncode == 0, r.stderr
    p = load_profile(out)
    assert p.base_albedo is None and p.materials()["dome"].eta == 1.47
    assert p.materials()["base"].kd == 0.8 and p.materials()["base"].lobes == ((0.05, 10.0),)
    assert p.materials_measured() == {"base": True, "dome": False}


@pytest.mark.parametrize(("args", "option"), [
    (("--from", "polyjet-black", "--dome-eta", "1.5"), "--dome-eta"),
    (("--from", "dlp", "--dome", "DOME"), "--from"),
    (("--from", "no-such-profile", "--dome", "DOME"), "--from"),
    (("--from", "polyjet-black"), "--dome"),
    (("--from", "polyjet-black", "--dome", "BAD"), "--dome"),
    (("--from", "polyjet-black", "--dome", "HOT"), "--dome"),
    (("--from", "polyjet-clear", "--dome", "DOME"), "--dome"),
    (("--from", "polyjet-clear", "--dome-eta", "0.9"), "--dome-eta"),
    (("--from", "polyjet-clear", "--dome-eta", "1.5", "--base-albedo", "1.2"), "--base-albedo"),
    (("--from", "polyjet-black", "--dome", "DOME", "--layer-um", "0"), "--layer-um"),
    (("--from", "polyjet-black", "--dome", "DOME", "--name", "my profile"), "--name"),
])
def test_bad_input_exits_2_naming_the_option(tmp_path, args, option):
    files = {"DOME": material_file(tmp_path / "d.json", "d", 0.01, [[0.04, 3000.0]]),
             "BAD": tmp_path / "bad.json", "HOT": material_file(tmp_path / "hot.json", "hot", 0.9, [[0.5, 10.0]])}
    files["BAD"].write_text("{not json")
    out = tmp_path / "p.json"
    r = run("profile", "new", *(str(files.get(a, a)) for a in args), "--out", str(out))
    assert r.returncode == 2, r.stdout
    assert r.stderr.startswith(f"error: {option}: "), r.stderr
    assert not out.exists()


def test_profile_files_are_validated_naming_the_field(tmp_path):
    d = load_profile("polyjet-black").to_dict()
    bad = tmp_path / "bad.json"
    for change, field in (({"layer_um": -1}, "profile.layer_um"), ({"printer": "fdm"}, "profile.printer"),
                          ({"measured": "yes"}, "profile.measured"),
                          ({"materials": {"base": d["materials"]["base"]}}, "profile.materials.dome"),
                          ({"materials": {**d["materials"], "dome": {"name": "x", "kd": 2.0}}}, "profile.materials.dome.kd")):
        bad.write_text(json.dumps({**d, **change}))
        with pytest.raises(InvalidParameterError) as err:
            load_profile(bad)
        assert err.value.name == field and "bad.json" in err.value.message
    with pytest.raises(InvalidParameterError, match="no profile file"):
        load_profile(tmp_path / "absent.json")
    with pytest.raises(InvalidParameterError, match="known: dlp, polyjet-black, polyjet-clear"):
        load_profile("polyjet-blue")


def test_shipped_profiles_say_what_is_illustrative():
    for name in ("polyjet-black", "polyjet-clear"):
        p = load_profile(name)
        assert p.reference == name and p.measured is False
        assert p.materials_measured() == {"base": False, "dome": False}
        assert all("source" in p.section_provenance(k) for k in ("layer_um", "materials.base", "materials.dome"))


def test_sweep_spec_takes_a_profile_by_path_and_refuses_it_once_edited(black, tmp_path):
    from workers.spec import SpecError, parse_spec

    out, _ = black
    raw = {"name": "lab", "seed": 1, "paths": 1000, "incidence_deg": [0, 30], "profiles": {"polyjet": str(out)},
           "families": {"polyjet_isotropic": {"m": [10, 100], "alpha": [0.5]}}}
    spec = parse_spec(raw)
    p = load_profile(out)
    assert spec.profiles["polyjet"] == p.reference
    assert parse_spec(spec.to_dict()) == spec and parse_spec(spec.to_dict()).spec_hash == spec.spec_hash
    assert parse_spec({**raw, "profiles": [str(out), "dlp"]}).profiles == {"polyjet": p.reference, "dlp": "dlp"}
    recorded = spec.to_dict()
    d = json.loads(out.read_text())
    d["layer_um"] = 15.0
    out.write_text(json.dumps(d))
    assert parse_spec(raw).spec_hash != spec.spec_hash  # the same spec text, another profile content: another sweep
    with pytest.raises(SpecError, match="has changed since it was recorded") as err:
        parse_spec(recorded)  # what resuming the recorded sweep does first
    assert err.value.name == "profiles.polyjet"
    with pytest.raises(SpecError) as err:
        parse_spec({**raw, "profiles": {"dlp": str(out)}})
    assert err.value.name == "profiles.dlp" and "polyjet printer" in err.value.message


def test_resuming_a_sweep_whose_profile_file_was_edited_is_refused(black, tmp_path):
    from workers.catalog import Catalog, ShardPlan
    from workers.driver import _profiles, resume_sweep
    from workers.spec import SpecError, parse_spec

    out, _ = black
    spec = parse_spec({"name": "lab", "seed": 1, "paths": 1000, "incidence_deg": [0], "profiles": {"polyjet": str(out)},
                       "families": {"polyjet_isotropic": {"m": [10], "alpha": [0.5]}}})
    db = f"sqlite:///{tmp_path / 'c.db'}"
    catalog = Catalog(db)
    try:
        sweep_id = catalog.create_sweep(name=spec.name, spec=spec.to_dict(), spec_hash=spec.spec_hash, seed=spec.seed,
                                        store_url=str(tmp_path / "g.zarr"), profiles=_profiles(spec),
                                        shards=[ShardPlan("polyjet_isotropic", 0, 1)])
        (recorded,) = catalog.sweep_profiles(sweep_id)
    finally:
        catalog.dispose()
    assert recorded.content_hash == load_profile(out).content_hash and recorded.source == str(out.resolve())
    assert recorded.materials_measured() == {"base": True, "dome": True}
    d = json.loads(out.read_text())
    d["materials"]["dome"]["kd"] = 0.02
    out.write_text(json.dumps(d))
    with pytest.raises(SpecError, match="has changed since it was recorded"):
        resume_sweep(sweep_id, db_url=db)
