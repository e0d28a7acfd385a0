"""Lobe plots: the curve lands where the lobe is (a mirror-side peak for a glossy lobe, a semicircle for Lambert)."""

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match import BlinnPhongTarget, target_table
from gamut.plot import COLOURS, in_plane_values, lobe_plot
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.gonio import incidence_directions

GRID = HemisphereGrid(32)


def test_lambert_in_plane_is_kd_cos_over_pi():
    wi = incidence_directions([30.0])
    table = np.full((1, GRID.size), 0.5 / np.pi)
    theta, v = in_plane_values(table[0], wi[0], GRID)
    np.testing.assert_allclose(v, 0.5 / np.pi * np.cos(theta), rtol=1e-12)


def test_glossy_peak_is_drawn_on_the_mirror_side_at_the_mirror_angle():
    wi = incidence_directions([40.0])
    lobe = target_table(BlinnPhongTarget(kd=0.0, ks=0.5, m=300.0), wi, GRID)
    theta, v = in_plane_values(lobe[0], wi[0], GRID)
    # a bin spans about 2.8 degrees at 32 x 32 and the cos factor pulls the f cos peak 0.6 degrees toward the normal
    assert abs(np.degrees(theta[np.argmax(v)]) - 40.0) <= 5.0
    img = lobe_plot(GRID, wi, [lobe], panel=200)
    assert img.shape == (112, 200, 3) and img.dtype == np.uint8
    ys, xs = np.nonzero(np.all(img == COLOURS[0], axis=-1))
    tip = np.argmax(np.hypot(xs - 100, 108 - ys))  # the curve's farthest pixel from the origin (100, 108)
    angle = np.degrees(np.arctan2(xs[tip] - 100, 108 - ys[tip]))
    assert abs(angle - 40.0) <= 6.0 and xs[tip] > 100  # right of the normal: the mirror side


def test_two_tables_two_colours_and_bad_input():
    wi = incidence_directions([0.0, 60.0])
    a = np.full((2, GRID.size), 0.1)
    img = lobe_plot(GRID, wi, [a, 2 * a], panel=64)
    assert img.shape == (44, 128, 3)
    for colour in COLOURS[:2]:
        assert np.any(np.all(img == colour, axis=-1))
    with pytest.raises(InvalidParameterError, match="rows"):
        lobe_plot(GRID, wi, [a[:1]])
    with pytest.raises(InvalidParameterError, match="panel"):
        lobe_plot(GRID, wi, [a], panel=8)
