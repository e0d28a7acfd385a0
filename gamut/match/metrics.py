"""Distances between BRDF tables on a gamut's grid (DESIGN section 8).

Both tables are ``(n_wi, n_wo)`` cosine-weighted bin averages [1/sr] on the
same incidences ``wi_dir`` and :class:`~gamut.simulate.bins.HemisphereGrid`
(what the store holds and :func:`gamut.match.quadrature.target_table` returns).
Every metric is a weighted RMS of the difference of a pointwise map ``g``:

``d(a, b) = sqrt( sum_ik W_ik (g_i(a_ik) - g_i(b_ik))^2 )``,
``W_ik = m_ik Omega_k / sum_jl m_jl Omega_l``

``Omega_k`` is the plain solid angle of exit bin ``k`` (``2 pi / n^2`` on the
equal-area grid, so every bin counts the same), every incidence counts the
same, and ``m`` is the optional mask (0/1 or weights >= 0) that a tabulated
target brings. The solid angle, not the projected one, because the
``cos theta_o`` weighting is already inside each bin average; weighting by it
again would discount the grazing exits twice.

=============  ============================================  ==================  =======================
``metric``     ``g_i(f)``                                    unit of ``d``       use
=============  ============================================  ==================  =======================
``"log"``      ``ln(1 + f cos theta_i)``                     dimensionless       default: perceptual
``"cuberoot"`` ``f^(1/3)``                                   [sr^-1/3]           as :mod:`~gamut.simulate.fit`
=============  ============================================  ==================  =======================

``"log"`` follows the fitting error of Löw et al. [Low2012]_, the RMS of
``ln(1 + f cos theta_i)`` differences: ``cos theta_i = wi_dir[i, 2]`` is the
incidence cosine (not the exit one), so ``f cos theta_i`` is the radiance
reflected toward ``wo`` per unit of radiance times solid angle arriving from
``wi``, and the logarithm of one plus it compresses a specular peak against
the diffuse floor roughly as vision does (``ln(1 + x) ~ x`` on a dark floor).
The weights above are our choice; the paper states its error over its
measured samples. ``"cuberoot"`` is the cube-root
metric of :mod:`gamut.simulate.fit` (the lightness-like compression of
CIELAB), on ``f`` itself. With a fixed mask both are Euclidean distances
between :func:`feature_map` vectors, which is what the index searches.

Uncomputed tables read NaN in the store; their distances are NaN.

References
----------
.. [Low2012] J. Löw, J. Kronander, A. Ynnerman, J. Unger, "BRDF models for
   accurate and efficient rendering of glossy surfaces", ACM Transactions on
   Graphics 31(1), 9:1-9:14, 2012.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

#: tables mapped at once by :func:`distances` (bounds the float64 working memory)
CHUNK = 256


@dataclass(frozen=True)
class Metric:
    """One metric of the table above.

    Attributes
    ----------
    name : str
    transform : callable
        ``transform(tables (..., n_wi, n_wo) [1/sr], cos_i (n_wi,)) -> g(tables)``.
    derivatives : callable
        ``derivatives(tables, cos_i) -> (g, dg/df, d2g/df2)``, the map and its first two derivatives in ``f``
        (for the Newton steps of :mod:`gamut.match.density`); ``cos_i`` broadcasts against ``tables``.
    unit : str
        Unit of the distance.
    description : str
    """

    name: str
    transform: Callable[[FloatArray, FloatArray], FloatArray]
    derivatives: Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray]]
    unit: str
    description: str


def _log(tables: FloatArray, cos_i: FloatArray) -> FloatArray:
    return np.asarray(np.log1p(tables * cos_i[:, None]))


def _cuberoot(tables: FloatArray, cos_i: FloatArray) -> FloatArray:
    return np.asarray(np.cbrt(tables))


def _log_derivatives(f: FloatArray, cos: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    u = 1.0 + f * cos
    d1 = cos / u
    return np.log(u), d1, -d1 * d1


#: |f| below which the cube root's derivatives are taken at this value [1/sr] (they diverge at 0)
CUBEROOT_FLOOR = 1e-9


def _cuberoot_derivatives(f: FloatArray, cos: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    g = np.cbrt(f)
    c = np.cbrt(np.maximum(np.abs(f), CUBEROOT_FLOOR))
    d1 = 1.0 / (3.0 * c * c)
    return g, d1, -2.0 * np.sign(f) * d1 / (3.0 * c * c * c)


METRICS: dict[str, Metric] = {
    "log": Metric("log", _log, _log_derivatives, "1",
                  "RMS of ln(1 + f cos theta_i) differences, solid-angle weighted [Low2012]"),
    "cuberoot": Metric("cuberoot", _cuberoot, _cuberoot_derivatives, "sr^-1/3",
                       "RMS of f^(1/3) differences, solid-angle weighted"),
}


def get_metric(metric: str) -> Metric:
    """Return the :class:`Metric` called ``metric``; :class:`InvalidParameterError` naming the known ones otherwise."""
    if metric not in METRICS:
        raise InvalidParameterError("metric", f"unknown metric {metric!r}; known: {', '.join(METRICS)}")
    return METRICS[metric]


def _shape(wi_dir: ArrayLike, grid: HemisphereGrid) -> tuple[FloatArray, tuple[int, int]]:
    w = np.atleast_2d(np.asarray(wi_dir, float))
    if w.ndim != 2 or w.shape[1] != 3:
        raise InvalidParameterError("wi_dir", f"must have shape (n_wi, 3), got {w.shape}")
    return w, (len(w), grid.size)


def metric_weights(wi_dir: ArrayLike, grid: HemisphereGrid, mask: ArrayLike | None = None) -> FloatArray:
    """Return the weights ``W`` (n_wi, n_wo) of the module docstring [dimensionless]; they sum to 1.

    Parameters
    ----------
    wi_dir : (n_wi, 3) float
        Incident directions.
    grid : HemisphereGrid
        The exit bins.
    mask : (n_wi, n_wo) bool or float, optional
        Which bins count (or how much, >= 0); default all.
    """
    _, shape = _shape(wi_dir, grid)
    if mask is None:  # every bin the same solid angle, every incidence the same weight
        return np.full(shape, 1.0 / (shape[0] * shape[1]))
    m = np.asarray(mask, float)
    try:
        m = np.broadcast_to(m, shape)
    except ValueError:
        raise InvalidParameterError("mask", f"must broadcast to (n_wi, n_wo) = {shape}, got {m.shape}") from None
    if not np.all(np.isfinite(m)) or np.any(m < 0.0):
        raise InvalidParameterError("mask", "must be finite and >= 0")
    w = grid.solid_angle * m
    total = float(w.sum())
    if total <= 0.0:
        raise InvalidParameterError("mask", "selects no bin; a target needs at least one known bin")
    return np.asarray(w / total)


def transform(tables: ArrayLike, wi_dir: ArrayLike, metric: str = "log") -> FloatArray:
    """Apply the metric's pointwise map ``g`` to tables (..., n_wi, n_wo) [1/sr] (float64).

    Raises
    ------
    InvalidParameterError
        For a shape that does not end in (n_wi, n_wo), or values below ``-1 / cos theta_i``.

    Notes
    -----
    A simulated bin is an unbiased Monte Carlo estimate and may dip slightly below 0 within its noise (the
    splitting estimator of :mod:`gamut.simulate.gonio`); both maps are defined there (``log1p`` above -1, the
    real cube root everywhere), so such values are used as they are, not clipped.
    """
    spec = get_metric(metric)
    w = np.atleast_2d(np.asarray(wi_dir, float))
    t = np.asarray(tables, float)
    if t.ndim < 2 or t.shape[-2] != len(w):
        raise InvalidParameterError("tables", f"must have shape (..., n_wi={len(w)}, n_wo), got {t.shape}")
    if np.any(t * w[:, 2][:, None] <= -1.0):
        raise InvalidParameterError("tables", "BRDF values must be > -1 / cos theta_i [1/sr] (a BRDF is >= 0 up to its noise)")
    return spec.transform(t, w[:, 2])


def feature_map(tables: ArrayLike, wi_dir: ArrayLike, grid: HemisphereGrid, metric: str = "log",
                mask: ArrayLike | None = None) -> FloatArray:
    """Map tables (..., n_wi, n_wo) to vectors (..., n_wi n_wo) whose Euclidean distance is :func:`distance`.

    ``F(t) = sqrt(W) g(t)``, flattened row-major (incidence, then bin), with
    ``W`` of :func:`metric_weights`, so that
    ``distance(a, b) = |F(a) - F(b)|`` for the same mask.
    """
    _, shape = _shape(wi_dir, grid)
    t = np.asarray(tables)
    if t.shape[-2:] != shape:
        raise InvalidParameterError("tables", f"must have shape (..., n_wi, n_wo) = (..., {shape[0]}, {shape[1]}), got {t.shape}")
    f = transform(t, wi_dir, metric) * np.sqrt(metric_weights(wi_dir, grid, mask))
    return np.asarray(f.reshape(*t.shape[:-2], shape[0] * shape[1]))


def distances(candidates: ArrayLike, target: ArrayLike, wi_dir: ArrayLike, grid: HemisphereGrid, metric: str = "log",
              mask: ArrayLike | None = None) -> FloatArray:
    """Distance of each of ``candidates`` (N, n_wi, n_wo) to ``target`` (n_wi, n_wo), (N,) (unit of the metric).

    Vectorised over chunks of :data:`CHUNK` tables (float32 store tables are
    mapped in float64). NaN tables give NaN.
    """
    _, shape = _shape(wi_dir, grid)
    c = np.asarray(candidates)
    if c.ndim != 3 or c.shape[1:] != shape:
        raise InvalidParameterError("candidates", f"must have shape (N, {shape[0]}, {shape[1]}), got {c.shape}")
    ft = feature_map(target, wi_dir, grid, metric, mask)
    out = np.empty(len(c))
    for start in range(0, len(c), CHUNK):
        fc = feature_map(c[start:start + CHUNK], wi_dir, grid, metric, mask)
        out[start:start + CHUNK] = np.sqrt(np.sum((fc - ft) ** 2, axis=1))
    return out


def distance(a: ArrayLike, b: ArrayLike, wi_dir: ArrayLike, grid: HemisphereGrid, metric: str = "log",
             mask: ArrayLike | None = None) -> float:
    """Distance between two tables (n_wi, n_wo) [1/sr] under ``metric`` (the module docstring's table).

    Parameters
    ----------
    a, b : (n_wi, n_wo) float [1/sr]
        Cosine-weighted bin averages on the same grid.
    wi_dir : (n_wi, 3) float
        Their incident directions (local frame, DESIGN section 3).
    grid : HemisphereGrid
        Their exit bins.
    metric : {"log", "cuberoot"}
    mask : (n_wi, n_wo) bool or float, optional
        Bins that count (e.g. :func:`gamut.match.quadrature.target_mask`).

    Returns
    -------
    float
        ``sqrt(sum W (g(a) - g(b))^2)``; dimensionless for ``"log"``, [sr^-1/3] for ``"cuberoot"``.
    """
    return float(distances(np.asarray(a)[None], b, wi_dir, grid, metric, mask)[0])
