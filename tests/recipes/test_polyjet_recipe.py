"""PolyJet recipes: the dome is the simulated one and follows its NDF, the lattice packs at alpha, the files print."""

import json
import math
import zipfile

import numpy as np
import pytest
import trimesh

from gamut.dome import build_dome
from gamut.dome.quality import ks_cos_theta
from gamut.errors import InvalidParameterError
from gamut.io import read_3mf, read_stl
from gamut.ndf import make_ndf
from gamut.recipes import make_recipe, polyjet_recipe
from gamut.simulate.geometry import ALPHA_MAX
from workers.layout import dome_seed

FACETS = 150


@pytest.fixture(scope="module")
def iso():
    return polyjet_recipe("polyjet_isotropic", {"m": 20.0, "alpha": 0.5}, facets=FACETS, seed=3)


@pytest.fixture(scope="module")
def iso_files(iso, tmp_path_factory):
    return iso.write_files(tmp_path_factory.mktemp("iso"))


def _moments(ndf):
    """E[cos theta] and E[cos^2 theta] of the per-solid-angle density, from its CDF: E[g] = g(1) - int g'(mu) F(mu) dmu."""
    x, w = np.polynomial.legendre.leggauss(400)
    mu, w = 0.5 * (x + 1.0), 0.5 * w
    f = ndf.cdf_cos_theta(mu)
    return 1.0 - np.sum(w * f), 1.0 - np.sum(w * 2.0 * mu * f)


@pytest.mark.parametrize(("family", "params"), [
    ("polyjet_isotropic", {"m": 20.0}),
    ("polyjet_anisotropic", {"nu": 10.0, "nv": 100.0}),
])
def test_dome_mesh_normals_follow_the_ndf(family, params, tmp_path):
    recipe = polyjet_recipe(family, {**params, "alpha": 0.4}, facets=FACETS)
    paths = recipe.write_files(tmp_path)
    mesh = trimesh.load(paths["dome.stl"], file_type="stl")
    up = mesh.face_normals[:, 2] > 1e-9
    cos, area = mesh.face_normals[up, 2], mesh.area_faces[up]
    mean = np.sum(area * cos) / np.sum(area)
    ndf = make_ndf(recipe.ndf, **params)
    m1, m2 = _moments(ndf)
    if family == "polyjet_isotropic":  # closed form for cos theta = u^(1/(m+1))
        m = params["m"]
        assert m1 == pytest.approx((m + 1) / (m + 2), rel=1e-12)
        assert m2 == pytest.approx((m + 1) / (m + 3), rel=1e-12)
    # equal-area facets: the area-weighted mean of cos theta estimates the density's mean; blue-noise normals are
    # at least as well stratified as i.i.d. draws, whose mean has standard error sqrt(var / N): allow 3 of them
    stderr = math.sqrt((m2 - m1**2) / FACETS)
    assert abs(mean - m1) < 3.0 * stderr
    # and the area-weighted distribution passes the KS test at 5 % (critical value 1.36 / sqrt(N)) on the written mesh
    v = np.asarray(mesh.vertices)
    assert ks_cos_theta(v, np.asarray(mesh.faces), ndf) < 1.36 / math.sqrt(FACETS)
    q = recipe.quality
    assert q["area_cv"] <= 0.01 and q["vanished_facets"] == 0 and q["watertight"] is True
    assert q["facets"] == FACETS


def test_recipe_rebuilds_the_simulated_dome(tmp_path):
    ndf_params = {"m": 20.0}
    seed = dome_seed(7, "polyjet_isotropic", ndf_params)  # what the sweep seeds this NDF's dome with
    recipe = polyjet_recipe("polyjet_isotropic", {**ndf_params, "alpha": 0.3}, facets=FACETS, radius_mm=1.5, seed=seed)
    ref = build_dome(make_ndf("blinn-phong", m=20.0), FACETS, 1.5, seed=seed)
    np.testing.assert_array_equal(recipe.dome.vertices, ref.vertices)
    np.testing.assert_array_equal(recipe.dome.triangles, ref.triangles)
    np.testing.assert_array_equal(recipe.dome.normals, ref.normals)
    corners, _ = read_stl(recipe.write_files(tmp_path)["dome.stl"])
    np.testing.assert_array_equal(corners, ref.vertices[ref.triangles].astype(np.float32))
    other = build_dome(make_ndf("blinn-phong", m=20.0), FACETS, 1.5, seed=seed + 1)
    assert not np.array_equal(other.normals, recipe.dome.normals)  # the seed matters, so the check above has teeth


