"""Nearest neighbours: exact top k against brute force, k > N, ties by id, float32 cancellation, PCA."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import gamut.match.index as index_module
from gamut.errors import InvalidParameterError
from gamut.match.index import ExactIndex, NeighbourIndex, fit_pca, make_index


def brute_force(features, ids, query, k):
    d = np.sqrt(np.sum((np.asarray(features, float) - query) ** 2, axis=1))
    order = np.lexsort((ids, d))[:k]
    return ids[order], d[order]


@given(st.integers(1, 60), st.integers(1, 8), st.integers(1, 70), st.integers(0, 2**32 - 1))
@settings(max_examples=80, deadline=None)
def test_top_k_equals_brute_force(n, dim, k, seed):
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, dim))
    ids = rng.permutation(10 * n)[:n]
    queries = rng.normal(size=(3, dim))
    got_ids, got_d = ExactIndex(features, ids).search(queries, k)
    assert got_ids.shape == (3, min(k, n))
    for q, gi, gd in zip(queries, got_ids, got_d, strict=True):
        want_ids, want_d = brute_force(features, ids, q, k)
        np.testing.assert_array_equal(gi, want_ids)
        np.testing.assert_allclose(gd, want_d, rtol=1e-12, atol=1e-12)


@given(arrays(np.float64, (12, 3), elements=st.sampled_from([0.0, 1.0, 2.0])), st.integers(1, 12))
@settings(max_examples=60, deadline=None)
def test_ties_are_broken_by_id(features, k):
    """Features on a small lattice have many equal distances; the smaller id comes first, whatever the input order."""
    ids = np.arange(100, 112)[::-1].copy()
    perm = np.random.default_rng(0).permutation(12)
    q = np.array([1.0, 1.0, 1.0])
    a = ExactIndex(features, ids).search(q, k)
    b = ExactIndex(features[perm], ids[perm]).search(q, k)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[0], brute_force(features, ids, q, k)[0])


def test_k_larger_than_n_returns_everything():
    ids, d = ExactIndex(np.eye(3)).search(np.zeros(3), 10)
    np.testing.assert_array_equal(ids, [0, 1, 2])
    np.testing.assert_allclose(d, [1.0, 1.0, 1.0])


@pytest.fixture(params=["prefilter", "small"])
def search_path(request, monkeypatch):
    """Both ways a single query is searched: the float32 prefilter (SMALL = 0) and the small index's direct pass."""
    if request.param == "prefilter":
        monkeypatch.setattr(index_module, "SMALL", 0)
    return request.param


@given(st.integers(1, 60), st.integers(1, 8), st.integers(1, 70), st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None)
def test_a_single_query_equals_brute_force_on_both_paths(n, dim, k, seed):
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, dim))
    ids = rng.permutation(10 * n)[:n]
    q = rng.normal(size=dim)
    index = ExactIndex(features, ids)
    small = index.search(q, k)
    saved = index_module.SMALL
    index_module.SMALL = 0
    try:
        prefiltered = index.search(q, k)
    finally:
        index_module.SMALL = saved
    want_ids, want_d = brute_force(features, ids, q, k)
    for got_ids, got_d in (small, prefiltered):
        np.testing.assert_array_equal(got_ids, want_ids)
        np.testing.assert_allclose(got_d, want_d, rtol=1e-12, atol=1e-12)


def test_float32_cancellation_is_reranked_exactly(search_path):
    """Points 1e4 from the origin and 1e-3 apart: the float32 estimate |q|^2 - 2 q.f + |f|^2 cannot order them."""
    rng = np.random.default_rng(5)
    centre = np.full(16, 2500.0)
    features = centre + rng.normal(scale=1e-3, size=(500, 16))
    query = centre + rng.normal(scale=1e-3, size=16)
    est = np.sum(features**2, 1) - 2 * (features.astype(np.float32) @ query.astype(np.float32)) + query @ query
    true = np.sum((features - query) ** 2, 1)
    assert np.argmin(est) != np.argmin(true) or np.any(np.argsort(est)[:5] != np.argsort(true)[:5])  # float32 alone fails
    ids, d = ExactIndex(features).search(query, 5)
    want_ids, want_d = brute_force(features, np.arange(500), query, 5)
    np.testing.assert_array_equal(ids, want_ids)
    np.testing.assert_allclose(d, want_d, rtol=1e-12)


def test_index_interfaces_and_errors():
    idx = make_index(np.eye(4))
    assert isinstance(idx, NeighbourIndex) and idx.exact and len(idx) == 4
    with pytest.raises(InvalidParameterError, match="hnswlib"):  # an index nobody registered: how to get one
        make_index(np.eye(4), kind="annoy")
    with pytest.raises(InvalidParameterError, match="NaN"):
        ExactIndex(np.array([[np.nan, 0.0]]))
    with pytest.raises(InvalidParameterError, match="unique"):
        ExactIndex(np.eye(2), ids=[3, 3])
    with pytest.raises(InvalidParameterError, match="query"):
        idx.search(np.zeros(3), 1)
    with pytest.raises(InvalidParameterError, match="k"):
        idx.search(np.zeros(4), 0)


def low_rank(n, d, rank, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, rank)) @ rng.normal(size=(rank, d)) + 5.0


def test_pca_components_are_orthonormal_and_full_rank_pca_keeps_distances():
    x = low_rank(200, 30, 6)
    pca = fit_pca(x, 6)
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(6), atol=1e-12)
    z = pca.transform(x)
    i, j = np.random.default_rng(1).integers(0, 200, size=(2, 100))
    np.testing.assert_allclose(np.linalg.norm(z[i] - z[j], axis=1), np.linalg.norm(x[i] - x[j], axis=1), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(pca.inverse_transform(z), x, atol=1e-9)
    assert pca.explained_variance_ratio.sum() == pytest.approx(1.0)
    assert np.all(np.diff(pca.explained_variance) <= 0)


def test_projected_distances_never_exceed_the_full_ones():
    x = np.random.default_rng(2).normal(size=(100, 20))
    z = fit_pca(x, 5).transform(x)
    assert np.all(np.linalg.norm(z[:50] - z[50:], axis=1) <= np.linalg.norm(x[:50] - x[50:], axis=1) + 1e-12)


def test_randomised_pca_matches_the_exact_one(monkeypatch):
    x = low_rank(300, 80, 4, seed=3) + 1e-6 * np.random.default_rng(4).normal(size=(300, 80))
    exact = fit_pca(x, 4)
    monkeypatch.setattr(index_module, "EXACT_PCA_SIZE", 0)
    rand = fit_pca(x, 4)
    np.testing.assert_allclose(rand.components, exact.components, atol=1e-6)
    np.testing.assert_allclose(rand.explained_variance, exact.explained_variance, rtol=1e-8)
    with pytest.raises(InvalidParameterError, match="n_components"):
        fit_pca(x, 81)
