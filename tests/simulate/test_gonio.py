"""The virtual gonioreflectometer against analytic limits, Mitsuba's own BSDF and its own invariants.

Real Mitsuba 3 ray tracing (llvm_ad_rgb); DESIGN section 6's references.
"""

import numpy as np
import pytest

from gamut.simulate import (
    HemisphereGrid,
    blinn_phong,
    dielectric,
    flat_tile,
    heightfield_tile,
    incidence_directions,
    lambert,
    mirror,
    simulate_brdf,
)
from gamut.simulate.reference import analytic_table, mitsuba_bsdf_table, random_cosine_heightfield
from gamut.simulate.table import lobe_difference

WI = incidence_directions([0.0, 30.0, 60.0], [0.0, 40.0, -120.0])


def mirror_bin(grid, w):
    return int(grid.bin_index(np.array([-w[0], -w[1], w[2]])))


def test_flat_mirror_puts_all_energy_in_the_mirror_bin():
    table = simulate_brdf(flat_tile(mirror()), WI, paths=20_000)
    g = table.grid
    for i, w in enumerate(WI):
        k = mirror_bin(g, w)
        power = table.brdf[i] * g.projected_solid_angle
        assert power[k] == pytest.approx(1.0, abs=1e-6)
        assert np.count_nonzero(power) == 1


def test_flat_lambert_is_one_over_pi_in_every_bin():
    table = simulate_brdf(flat_tile(lambert(1.0)), WI[:2], paths=2_000_000)
    z = (table.brdf - 1 / np.pi) / table.brdf_stderr
    # every bin within Monte Carlo error: z-scores of unit variance, no outlier beyond 5.5 sigma in 8192 bins
    assert 0.85 < np.mean(z**2) < 1.15
    assert np.abs(z).max() < 5.5
    assert np.allclose(table.albedo(), 1.0, atol=1e-6)  # a white Lambertian reflects every path once


@pytest.mark.parametrize(
    "mat",
    [blinn_phong(0.2, [(0.5, 100.0), (0.2, 10.0)]), dielectric(1.5, 0.6), dielectric(1.5, 0.0)],
    ids=["blinn-phong", "coated-lambert", "resin"],
)
def test_material_sampling_matches_its_brdf(mat):
    """The kernel's Dr.Jit sampler reproduces the numpy BRDF on a flat surface (chi-square over the bins)."""
    grid = HemisphereGrid(32)
    wi = incidence_directions([5.0, 30.0, 60.0], [10.0, 40.0, -120.0])  # mirror directions away from bin corners
    table = simulate_brdf(flat_tile(mat), wi, paths=1_000_000, grid=grid)
    ref = analytic_table(mat, wi, grid, sub=6)
    ok = table.brdf_stderr > 0
    if mat.rho > 0 or mat.kd > 0:
        z = (table.brdf - ref)[ok] / table.brdf_stderr[ok]
        assert 0.7 < np.mean(z**2) < 1.3
    else:  # a pure delta: one bin, no noise
        for i, w in enumerate(wi):
            k = mirror_bin(grid, w)
            assert table.brdf[i, k] == pytest.approx(ref[i, k], rel=1e-5)
            assert np.count_nonzero(table.brdf[i]) == 1
    for i, w in enumerate(wi):
        assert table.albedo()[i] == pytest.approx(mat.albedo(w[2], samples=1_000_000), abs=4 * table.albedo_stderr()[i] + 2e-3)


@pytest.fixture(scope="module")
def beckmann_tiles():
    return {a: heightfield_tile(random_cosine_heightfield(a, seed=1), 1.0, mirror()) for a in (0.15, 0.3)}


