"""The BRDF of DLP greyscale microstructure (issue 4 item 4): what the lobes must do."""

import numpy as np
import pytest

from gamut.dlp.patterns import make_pattern
from gamut.simulate import HemisphereGrid, incidence_directions
from gamut.simulate.dlp import simulate_dlp
from gamut.simulate.table import lobe_widths

GRID = HemisphereGrid(32)
WI = incidence_directions([0.0])


def widths(pattern, ground=True, size=(1.5, 1.5)):
    table = simulate_dlp(pattern, WI, size_mm=size, ground=ground, paths=300_000, grid=GRID)
    assert np.all(table.albedo() <= 1 + 3 * table.albedo_stderr())
    return lobe_widths(table.brdf[0], GRID), table


def test_noise_lobes_widen_as_the_amplitude_grows():
    spread = [np.mean(widths(make_pattern("noise", amplitude=a, frequency=32.0))[0]) for a in (0.25, 1.0, 3.0)]
    assert spread[0] < spread[1] < spread[2]


def test_resin_reflects_about_four_percent_at_normal_incidence():
    """A smooth resin top (index 1.5) reflects ((1.5 - 1) / (1.5 + 1))^2 = 4 % at normal incidence; a gently rough one
    about as much."""
    _, table = widths(make_pattern("noise", amplitude=0.25, frequency=16.0), ground=False)
    assert table.albedo()[0] == pytest.approx(0.04, abs=0.003)
    assert table.attrs["pattern"] == "noise" and table.attrs["sa_um"] > 0


@pytest.mark.parametrize(("lu", "lv"), [(150.0, 50.0), (50.0, 150.0)])
def test_sinusoid_with_unequal_wavelengths_gives_an_anisotropic_lobe(lu, lv):
    (wu, wv), _ = widths(make_pattern("sinusoid", lambda_u_um=lu, lambda_v_um=lv), ground=False)
    # the shorter wavelength has the steeper slopes: the lobe is wider across it
    if lv < lu:
        assert wv > 1.3 * wu
    else:
        assert wu > 1.3 * wv


@pytest.mark.parametrize("orientation_deg", [0.0, 90.0])
def test_ridges_reflect_at_twice_their_inclination_across_their_direction(orientation_deg):
    """Symmetric ridges with facets inclined by beta send normal-incidence light to theta_o = 2 beta, across the ridges."""
    pattern = make_pattern("ridges", pitch_um=100.0, inclination=np.radians(10.0), orientation=np.radians(orientation_deg))
    table = simulate_dlp(pattern, WI, size_mm=(0.8, 0.8), supersample=4, ground=False, paths=300_000, grid=GRID)
    wu, wv = lobe_widths(table.brdf[0], GRID)
    across, along = (wu, wv) if orientation_deg == 0.0 else (wv, wu)
    assert along < 0.02 < 0.2 < across  # the lobe is a line across the ridges
    axis = 0 if orientation_deg == 0.0 else 1
    p = table.brdf[0] * GRID.projected_solid_angle
    mean_abs = p @ np.abs(GRID.centres[:, axis]) / p.sum()
    # single specular bounce off the printed facets: wo = 2 (n.z) n - z, every grid triangle the same projected area
    from gamut.dlp.printer import DLPPrinter
    from gamut.dlp.surface import printed_surface
    from gamut.simulate import heightfield_tile, mirror

    hf = printed_surface(pattern, DLPPrinter(), (0.8, 0.8), supersample=4, ground=False)
    n = heightfield_tile(hf.heights_um, hf.spacing_um, mirror()).face_normals()
    expected = np.mean(np.abs(2 * n[:, 2] * n[:, axis]))
    assert mean_abs == pytest.approx(expected, abs=0.01)  # the bins' centres quantise to about a third of a bin
    # and the printed facets are the asked ones, up to the rounded apexes and valleys of the pixel grid
    assert mean_abs == pytest.approx(np.sin(np.radians(20.0)), abs=0.03)
