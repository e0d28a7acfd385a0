"""Equal-solid-angle hemisphere bins: the maps, the solid angles, the projected solid angles."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.errors import InvalidParameterError
from gamut.simulate.bins import (
    HemisphereGrid,
    directions_to_square,
    disk_to_square,
    square_to_directions,
    square_to_disk,
)


@given(st.floats(-1, 1), st.floats(-1, 1))
@settings(max_examples=300, deadline=None)
def test_concentric_map_round_trip(a, b):
    px, py = square_to_disk(np.array([a]), np.array([b]))
    assert px[0] ** 2 + py[0] ** 2 <= 1 + 1e-12
    a2, b2 = disk_to_square(px, py)
    if max(abs(a), abs(b)) > 1e-9:  # the centre has no azimuth
        assert a2[0] == pytest.approx(a, abs=1e-9)
        assert b2[0] == pytest.approx(b, abs=1e-9)


def test_directions_are_unit_and_round_trip():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-1, 1, (2, 10000))
    w = square_to_directions(a, b)
    assert np.allclose(np.linalg.norm(w, axis=1), 1, atol=1e-12)
    assert np.all(w[:, 2] >= 0)
    a2, b2 = directions_to_square(w)
    assert np.allclose(a2, a, atol=1e-9) and np.allclose(b2, b, atol=1e-9)


@pytest.mark.parametrize("n", [8, 64])
def test_bins_have_equal_solid_angle(n):
    """Uniform directions on the hemisphere fill every bin equally (chi-square, 4 sigma)."""
    grid = HemisphereGrid(n)
    rng = np.random.default_rng(1)
    v = rng.normal(size=(2_000_000, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    counts = np.bincount(grid.bin_index(v), minlength=grid.size)
    expected = len(v) / grid.size
    chi2 = np.sum((counts - expected) ** 2 / expected)
    dof = grid.size - 1
    assert abs(chi2 - dof) < 4 * np.sqrt(2 * dof)
    assert grid.solid_angle * grid.size == pytest.approx(2 * np.pi)


def test_projected_solid_angles_sum_to_pi_and_match_monte_carlo():
    grid = HemisphereGrid(16)
    assert grid.projected_solid_angle.sum() == pytest.approx(np.pi, rel=1e-12)
    # Monte Carlo: E[cos theta 1_k] * 2 pi for uniform hemisphere directions
    rng = np.random.default_rng(2)
    v = rng.normal(size=(4_000_000, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    mc = np.bincount(grid.bin_index(v), v[:, 2], minlength=grid.size) / len(v) * 2 * np.pi
    assert np.allclose(mc, grid.projected_solid_angle, rtol=0.03, atol=2e-4)


def test_subcells_lie_in_their_bin_and_centres_too():
    grid = HemisphereGrid(32)
    sub = grid.subcell_directions(3)
    k = grid.bin_index(sub.reshape(-1, 3)).reshape(grid.size, 9)
    assert np.array_equal(k, np.repeat(np.arange(grid.size)[:, None], 9, axis=1))
    assert np.array_equal(grid.bin_index(grid.centres), np.arange(grid.size))


def test_pole_and_below_horizon():
    grid = HemisphereGrid(64)
    assert grid.bin_index(np.array([0.0, 0.0, -1.0])) == -1
    k = grid.bin_index(np.array([0.0, 0.0, 1.0]))
    assert grid.centres[k, 2] > 0.999


def test_bad_grid_size():
    with pytest.raises(InvalidParameterError, match="bins"):
        HemisphereGrid(2)