@pytest.mark.parametrize("alpha", [0.15, 0.3])
def test_random_cosine_mirror_surface_matches_mitsuba_roughconductor(beckmann_tiles, alpha):
    """DESIGN section 6 / issue 3: lobe relative L1 <= 10 % against roughconductor (beckmann, material none)."""
    wi = incidence_directions([0.0, 30.0])
    table = simulate_brdf(beckmann_tiles[alpha], wi, paths=1_000_000, seed=3)
    ref = mitsuba_bsdf_table({"type": "roughconductor", "distribution": "beckmann", "alpha": alpha, "material": "none"},
                             wi, table.grid)
    for i in range(len(wi)):
        assert lobe_difference(table.brdf[i], ref[i], table.grid) <= 0.10
    # a mirror surface loses nothing: every path leaves, however many bounces
    assert np.allclose(table.albedo(), 1.0, atol=1e-5)


def test_rough_lambert_surface_conserves_energy_and_is_reciprocal(beckmann_tiles):
    """Albedo <= 1 within error on a rough grey surface with inter-reflections; f(a, b) = f(b, a)."""
    grid = HemisphereGrid(16)
    tile = heightfield_tile(random_cosine_heightfield(0.5, n=128, k_min=4, k_max=8, seed=2), 1.0, blinn_phong(0.5, [(0.4, 30.0)]))
    a = grid.centres[grid.bin_index(np.array([np.sin(0.4), 0.0, np.cos(0.4)]))]
    b = grid.centres[grid.bin_index(np.array([-np.sin(0.9) * np.cos(0.5), np.sin(0.9) * np.sin(0.5), np.cos(0.9)]))]
    table = simulate_brdf(tile, np.stack([a, b]), paths=2_000_000, grid=grid, seed=5)
    assert np.all(table.albedo() <= 1.0 + 3 * table.albedo_stderr())
    ka, kb = grid.bin_index(a), grid.bin_index(b)
    f_ab, f_ba = table.brdf[0, kb], table.brdf[1, ka]
    se = np.hypot(table.brdf_stderr[0, kb], table.brdf_stderr[1, ka])
    assert abs(f_ab - f_ba) < 4 * se + 0.02 * f_ab  # bin averages of a smooth BRDF: 2 % for the bins' finite size


def test_same_seed_same_table_and_other_seeds_within_error():
    tile = heightfield_tile(random_cosine_heightfield(0.3, n=128, k_min=4, k_max=8, seed=0), 1.0, blinn_phong(0.3, [(0.6, 50.0)]))
    wi = incidence_directions([20.0])
    grid = HemisphereGrid(16)
    t1 = simulate_brdf(tile, wi, paths=300_000, seed=7, grid=grid)
    t2 = simulate_brdf(tile, wi, paths=300_000, seed=7, grid=grid)
    assert np.array_equal(t1.brdf, t2.brdf) and np.array_equal(t1.brdf_stderr, t2.brdf_stderr)
    t3 = simulate_brdf(tile, wi, paths=300_000, seed=8, grid=grid, batch=1 << 16)
    assert not np.array_equal(t1.brdf, t3.brdf)
    ok = t1.brdf_stderr > 0
    z = (t1.brdf - t3.brdf)[ok] / np.hypot(t1.brdf_stderr, t3.brdf_stderr)[ok]
    # the stated error is the i.i.d. one; Morton-stratified origins make it conservative, never optimistic
    assert np.mean(z**2) < 1.2
    assert np.abs(z).max() < 5.0


def test_batch_size_does_not_change_the_table():
    tile = flat_tile(blinn_phong(0.3, [(0.6, 50.0)]))
    wi = incidence_directions([45.0])
    t1 = simulate_brdf(tile, wi, paths=100_000, seed=1)
    t2 = simulate_brdf(tile, wi, paths=100_000, seed=1, batch=7_000)
    assert np.allclose(t1.brdf, t2.brdf, rtol=1e-12, atol=1e-15)


def test_bounce_limit_counts_the_last_bounce():
    """max_bounces = 1 is single scattering: a flat mirror still reflects everything, a deep surface loses some."""
    wi = incidence_directions([30.0])
    flat = simulate_brdf(flat_tile(mirror()), wi, paths=2000, max_bounces=1)
    assert flat.albedo()[0] == pytest.approx(1.0) and flat.attrs["truncated"] == [0.0]
    rough = heightfield_tile(random_cosine_heightfield(1.0, n=64, k_min=2, k_max=6, seed=0), 1.0, mirror())
    single = simulate_brdf(rough, wi, paths=20_000, max_bounces=1)
    multi = simulate_brdf(rough, wi, paths=20_000)
    assert single.attrs["truncated"][0] > 0.01  # some paths needed a second bounce
    assert single.albedo()[0] + single.attrs["truncated"][0] == pytest.approx(1.0, abs=1e-5)
    assert multi.albedo()[0] == pytest.approx(1.0, abs=1e-5)


