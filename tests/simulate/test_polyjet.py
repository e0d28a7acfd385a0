"""The PolyJet dome lattice: what its simulated BRDF must do (issue 3), and Eq. 1 beside it."""

import numpy as np
import pytest

from gamut.dome import build_dome
from gamut.dome.terrace import facet_planes, section, terraced_dome
from gamut.ndf import make_ndf
from gamut.simulate import HemisphereGrid, Material, incidence_directions, lambert, mirror
from gamut.simulate.fit import fit_table
from gamut.simulate.polyjet import simulate_domes
from gamut.simulate.reference import analytic_table
from gamut.simulate.table import relative_l1

BLACK = Material("black", note="absorbs everything")
WI = incidence_directions([0.0, 30.0])


@pytest.fixture(scope="module")
def domes():
    return {m: build_dome(make_ndf("blinn-phong", m=m), 300, 2.0, seed=0) for m in (10.0, 100.0, 1000.0)}


def test_fitted_exponent_rises_with_the_dome_ndf_exponent(domes):
    fitted = []
    for dome in domes.values():
        r = simulate_domes(dome.ndf, 0.9, mirror(), BLACK, WI, paths=300_000, dome=dome, eq1=False)
        fit = fit_table(r.table, "blinn-phong")
        fitted.append(fit.params["m"])
    assert fitted[0] < fitted[1] < fitted[2]
    # mirror facets reflect with the NDF itself: the fitted exponent is the NDF's within a factor 2
    for m, f in zip(domes, fitted, strict=True):
        assert m / 2 < f < 2 * m


def test_table_tends_to_the_base_as_alpha_goes_to_zero(domes):
    grid = HemisphereGrid(16)
    base = lambert(0.5)
    ref = analytic_table(base, WI, grid)
    diffs = []
    for alpha in (0.3, 0.1, 0.01):
        r = simulate_domes(domes[100.0].ndf, alpha, mirror(), base, WI, paths=400_000, grid=grid, dome=domes[100.0], eq1=False)
        diffs.append(max(relative_l1(r.table.brdf[i], ref[i], grid.projected_solid_angle) for i in range(len(WI))))
    assert diffs[0] > diffs[1] > diffs[2]
    assert diffs[2] < 0.05


def test_eq1_agrees_at_low_density_and_departs_at_high(domes):
    """Eq. 1 neglects the domes shadowing the base and light between domes: exact as alpha -> 0, off at 0.9."""
    grid = HemisphereGrid(16)
    dome = domes[10.0]
    low = simulate_domes(dome.ndf, 0.02, mirror(), lambert(0.5), WI, paths=500_000, grid=grid, dome=dome)
    high = simulate_domes(dome.ndf, 0.9, mirror(), lambert(0.5), WI, paths=500_000, grid=grid, dome=dome)
    assert np.all(low.eq1_difference < 0.03)
    assert np.all(high.eq1_difference > 3 * low.eq1_difference)
    # energy: neither table reflects more than comes in
    for r in (low, high):
        assert np.all(r.table.albedo() <= 1 + 3 * r.table.albedo_stderr())
        assert np.all(r.eq1.albedo() <= 1 + 1e-3)


@pytest.mark.parametrize("alpha", [0.3, 0.9])
def test_density_is_the_covered_fraction(domes, alpha):
    """Black domes on a mirror base, light from the zenith: what comes back is the uncovered fraction, 1 - alpha."""
    dome = domes[10.0]
    r = simulate_domes(dome.ndf, alpha, BLACK, mirror(), incidence_directions([0.0]), paths=400_000, dome=dome, eq1=False)
    assert r.table.albedo()[0] == pytest.approx(1 - alpha, abs=4 * r.table.albedo_stderr()[0] + 5e-4)


def test_eq1_is_exact_for_isolated_domes(domes):
    """Mirror domes over a black base at alpha = 0.01: no dome shadows or lights another, Eq. 1 must match."""
    dome = domes[10.0]
    wi = incidence_directions([45.0, 70.0])
    r = simulate_domes(dome.ndf, 0.01, mirror(), BLACK, wi, paths=2_000_000, dome=dome, grid=HemisphereGrid(16))
    se = np.hypot(r.table.albedo_stderr(), np.sqrt(np.sum((r.eq1.brdf_stderr * r.eq1.grid.projected_solid_angle) ** 2, axis=1)))
    assert np.all(np.abs(r.table.albedo() - r.eq1.albedo()) < 4 * se)
    assert np.all(r.table.albedo() > 0.005)  # the domes do reflect: about alpha of the light


