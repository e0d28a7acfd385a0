"""Spatially varying print jobs (gamut.recipes.svbrdf): per-region patterns and per-region dome lattices in one job."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gamut.dlp import layer_image
from gamut.errors import InvalidParameterError
from gamut.io.layerstack import read_sl1
from gamut.io.png import read_png
from gamut.io.stl import read_stl
from gamut.recipes import dlp_recipe, polyjet_recipe
from gamut.recipes.svbrdf import svbrdf_job

SIZE = (2.0, 1.5)


def assert_same_grey_levels(got: np.ndarray, want: np.ndarray) -> None:
    """Equal grey levels, but where float32 noise rounds to the next level (module notes: ~1 pixel in 500,000)."""
    diff = np.abs(got.astype(np.int64) - want.astype(np.int64))
    assert diff.max() <= 1 and np.count_nonzero(diff) <= 1 + got.size // 50_000


@pytest.fixture(scope="module")
def dlp_recipes():
    return {0: dlp_recipe("dlp_noise", {"A": 3.0, "B": 20.0}, size_mm=(1.0, 1.0), layers=3),
            7: dlp_recipe("dlp_ridges", {"pitch_um": 200.0, "inclination_deg": 5.0}, size_mm=(1.0, 1.0), layers=4)}


def test_each_dlp_region_holds_its_own_single_recipe_layer(dlp_recipes, tmp_path):
    labels = np.zeros((30, 40), dtype=np.int64)
    labels[:, 25:] = 7
    labels[20:, :10] = 7
    job = svbrdf_job(labels, dlp_recipes, size_mm=SIZE, printer="dlp")
    printer = dlp_recipes[0].printer
    assert job.top is not None and job.top.shape == printer.region_px(SIZE)[::-1]
    for label, recipe in dlp_recipes.items():
        single = layer_image(recipe.pattern, printer, job.size_mm).values
        mask = job.grid_labels == label
        assert mask.any() and (~mask).any()
        assert_same_grey_levels(job.top[mask], single[mask])
    # nearest-neighbour resampling: a projector pixel's centre in map column c >= 25 is label 7
    x = (np.arange(job.top.shape[1]) + 0.5) * printer.pitch_um / 1000.0
    assert np.all(job.grid_labels[0, x > 25 * SIZE[0] / 40 + 1e-9] == 7)
    assert np.all(job.grid_labels[0, x < 25 * SIZE[0] / 40 - 1e-9] == 0)
    paths = job.write_files(tmp_path)
    assert set(paths) == {"layer.png", "stack.zip", "job.json"}
    np.testing.assert_array_equal(read_png(paths["layer.png"]).values, job.top)
    archive = read_sl1(paths["stack.zip"])
    assert len(archive.layers) == 4  # the most layers of the recipes
    assert np.count_nonzero(archive.layers[0] == 255) == job.top.size
    assert np.array_equal(np.sort(archive.layers[-1][archive.layers[0] == 255]), np.sort(job.top.ravel()))
    meta = json.loads(paths["job.json"].read_text())
    assert {r["label"]: r["pixels"] for r in meta["regions"]} == {0: int((labels == 0).sum()), 7: int((labels == 7).sum())}


def test_a_label_without_a_recipe_is_refused_naming_it(dlp_recipes):
    labels = np.array([[0, 7], [3, 0]])
    with pytest.raises(InvalidParameterError) as info:
        svbrdf_job(labels, dlp_recipes, size_mm=SIZE, printer="dlp")
    assert info.value.name == "recipes.3"
    with pytest.raises(InvalidParameterError) as info:
        svbrdf_job(np.zeros((2, 2), int), dlp_recipes, size_mm=SIZE, printer="polyjet")
    assert info.value.name == "recipes.0"
    with pytest.raises(InvalidParameterError) as info:
        svbrdf_job(np.zeros((2, 2), int), dlp_recipes, size_mm=(0.0, 1.0), printer="dlp")
    assert info.value.name == "size_mm"


def test_polyjet_regions_are_covered_at_their_own_density(tmp_path):
    recipes = {1: polyjet_recipe("polyjet_isotropic", {"m": 20.0, "alpha": 0.3}, facets=60, radius_mm=1.0),
               2: polyjet_recipe("polyjet_isotropic", {"m": 100.0, "alpha": 0.8}, facets=60, radius_mm=1.0)}
    size = (40.0, 30.0)
    labels = np.ones((30, 40), dtype=np.int64)
    labels[:, 20:] = 2  # two 20 x 30 mm halves
    job = svbrdf_job(labels, recipes, size_mm=size, printer="polyjet")
    assert job.centres_mm is not None and job.dome_labels is not None
    for label, recipe in recipes.items():
        ax, ay = recipe.dome.footprint_extent_mm
        pts = job.centres_mm[job.dome_labels == label]
        # every dome's axis lies in its region, its footprint on the plate
        assert np.all(pts[:, 0] - ax >= 0) and np.all(pts[:, 0] + ax <= size[0]) and np.all(pts[:, 1] + ay <= size[1])
        assert np.all((pts[:, 0] >= 20.0) == (label == 2))
        # covered fraction = alpha, less the edge bands the module docstring bounds: perimeter (ax + max(Lx, Ly)) / area
        band = 2 * (20.0 + 30.0) * (max(ax, ay) + max(recipe.cell_mm)) / (20.0 * 30.0)
        covered = job.covered_fraction(label)
        assert recipe.alpha * (1 - band) <= covered <= recipe.alpha * (1 + 0.5 * band)
        # the deficit is the edge band: the interior (axes more than a cell from every edge) has exactly the lattice density
        lx, ly = recipe.cell_mm
        x0 = 20.0 if label == 2 else 0.0
        x, y = pts[:, 0], pts[:, 1]
        inner = pts[(x > x0 + 2 * lx) & (x < x0 + 20.0 - 2 * lx) & (y > 2 * ly) & (y < 30 - 2 * ly)]
        area = (20.0 - 4 * lx) * (30.0 - 4 * ly)
        rel = 2 * (lx / 20 + ly / 30) + 0.05
        assert len(inner) * recipe.dome.footprint_area_mm2 / area == pytest.approx(recipe.alpha, rel=rel)
    paths = job.write_files(tmp_path)
    verts, tris = read_stl(paths["job.stl"])
    per_dome = {k: len(r.dome.triangles) for k, r in recipes.items()}
    assert len(tris) == 12 + sum(per_dome[int(k)] for k in job.dome_labels)
    assert verts[:, 2].min() == pytest.approx(0.0) and verts[:, 0].max() <= size[0] + 1e-9
    placement = json.loads(paths["placement.json"].read_text())
    assert len(placement["domes"]) == len(job.centres_mm)
    assert {r["label"] for r in placement["regions"]} == {1, 2}
