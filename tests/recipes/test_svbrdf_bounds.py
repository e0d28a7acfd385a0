"""The bounds of a spatially varying job (gamut.recipes.svbrdf): footprint, triangles, labels, checked before the work."""

from __future__ import annotations

import time

import numpy as np
import pytest

from gamut.dlp import DLPPrinter
from gamut.errors import InvalidParameterError
from gamut.io.stl import read_stl
from gamut.recipes import polyjet_recipe
from gamut.recipes.svbrdf import (
    MAX_LABELS,
    MAX_TRIANGLES,
    POLYJET_TRAY_MM,
    check_footprint,
    footprint_limit_mm,
    svbrdf_job,
)


@pytest.fixture(scope="module")
def dense():
    """The densest default dome lattice (alpha 0.9, the profile's 2 mm dome of 3992 triangles)."""
    return polyjet_recipe("polyjet_isotropic", {"m": 30.0, "alpha": 0.9})


def test_the_footprint_limits_are_the_tray_and_the_projector_frame():
    assert POLYJET_TRAY_MM == (490.0, 390.0)  # Stratasys Objet500 Connex, net build size
    assert footprint_limit_mm("polyjet") == POLYJET_TRAY_MM
    assert footprint_limit_mm("dlp") == pytest.approx((2560 * 15.08e-3, 1600 * 15.08e-3))  # the 2x lens's frame
    assert footprint_limit_mm("dlp", DLPPrinter(lens="1x")) == pytest.approx((2560 * 7.54e-3, 1600 * 7.54e-3))
    check_footprint("polyjet", (490.0, 390.0))
    for printer, size in (("polyjet", (490.5, 10.0)), ("polyjet", (10.0, 391.0)), ("dlp", (38.7, 1.0))):
        with pytest.raises(InvalidParameterError, match="is larger than") as info:
            check_footprint(printer, size)
        assert info.value.name == "size_mm"


def test_a_large_polyjet_footprint_is_refused_before_any_mesh_is_made(dense):
    # the reported request: 300 x 300 mm from a 1 x 1 map (6438 domes, 25.7 M triangles, a 1.3 GB STL)
    start = time.perf_counter()
    with pytest.raises(InvalidParameterError, match="6438 domes, 25700508 triangles") as info:
        svbrdf_job(np.zeros((1, 1), np.int64), {0: dense}, size_mm=(300.0, 300.0), printer="polyjet")
    assert info.value.name == "size_mm"
    assert time.perf_counter() - start < 1.0
    with pytest.raises(InvalidParameterError, match="PolyJet tray"):
        svbrdf_job(np.zeros((1, 1), np.int64), {0: dense}, size_mm=(500.0, 5.0), printer="polyjet")


def test_the_largest_allowed_polyjet_job_is_a_bounded_stl(dense, tmp_path):
    job = svbrdf_job(np.zeros((1, 1), np.int64), {0: dense}, size_mm=(61.0, 61.0), printer="polyjet")
    assert job.dome_labels is not None
    triangles = 12 + len(job.dome_labels) * len(dense.dome.triangles)
    assert 0.95 * MAX_TRIANGLES < triangles <= MAX_TRIANGLES
    paths = job.write_files(tmp_path)
    assert paths["job.stl"].stat().st_size == 84 + 50 * triangles <= 50_000_084  # binary STL: header, count, 50 B each
    assert len(read_stl(paths["job.stl"])[1]) == triangles
    with pytest.raises(InvalidParameterError, match="more than a job may have") as info:
        svbrdf_job(np.zeros((1, 1), np.int64), {0: dense}, size_mm=(62.0, 62.0), printer="polyjet")
    assert info.value.name == "size_mm"


def test_a_map_of_more_labels_than_a_job_takes_is_refused(dense):
    labels = np.arange(MAX_LABELS + 1, dtype=np.int64).reshape(1, -1)
    recipes = dict.fromkeys(range(MAX_LABELS + 1), dense)
    with pytest.raises(InvalidParameterError, match=f"{MAX_LABELS + 1} distinct labels") as info:
        svbrdf_job(labels, recipes, size_mm=(20.0, 20.0), printer="polyjet")
    assert info.value.name == "labels"
