"""Nearest-neighbour search over feature vectors (DESIGN section 8).

Features are :func:`gamut.match.metrics.feature_map` vectors (or their
:class:`PCA` projection), in which the matching metric is a plain Euclidean
distance. :class:`ExactIndex` is the default: it finds the exact ``k``
nearest neighbours in two passes,

1. a float32 pass over all points with ``|q - f|^2 = |q|^2 - 2 q.f + |f|^2``
   (one matrix product a batch of queries, the norms kept in float64), which
   keeps every point whose float32 estimate can be within the k-th best:
   estimate ``<= k-th estimate + 2 tol``, ``tol = 2 gamma_{D+2} |q| max|f|``
   the forward error bound of a D-term float32 dot product (Higham, Accuracy
   and Stability of Numerical Algorithms, Section 3.1, ``gamma_n = n u / (1 - n u)``,
   ``u = 2^-24``), plus the rounding of ``q`` and ``f`` to float32;
2. an exact re-ranking of those candidates in float64, from the differences
   ``q - f`` of the stored float64 features (no cancellation), ordered by
   (distance, id), so ties go to the smaller id.

The result is therefore the brute-force top k in float64, whatever float32
did. A single query on a small index (at most :data:`SMALL` feature
values) skips the first pass: the same float64 distances and order. With a
PCA projection the index searches the projected distances (a
lower bound of the full ones, since the projection is orthogonal); the
caller re-ranks its candidates with the exact metric
(:func:`gamut.match.metrics.distances`), as DESIGN section 8 asks.

Approximate indexes (HNSW and the like) plug in through
:class:`ApproximateIndex` and :data:`APPROXIMATE_INDEXES`. gamut ships one,
:class:`gamut.match.hnsw.HNSWIndex` over hnswlib, registered as ``"hnsw"``
where the optional extra ``gamut[ann]`` is installed (hnswlib builds from
source: it needs a C++ compiler); without it the registry is empty and
:func:`make_index` says how to add one.

References
----------
.. [Halko2011] N. Halko, P.-G. Martinsson, J. A. Tropp, "Finding structure
   with randomness: probabilistic algorithms for constructing approximate
   matrix decompositions", SIAM Review 53(2), 217-288, 2011 (Algorithm 4.4,
   randomised subspace iteration, used by :func:`fit_pca` for large inputs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray

IntArray = NDArray[np.int64]

#: float32 unit roundoff
U32 = 2.0**-24
#: working memory of one batch of float32 estimates [bytes]
BATCH_BYTES = 1 << 27
#: feature values (N x D) up to which a single query computes every distance exactly, without the float32 prefilter
SMALL = 1 << 16
#: largest min(N, D) for which fit_pca uses a full SVD
EXACT_PCA_SIZE = 2048


def _features(features: ArrayLike) -> FloatArray:
    f = np.asarray(features, float)
    if f.ndim != 2 or f.shape[0] < 1 or f.shape[1] < 1:
        raise InvalidParameterError("features", f"must have shape (N, D) with N, D >= 1, got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise InvalidParameterError("features", "hold NaN or inf: drop tables the sweep has not computed yet (they read NaN)")
    return np.ascontiguousarray(f)


@runtime_checkable
class NeighbourIndex(Protocol):
    """What every index provides: ``search(query, k) -> (ids, distances)``."""

    #: whether :meth:`search` returns the exact top k
    exact: bool

    def __len__(self) -> int:
        """Return the number of indexed points."""
        ...

    def search(self, query: ArrayLike, k: int) -> tuple[IntArray, FloatArray]:
        """Return the ids and Euclidean distances of the ``k`` nearest points, nearest first."""
        ...


@runtime_checkable
class ApproximateIndex(NeighbourIndex, Protocol):
    """An approximate index (HNSW, IVF...) over the same features: candidates to re-rank exactly.

    An implementation is built by a factory ``factory(features (N, D), ids (N,)) -> ApproximateIndex``
    registered in :data:`APPROXIMATE_INDEXES` under its name; its ``exact`` is False and its
    :meth:`search` may miss true neighbours, so callers ask for more than they need and re-rank
    (:func:`gamut.match.metrics.distances`).
    """


#: factories of approximate indexes by name (``"hnsw"``...), registered by the package that brings the library
APPROXIMATE_INDEXES: dict[str, Callable[[FloatArray, IntArray], ApproximateIndex]] = {}


class ExactIndex:
    """Exact k-nearest-neighbour search (module docstring).

    Parameters
    ----------
    features : (N, D) float
        Points, finite.
    ids : (N,) int, optional
        Their ids, unique (default ``0 .. N-1``); ties are broken by the smaller id.
    """

    exact = True

    def __init__(self, features: ArrayLike, ids: ArrayLike | None = None) -> None:
        f = _features(features)
        n = len(f)
        i = np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids)
        if i.shape != (n,) or not np.issubdtype(i.dtype, np.integer):
            raise InvalidParameterError("ids", f"must be {n} integers, got dtype {i.dtype} shape {i.shape}")
        if len(np.unique(i)) != n:
            raise InvalidParameterError("ids", "must be unique")
        self._f64 = f
        self._f32 = f.astype(np.float32)
        self._sq = np.einsum("ij,ij->i", f, f)
        self._fmax = float(np.sqrt(self._sq.max()))
        self._ids = i.astype(np.int64)
        d = f.shape[1] + 2
        self._gamma = d * U32 / (1.0 - d * U32)

    def __len__(self) -> int:
        """Return the number of indexed points."""
        return len(self._f64)

    @property
    def dim(self) -> int:
        """Feature dimension D."""
        return int(self._f64.shape[1])

    @property
    def ids(self) -> IntArray:
        """The points' ids (N,)."""
        return self._ids

    def search(self, query: ArrayLike, k: int) -> tuple[IntArray, FloatArray]:
        """Return the ids and exact Euclidean distances of the ``min(k, N)`` nearest points, nearest first.

        Parameters
        ----------
        query : (D,) or (Q, D) float
            One query or a batch.
        k : int
            Neighbours wanted, >= 1; more than N gives all N.

        Returns
        -------
        ids : (k',) or (Q, k') int64
        distances : (k',) or (Q, k') float64
            ``k' = min(k, N)``; ordered by (distance, id).
        """
        q = np.asarray(query, float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        if q2.ndim != 2 or q2.shape[1] != self.dim or not np.all(np.isfinite(q2)):
            raise InvalidParameterError("query", f"must be finite with shape (D,) or (Q, D), D = {self.dim}, got {q.shape}")
        if not (isinstance(k, int | np.integer) and k >= 1):
            raise InvalidParameterError("k", f"must be an integer >= 1, got {k!r}")
        kk = int(min(k, len(self)))
        if len(q2) == 1 and len(self) * self.dim <= SMALL:  # a small index: every distance exactly, no prefilter
            diff = self._f64 - q2[0]
            exact = np.einsum("ij,ij->i", diff, diff)
            order = np.lexsort((self._ids, exact))[:kk]
            found, dist = self._ids[order], np.sqrt(exact[order])
            return (found, dist) if single else (found[None], dist[None])
        out_ids = np.empty((len(q2), kk), np.int64)
        out_d = np.empty((len(q2), kk))
        batch = max(1, BATCH_BYTES // (8 * len(self)))
        for start in range(0, len(q2), batch):
            qb = q2[start:start + batch]
            qsq = np.einsum("ij,ij->i", qb, qb)
            est = self._sq[None, :] - 2.0 * (qb.astype(np.float32) @ self._f32.T).astype(float) + qsq[:, None]
            tol = 2.0 * self._gamma * np.sqrt(qsq) * self._fmax + 8.0 * np.finfo(float).eps * (qsq + self._fmax**2)
            for r in range(len(qb)):
                kth = np.partition(est[r], kk - 1)[kk - 1]
                cand = np.flatnonzero(est[r] <= kth + 2.0 * tol[r])
                diff = self._f64[cand] - qb[r]
                exact = np.einsum("ij,ij->i", diff, diff)
                order = np.lexsort((self._ids[cand], exact))[:kk]
                out_ids[start + r] = self._ids[cand[order]]
                out_d[start + r] = np.sqrt(exact[order])
        if single:
            return out_ids[0], out_d[0]
        return out_ids, out_d


def make_index(features: ArrayLike, ids: ArrayLike | None = None, kind: str = "exact") -> NeighbourIndex:
    """Build the index ``kind``: ``"exact"`` (:class:`ExactIndex`) or a name in :data:`APPROXIMATE_INDEXES`."""
    if kind == "exact":
        return ExactIndex(features, ids)
    if kind not in APPROXIMATE_INDEXES:
        known = ", ".join(["exact", *APPROXIMATE_INDEXES])
        raise InvalidParameterError("kind", f"no approximate index {kind!r} is registered (known: {known}); install a library "
                                            "such as hnswlib and register a factory in gamut.match.index.APPROXIMATE_INDEXES, "
                                            "or use kind='exact'")
    f = _features(features)
    i = np.arange(len(f), dtype=np.int64) if ids is None else np.asarray(ids, np.int64)
    return APPROXIMATE_INDEXES[kind](f, i)


@dataclass(frozen=True, eq=False)
class PCA:
    """A principal-component projection ``z = (x - mean) V^T``.

    Attributes
    ----------
    mean : (D,) float
    components : (n, D) float
        Orthonormal rows, by decreasing variance; each row's largest-magnitude entry is positive.
    explained_variance : (n,) float
        Variance of the data along each component (divided by N - 1).
    total_variance : float
        Sum of the variances of all D coordinates.
    """

    mean: FloatArray
    components: FloatArray
    explained_variance: FloatArray
    total_variance: float

    @property
    def explained_variance_ratio(self) -> FloatArray:
        """Fraction of the total variance along each component."""
        return np.asarray(self.explained_variance / self.total_variance if self.total_variance > 0 else
                          np.zeros_like(self.explained_variance))

    def transform(self, x: ArrayLike) -> FloatArray:
        """Project points (..., D) to (..., n)."""
        return np.asarray((np.asarray(x, float) - self.mean) @ self.components.T)

    def inverse_transform(self, z: ArrayLike) -> FloatArray:
        """Map projections (..., n) back to (..., D) (the nearest point of the principal subspace)."""
        return np.asarray(np.asarray(z, float) @ self.components + self.mean)


def fit_pca(features: ArrayLike, n_components: int, *, seed: int = 0, power_iterations: int = 4,
            oversample: int = 10) -> PCA:
    """Fit the ``n_components`` leading principal components of ``features`` (N, D).

    Exact when ``min(N, D) <= 2048``: the eigenvectors of the centred data's
    Gram matrix where ``N < D``, its SVD otherwise; beyond, randomised
    subspace iteration [Halko2011]_ (Algorithm 4.4, ``oversample`` extra
    directions, ``power_iterations`` passes, seeded, so deterministic).

    Parameters
    ----------
    features : (N, D) float
    n_components : int
        In [1, min(N, D)].
    seed : int
        Seed of the randomised range finder.
    power_iterations, oversample : int
        Its accuracy controls (>= 0).

    Returns
    -------
    PCA
    """
    x = _features(features)
    n, d = x.shape
    if not (isinstance(n_components, int | np.integer) and 1 <= n_components <= min(n, d)):
        raise InvalidParameterError("n_components", f"must be an integer in [1, min(N, D) = {min(n, d)}], got {n_components!r}")
    mean = x.mean(axis=0)
    xc = x - mean
    if min(n, d) <= EXACT_PCA_SIZE and n < d:
        # fewer points than dimensions: the eigenvectors of the Gram matrix (n x n), the SVD's right singular
        # vectors up to rounding for the leading components, in n^2 d operations rather than the SVD's
        lam, u = np.linalg.eigh(xc @ xc.T)
        top = np.argsort(lam)[::-1]
        s = np.sqrt(np.maximum(lam[top], 0.0))
        keep = top[:n_components]
        vt = (u[:, keep].T @ xc) / np.where(s[:n_components] > 0.0, s[:n_components], 1.0)[:, None]
        q = np.linalg.qr(vt.T)[0].T  # orthonormal again (the Gram route leaves rounding in their products)
        vt = q * np.sign(np.einsum("ij,ij->i", q, vt))[:, None]
    elif min(n, d) <= EXACT_PCA_SIZE:
        _, s, vt = np.linalg.svd(xc, full_matrices=False)
    else:
        rng = np.random.default_rng(seed)
        width = min(n_components + oversample, min(n, d))
        qm, _ = np.linalg.qr(xc @ rng.standard_normal((d, width)))
        for _ in range(power_iterations):
            qm, _ = np.linalg.qr(xc.T @ qm)
            qm, _ = np.linalg.qr(xc @ qm)
        _, s, vt = np.linalg.svd(qm.T @ xc, full_matrices=False)
    comps = vt[:n_components].copy()
    flip = np.sign(comps[np.arange(n_components), np.argmax(np.abs(comps), axis=1)])
    comps *= np.where(flip == 0, 1.0, flip)[:, None]
    dof = max(n - 1, 1)
    return PCA(mean, comps, np.asarray(s[:n_components] ** 2 / dof), float(np.sum(xc * xc) / dof))
