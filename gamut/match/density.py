"""The continuous density alpha (and base albedo) of a PolyJet candidate (DESIGN sections 4.2 and 8).

A sweep simulates a dome family at a few densities ``a_0 < ... < a_k``; the
printer can realise any alpha in between (the lattice spacing is
continuous), so the best alpha for a target is solved, not looked up.

Interpolation. Between neighbouring sweep points the table is linear in
alpha,

``T(alpha) = (1 - t) T_j + t T_{j+1}``,  ``t = (alpha - a_j) / (a_{j+1} - a_j)``  in [0, 1],

which is exact for the paper's Eq. 1 [Rouiller2013]_,
``f_eff = (1 - alpha) f_b + alpha f_micro`` (linear in alpha), and otherwise
a first-order model of what the simulation adds (shadowing of the base by
the domes, interreflections). The metric is not linear in the table
(:mod:`gamut.match.metrics`), so each segment is a scalar minimisation of
the squared distance over ``t`` in [0, 1]; the sweep points themselves are
evaluated exactly, and the best over segments and sweep points wins (the
lower alpha on exact ties).

Search. All segments (of one candidate, or of many at once:
:func:`solve_densities`) are solved together with array operations. A
segment is skipped when a lower bound on its distance (the metric's map is
monotone in ``f``, so each bin's term is at least its distance to the
interval between the segment's end values) shows it cannot beat its
candidate's best sweep point. On the others, a lattice of 5 points per
segment brackets the best one, then safeguarded
Newton steps on the derivative of the squared distance, with the metric's
analytic first and second derivatives, shrink the bracket (a bisection
where a Newton step would leave it), to ``1e-9`` in ``t``. A segment whose
distance has two minima further apart than the lattice spacing (0.25 in
``t``) may be solved to the worse one; the smooth, near-linear tables of a
sweep have not shown one.

Second axis. Where a family also sweeps ``base_albedo``
(``polyjet_isotropic[m, alpha, base_albedo, wi, wo]``),
:func:`solve_density_albedo` interpolates bilinearly on each cell of the
(alpha, base_albedo) grid and minimises over the cell with L-BFGS-B from the
best point of a 5 x 5 lattice in it (and the cell's corners exactly).
Bilinear is exact for Eq. 1 with a Lambertian base (``f_b = rho / pi``), and
approximate where light bounces off the base more than once, or for the
coated-diffuse dome material whose body albedo follows ``rho``
(``rho / (1 - rho F_int)`` is not linear).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize

from gamut.errors import InvalidParameterError
from gamut.match.metrics import Metric, feature_map, get_metric, metric_weights
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

#: the search stops when every Newton (or bisection) step is below this, in the segment's unit parameter t
XATOL = 1e-9
#: points per segment of the starting lattice (ends included: the sweep points)
SEARCH_LATTICE = 5
#: relative difference of squared distances below which a sweep point and a segment's interior tie
TIE = 1e-12
#: squared distance below which a sweep point and a segment's interior tie whatever their ratio (rounding of ~0)
TIE_ABSOLUTE = 1e-24
#: most Newton steps per segment (each at least halves the bracket where Newton fails)
NEWTON_STEPS = 60
#: the lattice's points on a segment, s in [0, 1]
_SEARCH_POINTS = np.linspace(0.0, 1.0, SEARCH_LATTICE)
_SEARCH_POINTS.setflags(write=False)
#: per-cell starting lattice of the two-axis search
LATTICE = 5


@dataclass(frozen=True)
class DensityFit:
    """The best density of one candidate for one target.

    Attributes
    ----------
    alpha : float [dimensionless]
        Best density, in ``[a_0, a_k]``.
    table : (n_wi, n_wo) float [1/sr]
        The interpolated table at ``alpha``.
    error : float
        Its distance to the target (unit of the metric).
    segment : int
        ``j`` of the segment ``[a_j, a_{j+1}]`` holding ``alpha`` (``k`` at the last point).
    at_bound : {"lower", "upper", None}
        ``alpha`` is the sweep's smallest / largest density: the target may want one outside the gamut.
    """

    alpha: float
    table: FloatArray
    error: float
    segment: int
    at_bound: str | None


@dataclass(frozen=True)
class DensityAlbedoFit:
    """The best (density, base albedo) of one candidate for one target.

    Attributes
    ----------
    alpha : float [dimensionless]
    base_albedo : float [dimensionless]
    table : (n_wi, n_wo) float [1/sr]
        The bilinearly interpolated table.
    error : float
        Its distance to the target (unit of the metric).
    at_bound : tuple of str
        Which of ``"alpha_min"``, ``"alpha_max"``, ``"base_albedo_min"``, ``"base_albedo_max"`` the result lies on.
    """

    alpha: float
    base_albedo: float
    table: FloatArray
    error: float
    at_bound: tuple[str, ...]


def _axis(name: str, values: ArrayLike) -> FloatArray:
    a = np.asarray(values, float)
    if a.ndim != 1 or len(a) < 1 or not np.all(np.isfinite(a)):
        raise InvalidParameterError(name, f"must be a non-empty 1-D array of finite values, got shape {a.shape}")
    if np.any(np.diff(a) <= 0.0):
        raise InvalidParameterError(name, f"must be strictly increasing, got {a.tolist()}")
    return a


def _tables(tables: ArrayLike, lead: tuple[int, ...], target: ArrayLike) -> tuple[FloatArray, FloatArray]:
    t = np.asarray(tables, float)
    y = np.asarray(target, float)
    if y.ndim != 2 or t.shape != (*lead, *y.shape):
        raise InvalidParameterError("tables", f"must have shape {(*lead, *y.shape)} (sweep points, n_wi, n_wo), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidParameterError("tables", "holds NaN: a table of the sweep is not computed yet; finish (resume) the sweep "
                                              "or drop that sweep point")
    return t, y


def interpolate_tables(alphas: ArrayLike, tables: ArrayLike, alpha: float) -> FloatArray:
    """Piecewise-linear interpolation of ``tables`` (k+1, n_wi, n_wo) [1/sr] at ``alpha`` in ``[a_0, a_k]``."""
    a = _axis("alphas", alphas)
    t = np.asarray(tables, float)
    if t.shape[0] != len(a):
        raise InvalidParameterError("tables", f"need one table per alpha ({len(a)}), got {t.shape[0]}")
    if not (a[0] <= alpha <= a[-1]):
        raise InvalidParameterError("alpha", f"must be in [{a[0]:g}, {a[-1]:g}] (the sweep's densities), got {alpha!r}")
    if len(a) == 1:
        return np.asarray(t[0].copy())
    j = min(int(np.searchsorted(a, alpha, side="right")) - 1, len(a) - 2)
    s = (alpha - a[j]) / (a[j + 1] - a[j])
    return np.asarray((1.0 - s) * t[j] + s * t[j + 1])


def solve_density(alphas: ArrayLike, tables: ArrayLike, target: ArrayLike, wi_dir: ArrayLike, grid: HemisphereGrid,
                  metric: str = "log", mask: ArrayLike | None = None) -> DensityFit:
    """Solve the density in ``[a_0, a_k]`` whose interpolated table is nearest ``target`` (module docstring).

    Parameters
    ----------
    alphas : (k+1,) float [dimensionless]
        The sweep's densities, strictly increasing.
    tables : (k+1, n_wi, n_wo) float [1/sr]
        One candidate's tables along its alpha axis (the other axes fixed).
    target : (n_wi, n_wo) float [1/sr]
        The target's table (:func:`gamut.match.quadrature.target_table`).
    wi_dir : (n_wi, 3) float
        Incident directions.
    grid : HemisphereGrid
        Exit bins.
    metric : {"log", "cuberoot"}
    mask : (n_wi, n_wo) bool or float, optional
        Bins that count (:func:`gamut.match.quadrature.target_mask`).

    Returns
    -------
    DensityFit
    """
    a = _axis("alphas", alphas)
    t, y = _tables(tables, (len(a),), target)
    return solve_densities(a, t[None], y, wi_dir, grid, metric, mask)[0]


def solve_densities(alphas: ArrayLike, tables: ArrayLike, target: ArrayLike, wi_dir: ArrayLike, grid: HemisphereGrid,
                    metric: str = "log", mask: ArrayLike | None = None) -> list[DensityFit]:
    """:func:`solve_density` for ``G`` candidates on the same densities at once, ``tables`` (G, k+1, n_wi, n_wo) [1/sr].

    Every segment of every candidate is solved together (module docstring, *Search*); returns one fit per candidate.
    """
    a = _axis("alphas", alphas)
    t4 = np.asarray(tables, float)
    if t4.ndim != 4:
        raise InvalidParameterError("tables", f"must have shape (candidates, sweep points, n_wi, n_wo), got {t4.shape}")
    t, y = _tables(t4, t4.shape[:2], target)
    if len(a) != t.shape[1]:
        raise InvalidParameterError("tables", f"need one table per alpha ({len(a)}), got {t.shape[1]}")
    n_cand, n_pts = t.shape[:2]
    n = y.size
    spec = get_metric(metric)
    w = metric_weights(wi_dir, grid, mask).reshape(n)
    cos = np.broadcast_to(np.atleast_2d(np.asarray(wi_dir, float))[:, 2][:, None], y.shape).reshape(n)
    if np.any(t * cos.reshape(y.shape) <= -1.0) or np.any(y * cos.reshape(y.shape) <= -1.0):
        raise InvalidParameterError("tables", "BRDF values must be > -1 / cos theta_i [1/sr] (a BRDF is >= 0 up to its noise)")
    gy = spec.transform(y, cos.reshape(y.shape)[:, 0]).reshape(n)
    flat = t.reshape(n_cand, n_pts, n)
    g_pts = spec.transform(flat.reshape(-1, *y.shape), cos.reshape(y.shape)[:, 0]).reshape(n_cand, n_pts, n)
    point_sq = np.einsum("n,cpn->cp", w, (g_pts - gy) ** 2)
    # the sweep points themselves: exact, the lower alpha on ties
    j_pt = np.argmin(point_sq, axis=1)
    best_sq = point_sq[np.arange(n_cand), j_pt]
    best_s = np.zeros(n_cand)
    best_seg = j_pt.copy()
    if n_pts >= 2:
        s, sq = _segment_minima(flat, g_pts, point_sq, gy, w, cos, spec, y.shape)  # (n_cand, n_pts - 1) each
        j_seg = np.argmin(sq, axis=1)
        seg_sq = sq[np.arange(n_cand), j_seg]
        better = seg_sq < best_sq * (1.0 - TIE) - TIE_ABSOLUTE  # a sweep point wins a tie (within rounding)
        best_sq = np.where(better, seg_sq, best_sq)
        best_seg = np.where(better, j_seg, best_seg)
        best_s = np.where(better, s[np.arange(n_cand), j_seg], 0.0)
    fits = []
    for c in range(n_cand):
        j, frac = int(best_seg[c]), float(best_s[c])
        if frac == 0.0:
            alpha, table = float(a[j]), t[c, j]
        elif frac == 1.0:
            alpha, table = float(a[j + 1]), t[c, j + 1]
        else:
            alpha = float(a[j] + frac * (a[j + 1] - a[j]))
            table = (1.0 - frac) * t[c, j] + frac * t[c, j + 1]
        bound = "lower" if alpha == a[0] else ("upper" if alpha == a[-1] else None)
        fits.append(DensityFit(alpha, np.asarray(table), float(np.sqrt(max(float(best_sq[c]), 0.0))), j, bound))
    return fits


def _segment_minima(flat: FloatArray, g_pts: FloatArray, point_sq: FloatArray, gy: FloatArray, w: FloatArray,
                    cos: FloatArray, spec: Metric, shape: tuple[int, ...]) -> tuple[FloatArray, FloatArray]:
    """Minimise ``phi(s) = sum W (g((1 - s) T_j + s T_{j+1}) - g(y))^2`` over ``s`` in [0, 1] on every segment.

    ``flat`` (candidates, points, n) holds each candidate's tables, flattened from ``shape`` (n_wi, n_wo), ``g_pts``
    their metric map and ``point_sq`` (candidates, points) their ``phi`` at the sweep points; ``cos`` is each bin's
    incidence cosine.

    1. A lower bound prunes segments: ``g`` is monotone in ``f`` and ``f`` linear in ``s``, so each bin's term is
       at least its squared distance from ``g(y)`` to the interval between its two end values, and ``phi`` at least
       their weighted sum. A segment whose bound is not below its candidate's best sweep point cannot hold a
       better density and is left at its better end.
    2. A lattice of :data:`SEARCH_LATTICE` points on each remaining segment (its ends are the sweep points).
    3. Safeguarded Newton steps on ``phi'`` from the vertex of the parabola through the best lattice point and
       its neighbours (the metric's analytic first and second derivatives), bracketed by the lattice neighbours,
       with a bisection wherever Newton would leave the bracket or ``phi'' <= 0``, until every step is below
       :data:`XATOL`.

    Returns ``(s, phi(s))``, each (candidates, points - 1).
    """
    n_cand, n_pts, n = flat.shape
    n_seg = n_pts - 1
    g_lo, g_hi = g_pts[:, :-1], g_pts[:, 1:]
    gap = np.maximum(np.maximum(np.minimum(g_lo, g_hi) - gy, gy - np.maximum(g_lo, g_hi)), 0.0)
    bound = (gap * gap) @ w  # (n_cand, n_seg)
    best_point = point_sq.min(axis=1)
    keep = bound < best_point[:, None] * (1.0 - TIE) - TIE_ABSOLUTE
    # a pruned segment: its better end (the lower one on ties)
    right_better = point_sq[:, 1:] < point_sq[:, :-1]
    s_out = np.where(right_better, 1.0, 0.0).ravel()
    sq_out = np.where(right_better, point_sq[:, 1:], point_sq[:, :-1]).ravel()
    rows = np.flatnonzero(keep.ravel())
    if len(rows) == 0:
        return s_out.reshape(n_cand, n_seg), sq_out.reshape(n_cand, n_seg)
    lo = flat[:, :-1].reshape(-1, n)[rows]  # one row per (candidate, segment) kept
    d = (flat[:, 1:] - flat[:, :-1]).reshape(-1, n)[rows]
    lattice = _SEARCH_POINTS
    inner = lattice[1:-1]
    trial = lo[:, None, :] + inner[None, :, None] * d[:, None, :]
    cos_i = cos.reshape(shape)[:, 0]
    inner_sq = (spec.transform(trial.reshape(*trial.shape[:2], *shape), cos_i).reshape(trial.shape) - gy) ** 2 @ w
    grid_sq = np.concatenate([point_sq[:, :-1].reshape(-1, 1)[rows], inner_sq, point_sq[:, 1:].reshape(-1, 1)[rows]],
                             axis=1)
    r_all = np.arange(len(rows))
    i0 = np.argmin(grid_sq, axis=1)
    step = 1.0 / (SEARCH_LATTICE - 1)
    # the parabola through the best lattice point and its neighbours (the middle three where it is an end)
    j = np.minimum(np.maximum(i0, 1), SEARCH_LATTICE - 2)
    f0, f1, f2 = grid_sq[r_all, j - 1], grid_sq[r_all, j], grid_sq[r_all, j + 1]
    curv = f0 - 2.0 * f1 + f2
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(curv > 0.0, 0.5 * (f0 - f2) / curv, 0.0)
    lattice_min = grid_sq[r_all, i0]
    left = np.maximum(lattice[i0] - step, 0.0)
    right = np.minimum(lattice[i0] + step, 1.0)
    s = np.minimum(np.maximum(lattice[j] + np.minimum(np.maximum(offset, -1.0), 1.0) * step, left), right)
    active = np.arange(len(rows))  # rows still moving by more than XATOL; a converged row is left where it is
    for _ in range(NEWTON_STEPS):
        if len(active) == 0:
            break
        x = s[active]
        dd = d[active]
        g, d1, d2 = spec.derivatives(lo[active] + x[:, None] * dd, cos)
        r = g - gy
        grad = (r * d1 * dd) @ w
        hess = ((d1 * d1 + r * d2) * dd * dd) @ w
        # the minimum lies left of x where phi' > 0, right of it where phi' < 0
        right[active] = np.where(grad > 0.0, x, right[active])
        left[active] = np.where(grad < 0.0, x, left[active])
        lo_b, hi_b = left[active], right[active]
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = x - grad / hess
        ok = (hess > 0.0) & (newton >= lo_b) & (newton <= hi_b)
        new = np.where(grad == 0.0, x, np.where(ok, newton, 0.5 * (lo_b + hi_b)))
        s[active] = new
        active = active[np.abs(new - x) > XATOL]
    g, _, _ = spec.derivatives(lo + s[:, None] * d, cos)
    sq = (g - gy) ** 2 @ w
    # at a segment's end, the sweep point's own value (lo + 1 (hi - lo) need not round to hi)
    sq = np.where(s == 0.0, grid_sq[:, 0], np.where(s == 1.0, grid_sq[:, -1], sq))
    # a lattice point is kept where it beats the refined point (a bracket's end may beat a stalled interior point)
    better = sq < lattice_min
    s_out[rows] = np.where(better, s, lattice[i0])
    sq_out[rows] = np.where(better, sq, lattice_min)
    return s_out.reshape(n_cand, n_seg), sq_out.reshape(n_cand, n_seg)


def solve_density_albedo(alphas: ArrayLike, albedos: ArrayLike, tables: ArrayLike, target: ArrayLike, wi_dir: ArrayLike,
                         grid: HemisphereGrid, metric: str = "log", mask: ArrayLike | None = None) -> DensityAlbedoFit:
    """Solve (alpha, base_albedo) by bilinear interpolation of ``tables`` (k_a, k_b, n_wi, n_wo) [1/sr].

    Parameters
    ----------
    alphas : (k_a,) float [dimensionless]
        Densities, strictly increasing, at least 2.
    albedos : (k_b,) float [dimensionless]
        Base albedos, strictly increasing, at least 2.
    tables : (k_a, k_b, n_wi, n_wo) float [1/sr]
        One candidate's tables, in the store's axis order (alpha, then base_albedo).
    target, wi_dir, grid, metric, mask
        As for :func:`solve_density`.

    Returns
    -------
    DensityAlbedoFit
    """
    a = _axis("alphas", alphas)
    b = _axis("albedos", albedos)
    if len(a) < 2 or len(b) < 2:
        raise InvalidParameterError("tables", "need at least 2 densities and 2 base albedos; use solve_density for one axis")
    t, y = _tables(tables, (len(a), len(b)), target)
    fy = feature_map(y, wi_dir, grid, metric, mask)
    ft = feature_map(t, wi_dir, grid, metric, mask)

    def cell_table(i: int, j: int, s: float, r: float) -> FloatArray:
        return np.asarray((1 - s) * (1 - r) * t[i, j] + s * (1 - r) * t[i + 1, j] + (1 - s) * r * t[i, j + 1]
                          + s * r * t[i + 1, j + 1])

    def sq(table: FloatArray) -> float:
        return float(np.sum((feature_map(table, wi_dir, grid, metric, mask) - fy) ** 2))

    corner = np.sum((ft - fy) ** 2, axis=-1)
    i0, j0 = np.unravel_index(int(np.argmin(corner)), corner.shape)
    best = (float(corner[i0, j0]), float(a[i0]), float(b[j0]), t[i0, j0])
    lattice = np.linspace(0.0, 1.0, LATTICE)
    for i in range(len(a) - 1):
        for j in range(len(b) - 1):
            vals = [(sq(cell_table(i, j, s, r)), s, r) for s in lattice for r in lattice]
            _, s0, r0 = min(vals)
            res = minimize(lambda x, i=i, j=j: sq(cell_table(i, j, float(x[0]), float(x[1]))), np.array([s0, r0]),
                           method="L-BFGS-B", bounds=[(0.0, 1.0), (0.0, 1.0)], options={"ftol": 1e-15, "gtol": 1e-12})
            s, r = float(res.x[0]), float(res.x[1])
            if float(res.fun) < best[0]:
                best = (float(res.fun), float(a[i] + s * (a[i + 1] - a[i])), float(b[j] + r * (b[j + 1] - b[j])),
                        cell_table(i, j, s, r))
    err, alpha, albedo, table = best
    bounds = tuple(name for name, hit in (("alpha_min", alpha == a[0]), ("alpha_max", alpha == a[-1]),
                                          ("base_albedo_min", albedo == b[0]), ("base_albedo_max", albedo == b[-1])) if hit)
    return DensityAlbedoFit(alpha, albedo, np.asarray(table), float(np.sqrt(err)), bounds)


#: most exact evaluations :func:`refine_segment` spends on one candidate
REFINE_STEPS = 8
#: :func:`refine_segment` stops when a Newton step moves alpha by less than this [dimensionless]
ALPHA_TOL = 1e-6
#: a reduced-space ``t*`` this close to a segment's end starts at the sweep point itself
SNAP = 1e-3


@dataclass(frozen=True)
class SegmentFit:
    """The exact best point found along a candidate's alpha axis by :func:`refine_segment`.

    Attributes
    ----------
    segment : int
        ``j`` of the segment ``[a_j, a_{j+1}]``.
    s : float
        Position in it, [0, 1].
    sq : float
        The squared distance there (unit of the metric, squared).
    """

    segment: int
    s: float
    sq: float


def refine_segment(alphas: FloatArray, table: Callable[[int], np.ndarray], gy: np.ndarray, weights: np.ndarray | float,
                   cos: np.ndarray, metric: str, segment: int, s0: float) -> SegmentFit:
    """Minimise the exact squared distance along a candidate's piecewise-linear alpha axis, from a start point.

    Safeguarded Newton steps on ``phi(s) = sum W (g((1 - s) T_j + s T_{j+1}) - g(y))^2`` (the metric's analytic
    derivatives, as in :func:`solve_densities`), starting in segment ``segment`` at ``s0`` (a sweep point where
    ``s0`` is within :data:`SNAP` of an end); at a segment's end whose slope points out of it, the search moves
    to the neighbouring segment. Stops when a step moves alpha by less than :data:`ALPHA_TOL`, or after
    :data:`REFINE_STEPS` evaluations, and returns the best point evaluated (a sweep point on ties).

    Parameters
    ----------
    alphas : (k+1,) float
        The candidate's complete sweep points along alpha, increasing.
    table : callable
        ``table(j)`` returns its table at ``alphas[j]``, flattened (incidence, bin), (n,) float32 or float64; read
        once each, only where the search goes.
    gy : (n,) float, the dtype of the tables
        ``g(target)``, flattened.
    weights : (n,) float or float
        The metric's weights ``W`` (a scalar where all are equal).
    cos : (n,) float
        Each value's incidence cosine.
    metric : str
    segment : int
        Starting segment, in [0, k).
    s0 : float
        Starting position in it.

    Notes
    -----
    The arithmetic is in the tables' precision: for a store's float32 tables
    the squared distance is good to a relative ~1e-6. Each evaluation is one
    pass over the ``n`` values.
    """
    spec = get_metric(metric)
    read: dict[int, np.ndarray] = {}

    def at(i: int) -> np.ndarray:
        if i not in read:
            read[i] = table(i)
        return read[i]

    evaluate = _log_terms(at, gy, weights, cos) if metric == "log" else _metric_terms(at, gy, weights, cos, spec)
    j = int(segment)
    s = 0.0 if s0 < SNAP else (1.0 if s0 > 1.0 - SNAP else float(s0))
    best: SegmentFit | None = None
    visited: set[tuple[int, float]] = set()
    for _ in range(REFINE_STEPS):
        sq, grad, hess = evaluate(j, s)
        visited.add((j, s))
        point = s in (0.0, 1.0)
        if best is None or sq < best.sq or (sq == best.sq and point and best.s not in (0.0, 1.0)):
            best = SegmentFit(j, s, sq)
        if s == 1.0 and grad < 0.0 and j + 2 < len(alphas) and (j + 1, 0.0) not in visited:
            j, s = j + 1, 0.0
            continue
        if s == 0.0 and grad > 0.0 and j > 0 and (j - 1, 1.0) not in visited:
            j, s = j - 1, 1.0
            continue
        if grad == 0.0:
            break
        step = -grad / hess if hess > 0.0 else -math.copysign(0.25, grad)
        new = min(max(s + step, 0.0), 1.0)
        if abs(new - s) * (alphas[j + 1] - alphas[j]) < ALPHA_TOL or (j, new) in visited:
            break
        s = new
    if best is None:  # unreachable: the loop runs at least once (REFINE_STEPS >= 1)
        raise AssertionError("refine_segment evaluated no point")
    return best


_Terms = Callable[[int, float], tuple[float, float, float]]


def _metric_terms(at: Callable[[int], np.ndarray], gy: np.ndarray, weights: np.ndarray | float, cos: np.ndarray,
                  spec: Metric) -> _Terms:
    """``(phi, phi', phi'')`` at ``(j, s)`` for any metric, from its analytic derivatives (:func:`refine_segment`)."""
    steps: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # per segment: T_{j+1} - T_j and its square

    def evaluate(j: int, s: float) -> tuple[float, float, float]:
        lo, hi = at(j), at(j + 1)
        if j not in steps:
            steps[j] = (hi - lo, np.square(hi - lo))
        d, dd = steps[j]
        f = hi if s == 1.0 else (lo if s == 0.0 else lo + lo.dtype.type(s) * d)
        g, d1, d2 = spec.derivatives(f, cos)
        r = g - gy
        wr = r * weights
        sq = float(np.dot(wr, r))
        grad = 2.0 * float(np.dot(wr * d1, d))
        d1 *= d1
        d2 *= r
        d1 += d2
        hess = (2.0 * float(weights) * float(np.dot(d1, dd)) if not isinstance(weights, np.ndarray)
                else 2.0 * float(np.dot(d1 * weights, dd)))  # phi'' = 2 sum W (g'^2 + r g'') d^2
        return sq, grad, hess

    return evaluate


def _log_terms(at: Callable[[int], np.ndarray], gy: np.ndarray, weights: np.ndarray | float, cos: np.ndarray) -> _Terms:
    """:func:`_metric_terms` for the log metric in fewer passes over the values: the same quantities.

    With ``u(s) = 1 + f(s) cos theta_i = U_j + s B_j`` (``U_j = 1 + T_j cos theta_i``, kept per table;
    ``B_j = U_{j+1} - U_j``, per segment), ``g' d = q = B_j / u`` and ``g'' = -g'^2``, so
    ``phi' = 2 sum W r q`` and ``phi'' = 2 sum W q^2 (1 - r)`` (``r = ln u - g(y)``). At a sweep point ``u`` is
    that table's ``U`` itself, computed as :mod:`gamut.match.metrics` computes ``g(y)`` (an entry's own distance
    is then exactly 0). About 10 passes over the values an evaluation instead of 17.
    """
    dtype = gy.dtype
    c = np.asarray(cos, dtype)
    one = dtype.type(1.0)
    wa = np.asarray(weights, dtype) if isinstance(weights, np.ndarray) else None
    w = float(weights) if wa is None else 1.0
    u_of: dict[int, np.ndarray] = {}
    b_of: dict[int, np.ndarray] = {}

    def u_at(i: int) -> np.ndarray:
        if i not in u_of:
            u = at(i) * c
            u += one
            u_of[i] = u
        return u_of[i]

    def evaluate(j: int, s: float) -> tuple[float, float, float]:
        lo = u_at(j)
        if j not in b_of:
            b_of[j] = u_at(j + 1) - lo
        b = b_of[j]
        if s == 0.0:
            u = lo
        elif s == 1.0:
            u = u_at(j + 1)
        else:
            u = b * dtype.type(s)
            u += lo
        r = np.log(u)
        r -= gy
        q = b / u
        if wa is None:
            sq, grad, qq = float(np.dot(r, r)), float(np.dot(r, q)), float(np.dot(q, q))
            q *= q
            return w * sq, 2.0 * w * grad, 2.0 * w * (qq - float(np.dot(r, q)))
        wr = wa * r
        sq, grad = float(np.dot(wr, r)), float(np.dot(wr, q))
        q *= q
        return sq, 2.0 * grad, 2.0 * (float(np.dot(wa, q)) - float(np.dot(wr, q)))

    return evaluate
