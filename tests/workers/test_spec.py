"""Sweep specs and the work units cut from them: validation, presets, shard ownership, seeds."""

from __future__ import annotations

import itertools
import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.workers.conftest import SPEC
from workers.layout import (
    array_shape,
    check_units_own_shards,
    dome_seed,
    incidence_angles,
    shard_shape,
    table_seed,
    work_units,
)
from workers.spec import SpecError, load_preset, load_spec, parse_spec, preset_names


def _spec(**changes: Any) -> dict[str, Any]:
    d = json.loads(json.dumps(SPEC))
    d.update(changes)
    return d


def _families(**changes: Any) -> dict[str, Any]:
    fams = json.loads(json.dumps(SPEC["families"]))
    fams.update(changes)
    return fams


def test_canonical_form_round_trips_with_the_same_hash() -> None:
    s = parse_spec(_spec())
    again = parse_spec(s.to_dict())
    assert again == s and again.spec_hash == s.spec_hash
    assert parse_spec(_spec(seed=6)).spec_hash != s.spec_hash
    # defaults are filled in, so writing a default out changes nothing
    assert parse_spec(_spec(bins=16, splits=16, retries=2)).spec_hash == s.spec_hash


@pytest.mark.parametrize(("change", "field"), [
    ({"paths": 999}, "paths"),
    ({"seed": -1}, "seed"),
    ({"name": "a b"}, "name"),
    ({"incidence_deg": [0, 90]}, "incidence_deg[1]"),
    ({"incidence_deg": [0, 0]}, "incidence_deg"),
    ({"azimuth_deg": [360]}, "azimuth_deg[0]"),
    ({"bins": 3}, "bins"),
    ({"splits": 65}, "splits"),
    ({"colour": 1}, "colour"),
    ({"profiles": {"polyjet": "dlp"}}, "profiles.polyjet"),
    ({"profiles": {"sla": "dlp"}}, "profiles.sla"),
    ({"profiles": ["polyjet-shiny"]}, "profiles[0]"),
    ({"dome": {"facets": 4}}, "dome.facets"),
    ({"dlp": {"size_mm": [30, 1]}}, "dlp.size_mm"),
    ({"dlp": {"lens": "3x"}}, "dlp.lens"),
    ({"families": {}}, "families"),
    ({"families": _families(polyjet_hexagonal={"m": [1]})}, "families.polyjet_hexagonal"),
    ({"families": _families(polyjet_isotropic={"m": [10], "alpha": [0.91]})}, "families.polyjet_isotropic.alpha[0]"),
    ({"families": _families(polyjet_isotropic={"m": [0], "alpha": [0.5]})}, "families.polyjet_isotropic.m[0]"),
    ({"families": _families(polyjet_isotropic={"m": [10, 10], "alpha": [0.5]})}, "families.polyjet_isotropic.m"),
    ({"families": _families(polyjet_isotropic={"alpha": [0.5]})}, "families.polyjet_isotropic.m"),
    ({"families": _families(polyjet_isotropic={"m": [1], "alpha": [0.5], "n": [1]})}, "families.polyjet_isotropic.n"),
    ({"families": _families(polyjet_isotropic={"m": [1], "alpha": [0.5], "base_albedo": [0.5]})},
     "families.polyjet_isotropic.base_albedo"),
    ({"families": _families(dlp_noise={"A": [1], "B": [32], "ground": [True, False]})}, "families.dlp_noise.ground"),
    ({"families": _families(dlp_noise={"A": [1], "B": [32], "ground": [True]})}, "families.dlp_noise.ground"),
    ({"families": _families(dlp_noise={"A": [1], "B": ["x"]})}, "families.dlp_noise.B[0]"),
    ({"compare": {"ideal_printer": 1}}, "compare.ideal_printer"),
    ({"compare": {"no_membrane": True}}, "compare.no_membrane"),
    ({"compare": True}, "compare"),
    ({"dome": {"quantise": True}}, "dome.quantise"),
    # 100 um ridges at 20 degrees would be 18.2 um tall; a full exposure cures 17.8 um
    ({"families": _families(dlp_ridges={"pitch_um": [100], "inclination_deg": [10, 20]})},
     "families.dlp_ridges.inclination_deg[1]"),
    ({"families": _families(polyjet_isotropic={"m": [1], "alpha": [0.3, 0.5]})}, "families.polyjet_anisotropic.alpha"),
    ({"families": _families(polyjet_isotropic={"m": [1, 2], "alpha": [0.4, 0.9069], "shard": {"beta": 2}})},
     "families.polyjet_isotropic.shard.beta"),
])
def test_invalid_fields_are_named(change: dict[str, Any], field: str) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(_spec(**change))
    assert info.value.name == field, info.value


