"""A family's tables reduced for matching: principal components of the metric's features (DESIGN section 8).

Every table ``T_p`` of a family maps to its feature vector
``F_p = sqrt(W) g(T_p)`` (:func:`gamut.match.metrics.feature_map`, unmasked
weights), in which the metric is the Euclidean distance. The reduction keeps

* the mean ``mu`` and the ``r`` leading principal directions ``V`` (r, D) of
  the features (:func:`gamut.match.index.fit_pca` on a seeded sample), float32;
* each table's coordinates ``z_p = V (F_p - mu)`` and the norm ``e_p`` of
  what they leave out, ``e_p = |F_p - mu - V^T z_p|``.

For a target with features ``y`` (coordinates ``z_y``, left-out norm
``e_y``), the squared distance of table ``p`` is

``|F_p - y|^2 = |z_p - z_y|^2 + e_p^2 + e_y^2 - 2 <r_p, r_y>``

with ``r`` the left-out parts. The score drops the last term: the left-out
parts of a sweep's tables are mostly their Monte Carlo noise, independent
from one table to the next and from the target, so the term averages out
(a lower bound, ``(e_p - e_y)^2`` for it, is loose by ``2 e_p e_y``, which
would rank noisier tables worse whatever their place).

Continuous density. Along a family's alpha axis the sweep's neighbouring
complete tables form segments ``T(t) = (1 - t) T_j + t T_{j+1}``. In the
reduced space the segment is taken as the chord ``z(t) = (1 - t) z_j + t
z_{j+1}`` (the metric's map is not linear in the table, so this is a first
-order model of the exact curve), whose squared distance to ``z_y`` is a
parabola in ``t``, minimised in closed form:

``t* = clip((e_j^2 - <z_j - z_y, d>) / (|d|^2 + e_j^2 + e_{j+1}^2), 0, 1)``,  ``d = z_{j+1} - z_j``,

the left-out parts of the two ends taken as independent (their mixture's
squared norm ``(1 - t)^2 e_j^2 + t^2 e_{j+1}^2``). These scores rank the
candidates only; :mod:`gamut.match.gamut` evaluates the best few with the
exact metric (:func:`gamut.match.density.refine_segment`).

A masked target (its mask ``m`` weights the bins, :func:`gamut.match.quadrature.target_mask`)
is scored with the quadratic form of the masked metric restricted to the
subspace, ``(z - z_y)^T A (z - z_y)`` with ``A = V diag(m W / W_0) V^T``
(``W_0`` the unmasked weight), and no left-out term: a ranking, not a bound.

Cost per query: ``O((N + S) r)`` for ``N`` tables and ``S`` segments (``O((N + S) r^2)``
with a mask), after the target's projection, ``O(r D)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.match.density import TIE, TIE_ABSOLUTE
from gamut.match.index import fit_pca
from gamut.match.metrics import feature_map
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

#: principal directions kept per family (fewer where the family has fewer tables)
RANK = 64
#: most feature values (tables x D) a family's PCA is fitted on: 2^25 float64 values, 256 MiB
PCA_SAMPLE_VALUES = 1 << 25
#: tables mapped to features at once while reducing (bounds the working memory)
CHUNK = 64


def _inverse(x: FloatArray) -> FloatArray:
    """``1 / x`` where ``x > 0``, else 0."""
    safe = np.where(x > 0.0, x, 1.0)
    return np.where(x > 0.0, 1.0 / safe, 0.0)


@dataclass(frozen=True, eq=False)
class Reduction:
    """One family's reduced tables under one metric (module docstring).

    Attributes
    ----------
    ids : (N,) int64
        Flat positions of the family's complete tables, increasing; row ``n`` of every array below is ``ids[n]``.
    mean : (D,) float32
    basis : (r, D) float32
        Orthonormal rows.
    coords : (N, r) float64
    residual : (N,) float64
        ``e_p``.
    group : (N,) int64
        The setting of each table: tables that differ only along the continuous axis share a group.
    seg_lo, seg_hi : (S,) int64
        Rows of each segment's ends (neighbouring complete tables of one group along alpha).
    """

    ids: np.ndarray
    mean: np.ndarray
    basis: np.ndarray
    coords: FloatArray
    residual: FloatArray
    group: np.ndarray
    seg_lo: np.ndarray
    seg_hi: np.ndarray

    def __post_init__(self) -> None:
        d = self.coords[self.seg_hi] - self.coords[self.seg_lo]
        object.__setattr__(self, "_sq", np.einsum("ij,ij->i", self.coords, self.coords))
        object.__setattr__(self, "_d", d)
        object.__setattr__(self, "_dd", np.einsum("ij,ij->i", d, d))
        object.__setattr__(self, "_zd", np.einsum("ij,ij->i", self.coords[self.seg_lo], d))
        q_lo, q_hi = self.residual[self.seg_lo] ** 2, self.residual[self.seg_hi] ** 2  # the unmasked scores' constants
        object.__setattr__(self, "_q_lo", q_lo)
        object.__setattr__(self, "_q_hi", q_hi)
        object.__setattr__(self, "_inv_den", _inverse(self._dd + q_lo + q_hi))  # type: ignore[attr-defined]
        order = np.lexsort((np.arange(len(self.group)), self.group))  # rows by group; within one, along alpha
        object.__setattr__(self, "_by_group", order)
        object.__setattr__(self, "_starts", np.searchsorted(self.group[order], np.arange(self.n_groups + 1)))
        g_seg = self.group[self.seg_lo]
        groups = np.unique(g_seg)
        object.__setattr__(self, "_seg_runs", (groups, np.append(np.searchsorted(g_seg, groups), len(g_seg))))

    @property
    def by_group(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows ordered by group (along alpha within one) and each group's start in that order, (N,), (G + 1,)."""
        return self._by_group, self._starts  # type: ignore[attr-defined]

    @property
    def segment_runs(self) -> tuple[np.ndarray, np.ndarray]:
        """The groups that have segments, and the start of each one's run of segments (segments are stored by group)."""
        return self._seg_runs  # type: ignore[attr-defined]

    def rows_of(self, group: int) -> np.ndarray:
        """Rows of one setting's tables, in the order of their positions (along alpha where it is swept)."""
        return np.asarray(self._by_group[self._starts[group]:self._starts[group + 1]])  # type: ignore[attr-defined]

    @property
    def n_groups(self) -> int:
        """Distinct settings."""
        return int(self.group.max()) + 1 if len(self.group) else 0

    @property
    def nbytes(self) -> int:
        """Memory held [bytes]."""
        arrays = (self.ids, self.mean, self.basis, self.coords, self.residual, self.group, self.seg_lo, self.seg_hi,
                  self._d, self._dd, self._zd, self._sq, self._q_lo, self._q_hi, self._inv_den)  # type: ignore[attr-defined]
        return int(sum(a.nbytes for a in arrays))

    def project(self, features: np.ndarray) -> tuple[FloatArray, float]:
        """Return ``(z_y, e_y)`` of one target's features (D,).

        ``e_y^2 = |x|^2 - |z_y|^2`` (orthonormal rows, in float64): reconstructing ``x - V^T z_y`` instead cost
        8 ms at D = 65,536 against 0.5 ms (the float64 product widened the float32 basis, 32 MiB, every query);
        where ``e_y^2`` is below 1e-3 of ``|x|^2`` the difference would cancel, and ``x - V^T z_y`` is
        reconstructed in float32 instead (the families' scores are ranked together, so ``e_y`` matters).
        """
        x = np.asarray(features, np.float32) - self.mean
        z = (self.basis @ x).astype(float)
        x64 = x.astype(float)
        xx = float(x64 @ x64)
        e2 = xx - float(z @ z)
        if e2 < 1e-3 * xx:  # near the subspace the difference cancels: reconstruct (in float32, no widening)
            return z, float(np.linalg.norm(x - z.astype(np.float32) @ self.basis))
        return z, float(np.sqrt(e2))

    def fold(self, distinct: np.ndarray, index: np.ndarray) -> FoldedBasis:
        """Return the basis folded onto a symmetric target's distinct feature values (:class:`FoldedBasis`).

        ``distinct`` (d,), ``index`` (D,): :func:`gamut.match.quadrature.symmetry_layout` of the family's incidences
        (the features repeat the table's values, every bin carrying the same metric weight).
        """
        index = np.asarray(index, np.int64)
        if index.shape != self.mean.shape or len(distinct) == 0 or index.max() >= len(distinct):
            raise InvalidParameterError("index", f"must lay out the {len(self.mean)} features onto the distinct values, "
                                                 f"got {index.shape} into {len(distinct)}")
        order = np.argsort(index, kind="stable")
        starts = np.searchsorted(index[order], np.arange(len(distinct)))
        counts = np.diff(np.append(starts, len(index)))
        basis = np.add.reduceat(self.basis[:, order].astype(float), starts, axis=1)  # V S: the copies' columns summed
        mean = self.mean.astype(float)
        mean_sym = np.add.reduceat(mean[order], starts) / counts  # mu averaged over each value's copies
        return FoldedBasis(np.asarray(distinct, np.int64), np.ascontiguousarray(basis, np.float32),
                           mean_sym.astype(np.float32), self.basis.astype(float) @ (mean - mean_sym[index]))

    def project_folded(self, features: np.ndarray, folded: FoldedBasis) -> tuple[FloatArray, float]:
        """:meth:`project` for features that repeat their distinct values as ``folded``'s layout says, reading less.

        ``z_y = V S (F_c - mu_c) - V (mu - S mu_c)``, ``F_c`` the distinct values, ``mu_c`` the mean averaged over
        each value's copies: the product reads ``d`` of every basis row's ``D`` values (21,168 of 65,536 at the
        ``default`` preset's 16 incidences), and its argument is centred as :meth:`project`'s is.
        """
        f = np.asarray(features, np.float32)
        x = f - self.mean
        z = (folded.basis @ (f[folded.distinct] - folded.mean)).astype(float) - folded.mean_rest
        x64 = x.astype(float)
        xx = float(x64 @ x64)
        e2 = xx - float(z @ z)
        if e2 < 1e-3 * xx:  # as in project: near the subspace, reconstruct
            return z, float(np.linalg.norm(x - z.astype(np.float32) @ self.basis))
        return z, float(np.sqrt(e2))

    def scores(self, z: FloatArray, e: float, quad: FloatArray | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Score every table and segment for a target at ``(z, e)`` (module docstring).

        ``quad``: the masked form's ``A`` (r, r), or None for the unmasked metric.

        Returns
        -------
        point : (N,) float
            Each table's score.
        segment : (S,) float
            Each segment's score at its ``t*``.
        t : (S,) float
            ``t*`` in [0, 1].
        """
        if quad is None:
            point = self._sq - 2.0 * (self.coords @ z) + float(z @ z)  # type: ignore[attr-defined]
            ad = self._zd - self._d @ z  # type: ignore[attr-defined]
            dd = self._dd  # type: ignore[attr-defined]
            res = self.residual
        else:
            diff = self.coords - z
            point = np.einsum("ij,ij->i", diff @ quad, diff)
            da = self._d @ quad  # type: ignore[attr-defined]
            ad = np.einsum("ij,ij->i", da, diff[self.seg_lo])
            dd = np.einsum("ij,ij->i", da, self._d)  # type: ignore[attr-defined]
            res = np.zeros_like(self.residual)
            e = 0.0
        point = np.maximum(point, 0.0)
        if quad is None:
            q_lo, q_hi, inv = self._q_lo, self._q_hi, self._inv_den  # type: ignore[attr-defined]
        else:
            q_lo, q_hi = res[self.seg_lo] ** 2, res[self.seg_hi] ** 2
            inv = _inverse(dd + q_lo + q_hi)
        t = np.clip((q_lo - ad) * inv, 0.0, 1.0)  # 0 where the segment has no length (inv = 0)
        pca = np.maximum(point[self.seg_lo] + 2.0 * t * ad + t * t * dd, 0.0)
        segment = pca + (1.0 - t) ** 2 * q_lo + t * t * q_hi + e * e
        return point + res * res + e * e, segment, t

    def setting_scores(self, z: FloatArray, e: float, quad: FloatArray | None = None
                       ) -> tuple[FloatArray, np.ndarray, FloatArray]:
        """Each setting's best :meth:`scores`: its score, where it lies (segment index, or ``-1 - row`` at a table), its ``t``.

        A table wins a tie with a segment (within :data:`~gamut.match.density.TIE`), the lower alpha a tie of tables.
        """
        point, seg, t = self.scores(z, e, quad)
        by_group, starts = self.by_group
        score, first = _first_min(point[by_group], starts)
        score = score.copy()
        where = -1 - by_group[first].astype(np.int64)
        t_out = np.zeros(len(score))
        if len(seg):
            groups, seg_starts = self.segment_runs  # segments are stored group by group
            best, first = _first_min(seg, seg_starts)
            better = best < score[groups] * (1.0 - TIE) - TIE_ABSOLUTE
            groups, first = groups[better], first[better]
            score[groups], where[groups], t_out[groups] = seg[first], first, t[first]
        return score, where, t_out

    def masked_form(self, mask_weights: FloatArray) -> FloatArray:
        """Return ``A = V diag(m W / W_0) V^T`` (r, r) for the masked weights ``m W`` (D,), normalised to sum 1."""
        scale = np.asarray(mask_weights, float) * len(self.mean)  # W_0 = 1 / D
        return np.asarray((self.basis * scale.astype(np.float32)) @ self.basis.T, float)


def _first_min(values: FloatArray, starts: np.ndarray) -> tuple[FloatArray, np.ndarray]:
    """Per run ``values[starts[g]:starts[g + 1]]`` (each non-empty): its minimum and the first index holding it."""
    best = np.minimum.reduceat(values, starts[:-1])
    counts = np.diff(starts)
    hit = np.flatnonzero(values == np.repeat(best, counts))
    run = np.repeat(np.arange(len(counts)), counts)[hit]
    return best, hit[np.searchsorted(run, np.arange(len(counts)))]


@dataclass(frozen=True, eq=False)
class FoldedBasis:
    """A :class:`Reduction`'s basis for targets whose features repeat their values by the grid's symmetries.

    Attributes
    ----------
    distinct : (d,) int64
        Positions of the distinct feature values (``symmetry_layout``'s).
    basis : (r, d) float32
        ``V S``: each basis row summed over the copies of every distinct value.
    mean : (d,) float32
        The features' mean averaged over each value's copies, ``mu_c``.
    mean_rest : (r,) float64
        ``V (mu - S mu_c)``, what of the mean the average leaves out, projected.
    """

    distinct: np.ndarray
    basis: np.ndarray
    mean: np.ndarray
    mean_rest: FloatArray

    @property
    def nbytes(self) -> int:
        """Memory held [bytes]."""
        return int(self.distinct.nbytes + self.basis.nbytes + self.mean.nbytes + self.mean_rest.nbytes)


def reduce_family(tables: np.ndarray, wi_dir: FloatArray, grid: HemisphereGrid, metric: str, axis_names: tuple[str, ...],
                  continuous: str | None, complete: np.ndarray, rank: int = RANK, seed: int = 0) -> Reduction:
    """Reduce one family's complete tables (module docstring).

    Parameters
    ----------
    tables : (*shape, n_wi, n_wo) float [1/sr]
        The family's tables (an array or a memory map); only the complete ones are read.
    wi_dir, grid, metric
        As for :func:`gamut.match.metrics.feature_map`.
    axis_names : tuple of str
        The sweep axes, in array order.
    continuous : str or None
        The axis solved continuously (``alpha``), or None.
    complete : bool array of the family's shape
        Which tables are computed.
    rank : int
        Principal directions kept, at most.
    seed : int
        Seed of the PCA's sample.
    """
    shape = complete.shape
    flat = tables.reshape(-1, *tables.shape[-2:])
    ids = np.flatnonzero(complete.ravel()).astype(np.int64)
    dim = tables.shape[-2] * tables.shape[-1]

    def features(rows: np.ndarray) -> np.ndarray:
        return np.asarray(feature_map(np.asarray(flat[rows], float), wi_dir, grid, metric), np.float32)

    size = int(min(len(ids), max(4 * rank, PCA_SAMPLE_VALUES // dim)))
    sample = ids if size == len(ids) else np.sort(np.random.default_rng(seed).choice(ids, size=size, replace=False))
    parts = [features(sample[s:s + CHUNK]) for s in range(0, len(sample), CHUNK)]
    pca = fit_pca(np.concatenate(parts).astype(float), int(min(rank, len(sample), dim)), seed=seed)
    del parts
    mean = pca.mean.astype(np.float32)
    basis = np.ascontiguousarray(pca.components, np.float32)
    coords = np.empty((len(ids), basis.shape[0]))
    residual = np.empty(len(ids))
    for s in range(0, len(ids), CHUNK):
        x = features(ids[s:s + CHUNK]) - mean
        z = x @ basis.T
        coords[s:s + CHUNK] = z
        residual[s:s + CHUNK] = np.linalg.norm(x - z @ basis, axis=1)  # by reconstruction: no cancellation
    # settings: the positions with the continuous axis dropped
    pos = np.stack(np.unravel_index(ids, shape), axis=1) if len(ids) else np.empty((0, len(shape)), np.int64)
    a_ax = axis_names.index(continuous) if continuous is not None else None
    key = pos if a_ax is None else np.delete(pos, a_ax, axis=1)
    if key.shape[1] == 0:
        group = np.zeros(len(ids), np.int64)
    else:
        _, group = np.unique(key, axis=0, return_inverse=True)
        group = np.asarray(group, np.int64).ravel()
    if a_ax is None or len(ids) < 2:
        seg_lo = seg_hi = np.empty(0, np.int64)
    else:
        # ids are increasing, so within a group the rows run along alpha (the axis order) when alpha is the last
        # axis; sort by (group, alpha index) to be safe for any axis order
        order = np.lexsort((pos[:, a_ax], group))
        same = group[order][1:] == group[order][:-1]
        seg_lo, seg_hi = order[:-1][same], order[1:][same]
    return Reduction(ids, mean, basis, coords, residual, group, seg_lo.astype(np.int64), seg_hi.astype(np.int64))