@pytest.mark.parametrize("alpha", [0.2, 0.6, 0.9069])
def test_lattice_spacing_satisfies_the_hex_packing_identity(alpha):
    recipe = polyjet_recipe("polyjet_isotropic", {"m": 20.0, "alpha": alpha}, facets=60)
    lx, ly = recipe.cell_mm
    a_fp = recipe.dome.footprint_area_mm2
    built = min(alpha, ALPHA_MAX)
    assert 2.0 * a_fp / (lx * ly) == pytest.approx(built, rel=1e-12)
    # in coordinates scaled by the footprint's half-widths the lattice is exactly regular hexagonal:
    # both lattice vectors (Lx, 0) and (Lx/2, Ly/2) have the same length d
    ax, ay = recipe.dome.footprint_extent_mm
    d1, d2 = lx / ax, math.hypot(0.5 * lx / ax, 0.5 * ly / ay)
    assert d1 == pytest.approx(d2, rel=1e-12)
    # and for this (nearly round) footprint the spacing obeys alpha = A_fp / ((sqrt 3 / 2) d^2) up to its out-of-roundness
    d = recipe.spacing_mm
    assert d == pytest.approx(min(lx, math.hypot(lx / 2, ly / 2)), rel=1e-12)
    assert a_fp / (math.sqrt(3.0) / 2.0 * d**2) == pytest.approx(built, rel=2.0 * abs(ax / ay - 1.0))
    lattice = recipe.to_dict()["lattice"]
    assert lattice["spacing_mm"] == d and lattice["cell_mm"] == [lx, ly]


def _tile_checks(recipe, path):
    mesh = trimesh.load(path, file_type="stl")
    layout = recipe.tile
    w, h = layout.size_mm
    lx, ly = recipe.cell_mm
    nx, ny = layout.cells
    # a whole number of cells, the nearest to 20 mm along each axis
    assert w == pytest.approx(nx * lx) and h == pytest.approx(ny * ly)
    assert abs(w - 20.0) <= lx / 2 + 1e-9 and abs(h - 20.0) <= ly / 2 + 1e-9
    # mm: plate bottom on z = 0, 1 mm plate, domes on top, nothing outside the plate's rectangle (float32 STL)
    top = 1.0 + recipe.dome.height_mm
    np.testing.assert_allclose(mesh.bounds, [[0.0, 0.0, 0.0], [w, h, top]], atol=1e-5)
    assert b"mm" in path.read_bytes()[:80]
    _one_solid(mesh)
    # covered fraction: the plate's top face left exposed between the domes is 1 - alpha of the plate; the pieces clipped
    # at the edges add up to whole domes (one period of the lattice), so the covered part is alpha itself (float32 STL)
    exposed = (mesh.face_normals[:, 2] > 1.0 - 1e-9) & (np.abs(mesh.triangles_center[:, 2] - 1.0) < 1e-5)
    covered = 1.0 - mesh.area_faces[exposed].sum() / (w * h)
    built = min(recipe.alpha, ALPHA_MAX)
    assert covered == pytest.approx(built, rel=1e-5)
    # the union adds the domes' volume to the plate's: pieces clipped at the edges add up to whole domes
    dome_volume = trimesh.Trimesh(recipe.dome.vertices, recipe.dome.triangles).volume
    assert mesh.volume == pytest.approx(w * h * 1.0 + 2 * nx * ny * dome_volume, rel=1e-5)
    # the whole domes alone cover less: alpha minus the clipped edge pieces (2 nx ny dome equivalents in all)
    whole = int(np.count_nonzero(~layout.clipped))
    assert whole * recipe.dome.footprint_area_mm2 / (w * h) == pytest.approx(built * whole / (2 * nx * ny), rel=1e-12)
    assert whole < 2 * nx * ny


def test_tile_is_whole_cells_of_closed_shells_covering_alpha(iso, iso_files):
    _tile_checks(iso, iso_files["tile.stl"])


def test_tile_at_the_densest_packing(tmp_path):
    recipe = polyjet_recipe("polyjet_anisotropic", {"nu": 10.0, "nv": 100.0, "alpha": 0.9069}, facets=60, tile_mm=10.0)
    path = recipe.write_files(tmp_path)["tile.stl"]
    mesh = trimesh.load(path, file_type="stl")
    layout = recipe.tile
    w, h = layout.size_mm
    assert abs(w - 10.0) <= recipe.cell_mm[0] / 2 and abs(h - 10.0) <= recipe.cell_mm[1] / 2
    _one_solid(mesh)
    # neighbouring footprints overlap by about 3e-4 of the cell at the densest packing: the union fuses them
    exposed = (mesh.face_normals[:, 2] > 1.0 - 1e-9) & (np.abs(mesh.triangles_center[:, 2] - 1.0) < 1e-5)
    assert 1.0 - mesh.area_faces[exposed].sum() / (w * h) == pytest.approx(ALPHA_MAX, abs=1e-3)


