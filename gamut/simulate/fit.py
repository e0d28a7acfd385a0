"""Fit analytic BRDF models to a BRDF table or to measured samples (DESIGN section 6, issue 3 item 4).

Models (one front door, :func:`fit_table` / :func:`fit_samples` with ``model=``):

``blinn-phong``
    ``f = kd / pi + ks (m + 8) / (8 pi) (n.h)^m``, the energy-normalised
    Blinn-Phong lobe of DESIGN section 6 [BlinnPhong1977]_; parameters
    ``kd``, ``ks``, ``m``.
``ashikhmin-shirley``
    ``f = kd / pi + ks sqrt((nu + 1)(nv + 1)) / (8 pi) (n.h)^e / ((h.k) max(cos theta_i, cos theta_o))``,
    ``e = (nu (h.u)^2 + nv (h.v)^2) / (1 - (n.h)^2)``, the specular lobe of
    Ashikhmin and Shirley 2000 [Ashikhmin2000]_ with ``u`` = +x. Deviation
    from the paper: no Schlick Fresnel factor (``ks`` takes its place) and a
    Lambertian diffuse term instead of the paper's coupled one, so that ``kd``
    and ``ks`` mean the same in both models.

Error measure. Tables are compared bin by bin, weighted by each bin's
projected solid angle, either linearly (the default for tables: the power in
each bin) or after a cube root, which compresses the range between a sharp
peak and the diffuse floor (the default for measured samples, and the
``cuberoot`` metric of the matching service). The reported ``relative_l1`` is
``sum |f_model - f| Omega_perp / sum f Omega_perp`` (power-weighted). Model
values for a table are bin averages, by quadrature on 4 x 4 equal-area
sub-cells a bin, so sharp lobes are compared with what the bins hold, not
with their value at the centre. ``ks`` may reach 4: a fitted model describes
a table, and need not be an energy-conserving :class:`Material` (a lattice of
mirror facets fitted with a Fresnel-free Blinn-Phong lobe gives ``ks`` about 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.table import BRDFTable

MAX_EXPONENT = 1.0e5
SUB = 4


def _cos_half(wi: FloatArray, wo: FloatArray) -> FloatArray:
    """``n.h`` of the half vector of unit vectors (..., 3), in [0, 1], without forming ``h``."""
    hx = wi[..., 0] + wo[..., 0]
    hy = wi[..., 1] + wo[..., 1]
    hz = wi[..., 2] + wo[..., 2]
    return np.asarray(np.clip(hz / np.sqrt(np.maximum(hx * hx + hy * hy + hz * hz, 1e-300)), 0.0, 1.0))


def where_above(wi: FloatArray, wo: FloatArray, f: FloatArray) -> FloatArray:
    """Return ``f`` where both directions are above the surface, 0 elsewhere (no pass over ``f`` when all of them are)."""
    up_i, up_o = wi[..., 2] > 0.0, wo[..., 2] > 0.0
    if up_i.all() and up_o.all():  # the quadrature's case: a pass over the inputs, not over their broadcast product
        return np.asarray(f)
    return np.asarray(np.where(up_i & up_o, f, 0.0))


def blinn_phong_brdf(wi: FloatArray, wo: FloatArray, kd: float, ks: float, m: float) -> FloatArray:
    """Lambert + energy-normalised Blinn-Phong [1/sr] for local unit vectors (..., 3)."""
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    f = ks * (m + 8.0) / (8.0 * np.pi) * _cos_half(wi, wo) ** m
    return where_above(wi, wo, f + kd / np.pi if kd else f)


def ashikhmin_shirley_brdf(wi: FloatArray, wo: FloatArray, kd: float, ks: float, nu: float, nv: float) -> FloatArray:
    """Lambert + Ashikhmin-Shirley specular lobe without Fresnel [1/sr] (u = +x), for local unit vectors (..., 3).

    ``ks sqrt((nu + 1)(nv + 1)) / (8 pi) (n.h)^e / ((h.k) max(cos theta_i, cos theta_o))`` with
    ``e = (nu h_u^2 + nv h_v^2) / (1 - (n.h)^2)`` [Ashikhmin2000]_. Written on the components of ``s = wi + wo``,
    from which ``|s|`` cancels: ``e = (nu s_x^2 + nv s_y^2) / (s_x^2 + s_y^2)`` and, for unit vectors,
    ``h.k = |s| / 2``.
    """
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    sx = wi[..., 0] + wo[..., 0]
    sy = wi[..., 1] + wo[..., 1]
    sz = wi[..., 2] + wo[..., 2]
    x2, y2 = sx * sx, sy * sy
    xy2 = x2 + y2
    norm = np.sqrt(np.maximum(xy2 + sz * sz, 1e-300))
    ch = np.clip(sz / norm, 0.0, 1.0)
    x2 *= nu
    y2 *= nv
    x2 += y2
    e = x2 / np.maximum(xy2, 1e-300)  # the lobe's exponent; 0 along the normal (any value gives (n.h)^e = 1 there)
    lobe = np.where(ch > 0.0, ch**e, 0.0)
    denom = np.maximum(0.5 * norm, 1e-12) * np.maximum(wi[..., 2], wo[..., 2])
    f = (ks * np.sqrt((nu + 1.0) * (nv + 1.0)) / (8.0 * np.pi)) * lobe / denom
    return where_above(wi, wo, f + kd / np.pi if kd else f)


@dataclass(frozen=True)
class _Model:
    names: tuple[str, ...]
    evaluate: Callable[..., FloatArray]
    log_params: tuple[str, ...]
    starts: tuple[dict[str, float], ...]


MODELS: dict[str, _Model] = {
    "blinn-phong": _Model(("kd", "ks", "m"), blinn_phong_brdf, ("m",),
                          tuple({"m": m} for m in (3.0, 30.0, 300.0, 3000.0))),
    "ashikhmin-shirley": _Model(("kd", "ks", "nu", "nv"), ashikhmin_shirley_brdf, ("nu", "nv"),
                                tuple({"nu": a, "nv": b} for a, b in ((10.0, 10.0), (100.0, 100.0), (1000.0, 1000.0),
                                                                      (30.0, 300.0), (300.0, 30.0)))),
}


@dataclass(frozen=True)
class FitResult:
    """The best parameters of a model and how well they fit.

    Attributes
    ----------
    model : str
    params : dict of str to float
    relative_l1 : float [dimensionless]
        Power-weighted relative L1 error (tables) or plain relative L1 (samples).
    rms_cuberoot : float [sr^-1/3]
        Weighted RMS of the cube-root residuals.
    success : bool
    evaluations : int
    """

    model: str
    params: dict[str, float]
    relative_l1: float
    rms_cuberoot: float
    success: bool
    evaluations: int

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON)."""
        return {"model": self.model, "params": self.params, "relative_l1": self.relative_l1,
                "rms_cuberoot": self.rms_cuberoot, "success": self.success, "evaluations": self.evaluations}