def test_families_must_share_axis_values_and_the_message_says_why() -> None:
    fams = _families(polyjet_isotropic={"m": [1], "alpha": [0.3, 0.5]})
    with pytest.raises(SpecError, match="share axis coordinates"):
        parse_spec(_spec(families=fams))


def test_base_albedo_axis_with_the_clear_profile() -> None:
    fams = {"polyjet_isotropic": {"m": [10], "alpha": [0.5], "base_albedo": [0.2, 0.8]}}
    s = parse_spec(_spec(profiles={"polyjet": "polyjet-clear"}, families=fams))
    f = s.family("polyjet_isotropic")
    assert [a for a, _ in f.axes] == ["m", "alpha", "base_albedo"]
    assert array_shape(s, f) == (1, 1, 2, 2, 256)


def test_misaligned_tasks_are_refused_and_aligned_ones_accepted() -> None:
    base = {"m": [1, 2], "alpha": [0.1, 0.2, 0.3, 0.4, 0.5], "shard": {"alpha": 2}}
    fams = {"polyjet_isotropic": {**base, "task": {"alpha": 3}}}
    with pytest.raises(SpecError, match="split shards of 2") as info:
        parse_spec(_spec(families=fams))
    assert info.value.name == "families.polyjet_isotropic.task.alpha"
    for task in (2, 4, 5, 9):  # multiples of the shard, or the whole axis (the last shard is partial: 5 = 2 + 2 + 1)
        s = parse_spec(_spec(families={"polyjet_isotropic": {**base, "task": {"alpha": task}}}))
        check_units_own_shards(s, work_units(s))


