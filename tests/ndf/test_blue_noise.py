"""CCVT blue-noise normals: equal capacities, blue noise, symmetry, Balzer's fixed point."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from gamut.ndf import AshikhminShirley, BlinnPhong
from gamut.ndf.blue_noise import blue_noise_normals, hilbert_index, iid_normals, marginal_ks

CASES = [(BlinnPhong(1.0), 1000), (BlinnPhong(100.0), 1000), (AshikhminShirley(20.0, 400.0), 1000), (BlinnPhong(10.0), 999)]


def min_normalised_nn(normals, ndf):
    """Smallest nearest-neighbour distance on the disk, scaled by sqrt(local density) (so lobes compare)."""
    xy = normals[:, :2]
    d = cKDTree(xy).query(xy, 2)[0][:, 1]
    density = ndf.pdf(normals) / normals[:, 2]  # per unit disk area (orthographic projection)
    return float(np.min(d * np.sqrt(density)))


@pytest.mark.parametrize(("ndf", "n"), CASES, ids=repr)
def test_equal_capacities_symmetry_and_fixed_point(ndf, n):
    res = blue_noise_normals(ndf, n, seed=1, points_per_site=32)
    caps = res.capacities
    assert np.all(caps[: n // 2] == 32)
    if n % 2:
        assert caps[-1] == 16  # the pole stands for half a pair
        np.testing.assert_allclose(res.normals[-1], [0, 0, 1])
    k = n // 2
    np.testing.assert_allclose(res.normals[k : 2 * k], res.normals[:k] * [-1, -1, 1], atol=1e-15)
    assert np.abs(res.normals[:, :2].sum(axis=0)).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(res.normals, axis=1), 1.0, atol=1e-12)
    assert np.all(res.normals[:, 2] > 0)
    # Balzer's algorithm ends when a sweep swaps nothing, and the swaps die out
    assert res.swaps[-1] == 0 and res.iterations < 200
    assert res.swaps[0] > 10 * max(res.swaps[-3:])


@pytest.mark.parametrize(("ndf", "n"), CASES, ids=repr)
def test_blue_noise_beats_iid_nearest_neighbour_distance(ndf, n):
    """Measured ratios of the minimum density-scaled NN distance, CCVT / i.i.d., seeds 0 to 2:
    6.7 to 17.8 at 999-1000 facets (after stratification); we demand 3."""
    ratios = []
    for seed in range(3):
        ccvt = blue_noise_normals(ndf, n, seed=seed).normals
        iid = iid_normals(ndf, n, seed=seed)
        ratios.append(min_normalised_nn(ccvt, ndf) / min_normalised_nn(iid, ndf))
    assert min(ratios) > 3.0, ratios


def test_stratified_marginals_and_small_moves():
    ndf = AshikhminShirley(100.0, 10.0)
    raw = blue_noise_normals(ndf, 1000, seed=2, stratify=False)
    fixed = blue_noise_normals(ndf, 1000, seed=2, stratify=True)
    ks_c, ks_p = marginal_ks(fixed.normals, ndf)
    assert ks_c <= 1.5 / 1000 and ks_p <= 1.5 / 1000
    # the correction only reorders within the lattice: moves stay below ~one site spacing
    spacing = np.median(cKDTree(raw.normals).query(raw.normals, 2)[0][:, 1])
    moves = np.linalg.norm(fixed.normals - raw.normals, axis=1)
    assert np.quantile(moves, 0.95) < 1.0 * spacing
    assert (fixed.ks_cos_theta_ccvt, fixed.ks_phi_ccvt) == pytest.approx(marginal_ks(raw.normals, ndf))


@pytest.mark.parametrize("ndf", [AshikhminShirley(0.0, 0.0), AshikhminShirley(1500.0, 1.0), BlinnPhong(1500.0)], ids=repr)
def test_stratified_normals_stay_exactly_symmetric(ndf):
    """Regression: ranking mirror images separately broke the symmetry by ~1e-6, and Newton stalled."""
    n = blue_noise_normals(ndf, 1000, seed=0).normals
    np.testing.assert_array_equal(n[500:], n[:500] * [-1, -1, 1])
    assert np.abs(n[:, :2].sum(axis=0)).max() < 1e-12


def test_deterministic_per_seed():
    ndf = BlinnPhong(50.0)
    a = blue_noise_normals(ndf, 200, seed=5).normals
    b = blue_noise_normals(ndf, 200, seed=5).normals
    c = blue_noise_normals(ndf, 200, seed=6).normals
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_hilbert_index_is_a_continuous_bijection():
    order = 4
    n = 1 << order
    ij = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    d = hilbert_index((ij[:, 0] + 0.5) / n, (ij[:, 1] + 0.5) / n, order=order)
    assert sorted(d.tolist()) == list(range(n * n))
    path = ij[np.argsort(d)]
    steps = np.abs(np.diff(path, axis=0)).sum(axis=1)
    assert np.all(steps == 1)  # consecutive cells along the curve are grid neighbours
