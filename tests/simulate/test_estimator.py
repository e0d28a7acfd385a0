"""The first-event splitting estimator with visibility rays (gamut.simulate.gonio, "Splitting").

Real Mitsuba 3 ray tracing on dome lattices with real occlusion: the estimator agrees with plain path tracing
(splits = 1) bin by bin within the combined standard errors, its stated standard error is the spread over
independent seeds, no contribution and no table value is ever negative, energy is conserved, and at the
default splits it cuts the variance at least tenfold.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.dome import Dome, build_dome
from gamut.ndf import make_ndf
from gamut.profiles import load_profile
from gamut.simulate import HemisphereGrid, dome_lattice_tile, incidence_directions, lambert, simulate_brdf
from gamut.simulate.geometry import Tile
from gamut.simulate.gonio import DEFAULT_SPLITS, stream_seed
from gamut.simulate.kernel import SceneKernel
from gamut.simulate.materials import Material, blinn_phong, clear_dielectric

CLOSE_PACKED = 0.9069  # the densest hexagonal lattice: the most shadowing and inter-reflection
GRID = HemisphereGrid(16)


@cache
def dome(m: float, facets: int = 200) -> Dome:
    return build_dome(make_ndf("blinn-phong", m=m), facets, 2.0)


@cache
def polyjet_tile(m: float, alpha: float = CLOSE_PACKED) -> Tile:
    mats = load_profile("polyjet-black").materials()
    return dome_lattice_tile(dome(m), alpha, mats["dome"], mats["base"])


def z_scores(a, b, min_rel=0.25):
    """Bin-wise (a - b) / combined standard error over bins both estimate with relative error below ``min_rel``."""
    se = np.hypot(a.brdf_stderr, b.brdf_stderr)
    mean = 0.5 * (a.brdf + b.brdf)
    ok = (a.brdf_stderr > 0) & (b.brdf_stderr > 0) & (a.brdf_stderr < min_rel * mean) & (b.brdf_stderr < min_rel * mean)
    return ((a.brdf - b.brdf) / np.where(ok, se, 1.0))[ok]


OTHER_DOMES = {"white": lambert(1.0), "clear": clear_dielectric(1.5)}


@pytest.mark.parametrize(("m", "domes"), [(10.0, "polyjet-black"), (1000.0, "polyjet-black"), (10.0, "white"), (10.0, "clear")],
                         ids=["m10-polyjet-black", "m1000-polyjet-black", "m10-white-on-grey", "m10-clear-on-grey"])
def test_splitting_agrees_with_plain_path_tracing(m, domes):
    """Close-packed domes (alpha = 0.9069) of a wide (m = 10) and a narrow (m = 1000) NDF, two incidences.

    The profile's dark glossy materials; white Lambertian domes on a grey base (much inter-reflection); clear
    domes traced through (a first-event sample refracted into the body is occluded, never escaped).
    """
    if domes in OTHER_DOMES:
        tile = dome_lattice_tile(dome(m), CLOSE_PACKED, OTHER_DOMES[domes], lambert(0.5))
    else:
        tile = polyjet_tile(m)
    wi = incidence_directions([30.0, 70.0], [0.0, 20.0])
    plain = simulate_brdf(tile, wi, paths=600_000, grid=GRID, seed=1, splits=1)
    split = simulate_brdf(tile, wi, paths=150_000, grid=GRID, seed=2)
    z = z_scores(plain, split)
    assert len(z) > 300
    # no bias: the bin-wise differences are unit-variance noise around 0 (a bias of 0.2 sigma in every bin: mean 0.2)
    assert abs(np.mean(z)) < 4.0 / np.sqrt(len(z)) + 0.05
    assert 0.8 < np.std(z) < 1.25
    assert np.abs(z).max() < 5.5
    da = plain.albedo() - split.albedo()
    assert np.all(np.abs(da) < 4.0 * np.hypot(plain.albedo_stderr(), split.albedo_stderr()))
    assert np.all(split.albedo() <= 1.0)


def test_stated_standard_error_is_the_spread_over_seeds():
    """Independent seeds differ by their stated errors: z-scores of pairs have a standard deviation near 1."""
    tile = polyjet_tile(100.0)
    wi = incidence_directions([40.0])
    tables = [simulate_brdf(tile, wi, paths=100_000, grid=GRID, seed=s) for s in range(6)]
    z = np.concatenate([z_scores(tables[i], tables[i + 1]) for i in (0, 2, 4)])
    assert len(z) > 300
    assert 0.8 < np.std(z) < 1.25
    assert abs(np.mean(z)) < 4.0 / np.sqrt(len(z))


@pytest.mark.parametrize("domes", ["white", "clear"])
def test_lossless_domes_on_a_white_base_conserve_energy(domes):
    """Nothing absorbs: every path leaves (or is truncated), so albedo + truncated = 1 within the albedo's error."""
    tile = dome_lattice_tile(dome(10.0), CLOSE_PACKED, OTHER_DOMES[domes], lambert(1.0))
    wi = incidence_directions([0.0, 60.0])
    table = simulate_brdf(tile, wi, paths=200_000, grid=GRID, seed=3)
    total = table.albedo() + np.asarray(table.attrs["truncated"])
    assert np.all(np.abs(total - 1.0) < 4.0 * table.albedo_stderr())
    assert np.all(table.albedo_stderr() < 5e-3)