def test_bad_arguments():
    from gamut.errors import InvalidParameterError

    tile = flat_tile(mirror())
    with pytest.raises(InvalidParameterError, match="paths"):
        simulate_brdf(tile, WI, paths=10)
    with pytest.raises(InvalidParameterError, match="wi_dir"):
        simulate_brdf(tile, np.array([[0.0, 0.0, -1.0]]))
    with pytest.raises(InvalidParameterError, match="theta_i_deg"):
        incidence_directions([95.0])


def test_mitsuba_plugin_renders_the_same_brdf():
    """The gamut_material plugin under Mitsuba's own path tracer: radiance / (E cos theta_i) = f on a flat plane."""
    from gamut.simulate.kernel import mi
    from gamut.simulate.mitsuba_bsdf import bsdf_dict

    mat = blinn_phong(0.2, [(0.5, 100.0), (0.2, 10.0)])
    wi = np.array([0.5, 0.0, np.sqrt(0.75)])
    for wo in (np.array([-0.3, 0.2, 5.0]), np.array([-0.5, 0.05, 0.9])):
        wo = wo / np.linalg.norm(wo)
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 4},
            "light": {"type": "directional", "direction": (-wi).tolist(), "irradiance": {"type": "rgb", "value": [1.0] * 3}},
            "plane": {"type": "rectangle", "bsdf": bsdf_dict(mat)},
            "sensor": {"type": "orthographic",
                       "to_world": mi.ScalarTransform4f().look_at(origin=(5 * wo).tolist(), target=[0, 0, 0], up=[0, 1, 0])
                       @ mi.ScalarTransform4f().scale([0.3, 0.3, 1.0]),
                       "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 4}},
        })
        img = np.asarray(mi.render(scene))[..., 0]
        assert img.mean() / wi[2] == pytest.approx(float(mat.eval(wi, wo)), rel=1e-4)


def test_splitting_is_unbiased_and_less_noisy():
    """The first-event splitting estimator agrees with plain binning within error and has a smaller error."""
    grid = HemisphereGrid(16)
    tile = heightfield_tile(random_cosine_heightfield(0.4, n=128, k_min=4, k_max=8, seed=3), 1.0,
                            blinn_phong(0.3, [(0.5, 40.0)]))
    wi = incidence_directions([40.0])
    plain = simulate_brdf(tile, wi, paths=400_000, grid=grid, seed=2, splits=1)
    split = simulate_brdf(tile, wi, paths=400_000, grid=grid, seed=4, splits=16)
    ok = (plain.brdf_stderr > 0) & (split.brdf_stderr > 0)
    z = (plain.brdf - split.brdf)[ok] / np.hypot(plain.brdf_stderr, split.brdf_stderr)[ok]
    assert np.mean(z**2) < 1.3 and np.abs(z).max() < 5.0
    assert abs(plain.albedo()[0] - split.albedo()[0]) < 4 * np.hypot(plain.albedo_stderr()[0], split.albedo_stderr()[0])
    lobe = (grid.centres[:, 2] > 0.5) & (plain.brdf[0] > 0)
    assert np.median(split.brdf_stderr[0, lobe] / plain.brdf_stderr[0, lobe]) < 0.5
    # the group-mean error is honest: a second seed lands within it
    again = simulate_brdf(tile, wi, paths=400_000, grid=grid, seed=5, splits=16)
    z2 = (split.brdf - again.brdf)[ok] / np.hypot(split.brdf_stderr, again.brdf_stderr)[ok]
    assert 0.6 < np.mean(z2**2) < 1.4