@given(shape=st.lists(st.integers(1, 6), min_size=2, max_size=3), data=st.data())
@settings(max_examples=60, deadline=None)
def test_units_partition_the_array_and_own_whole_shards(shape: list[int], data: st.DataObject) -> None:
    if len(shape) == 2:
        family, names = "dlp_noise", ["A", "B"]
        values: dict[str, Any] = {"A": [0.25 * (i + 1) for i in range(shape[0])],
                                  "B": [16.0 * (i + 1) for i in range(shape[1])]}
    else:
        family, names = "polyjet_anisotropic", ["nu", "nv", "alpha"]
        values = {"nu": [10.0 * (i + 1) for i in range(shape[0])], "nv": [10.0 * (i + 1) for i in range(shape[1])],
                  "alpha": [0.1 * (i + 1) for i in range(shape[2])]}
    shard = {n: data.draw(st.integers(1, s)) for n, s in zip(names, shape, strict=True)}
    task = {n: shard[n] * data.draw(st.integers(1, 3)) for n in names}
    s = parse_spec(_spec(families={family: {**values, "shard": shard, "task": task}}))
    units = work_units(s)
    check_units_own_shards(s, units)
    seen = np.zeros(shape, int)
    for u in units:
        for pos in u.positions():
            seen[pos] += 1
    assert np.all(seen == 1)  # every table in exactly one unit
    fam = s.family(family)
    assert sum(u.tables for u in units) == fam.tables == math.prod(shape)
    assert shard_shape(s, fam)[:len(shape)] == tuple(min(shard[n], k) for n, k in zip(names, shape, strict=True))
    # no two units touch one shard
    owner: dict[tuple[int, ...], int] = {}
    for u in units:
        for pos in u.positions():
            key = tuple(p // sh for p, sh in zip(pos, fam.shard, strict=True))
            assert owner.setdefault(key, u.index) == u.index


def test_table_seeds_depend_on_the_table_not_on_the_sharding() -> None:
    p = {"m": 10.0, "alpha": 0.5}
    assert table_seed(5, "polyjet_isotropic", p) == table_seed(5, "polyjet_isotropic", dict(reversed(p.items())))
    seeds = {table_seed(5, "polyjet_isotropic", {"m": m, "alpha": a}) for m, a in itertools.product([1.0, 10.0], [0.1, 0.5])}
    assert len(seeds) == 4 and all(0 <= x < 2**63 for x in seeds)
    assert table_seed(6, "polyjet_isotropic", p) != table_seed(5, "polyjet_isotropic", p)
    assert table_seed(5, "polyjet_anisotropic", p) != table_seed(5, "polyjet_isotropic", p)
    # a dome's normals are shared by its densities
    assert dome_seed(5, "polyjet_isotropic", {"m": 10.0}) != table_seed(5, "polyjet_isotropic", p)


def test_anisotropic_incidences_take_normal_incidence_once() -> None:
    s = parse_spec(_spec(incidence_deg=[0, 30, 60], azimuth_deg=[0, 45, 90]))
    t, p = incidence_angles(s, "wi_aniso")
    assert t.tolist() == [0, 30, 30, 30, 60, 60, 60] and p.tolist() == [0, 0, 45, 90, 0, 45, 90]
    t, p = incidence_angles(s, "wi")
    assert t.tolist() == [0, 30, 60] and p.tolist() == [0, 0, 0]


def test_presets_cover_the_papers_ranges() -> None:
    assert preset_names() == ["default", "quickstart", "small"]
    d = load_preset("default")
    iso = dict(d.family("polyjet_isotropic").axes)
    assert min(iso["m"]) == 1 and max(iso["m"]) == 1500  # Rouiller et al. 2013: Blinn-Phong exponents 1 to 1500
    assert max(iso["alpha"]) == 0.9069  # hexagonal close packing pi / (2 sqrt 3)
    noise = dict(d.family("dlp_noise").axes)
    assert (min(noise["A"]), max(noise["A"]), min(noise["B"]), max(noise["B"])) == (0.25, 3.0, 16, 64)  # Luongo et al. 2020
    for spec in (d, load_preset("small"), load_preset("quickstart")):  # only print settings are axes: ground is the profile's
        assert all(name in {a.name for a in f.definition.axes} | {"base_albedo"}
                   for f in spec.families for name, _ in f.axes)
        assert "ground" not in dict(spec.family("dlp_noise").axes) and spec.compare == {"ideal_printer": False}
    assert {f.name for f in d.families} == {"polyjet_isotropic", "polyjet_anisotropic", "dlp_noise", "dlp_sinusoid", "dlp_ridges"}
    small, quick = load_preset("small"), load_preset("quickstart")
    assert {f.name for f in small.families} == {f.name for f in d.families} and small.tables < d.tables / 5
    # the main job's preset: every family, finer than small on the axes its examples fall on, still a few minutes
    assert {f.name for f in quick.families} == {f.name for f in d.families} and small.tables < quick.tables < d.tables / 5
    assert len(dict(quick.family("polyjet_isotropic").axes)["m"]) > len(dict(small.family("polyjet_isotropic").axes)["m"])
    for spec in (d, small, quick):
        check_units_own_shards(spec, work_units(spec))


def test_ground_is_refused_as_an_axis_and_the_message_says_what_to_do() -> None:
    with pytest.raises(SpecError, match="part of the dlp profile") as info:
        parse_spec(_spec(families={"dlp_noise": {"A": [1.0], "B": [32], "ground": [True, False]}}))
    assert "compare: {ideal_printer: true}" in info.value.message


def test_the_ideal_printer_comparison_gets_units_of_its_own() -> None:
    """compare.ideal_printer: every DLP family once more, as reference/<family>, after the printable units."""
    plain = parse_spec(_spec())
    s = parse_spec(_spec(compare={"ideal_printer": True}))
    assert s.spec_hash != plain.spec_hash and parse_spec(s.to_dict()) == s
    assert [f.name for f in s.reference_families] == ["dlp_noise", "dlp_ridges"]  # DLP only: the domes have no ground noise
    units, printable = work_units(s), work_units(plain)
    assert units[: len(printable)] == printable
    extra = units[len(printable):]
    assert {u.family for u in extra} == {"reference/dlp_noise", "reference/dlp_ridges"}
    for u in extra:
        base = u.family.removeprefix("reference/")
        assert s.family(u.family) == s.family(base)
        assert (u.start, u.stop) in {(p.start, p.stop) for p in printable if p.family == base}
    check_units_own_shards(s, units)
    with pytest.raises(KeyError):
        plain.family("reference/dlp_noise")  # no comparison asked for
    with pytest.raises(KeyError):
        s.family("reference/polyjet_isotropic")


def test_stair_stepping_is_the_profile_s() -> None:
    """dome.quantise comes from the polyjet profile; a spec may restate it, not change it."""
    assert parse_spec(_spec()).dome["quantise"] is False
    assert parse_spec(_spec(dome={"facets": 80, "quantise": False})).dome["quantise"] is False
    with pytest.raises(SpecError, match="property of the printer") as info:
        parse_spec(_spec(dome={"facets": 80, "quantise": True}))
    assert info.value.name == "dome.quantise"


@pytest.mark.parametrize("text, field", [
    ("name: a\nseed: 1\nname: b\n", "name"),
    ("name: a\nfamilies:\n  dlp_noise: {A: [1.0], B: [16]}\n  dlp_noise: {A: [2.0], B: [32]}\n", "families.dlp_noise"),
    ("name: a\nfamilies:\n  dlp_noise:\n    A: [1.0]\n    B: [16]\n    A: [3.0]\n", "families.dlp_noise.A"),
    ("name: a\npaths: 1000\npaths: 2000\n", "paths"),
])
def test_a_key_given_twice_is_refused_naming_it(tmp_path, text, field):
    """YAML keeps the last of two equal keys: a dropped family or axis would be swept silently; refuse it."""
    path = tmp_path / "dup.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert info.value.name == field and "twice" in info.value.message


def test_the_presets_have_no_duplicate_keys():
    for name in preset_names():
        assert load_preset(name).name == name


def test_base_albedo_is_an_axis_of_the_polyjet_families_only() -> None:
    """A coloured polyjet base is no axis of a DLP family (its geometry takes no base albedo)."""
    fams = {"dlp_noise": {"A": [1.0], "B": [16], "base_albedo": [0.5]}}
    with pytest.raises(SpecError) as info:
        parse_spec(_spec(profiles={"polyjet": "polyjet-clear"}, families=fams))
    assert info.value.name == "families.dlp_noise.base_albedo" and "not an axis of dlp_noise" in info.value.message
    ok = parse_spec(_spec(profiles={"polyjet": "polyjet-clear"},
                          families={"polyjet_isotropic": {"m": [10], "alpha": [0.5], "base_albedo": [0.5]}}))
    assert dict(ok.family("polyjet_isotropic").axes)["base_albedo"] == (0.5,)


def test_ridges_are_checked_against_the_spec_s_own_dlp_printer(tmp_path) -> None:
    """A shallower-curing dlp profile (alpha_um 9: a full exposure cures 9.1 um) cannot print ridges the published one can."""
    from gamut.families import profile_printer
    from gamut.profiles import load_profile

    data = load_profile("dlp").data
    path = tmp_path / "thin.json"
    path.write_text(json.dumps({**data, "name": "dlp-thin", "dlp": {**data["dlp"], "alpha_um": 9.0}}), encoding="utf-8")
    ridges = {"dlp_ridges": {"pitch_um": [80], "inclination_deg": [15]}}  # (80 / 2) tan 15 deg = 10.7 um high
    height = 40.0 * math.tan(math.radians(15.0))
    assert profile_printer(str(path)).reachable_height_um < height < profile_printer("dlp").reachable_height_um
    parse_spec(_spec(families=ridges))  # the published printer cures 17.8 um
    with pytest.raises(SpecError) as info:
        parse_spec(_spec(profiles={"dlp": str(path)}, families=ridges))
    assert info.value.name == "families.dlp_ridges.inclination_deg[0]" and "pitch_um 80" in info.value.message