def test_default_splitting_cuts_the_variance_tenfold():
    """The benchmark's dome lattice (alpha 0.7, m = 100, polyjet-black): variance / 10 or better at splits = 16."""
    mats = load_profile("polyjet-black").materials()
    tile = dome_lattice_tile(dome(100.0, 1000), 0.7, mats["dome"], mats["base"])
    wi = incidence_directions([30.0])
    grid = HemisphereGrid(64)
    plain = simulate_brdf(tile, wi, paths=400_000, grid=grid, seed=1, splits=1)
    split = simulate_brdf(tile, wi, paths=400_000, grid=grid, seed=1, splits=DEFAULT_SPLITS)
    lobe = (grid.centres[:, 2] > 0.5) & (plain.brdf[0] > 0) & (split.brdf[0] > 0)
    ratio = np.median((plain.brdf_stderr[0, lobe] / plain.brdf[0, lobe]) / (split.brdf_stderr[0, lobe] / split.brdf[0, lobe]))
    assert ratio**2 > 10.0


MATERIALS = {
    "polyjet-black": None,
    "glossy": blinn_phong(0.05, [(0.6, 2000.0), (0.2, 50.0)]),
    "white": lambert(1.0),
    "clear": clear_dielectric(1.5),
}


@given(
    m=st.sampled_from([10.0, 100.0, 1000.0]),
    alpha=st.sampled_from([0.3, 0.6, CLOSE_PACKED]),
    material=st.sampled_from(sorted(MATERIALS)),
    theta=st.floats(0.0, 85.0),
    phi=st.floats(-180.0, 180.0),
    splits=st.integers(2, 64),
    seed=st.integers(0, 2**32),
)
@pytest.mark.slow
@settings(max_examples=25, deadline=None)
def test_no_contribution_and_no_bin_is_ever_negative(m, alpha, material, theta, phi, splits, seed):
    mats = load_profile("polyjet-black").materials()
    mat: Material = MATERIALS[material] or mats["dome"]
    tile = dome_lattice_tile(dome(m), alpha, mat, mats["base"])
    wi = incidence_directions([theta], [phi])
    b = SceneKernel(tile).trace(wi[0], 4000, stream_seed(seed, 0), 0, 4000, bins=GRID.n, splits=splits, groups=8)
    assert len(b.split_value) == splits - 1
    for v in (b.value, *b.split_value):
        assert np.all(np.isfinite(v)) and np.all(v >= 0.0)
    table = simulate_brdf(tile, wi, paths=4000, grid=GRID, seed=seed, splits=splits)
    assert np.all(table.brdf >= 0.0) and np.all(np.isfinite(table.brdf_stderr)) and np.all(table.brdf_stderr >= 0.0)


@pytest.mark.parametrize("surface", ["domes-m10", "domes-m1000", "clear-domes", "heightfield"])
def test_the_escape_slope_shortcut_gives_the_rays_answer(surface):
    """A sample steeper than every face skips its visibility ray: the table is that of tracing every ray.

    Only a ray that grazes the surface within float32 rounding may be answered differently (1 in 3e6 seen).
    """
    from gamut.simulate import heightfield_tile
    from gamut.simulate.reference import random_cosine_heightfield

    mats = load_profile("polyjet-black").materials()
    tile = {
        "domes-m10": lambda: dome_lattice_tile(dome(10.0), CLOSE_PACKED, lambert(1.0), mats["base"]),
        "domes-m1000": lambda: polyjet_tile(1000.0),
        "clear-domes": lambda: dome_lattice_tile(dome(10.0), CLOSE_PACKED, clear_dielectric(1.5), lambert(0.5)),
        "heightfield": lambda: heightfield_tile(random_cosine_heightfield(0.3, n=128, k_min=4, k_max=10, seed=4), 1.0,
                                                lambert(0.8)),
    }[surface]()
    kernel = SceneKernel(tile)
    assert 0.0 < kernel.escape_slope < np.inf
    wi = incidence_directions([50.0], [30.0])[0]
    fast = kernel.trace(wi, 100_000, 7, 0, 100_000, bins=GRID.n, splits=16)
    kernel.escape_slope = np.inf  # every sample's ray traced
    slow = kernel.trace(wi, 100_000, 7, 0, 100_000, bins=GRID.n, splits=16)
    assert fast.visibility_segments < slow.visibility_segments
    differ = sum(int(np.sum(a != b)) for a, b in zip(fast.split_value, slow.split_value, strict=True))
    assert differ <= 2
    assert all(np.array_equal(a, b) for a, b in zip(fast.split_key, slow.split_key, strict=True))
