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
(:mod:`gamut.match.metrics`), so each segment is a bounded scalar
minimisation (:func:`scipy.optimize.minimize_scalar`, ``method="bounded"``)
of the squared distance; the sweep points themselves are evaluated exactly
(the bounded method never evaluates its bounds), and the best over segments
and sweep points wins (the lower alpha on exact ties).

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

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize, minimize_scalar

from gamut.errors import InvalidParameterError
from gamut.match.metrics import feature_map
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

#: absolute tolerance of the bounded scalar search, in the segment's unit parameter t
XATOL = 1e-9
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
        The target's table (:func:`gamut.match.targets.target_table`).
    wi_dir : (n_wi, 3) float
        Incident directions.
    grid : HemisphereGrid
        Exit bins.
    metric : {"log", "cuberoot"}
    mask : (n_wi, n_wo) bool or float, optional
        Bins that count (:func:`gamut.match.targets.target_mask`).

    Returns
    -------
    DensityFit
    """
    a = _axis("alphas", alphas)
    t, y = _tables(tables, (len(a),), target)
    # distances are Euclidean in feature space; F is not linear in the table, so map each trial table
    fy = feature_map(y, wi_dir, grid, metric, mask)
    fp = feature_map(t, wi_dir, grid, metric, mask)

    def sq(table: FloatArray) -> float:
        return float(np.sum((feature_map(table, wi_dir, grid, metric, mask) - fy) ** 2))

    point_sq = np.sum((fp - fy) ** 2, axis=1)
    j_best = int(np.argmin(point_sq))
    best = (float(point_sq[j_best]), float(a[j_best]), j_best, t[j_best])
    for j in range(len(a) - 1):
        lo, hi = t[j], t[j + 1]
        res = minimize_scalar(lambda s, lo=lo, hi=hi: sq((1.0 - s) * lo + s * hi), bounds=(0.0, 1.0), method="bounded",
                              options={"xatol": XATOL})
        s = float(res.x)
        if float(res.fun) < best[0]:
            best = (float(res.fun), float(a[j] + s * (a[j + 1] - a[j])), j, (1.0 - s) * lo + s * hi)
    err, alpha, seg, table = best
    bound = "lower" if alpha == a[0] else ("upper" if alpha == a[-1] else None)
    return DensityFit(alpha, np.asarray(table), float(np.sqrt(err)), seg, bound)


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