def _model(name: str) -> _Model:
    if name not in MODELS:
        raise InvalidParameterError("model", f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[name]


METRICS: dict[str, Callable[[FloatArray], FloatArray]] = {"cuberoot": np.cbrt, "linear": lambda x: np.asarray(x)}


def _fit(model: str, predict: Callable[[dict[str, float]], FloatArray], data: FloatArray, weights: FloatArray,
         albedo_hint: float, metric: str) -> FitResult:
    spec = _model(model)
    if metric not in METRICS:
        raise InvalidParameterError("metric", f"unknown metric {metric!r}; known: {', '.join(METRICS)}")
    g = METRICS[metric]
    target = g(data)
    sw = np.sqrt(weights)

    def unpack(x: FloatArray) -> dict[str, float]:
        return {k: float(np.exp(v) if k in spec.log_params else v) for k, v in zip(spec.names, x, strict=True)}

    def residual(x: FloatArray) -> FloatArray:
        return np.asarray((g(predict(unpack(x))) - target) * sw)

    lo = [0.0] * len(spec.names)  # kd, ks >= 0; log exponents >= 0, i.e. exponents >= 1
    hi = [1.0 if k == "kd" else (4.0 if k == "ks" else float(np.log(MAX_EXPONENT))) for k in spec.names]
    best = None
    for start in spec.starts:
        x0 = [min(max(albedo_hint * 0.2, 1e-3), 0.9) if k == "kd" else (min(max(albedo_hint * 0.8, 1e-3), 3.9) if k == "ks"
              else float(np.log(start[k]))) for k in spec.names]
        res = least_squares(residual, x0, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=400)
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None  # noqa: S101 - the start list is never empty
    params = unpack(best.x)
    pred = predict(params)
    rel = float(np.sum(weights * np.abs(pred - data)) / max(float(np.sum(weights * data)), 1e-300))
    rms = float(np.sqrt(np.sum(weights * (np.cbrt(pred) - np.cbrt(data)) ** 2) / np.sum(weights)))
    return FitResult(model, params, rel, rms, bool(best.success), int(best.nfev))


def fit_table(table: BRDFTable, model: str = "blinn-phong", metric: str = "linear") -> FitResult:
    """Fit ``model`` to every incidence of ``table`` at once (bin averages compared with bin averages).

    ``metric="linear"`` (default) compares the power in each bin: the best
    smooth lobe through a spiky table (mirror facets of a dome give one spike
    a facet) is then its local average. ``"cuberoot"`` weighs the diffuse
    floor more, for smooth tables.
    """
    spec = _model(model)
    grid = table.grid
    sub = grid.subcell_directions(SUB)  # (n_wo, SUB^2, 3)
    wi = table.wi_dir

    def predict(p: dict[str, float]) -> FloatArray:
        rows = [grid.bin_average(spec.evaluate(np.broadcast_to(w, sub.shape), sub, **p), SUB) for w in wi]
        return np.concatenate(rows)

    data = table.brdf.ravel()
    weights = np.tile(grid.projected_solid_angle, len(wi))
    return _fit(model, predict, data, weights, float(np.mean(table.albedo())), metric)


def fit_samples(wi: FloatArray, wo: FloatArray, value: FloatArray, model: str = "blinn-phong",
                metric: str = "cuberoot") -> FitResult:
    """Fit ``model`` to measured samples ``value[n] = f(wi[n], wo[n])`` [1/sr] (local unit vectors (n, 3)).

    Raises
    ------
    InvalidParameterError
        For mismatched shapes, too few samples, directions below the surface
        or negative / non-finite values.
    """
    wi = np.asarray(wi, float)
    wo = np.asarray(wo, float)
    v = np.asarray(value, float)
    if wi.shape != wo.shape or wi.ndim != 2 or wi.shape[1] != 3 or v.shape != (len(wi),):
        raise InvalidParameterError("samples", f"need wi (n, 3), wo (n, 3), value (n,), got {wi.shape}, {wo.shape}, {v.shape}")
    if len(v) < len(_model(model).names) + 1:
        raise InvalidParameterError("samples", f"need more than {len(_model(model).names)} samples, got {len(v)}")
    if np.any(wi[:, 2] <= 0) or np.any(wo[:, 2] <= 0):
        raise InvalidParameterError("samples", "every wi and wo must be above the surface (z > 0)")
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InvalidParameterError("samples", "values must be finite and >= 0")
    spec = _model(model)
    wi = wi / np.linalg.norm(wi, axis=1, keepdims=True)
    wo = wo / np.linalg.norm(wo, axis=1, keepdims=True)
    albedo_hint = float(np.pi * np.median(v))
    return _fit(model, lambda p: spec.evaluate(wi, wo, **p), v, np.ones(len(v)), max(albedo_hint, 0.05), metric)