def test_stair_stepped_domes_sharpen_the_lobe(domes):
    """Rouiller et al. 2013: printed (layered) domes gave sharper lobes than simulated smooth ones."""
    wi = incidence_directions([30.0])
    dome = domes[10.0]
    smooth = simulate_domes(dome.ndf, 0.9, mirror(), BLACK, wi, paths=300_000, dome=dome, eq1=False)
    layered = simulate_domes(dome.ndf, 0.9, mirror(), BLACK, wi, paths=300_000, dome=dome, eq1=False, layer_mm=0.016)
    g = smooth.table.grid
    k = int(g.bin_index(np.array([-wi[0, 0], -wi[0, 1], wi[0, 2]])))
    p_smooth = smooth.table.brdf[0, k] * g.projected_solid_angle[k]
    p_layered = layered.table.brdf[0, k] * g.projected_solid_angle[k]
    assert p_layered > 5 * p_smooth
    assert fit_table(layered.table).params["m"] > fit_table(smooth.table).params["m"]


def test_terraced_dome_geometry(domes):
    dome = domes[10.0]
    layer = 0.05
    v, t = terraced_dome(dome, layer)
    # every vertex on a layer boundary, at most half a layer above the dome
    assert np.allclose(np.round(v[:, 2] / layer) * layer, v[:, 2], atol=1e-12)
    assert v[:, 2].max() <= dome.height_mm + layer / 2 + 1e-12
    # faces are terraces (normal +z) or walls (horizontal normal)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n = n[np.linalg.norm(n, axis=1) > 1e-15]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.all(np.isclose(n[:, 2], 1.0) | np.isclose(n[:, 2], 0.0, atol=1e-9))
    # walls face outwards, away from the dome's axis
    area = np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    centre = v[t].mean(axis=1)[area > 1e-15]
    walls = np.isclose(n[:, 2], 0.0, atol=1e-9)
    assert np.all(np.sum(n[walls, :2] * centre[walls, :2], axis=1) > 0)
    # sections shrink with height and the lowest is the footprint (to first order in the layer)
    normals, offsets = facet_planes(dome)
    areas = []
    for z in np.arange(0.5, 6) * layer:
        poly = section(normals, offsets, z)
        x, y = poly[:, 0], poly[:, 1]
        areas.append(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    assert np.all(np.diff(areas) < 0)
    assert areas[0] == pytest.approx(dome.footprint_area_mm2, rel=0.05)
    assert section(normals, offsets, dome.height_mm * 1.01) is None


def test_eq1_model_difference_converges_once_the_noise_is_removed(domes):
    """Eq. 1 is integrated without sampling; the measured L1 falls with paths (noise), the corrected one stays put.

    Mirror domes at alpha = 0.9 over a Lambertian base, where Eq. 1 is off by about 10 % (shadowed base,
    light between domes): at 1e5 and 1e6 paths the corrected differences agree within their errors while the
    plain ones differ by several standard errors.
    """
    from gamut.simulate.polyjet import eq1_table

    dome = domes[10.0]
    grid = HemisphereGrid(32)
    wi = incidence_directions([0.0, 40.0])
    few = simulate_domes(dome.ndf, 0.9, mirror(), lambert(0.5), wi, paths=100_000, grid=grid, dome=dome, seed=2)
    many = simulate_domes(dome.ndf, 0.9, mirror(), lambert(0.5), wi, paths=1_000_000, grid=grid, dome=dome, seed=2)
    a, b = few.eq1_model, many.eq1_model
    assert np.array_equal(few.eq1.brdf, many.eq1.brdf) and not np.any(few.eq1.brdf_stderr)  # no noise in Eq. 1
    se = np.hypot(a.stderr, b.stderr)
    assert np.all(a.raw - b.raw > 3 * se)  # the plain L1 carries the noise
    assert np.all(np.abs(a.corrected - b.corrected) < 2 * se + a.bias_bound)
    assert np.all(np.abs(a.corrected - b.corrected) < 0.5 * (a.raw - b.raw))
    assert np.all(b.noise < a.noise / 2.5)  # the pure-noise L1 falls as 1 / sqrt(paths)
    assert np.all((b.corrected > 0.05) & (b.corrected < 0.2))
    # the bin quadrature has converged: 8 x 8 sub-cells change the table by far less than the model difference
    fine = eq1_table(dome, 0.9, mirror(), lambert(0.5), wi, grid=grid, sub=8)
    w = grid.projected_solid_angle
    assert np.all(np.sum(np.abs(fine.brdf - few.eq1.brdf) * w, axis=1) < 0.1 * b.corrected)
