"""The approximate index for large gamuts: HNSW (Malkov and Yashunin 2018, through hnswlib), re-ranked exactly.

:class:`HNSWIndex` builds a hierarchical navigable small-world graph over the
feature vectors (float32, L2) and answers ``search(query, k)`` by asking the
graph for ``oversample * k`` candidates (at least :data:`MIN_CANDIDATES`),
then re-ranking them by their exact float64 Euclidean distance, ordered by
(distance, id) like :class:`~gamut.match.index.ExactIndex`. Its ``exact`` is
False: a true neighbour the graph misses is not returned
(``benchmarks/match.py`` measures recall@10 against the exact index).

Graph parameters: ``M = 16`` links per node, ``ef_construction = 200``,
``ef`` at query time ``max(candidates, 64)``; the graph is built on one
thread with a fixed seed, so the same features give the same graph and the
same answers (hnswlib's multi-threaded insertion order is not
deterministic; ``threads`` > 1 trades that for build speed).

Registered as ``"hnsw"`` in :data:`gamut.match.index.APPROXIMATE_INDEXES`
when hnswlib is installed (``pip install 'gamut[ann]'``, which needs a C++ compiler).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.errors import InvalidParameterError
from gamut.match.index import APPROXIMATE_INDEXES

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

M = 16
EF_CONSTRUCTION = 200
MIN_CANDIDATES = 64
SEED = 2018


class HNSWIndex:
    """An HNSW graph over ``features`` (N, D) with exact re-ranking (see the module notes).

    Parameters
    ----------
    features : (N, D) float
        Finite feature vectors.
    ids : (N,) int, optional
        Their ids (default 0..N-1).
    oversample : int
        Candidates asked of the graph per wanted neighbour.
    threads : int
        Insertion threads (1: deterministic).
    """

    exact = False

    def __init__(self, features: ArrayLike, ids: ArrayLike | None = None, *, oversample: int = 4, threads: int = 1) -> None:
        import hnswlib

        f = np.ascontiguousarray(np.asarray(features, float))
        if f.ndim != 2 or len(f) < 1 or f.shape[1] < 1 or not np.all(np.isfinite(f)):
            raise InvalidParameterError("features", f"must be finite with shape (N, D), N, D >= 1, got {f.shape}")
        self._f64 = f
        self._ids = np.arange(len(f), dtype=np.int64) if ids is None else np.asarray(ids, np.int64)
        if self._ids.shape != (len(f),):
            raise InvalidParameterError("ids", f"must have shape ({len(f)},), got {self._ids.shape}")
        if oversample < 1:
            raise InvalidParameterError("oversample", f"must be >= 1, got {oversample}")
        self.oversample = int(oversample)
        self._graph = hnswlib.Index(space="l2", dim=f.shape[1])
        self._graph.init_index(max_elements=len(f), ef_construction=EF_CONSTRUCTION, M=M, random_seed=SEED)
        self._graph.add_items(f.astype(np.float32), np.arange(len(f)), num_threads=int(threads))

    def __len__(self) -> int:
        """Return the number of indexed points."""
        return len(self._f64)

    @property
    def nbytes(self) -> int:
        """Approximate memory of the index [bytes]: the float64 features and the graph's links and float32 copy."""
        return int(self._f64.nbytes + self._ids.nbytes + len(self) * (4 * self._f64.shape[1] + 8 * M * 2 + 16))

    def search(self, query: ArrayLike, k: int) -> tuple[IntArray, FloatArray]:
        """Return ids and exact Euclidean distances of (approximately) the ``min(k, N)`` nearest points, nearest first."""
        q = np.asarray(query, float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        if q2.ndim != 2 or q2.shape[1] != self._f64.shape[1] or not np.all(np.isfinite(q2)):
            raise InvalidParameterError("query", f"must be finite with shape (D,) or (Q, D), D = {self._f64.shape[1]}, "
                                                 f"got {q.shape}")
        if not (isinstance(k, int | np.integer) and k >= 1):
            raise InvalidParameterError("k", f"must be an integer >= 1, got {k!r}")
        kk = int(min(k, len(self)))
        n_cand = int(min(len(self), max(self.oversample * kk, MIN_CANDIDATES)))
        self._graph.set_ef(max(n_cand, MIN_CANDIDATES))
        labels, _ = self._graph.knn_query(q2.astype(np.float32), k=n_cand, num_threads=1)
        out_ids = np.empty((len(q2), kk), np.int64)
        out_d = np.empty((len(q2), kk))
        for r, cand in enumerate(np.asarray(labels, np.int64)):
            diff = self._f64[cand] - q2[r]
            exact = np.einsum("ij,ij->i", diff, diff)
            order = np.lexsort((self._ids[cand], exact))[:kk]
            out_ids[r] = self._ids[cand[order]]
            out_d[r] = np.sqrt(exact[order])
        if single:
            return out_ids[0], out_d[0]
        return out_ids, out_d


def available() -> bool:
    """Whether hnswlib is installed."""
    import importlib.util

    return importlib.util.find_spec("hnswlib") is not None


if available():
    APPROXIMATE_INDEXES["hnsw"] = HNSWIndex