def _one_solid(mesh):
    """One printable body: a single connected, watertight, consistently wound shell of positive volume, genus 0."""
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume and mesh.volume > 0
    assert mesh.euler_number == 2


def test_dome_files_parse_in_millimetres(iso, iso_files):
    mesh = trimesh.load(iso_files["dome.stl"], file_type="stl")
    assert mesh.is_watertight and mesh.volume > 0
    r = iso.dome.radius_mm
    np.testing.assert_allclose(mesh.bounds[0], [-iso.dome.footprint_extent_mm[0], -iso.dome.footprint_extent_mm[1], 0.0],
                               atol=1e-6)
    assert np.max(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1])) == pytest.approx(r, rel=1e-6)
    assert mesh.bounds[1][2] == pytest.approx(iso.dome.height_mm, rel=1e-6)
    with zipfile.ZipFile(iso_files["dome.3mf"]) as zf:
        assert {"[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"} <= set(zf.namelist())
        assert b'unit="millimeter"' in zf.read("3D/3dmodel.model")
    v, t, unit = read_3mf(iso_files["dome.3mf"])
    assert unit == "millimeter"
    np.testing.assert_allclose(v, iso.dome.vertices, rtol=1e-8, atol=1e-9)
    assert trimesh.Trimesh(v, t, process=False).is_watertight
    saved = json.loads(iso_files["recipe.json"].read_text())
    assert saved == json.loads(json.dumps(iso.to_dict()))
    assert saved["alpha"] == 0.5 and saved["ndf"] == {"model": "blinn-phong", "m": 20.0}
    assert saved["dome"]["facets"] == FACETS and saved["dome"]["radius_mm"] == pytest.approx(2.0)


def test_materials_carry_the_base_albedo_of_a_coloured_profile():
    recipe = make_recipe("polyjet", "polyjet_isotropic", {"m": 20.0, "alpha": 0.5, "base_albedo": 0.3},
                         profile="polyjet-clear", facets=24)
    assert recipe.base_albedo == 0.3
    assert recipe.materials["base"].kd == 0.3 and recipe.materials["dome"].clear  # clear domes over the coloured base
    d = recipe.to_dict()
    assert d["materials"]["base"]["kd"] == 0.3 and d["base_albedo"] == 0.3 and d["profile"] == "polyjet-clear"
    default = polyjet_recipe("polyjet_isotropic", {"m": 20.0, "alpha": 0.5}, profile="polyjet-clear", facets=24)
    assert default.base_albedo == 0.5 and default.materials["base"].kd == 0.5  # the profile's default
    black = polyjet_recipe("polyjet_isotropic", {"m": 20.0, "alpha": 0.5}, facets=24)
    assert black.base_albedo is None and black.materials["dome"].lobes  # glossy black domes
    with pytest.raises(InvalidParameterError) as err:
        polyjet_recipe("polyjet_isotropic", {"m": 20.0, "alpha": 0.5, "base_albedo": 0.3}, profile="polyjet-black")
    assert err.value.name == "base_albedo"


@pytest.mark.parametrize(("family", "params", "options", "field"), [
    ("polyjet_isotropic", {"m": 20.0}, {}, "alpha"),
    ("polyjet_isotropic", {"m": 20.0, "alpha": 0.95}, {}, "alpha"),
    ("polyjet_isotropic", {"m": 20.0, "alpha": 0.5, "nu": 3.0}, {}, "nu"),
    ("polyjet_anisotropic", {"nu": 10.0, "alpha": 0.5}, {}, "nv"),
    ("polyjet_isotropic", {"m": -1.0, "alpha": 0.5}, {}, "m"),
    ("polyjet_isotropic", {"m": "glossy", "alpha": 0.5}, {}, "m"),
    ("polyjet_isotropic", {"m": 20.0, "alpha": 0.5}, {"profile": "dlp"}, "profile"),
    ("polyjet_isotropic", {"m": 20.0, "alpha": 0.5}, {"facets": 3}, "facets"),
    ("polyjet_isotropic", {"m": 20.0, "alpha": 0.5}, {"tile_mm": 0.0}, "tile_mm"),
    ("dlp_noise", {"A": 1.0, "B": 32.0}, {}, "family"),
])
def test_bad_parameters_are_refused_by_name(family, params, options, field):
    with pytest.raises(InvalidParameterError) as err:
        make_recipe("polyjet", family, params, **options)
    assert err.value.name == field


def test_unknown_printer_is_refused():
    with pytest.raises(InvalidParameterError) as err:
        make_recipe("fdm", "polyjet_isotropic", {"m": 20.0, "alpha": 0.5})
    assert err.value.name == "printer"
