"""The HNSW index: the exact index's answers on easy data, exact distances, determinism, registration."""

from __future__ import annotations

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match.hnsw import HNSWIndex
from gamut.match.index import APPROXIMATE_INDEXES, ExactIndex, make_index


def _data(n: int = 3000, d: int = 24, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(40, d))
    return centres[rng.integers(0, 40, n)] + 0.3 * rng.normal(size=(n, d))


def test_recall_at_10_against_the_exact_index_and_exact_distances() -> None:
    f = _data()
    ids = np.arange(len(f)) * 3 + 7
    exact, approx = ExactIndex(f, ids), HNSWIndex(f, ids)
    q = _data(200, seed=2)
    e_ids, e_d = exact.search(q, 10)
    a_ids, a_d = approx.search(q, 10)
    recall = np.mean([len(set(a) & set(e)) / 10 for a, e in zip(a_ids, e_ids, strict=True)])
    assert recall >= 0.99, recall
    # the distances returned are exact (re-ranked in float64), so where the ids agree the distances agree
    same = a_ids == e_ids
    np.testing.assert_allclose(a_d[same], e_d[same], rtol=1e-12)
    assert np.all(np.diff(a_d, axis=1) >= 0.0)


def test_same_features_same_answers_and_small_indexes() -> None:
    f = _data(500)
    a, b = HNSWIndex(f), HNSWIndex(f)
    q = _data(20, seed=5)
    assert np.array_equal(a.search(q, 5)[0], b.search(q, 5)[0])
    ids, d = HNSWIndex(f[:3]).search(f[0], 10)  # k > N gives all N
    assert len(ids) == 3 and ids[0] == 0 and d[0] == 0.0


def test_registered_for_make_index_and_bad_input() -> None:
    assert APPROXIMATE_INDEXES["hnsw"] is HNSWIndex
    idx = make_index(_data(100), kind="hnsw")
    assert idx.exact is False and len(idx) == 100
    with pytest.raises(InvalidParameterError, match="query"):
        idx.search(np.zeros(3), 1)
    with pytest.raises(InvalidParameterError, match="k"):
        idx.search(np.zeros(24), 0)
    with pytest.raises(InvalidParameterError, match="features"):
        HNSWIndex(np.full((4, 2), np.nan))
