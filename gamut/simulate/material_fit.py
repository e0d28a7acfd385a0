"""Fit a printer's base material, Lambert plus Blinn-Phong lobes, to measured BRDF samples (DESIGN section 6).

The model is the one every PolyJet material of the simulator uses
(:class:`gamut.simulate.materials.Material`, [BlinnPhong1977]_):

``f(wi, wo) = kd / pi + sum_l ks_l (m_l + 8) / (8 pi) (n.h)^m_l``   [1/sr]

with one or two lobes. Rouiller et al. 2013 [Rouiller2013]_ fitted this form
to VeroBlack+ and TangoBlack+ sheets bent onto a cylinder; a lab does the same
with its own samples (a MERL or RGL file, or a CSV of goniometer readings).

Error measure
-------------
The fit minimises the RMS of the log residuals

``r_n = ln(f_model(wi_n, wo_n) + eps) - ln(f_n + eps)``,  ``eps = 1e-4`` [1/sr],

over the samples with ``f_n`` finite (missing MERL cells and directions below
the horizon are dropped). A log residual is a relative error, so the diffuse
floor of a black material (``f`` about 0.003 1/sr) counts as much as the
specular peak (hundreds of times brighter), which a linear or
``ln(1 + f cos theta_i)`` measure would let the peak dominate. ``eps`` keeps
zero readings (noise floor) finite; it is 3 % of the diffuse level of a
material with ``kd = 0.01``. The reported ``rms_log_error`` is this RMS (natural
log units: 0.05 is about 5 % typical relative error).

Constraints and starts
----------------------
``kd`` in [0, 1], ``ks_l >= 0``, ``1 <= m_l <= 1e5`` and energy conservation
``kd + sum_l ks_l a(m_l) <= 1`` (``a(m)`` the lobe's albedo at normal
incidence, :func:`gamut.simulate.materials.blinn_phong_albedo`, its largest),
enforced by a penalty residual and, for the last rounding, by scaling. Two
lobes are kept ordered (``m_1 >= m_2``, written as ``m_2 = m_1 exp(-d)``,
``d >= 0``) and the fit starts from several pairs of exponents spread over
three decades, so that the lobes do not collapse onto one; the best of the
starts is kept. A two-lobe fit that finds no second lobe returns it with
``ks = 0``.

Sampling a measured BRDF
------------------------
:func:`sample_directions` gives the (wi, wo) pairs at which a MERL or RGL
table is read: incidences ``theta_i`` = 5, 15, ..., 75 degrees in the x-z
plane, and for each the exit directions whose half vector lies on a grid that
is quadratic in ``theta_h`` (as MERL's own theta_h axis; dense near the mirror
direction, where the lobes live) and uniform in ``phi_h``, mirrored about the
half vector; pairs with ``wo`` at or below 2 degrees of the horizon are
dropped. Monochrome values are the Rec. 709 luminance of the RGB table
(:func:`gamut.io.merl.rgb_luminance`) unless a channel is chosen.

References
----------
.. [BlinnPhong1977] J. F. Blinn, "Models of light reflection for computer
   synthesized pictures", SIGGRAPH 1977 (BlinnPhong1977 in BIBLIOGRAPHY.bib).
.. [Rouiller2013] O. Rouiller, B. Bickel, J. Kautz, W. Matusik, M. Alexa,
   "3D-printing spatially varying BRDFs", IEEE CG&A 33(6), 2013 (Rouiller2013).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares, minimize_scalar

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.materials import MAX_EXPONENT, blinn_phong_albedo, fresnel_dielectric

#: floor added to model and data before the logarithm [1/sr]
LOG_FLOOR = 1.0e-4
#: what :attr:`MaterialFit.metric` says
LOG_METRIC = f"rms of ln(f_model + {LOG_FLOOR:g}) - ln(f + {LOG_FLOOR:g}), f in 1/sr"
#: starting exponents (m_1, m_2) of two-lobe fits; one-lobe fits start from each m_1
TWO_LOBE_STARTS = ((3000.0, 100.0), (1000.0, 30.0), (300.0, 10.0), (100.0, 4.0), (3000.0, 300.0), (30.0, 3.0))
ONE_LOBE_STARTS = (3.0, 30.0, 300.0, 3000.0)
_PENALTY = 1.0e3


@dataclass(frozen=True)
class MaterialFit:
    """The fitted Lambert + Blinn-Phong material and how well it fits.

    Attributes
    ----------
    kd : float [dimensionless]
        Lambertian albedo, in [0, 1].
    lobes : tuple of (ks, m)
        Blinn-Phong lobes, sharpest first: ``ks`` [dimensionless] >= 0, ``m`` [dimensionless] in [1, 1e5].
    rms_log_error : float [ln units]
        RMS of the log residuals (module notes).
    samples : int
        Samples the fit used.
    starts : int
        Starting points tried.
    """

    kd: float
    lobes: tuple[tuple[float, float], ...]
    rms_log_error: float
    samples: int
    starts: int

    @property
    def albedo(self) -> float:
        """``kd + sum ks a(m)``: the albedo at normal incidence, <= 1."""
        return self.kd + sum(ks * blinn_phong_albedo(m) for ks, m in self.lobes)

    def evaluate(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Evaluate the fitted BRDF [1/sr] for local unit vectors (n, 3)."""
        return _evaluate(_cos_half(np.asarray(wi, float), np.asarray(wo, float)), self.kd, self.lobes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form: ``kd``, ``lobes`` [[ks, m], ...], ``rms_log_error``, ``samples``, ``metric``."""
        return {"kd": self.kd, "lobes": [[ks, m] for ks, m in self.lobes], "rms_log_error": self.rms_log_error,
                "samples": self.samples, "metric": LOG_METRIC}


def _cos_half(wi: FloatArray, wo: FloatArray) -> FloatArray:
    h = wi + wo
    return np.asarray(np.clip(h[:, 2] / np.maximum(np.linalg.norm(h, axis=1), 1e-300), 0.0, 1.0))


def _evaluate(cos_h: FloatArray, kd: float, lobes: tuple[tuple[float, float], ...] | list[tuple[float, float]]) -> FloatArray:
    f = np.full(cos_h.shape, kd / np.pi)
    for ks, m in lobes:
        f = f + ks * (m + 8.0) / (8.0 * np.pi) * cos_h**m
    return f


def _check_samples(wi: FloatArray, wo: FloatArray, value: FloatArray, n_params: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    wi = np.asarray(wi, float)
    wo = np.asarray(wo, float)
    v = np.asarray(value, float)
    if wi.ndim != 2 or wi.shape[1:] != (3,) or wo.shape != wi.shape or v.shape != (len(wi),):
        raise InvalidParameterError("samples", f"need wi (n, 3), wo (n, 3), value (n,), got {wi.shape}, {wo.shape}, {v.shape}")
    if np.any(np.isfinite(v) & (v < 0)):
        raise InvalidParameterError("samples", f"BRDF values must be >= 0 [1/sr]; {int(np.sum(v < 0))} are negative")
    keep = np.isfinite(v) & np.all(np.isfinite(wi), axis=1) & np.all(np.isfinite(wo), axis=1)
    wi, wo, v = wi[keep], wo[keep], v[keep]
    if np.any(wi[:, 2] <= 0) or np.any(wo[:, 2] <= 0):
        raise InvalidParameterError("samples", "every wi and wo must be above the surface (theta < 90 degrees)")
    if len(v) < 3 * n_params:
        raise InvalidParameterError("samples", f"need at least {3 * n_params} finite samples for {n_params} parameters, "
                                               f"got {len(v)}")
    if not np.any(v > 0):
        raise InvalidParameterError("samples", "every value is 0: nothing to fit")
    wi = wi / np.linalg.norm(wi, axis=1, keepdims=True)
    wo = wo / np.linalg.norm(wo, axis=1, keepdims=True)
    return wi, wo, v


def fit_material(wi: FloatArray, wo: FloatArray, value: FloatArray, lobes: int = 2) -> MaterialFit:
    """Fit ``kd`` and ``lobes`` Blinn-Phong lobes to samples ``value[n] = f(wi[n], wo[n])`` (module notes).

    Parameters
    ----------
    wi, wo : array (n, 3)
        Unit vectors in the local frame (DESIGN section 3, +z the normal), ``wi`` toward the light.
    value : array (n,) [1/sr]
        Measured BRDF values (not multiplied by a cosine); NaN marks a missing sample (dropped).
    lobes : int
        1 or 2.

    Returns
    -------
    MaterialFit

    Raises
    ------
    InvalidParameterError
        ``lobes`` for a count other than 1 or 2; ``samples`` for mismatched
        shapes, negative values, directions below the surface, too few
        finite samples or all-zero values.
    """
    if lobes not in (1, 2):
        raise InvalidParameterError("lobes", f"must be 1 or 2, got {lobes!r}")
    wi, wo, v = _check_samples(wi, wo, value, 1 + 2 * lobes)
    ch = _cos_half(wi, wo)
    target = np.log(v + LOG_FLOOR)
    root_n = np.sqrt(len(v))
    log_max = float(np.log(MAX_EXPONENT))

    def unpack(x: FloatArray) -> tuple[float, list[tuple[float, float]]]:
        m1 = float(np.exp(x[2]))
        out = [(float(x[1]), m1)]
        if lobes == 2:
            out.append((float(x[3]), max(1.0, m1 * float(np.exp(-x[4])))))
        return float(x[0]), out

    def residual(x: FloatArray) -> FloatArray:
        kd, lb = unpack(x)
        r = np.log(_evaluate(ch, kd, lb) + LOG_FLOOR) - target
        excess = kd + sum(ks * blinn_phong_albedo(m) for ks, m in lb) - 1.0
        return np.append(r, _PENALTY * root_n * max(excess, 0.0))

    # starting heights: the floor of the data for kd, the peak for the lobes
    floor = float(np.quantile(v, 0.2))
    peak = float(np.max(v))
    kd0 = float(np.clip(np.pi * floor, 1e-4, 0.9))
    lo = [0.0, 0.0, 0.0] + ([0.0, 0.0] if lobes == 2 else [])
    hi = [1.0, 1.0, log_max] + ([1.0, log_max] if lobes == 2 else [])
    starts: list[list[float]] = []
    pairs = TWO_LOBE_STARTS if lobes == 2 else tuple((m, m) for m in ONE_LOBE_STARTS)
    for m1, m2 in pairs:
        ks1 = float(np.clip((peak - floor) * 8.0 * np.pi / (m1 + 8.0), 1e-4, 0.5))
        x0 = [kd0, ks1, float(np.log(m1))]
        if lobes == 2:
            x0 += [min(ks1, 0.3), float(np.log(m1 / m2))]
        starts.append(x0)
    best = None
    for x0 in starts:
        res = least_squares(residual, x0, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=300 * len(x0))
        if best is None or res.cost < best.cost:
            best = res
    if best is None:  # pragma: no cover - the start list is never empty
        raise InvalidParameterError("lobes", "no starting point")
    kd, lb = unpack(best.x)
    total = kd + sum(ks * blinn_phong_albedo(m) for ks, m in lb)
    if total > 1.0:  # the penalty leaves at most a rounding error; scale it away
        kd, lb = kd / total, [(ks / total, m) for ks, m in lb]
    lb = sorted(lb, key=lambda p: -p[1])
    rms = float(np.sqrt(np.mean((np.log(_evaluate(ch, kd, lb) + LOG_FLOOR) - target) ** 2)))
    return MaterialFit(kd=kd, lobes=tuple(lb), rms_log_error=rms, samples=len(v), starts=len(starts))


def sample_directions(theta_i_deg: tuple[float, ...] = (5.0, 15.0, 25.0, 35.0, 45.0, 55.0, 65.0, 75.0),
                      theta_h_steps: int = 32, phi_h_steps: int = 16, min_elevation_deg: float = 2.0
                      ) -> tuple[FloatArray, FloatArray]:
    """Return the (wi, wo) pairs at which a tabulated BRDF is read for a fit (module notes).

    Parameters
    ----------
    theta_i_deg : tuple of float [deg]
        Incidence polar angles, azimuth 0.
    theta_h_steps : int
        Half-vector polar angles ``theta_h = (k / K)^2 pi / 2``, k = 0..K-1 (k = 0: the mirror direction).
    phi_h_steps : int
        Half-vector azimuths, uniform in [0, 2 pi).
    min_elevation_deg : float [deg]
        Exit directions lower than this above the horizon are dropped.

    Returns
    -------
    wi, wo : ndarray (n, 3)
        Unit vectors in the local frame of DESIGN section 3.
    """
    t = np.radians(np.asarray(theta_i_deg, float))
    th = (np.arange(theta_h_steps) / theta_h_steps) ** 2 * (0.5 * np.pi)
    ph = np.arange(phi_h_steps) / phi_h_steps * 2.0 * np.pi
    tt, hh, pp = np.meshgrid(t, th, ph, indexing="ij")
    wi = np.stack([np.sin(tt), np.zeros_like(tt), np.cos(tt)], axis=-1).reshape(-1, 3)
    h = np.stack([np.sin(hh) * np.cos(pp), np.sin(hh) * np.sin(pp), np.cos(hh)], axis=-1).reshape(-1, 3)
    wo = 2.0 * np.sum(wi * h, axis=1, keepdims=True) * h - wi
    keep = (wo[:, 2] > np.sin(np.radians(min_elevation_deg))) & (np.sum(wi * h, axis=1) > 0)
    # theta_h = 0 repeats once per phi_h: keep one
    keep &= ~((hh.reshape(-1) == 0.0) & (pp.reshape(-1) > 0.0))
    return wi[keep], wo[keep] / np.linalg.norm(wo[keep], axis=1, keepdims=True)


def fit_dielectric_eta(theta_deg: ArrayLike, reflectance: ArrayLike) -> tuple[float, float]:
    """Fit the index of refraction of a smooth dielectric to its specular reflectance against angle.

    Minimises ``sum (F(cos theta, eta) - R)^2`` over ``eta`` in [1.01, 4],
    ``F`` the unpolarised Fresnel reflectance
    (:func:`gamut.simulate.materials.fresnel_dielectric`).

    Parameters
    ----------
    theta_deg : array (n,) [deg]
        Angles of incidence, in [0, 90).
    reflectance : array (n,) [dimensionless]
        Measured specular reflectance (the mirror-direction energy over the incident energy), in [0, 1].

    Returns
    -------
    eta : float [dimensionless]
    rms : float [dimensionless]
        RMS residual of the reflectance.

    Raises
    ------
    InvalidParameterError
        ``theta_deg`` / ``reflectance`` out of range, mismatched, or fewer than 2 samples.
    """
    t = np.asarray(theta_deg, float)
    r = np.asarray(reflectance, float)
    if t.ndim != 1 or r.shape != t.shape or len(t) < 2:
        raise InvalidParameterError("reflectance", f"need at least 2 (theta_deg, reflectance) pairs, got {t.shape}, {r.shape}")
    if not (np.all(np.isfinite(t)) and np.all((t >= 0) & (t < 90))):
        raise InvalidParameterError("theta_deg", "angles must be in [0, 90) degrees")
    if not (np.all(np.isfinite(r)) and np.all((r >= 0) & (r <= 1))):
        raise InvalidParameterError("reflectance", "values must be in [0, 1]")
    c = np.cos(np.radians(t))
    res = minimize_scalar(lambda eta: float(np.sum((fresnel_dielectric(c, eta) - r) ** 2)), bounds=(1.01, 4.0),
                          method="bounded", options={"xatol": 1e-6})
    eta = float(res.x)
    return eta, float(np.sqrt(np.mean((fresnel_dielectric(c, eta) - r) ** 2)))
