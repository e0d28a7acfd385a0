"""Lobe figures: slices land where the lobe is, one scale for all panels, units and legends a reader needs."""

import io

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match import BlinnPhongTarget, target_table
from gamut.plot import lobe_figure, polar_figure, slice_directions, slice_values
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.gonio import incidence_directions

GRID = HemisphereGrid(32)


def test_lambert_slices_are_kd_over_pi_everywhere():
    wi = incidence_directions([30.0])
    table = np.full((1, GRID.size), 0.5 / np.pi)
    for plane in ("in", "cross"):
        theta, f = slice_values(table[0], wi[0], GRID, plane)
        np.testing.assert_allclose(f, 0.5 / np.pi, rtol=1e-12)
        assert theta.min() > -90.0 and theta.max() < 90.0


def test_slice_directions_are_unit_and_span_the_right_planes():
    wi = incidence_directions([40.0], [30.0])[0]
    t, d = slice_directions(wi, "in")
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    normal_of_plane = np.cross(wi, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(d @ normal_of_plane, 0.0, atol=1e-12)  # in the plane of incidence
    mirror = np.array([-wi[0], -wi[1], wi[2]])
    assert np.allclose(d[np.argmin(np.abs(np.degrees(t) - 40.0))], mirror, atol=0.02)  # theta_o = theta_i on the mirror side
    t, d = slice_directions(wi, "cross")
    assert np.all(d[:, 2] > 0)
    np.testing.assert_allclose(d[np.argmin(np.abs(t))], mirror, atol=1e-2)  # angle 0 is the mirror direction
    with pytest.raises(InvalidParameterError, match="plane"):
        slice_directions(wi, "diagonal")


def test_glossy_peak_at_the_mirror_angle_in_plane_and_centred_across():
    wi = incidence_directions([40.0])
    lobe = target_table(BlinnPhongTarget(kd=0.0, ks=0.5, m=300.0), wi, GRID)
    theta, f = slice_values(lobe[0], wi[0], GRID, "in")
    assert abs(theta[np.argmax(f)] - 40.0) <= 4.0  # a bin spans about 2.8 degrees at 32 x 32
    x, g = slice_values(lobe[0], wi[0], GRID, "cross")
    assert abs(x[np.argmax(g)]) <= 4.0
    assert g.max() == pytest.approx(f.max(), rel=1e-12)  # both slices pass through the mirror bin


def _figure_lines(fig):
    return [(ax, line) for ax in fig.axes for line in ax.get_lines() if line.get_label() in ("target", "match")]


def test_lobe_figure_draws_both_tables_per_incidence_on_one_scale():
    wi = incidence_directions([0.0, 60.0])
    target = target_table(BlinnPhongTarget(kd=0.3, ks=0.2, m=200.0), wi, GRID)
    match = target_table(BlinnPhongTarget(kd=0.25, ks=0.25, m=120.0), wi, GRID)
    fig = lobe_figure(GRID, wi, [target, match], caption="error 0.0077 (log metric); limits: none")
    panels = [ax for ax in fig.axes if ax.get_lines()]
    assert len(panels) == 4  # 2 incidences x (in plane, across)
    assert len({ax.get_ylim() for ax in panels}) == 1 and panels[0].get_yscale() == "log"  # one scale
    assert all(ax.get_ylabel() in ("f [1/sr]", "") for ax in panels) and panels[0].get_ylabel() == "f [1/sr]"
    assert all("deg" in ax.get_xlabel() for ax in panels)
    assert [ax.get_title().split(":")[0] for ax in panels] == ["θi = 0°, φi = 0°"] * 2 + ["θi = 60°, φi = 0°"] * 2
    lines = _figure_lines(fig)
    assert len(lines) == 8
    # the drawn data are the tables' values: the in-plane target curve at 60 degrees peaks at the mirror angle
    ax60 = panels[2]
    curve = next(line for line in ax60.get_lines() if line.get_label() == "target")
    assert abs(curve.get_xdata()[np.argmax(curve.get_ydata())] - 60.0) <= 4.0
    ylo, yhi = panels[0].get_ylim()
    assert ylo <= 0.25 / np.pi * 0.99 and yhi >= target.max()  # the diffuse floor and the peak are both on the scale
    assert any("0.0077" in t.get_text() for t in fig.texts)
    assert fig.legends and [t.get_text() for t in fig.legends[0].get_texts()] == ["target", "match"]
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


def test_polar_figure_one_colour_scale_and_the_peak_at_the_mirror():
    wi = incidence_directions([30.0])
    target = target_table(BlinnPhongTarget(kd=0.1, ks=0.5, m=300.0), wi, GRID)
    fig = polar_figure(GRID, wi, [target, 0.5 * target])
    images = [im for ax in fig.axes for im in ax.get_images()]
    assert len(images) == 2
    assert images[0].norm.vmin == images[1].norm.vmin and images[0].norm.vmax == images[1].norm.vmax
    data = np.ma.filled(images[0].get_array(), np.nan)
    iy, ix = np.unravel_index(np.nanargmax(data), data.shape)
    res = data.shape[0]
    x, y = (ix + 0.5) / res * 2 - 1, (iy + 0.5) / res * 2 - 1
    # the mirror of wi = (sin 30, 0, cos 30) is at phi = 180 degrees, disk radius sqrt(1 - cos 30) = 0.366
    assert x == pytest.approx(-np.sqrt(1 - np.cos(np.radians(30.0))), abs=0.08) and abs(y) < 0.08
    assert any("1/sr" in ax.get_ylabel() for ax in fig.axes)  # the colour bar's label


def test_bad_input_is_refused_naming_it():
    wi = incidence_directions([0.0, 60.0])
    a = np.full((2, GRID.size), 0.1)
    with pytest.raises(InvalidParameterError, match="tables"):
        lobe_figure(GRID, wi, [a[:1], a])
    with pytest.raises(InvalidParameterError, match="labels"):
        lobe_figure(GRID, wi, [a], labels=("target", "match"))
    with pytest.raises(InvalidParameterError, match="scale"):
        lobe_figure(GRID, wi, [a, a], scale="sqrt")
