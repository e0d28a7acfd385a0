"""The family registry: one definition of each family, used alike by the sweep's tasks, the spec and the recipes.

A recipe must print what the sweep simulated: the geometry built on the sweep task's path
(:class:`workers.tasks.TableSimulator`) and on the recipe's path (:func:`gamut.recipes.make_recipe` with the options a
match passes for that sweep) is compared array for array, bit for bit, for every family. The registry's ranges are
compared with the spec parser's refusals and the recipes' refusals value for value.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.families import ALPHA_MAX, FAMILIES, Axis, DomeLattice, PrintedPatch
from gamut.recipes import make_recipe
from workers.layout import dome_seed, geometry_seed, table_params
from workers.spec import SpecError, parse_spec
from workers.tasks import TableSimulator

# one spec over every family; a coloured, stair-stepping polyjet profile (from a file) and the 2x lens make the
# options that are easy to drop on one of the two paths matter
SPEC: dict[str, Any] = {
    "name": "fam",
    "seed": 11,
    "incidence_deg": [0, 40],
    "azimuth_deg": [0, 90],
    "paths": 1000,
    "bins": 8,
    "dome": {"facets": 40, "radius_mm": 1.5},
    "dlp": {"size_mm": [0.3, 0.45], "lens": "2x", "supersample": 1},
    "families": {
        "polyjet_isotropic": {"m": [10, 200], "alpha": [0.4, 0.9069], "base_albedo": [0.2, 0.7]},
        "polyjet_anisotropic": {"nu": [5], "nv": [60], "alpha": [0.4, 0.9069], "base_albedo": [0.2, 0.7]},
        "dlp_noise": {"A": [1.5], "B": [24]},
        "dlp_sinusoid": {"lambda_u_um": [60], "lambda_v_um": [90]},
        "dlp_ridges": {"pitch_um": [60], "inclination_deg": [8]},
    },
}


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from gamut.profiles import load_profile

    clear = load_profile("polyjet-clear").data
    stepped = {**clear, "name": "polyjet-clear-stepped", "dome": {**clear.get("dome", {}), "quantise": True}}
    path = tmp_path_factory.mktemp("profiles") / "stepped.json"
    path.write_text(json.dumps(stepped), encoding="utf-8")
    return parse_spec({**SPEC, "profiles": {"polyjet": str(path), "dlp": "dlp"}})


def _recipe_options(spec: Any, family: str, params: dict[str, Any]) -> dict[str, Any]:
    """What a match passes to make_recipe for a point of this sweep (api.recipes: the spec's profile and options)."""
    d = spec.to_dict()
    if FAMILIES[family].printer == "polyjet":
        ndf = {k: params[k] for k in FAMILIES[family].seed_axes}
        return {"profile": d["profiles"]["polyjet"], "seed": dome_seed(d["seed"], family, ndf),
                **{k: d["dome"][k] for k in ("facets", "radius_mm", "quantise")}}
    return {"profile": d["profiles"]["dlp"], "lens": d["dlp"]["lens"], "size_mm": tuple(d["dlp"]["size_mm"])}


def _assert_same_tile(a: Any, b: Any) -> None:
    for name in ("vertices", "faces", "face_material"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.period == b.period and a.z_top == b.z_top and a.unit_um == b.unit_um
    assert [m.to_dict() for m in a.materials] == [m.to_dict() for m in b.materials]


@pytest.mark.parametrize("family", list(FAMILIES))
def test_the_recipe_is_built_from_the_geometry_the_sweep_simulated(spec: Any, family: str) -> None:
    fam = spec.family(family)
    sim = TableSimulator(spec, fam)
    positions = [(0,) * len(fam.shape), tuple(n - 1 for n in fam.shape)]  # the first and the last table
    for pos in positions:
        params = table_params(fam, pos)
        swept = sim.geometry(params)
        recipe = make_recipe(FAMILIES[family].printer, family, params, **_recipe_options(spec, family, params))
        built = recipe.geometry
        assert type(built) is type(swept)
        if isinstance(swept, DomeLattice):
            assert isinstance(built, DomeLattice)
            for name in ("vertices", "triangles", "triangle_facet", "normals", "areas"):
                assert getattr(built.dome, name).tobytes() == getattr(swept.dome, name).tobytes(), name
            assert built.alpha == swept.alpha and built.layer_mm == swept.layer_mm == 0.016  # the profile stair-steps
            assert built.base_albedo == swept.base_albedo == params["base_albedo"]
            assert recipe.cell_mm == swept.cell_mm and recipe.quantise is True
            assert recipe.materials["base"].kd == params["base_albedo"]
        else:
            assert isinstance(built, PrintedPatch) and isinstance(swept, PrintedPatch)
            h, g = built.surface.heights_um, swept.surface.heights_um
            assert h.shape == g.shape and h.tobytes() == g.tobytes()
            assert built.surface.spacing_um == swept.surface.spacing_um == 15.08  # the 2x lens, on both paths
            assert built.pattern == swept.pattern and built.printer == swept.printer and built.ground and swept.ground
        _assert_same_tile(built.tile(), swept.tile())


def test_a_dome_is_shared_by_the_densities_of_its_ndf_and_differs_between_ndfs(spec: Any) -> None:
    fam = spec.family("polyjet_isotropic")
    sim = TableSimulator(spec, fam)
    a, b, c = (sim.geometry(table_params(fam, p)) for p in ((0, 0, 0), (0, 1, 1), (1, 0, 0)))
    assert isinstance(a, DomeLattice) and isinstance(b, DomeLattice) and isinstance(c, DomeLattice)
    assert a.dome is b.dome and a.seed == b.seed == geometry_seed(11, "polyjet_isotropic", {"m": 10.0, "alpha": 0.4})
    assert c.seed != a.seed and c.dome.normals.tobytes() != a.dome.normals.tobytes()
    # the DLP geometry has no random stream: the seed changes nothing
    noise = FAMILIES["dlp_noise"]
    one, two = (noise.geometry({"A": 1.0, "B": 16.0}, "dlp", seed, size_mm=(0.2, 0.2)) for seed in (0, 99))
    assert isinstance(one, PrintedPatch) and isinstance(two, PrintedPatch)
    assert one.surface.heights_um.tobytes() == two.surface.heights_um.tobytes()
    assert geometry_seed(11, "dlp_noise", {"A": 1.0, "B": 16.0}) == 0


def test_the_ideal_printer_comparison_is_the_same_pattern_without_ground_noise(spec: Any) -> None:
    s = parse_spec({**spec.to_dict(), "compare": {"ideal_printer": True}})
    fam = s.family("dlp_noise")
    params = table_params(fam, (0, 0))
    printed, ideal = (TableSimulator(s, fam, ideal_printer=i).geometry(params) for i in (False, True))
    assert isinstance(printed, PrintedPatch) and isinstance(ideal, PrintedPatch)
    assert printed.ground and not ideal.ground and printed.pattern == ideal.pattern
    # the ground noise is a zero-mean roughness on top of the same relief: it raises Sq, never lowers it
    assert np.std(printed.surface.heights_um) > np.std(ideal.surface.heights_um) > 0.0


def _outside(axis: Axis) -> list[float]:
    """Values just outside the axis's range, on both sides."""
    below = axis.low if axis.low_open else np.nextafter(axis.low, -math.inf)
    return [float(below), float(np.nextafter(axis.high, math.inf))]


def _point(family: str) -> dict[str, float]:
    """A printable point of the family (the middle of SPEC's values)."""
    return {k: v[0] for k, v in SPEC["families"][family].items() if k != "base_albedo"}


@pytest.mark.parametrize(("family", "axis"), [(f, a) for f, d in FAMILIES.items() for a in d.axes])
def test_the_spec_and_the_recipe_refuse_what_the_registry_refuses_naming_the_field(family: str, axis: Axis) -> None:
    fam = FAMILIES[family]
    for value in _outside(axis):
        params = {**_point(family), axis.name: value}
        with pytest.raises(InvalidParameterError) as reg:
            fam.check(params)
        with pytest.raises(SpecError) as sp:
            parse_spec({**SPEC, "families": {family: {k: [v] for k, v in params.items()}}})
        with pytest.raises(InvalidParameterError) as rec:
            make_recipe(fam.printer, family, params)
        assert reg.value.name == rec.value.name == axis.name
        assert sp.value.name == f"families.{family}.{axis.name}[0]"
        assert sp.value.message == reg.value.message and f"[{axis.unit}]" in sp.value.message
    # and the range's own ends are in it
    ends = [axis.high] if axis.low_open else [axis.low, axis.high]
    for value in ends:
        assert fam.check({**_point(family), axis.name: value})[axis.name] == value
        if family != "dlp_ridges":  # ridges' ends are bounded by what a full exposure cures, checked apart
            parse_spec({**SPEC, "families": {family: {**{k: [v] for k, v in _point(family).items()}, axis.name: [value]}}})


def test_units_and_order_of_the_axes_are_the_stores() -> None:
    assert {f: [(a.name, a.unit) for a in d.axes] for f, d in FAMILIES.items()} == {
        "polyjet_isotropic": [("m", "1"), ("alpha", "1")],
        "polyjet_anisotropic": [("nu", "1"), ("nv", "1"), ("alpha", "1")],
        "dlp_noise": [("A", "1"), ("B", "1/mm")],
        "dlp_sinusoid": [("lambda_u_um", "um"), ("lambda_v_um", "um")],
        "dlp_ridges": [("pitch_um", "um"), ("inclination_deg", "degree")],
    }
    assert [d.anisotropic for d in FAMILIES.values()] == [False, True, False, True, True]
    assert [d.printer for d in FAMILIES.values()] == ["polyjet"] * 2 + ["dlp"] * 3


def test_one_density_constant_accepted_to_four_decimals_and_built_at_close_packing() -> None:
    from gamut.dome.build import build_dome
    from gamut.ndf import make_ndf
    from gamut.simulate import geometry

    assert geometry.ALPHA_MAX is ALPHA_MAX and ALPHA_MAX == math.pi / (2.0 * math.sqrt(3.0))
    assert not hasattr(geometry, "ALPHA_LIMIT")
    alpha = FAMILIES["polyjet_isotropic"].parameter("alpha")
    assert alpha is FAMILIES["polyjet_anisotropic"].parameter("alpha") and alpha.high == 0.9069 > ALPHA_MAX
    geometry.check_alpha(0.9069)
    for bad in (float(np.nextafter(0.9069, 1.0)), 0.0, math.nan):
        with pytest.raises(InvalidParameterError) as err:
            geometry.check_alpha(bad)
        assert err.value.name == "alpha"
    # 0.9069 is built at close packing: two footprints per cell cover ALPHA_MAX of it
    dome = build_dome(make_ndf("blinn-phong", m=20.0), 40, 1.0, seed=1)
    lx, ly = geometry.lattice_cell(dome, 0.9069)
    assert (lx, ly) == geometry.lattice_cell(dome, ALPHA_MAX)
    assert 2.0 * dome.footprint_area_mm2 / (lx * ly) == pytest.approx(ALPHA_MAX, rel=1e-12)


@pytest.mark.parametrize(("family", "params", "field"), [
    ("dlp_noise", {"A": 1.0, "B": 16.0, "ground": True}, "ground"),
    ("dlp_noise", {"A": 1.0, "B": 16.0, "base_albedo": 0.5}, "base_albedo"),
    ("dlp_noise", {"A": 1.0, "B": 16.0, "orientation_deg": 30.0}, "orientation_deg"),
    ("dlp_sinusoid", {"lambda_u_um": 60.0, "lambda_v_um": 60.0, "orientation_deg": 400.0}, "orientation_deg"),
    ("polyjet_isotropic", {"m": 10.0}, "alpha"),
    ("polyjet_isotropic", {"m": 10.0, "alpha": True}, "alpha"),
    ("polyjet_anisotropic", {"nu": 10.0, "nv": 10.0, "alpha": 0.5, "m": 3.0}, "m"),
])
def test_a_point_is_checked_by_name(family: str, params: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        FAMILIES[family].check(params)
    assert err.value.name == field


def test_importing_the_registry_builds_and_imports_nothing_heavy() -> None:
    import subprocess
    import sys

    heavy = "('scipy', 'gamut.dome', 'gamut.simulate', 'gamut.dlp')"
    code = f"import sys, gamut.families; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=Path(__file__).parents[1])
    assert out.stdout.strip() == "[]"
