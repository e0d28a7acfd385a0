"""Calibrating a DLP profile from measurements: the cure-depth law and the printed-surface model.

DESIGN section 5, [Luongo2020]_. Two fits, both non-linear least squares
(``scipy.optimize.least_squares``, trust-region reflective), both with
standard errors from the Jacobian at the optimum,

    cov = s^2 (J^T J)^-1,   s^2 = sum r^2 / (n - p),

n residuals, p parameters, and 95 % confidence intervals theta +- t_{0.975,
n - p} se (Student's t).

Cure-depth law (:func:`fit_cure_law`). A greyscale gradient print: pads
exposed at grey levels I, their grown heights h [um] measured as
[Luongo2020]_ did. The law tau f(I) = alpha + beta ln(I - gamma) holds where
something grew, so only levels with h > 0 enter the fit; the levels that grew
nothing must lie at or below the fitted threshold exp(-alpha / beta) + gamma,
within the threshold's own uncertainty, or the law does not describe the
print and the fit is refused. alpha, beta, gamma need at least 4 distinct
grown levels (3 parameters and one degree of freedom).

Printed-surface model (:func:`fit_surface`). Measured areal roughness Sa, Sq
[um] of noise samples printed at amplitudes A and frequencies B. The free
parameters are the profile's ``step_gain`` k and ``ground_scale`` s
(:mod:`gamut.dlp.surface`); the cure law, pitch and clamp stay those of the
base printer. Residuals are relative, (model - measured) / measured, for Sa
and for Sq of each sample, so that a 2 um and a 10 um sample weigh alike.
The model's Sa and Sq are those of a 2 x 2 mm patch (the paper's sample
size) levelled by a least-squares plane, as a microscope reports them.
Sa and Sq of one sample are nearly proportional (Sa / Sq about 0.79 for
every cell of Table 1), so the 2 n residuals carry little more than n
independent numbers and the standard errors are on the optimistic side.

:data:`LUONGO2020_TABLE1` holds the five cells of [Luongo2020]_ Table 1 the
shipped profile is fitted to; the sixth, (A, B) = (2, 32), is not among them
and the profile records the model's prediction for it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, stats

from gamut.dlp.patterns import make_pattern
from gamut.dlp.printer import DLPPrinter, cure_height
from gamut.dlp.roughness import sa_um, sq_um
from gamut.dlp.surface import ground_noise, sample_positions, surface_heights
from gamut.errors import InvalidParameterError

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

LUONGO2020_TABLE1 = ((0.625, 16.0, 2.21, 2.82), (2.0, 16.0, 3.30, 4.20), (3.0, 16.0, 5.53, 6.94),
                     (0.625, 32.0, 2.90, 3.64), (3.0, 32.0, 7.95, 10.10))
"""(A, B [1/mm], Sa [um], Sq [um]) of noise samples, 2 x 2 mm, 1x lens, microscope: [Luongo2020]_ Table 1, five of six cells."""

UNFITTED_CELL = (2.0, 32.0)
"""The cell of [Luongo2020]_ Table 1 the shipped fit did not use; the profile records the prediction."""

SAMPLE_MM = (2.0, 2.0)
"""Size of the paper's roughness samples [mm]."""

LEVEL = "plane"
"""Levelling of the model's Sa and Sq (:func:`gamut.dlp.roughness.levelled`), as microscope software does."""

CONFIDENCE = 0.95


def _covariance(jac: FloatArray, residuals: FloatArray, n_params: int, what: str) -> tuple[FloatArray, int]:
    """Return (s^2 (J^T J)^-1, n - p); refuse a singular problem naming ``what``."""
    dof = residuals.size - n_params
    jtj = jac.T @ jac
    if dof < 1 or not np.all(np.isfinite(jtj)) or np.linalg.matrix_rank(jtj) < n_params or np.linalg.cond(jtj) > 1e14:
        raise InvalidParameterError(what, "the measurements do not determine the parameters (singular least-squares problem)")
    s2 = float(residuals @ residuals) / dof
    return np.asarray(s2 * np.linalg.inv(jtj), dtype=np.float64), dof


# --- the cure-depth law -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CureLawFit:
    """The cure-depth law fitted to a gradient print (:func:`fit_cure_law`).

    Attributes
    ----------
    alpha_um, beta_um : float [um]
        tau f(I) = alpha + beta ln(I - gamma).
    gamma : float
        Exposure offset.
    stderr : dict of str to float
        Standard errors of ``alpha_um``, ``beta_um``, ``gamma`` (same units).
    ci95 : dict of str to (float, float)
        95 % confidence intervals (Student's t with ``dof`` degrees of freedom).
    dof : int
        Grown rows minus 3.
    rms_um : float [um]
        Root mean square residual of the grown rows.
    grey, height_um, residual_um : ndarray
        Every row as given, and model minus measured (0 for a row that grew
        nothing and is predicted to grow nothing).
    grown : ndarray of bool
        The rows that entered the fit (height > 0).
    threshold : float
        exp(-alpha / beta) + gamma, with its standard error ``threshold_stderr``.
    highest_zero : float or None
        The highest grey level that grew nothing, if any.
    """

    alpha_um: float
    beta_um: float
    gamma: float
    stderr: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    dof: int
    rms_um: float
    grey: FloatArray
    height_um: FloatArray
    residual_um: FloatArray
    grown: NDArray[np.bool_]
    threshold: float
    threshold_stderr: float
    highest_zero: float | None

    def calibration(self, tau_um: float) -> dict[str, float]:
        """Keywords of :func:`gamut.dlp.printer.cure_height` for a layer of ``tau_um`` [um]."""
        return {"alpha_um": self.alpha_um, "beta_um": self.beta_um, "gamma": self.gamma, "tau_um": tau_um}


def _law(p: FloatArray, grey: FloatArray) -> FloatArray:
    return p[0] + p[1] * np.log(grey - p[2])


def fit_cure_law(grey: ArrayLike, height_um: ArrayLike) -> CureLawFit:
    """Fit alpha, beta, gamma of tau f(I) = alpha + beta ln(I - gamma) to a greyscale gradient print.

    Parameters
    ----------
    grey : array_like (n,)
        Grey levels I of the pads, fractions of full exposure in [0, 1]
        (a level may repeat: several pads or measurements).
    height_um : array_like (n,) [um]
        Their measured grown heights, >= 0; 0 for a pad that grew nothing.

    Returns
    -------
    CureLawFit

    Raises
    ------
    InvalidParameterError
        ``grey`` / ``height_um`` for non-finite or out-of-range values or
        arrays of different lengths; ``height_um`` when fewer than 4 distinct
        levels grew (none grew: "no level above threshold"), when the fit
        cannot determine the parameters, or when a level that grew nothing
        lies clearly above the fitted threshold.

    Notes
    -----
    Start: gamma = 0 and a straight line of h against ln I. gamma is bounded
    below the lowest grown level (the logarithm's domain) and beta > 0 (more
    light cures deeper). A zero level I_z contradicts the law when
    I_z > threshold + 3 se(threshold) and the law there predicts more than
    3 rms of growth.
    """
    g = np.asarray(grey, dtype=np.float64).ravel()
    h = np.asarray(height_um, dtype=np.float64).ravel()
    if g.size != h.size:
        raise InvalidParameterError("grey", f"has {g.size} values but height_um has {h.size}")
    if not np.all(np.isfinite(g)):
        raise InvalidParameterError("grey", "values must be finite")
    if not np.all(np.isfinite(h)):
        raise InvalidParameterError("height_um", "values must be finite")
    if g.size and (g.min() < 0.0 or g.max() > 1.0):
        raise InvalidParameterError("grey", f"must be fractions of full exposure in [0, 1], got {g.min():g} to {g.max():g}")
    if h.size and h.min() < 0.0:
        raise InvalidParameterError("height_um", f"heights must be >= 0 um, got {h.min():g}")
    grown = h > 0.0
    levels = np.unique(g[grown])
    if levels.size == 0:
        raise InvalidParameterError("height_um", "no level grew (every height is 0): no level above the threshold, "
                                                 "nothing to fit; expose a gradient that reaches full exposure")
    if levels.size < 4 or levels.max() <= 0.0:
        raise InvalidParameterError("height_um", f"only {levels.size} distinct grey level(s) grew; alpha, beta and gamma need "
                                                 "at least 4 (print a gradient with more levels above the threshold)")
    gg, hh = g[grown], h[grown]
    slope, intercept = np.polyfit(np.log(gg), hh, 1)
    beta0 = max(float(slope), 1e-3)
    lowest = float(levels.min())
    p0 = np.array([float(intercept), beta0, min(0.0, lowest - 1e-3)])
    lower = np.array([-np.inf, 1e-9, -1.0])
    upper = np.array([np.inf, np.inf, lowest - 1e-9])
    p0 = np.clip(p0, lower + 1e-9, upper - 1e-9)

    def residual(p: FloatArray) -> FloatArray:
        return _law(p, gg) - hh

    def jacobian(p: FloatArray) -> FloatArray:
        return np.stack([np.ones_like(gg), np.log(gg - p[2]), -p[1] / (gg - p[2])], axis=1)

    res = optimize.least_squares(residual, p0, jac=jacobian, bounds=(lower, upper), x_scale="jac", method="trf")
    alpha, beta, gamma = (float(v) for v in res.x)
    cov, dof = _covariance(jacobian(res.x), res.fun, 3, "height_um")
    se = np.sqrt(np.diag(cov))
    t = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))
    names = ("alpha_um", "beta_um", "gamma")
    threshold = math.exp(-alpha / beta) + gamma
    # d threshold / d (alpha, beta, gamma)
    e = math.exp(-alpha / beta)
    grad = np.array([-e / beta, e * alpha / beta**2, 1.0])
    threshold_se = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    rms = float(math.sqrt(np.mean(res.fun**2)))
    model = cure_height(g, alpha_um=alpha, beta_um=beta, gamma=gamma, tau_um=1.0)
    zeros = g[~grown]
    highest_zero = float(zeros.max()) if zeros.size else None
    if highest_zero is not None:
        predicted = float(cure_height(highest_zero, alpha_um=alpha, beta_um=beta, gamma=gamma, tau_um=1.0))
        if highest_zero > threshold + 3.0 * threshold_se and predicted > 3.0 * max(rms, 1e-9):
            raise InvalidParameterError(
                "height_um",
                f"grey {highest_zero:g} grew nothing, but the law fitted to the levels that grew puts the threshold at "
                f"{threshold:.4g} +- {threshold_se:.2g} and predicts {predicted:.3g} um there: the print does not follow "
                "tau f(I) = alpha + beta ln(I - gamma) (check the zero pads and the measurement)")
    log.info("cure law: alpha %.4g um, beta %.4g um, gamma %.4g; rms %.3g um over %d grown rows", alpha, beta, gamma, rms,
             gg.size)
    return CureLawFit(
        alpha_um=alpha, beta_um=beta, gamma=gamma,
        stderr={k: float(v) for k, v in zip(names, se, strict=True)},
        ci95={k: (float(v - t * s), float(v + t * s)) for k, v, s in zip(names, res.x, se, strict=True)},
        dof=dof, rms_um=rms, grey=g, height_um=h, residual_um=model - h, grown=grown,
        threshold=threshold, threshold_stderr=threshold_se, highest_zero=highest_zero,
    )


# --- the printed-surface model --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceFit:
    """The printed-surface parameters fitted to measured roughness (:func:`fit_surface`).

    Attributes
    ----------
    step_gain, ground_scale : float
        The fitted k and s.
    stderr : dict of str to float
        Their standard errors.
    ci95 : dict of str to (float, float)
        95 % confidence intervals (Student's t).
    dof : int
        2 n - 2.
    amplitude, frequency : ndarray (n,)
        A and B [1/mm] of the samples.
    sa_um, sq_um : ndarray (n,) [um]
        Measured.
    model_sa_um, model_sq_um : ndarray (n,) [um]
        The fitted model's.
    rms_relative : float
        Root mean square of the 2 n relative residuals.
    """

    step_gain: float
    ground_scale: float
    stderr: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    dof: int
    amplitude: FloatArray
    frequency: FloatArray
    sa_um: FloatArray
    sq_um: FloatArray
    model_sa_um: FloatArray
    model_sq_um: FloatArray
    rms_relative: float

    def printer(self, base: DLPPrinter) -> DLPPrinter:
        """Return ``base`` with the fitted parameters."""
        return dataclasses.replace(base, step_gain=self.step_gain, ground_scale=self.ground_scale)

    def rows(self) -> list[dict[str, float]]:
        """Per sample: A, B, measured and model Sa and Sq [um], relative residuals."""
        return [
            {"A": float(a), "B": float(b), "sa_um": float(sa), "sq_um": float(sq), "model_sa_um": float(msa),
             "model_sq_um": float(msq), "residual_sa": float(msa / sa - 1.0), "residual_sq": float(msq / sq - 1.0)}
            for a, b, sa, sq, msa, msq in zip(self.amplitude, self.frequency, self.sa_um, self.sq_um, self.model_sa_um,
                                               self.model_sq_um, strict=True)
        ]


def _roughness_model(
    base: DLPPrinter, amplitude: FloatArray, frequency: FloatArray, size_mm: tuple[float, float], threads: int | None,
) -> Callable[[float, float], FloatArray]:
    """Return (k, s) -> [[Sa, Sq], ...] [um] of the samples; the patterns and the ground are evaluated once."""
    x, y = sample_positions(base, size_mm)
    ground = ground_noise(x[None, :], y[:, None], base.ground_octaves, threads=threads)
    cured = [base.printed_height(make_pattern("noise", amplitude=float(a), frequency=float(b))
                                 .relative_height(x[None, :], y[:, None], threads=threads))
             for a, b in zip(amplitude, frequency, strict=True)]

    def model(step_gain: float, ground_scale: float) -> FloatArray:
        printer = dataclasses.replace(base, step_gain=step_gain, ground_scale=ground_scale)
        out = np.empty((len(cured), 2))
        for i, c in enumerate(cured):
            h = surface_heights(c, ground, printer)
            out[i] = sa_um(h, LEVEL), sq_um(h, LEVEL)
        return out

    return model


def model_roughness(
    printer: DLPPrinter, amplitude: ArrayLike, frequency: ArrayLike, *, size_mm: tuple[float, float] = SAMPLE_MM,
    threads: int | None = None,
) -> FloatArray:
    """Return the model's [[Sa, Sq], ...] [um] of noise samples (A, B) printed by ``printer`` (plane-levelled).

    Parameters
    ----------
    printer : DLPPrinter
        The profile (its ``step_gain`` and ``ground_scale`` included).
    amplitude, frequency : array_like (n,)
        A >= 0 and B [1/mm] > 0 of each sample.
    size_mm : (float, float) [mm]
        Sample size; default the paper's 2 x 2 mm.
    threads : int, optional
        Worker threads of the noise evaluation.
    """
    a = np.atleast_1d(np.asarray(amplitude, dtype=np.float64))
    b = np.atleast_1d(np.asarray(frequency, dtype=np.float64))
    return _roughness_model(printer, a, b, size_mm, threads)(printer.step_gain, printer.ground_scale)


def fit_surface(
    amplitude: ArrayLike,
    frequency: ArrayLike,
    sa: ArrayLike,
    sq: ArrayLike,
    base: DLPPrinter | None = None,
    *,
    size_mm: tuple[float, float] = SAMPLE_MM,
    threads: int | None = None,
) -> SurfaceFit:
    """Fit the profile's ``step_gain`` and ``ground_scale`` to measured Sa and Sq of printed noise samples.

    Parameters
    ----------
    amplitude, frequency : array_like (n,)
        A >= 0 and B [1/mm] > 0 of each sample (``gamut dlp pattern --pattern noise``).
    sa, sq : array_like (n,) [um]
        Measured Sa and Sq, > 0, Sq >= Sa.
    base : DLPPrinter, optional
        The printer whose cure law, pitch and clamp stay fixed; default the
        published one.
    size_mm : (float, float) [mm]
        Sample size; default 2 x 2 mm.
    threads : int, optional
        Worker threads of the noise evaluation.

    Returns
    -------
    SurfaceFit

    Raises
    ------
    InvalidParameterError
        ``A`` / ``B`` / ``sa_um`` / ``sq_um`` for values out of range, fewer
        than 2 samples, or a problem the samples do not determine.
    """
    base = base or DLPPrinter()
    a, b, s_a, s_q = (np.atleast_1d(np.asarray(v, dtype=np.float64)).ravel() for v in (amplitude, frequency, sa, sq))
    n = a.size
    for name, v in (("A", a), ("B", b), ("sa_um", s_a), ("sq_um", s_q)):
        if v.size != n:
            raise InvalidParameterError(name, f"has {v.size} values, A has {n}")
        if not np.all(np.isfinite(v)):
            raise InvalidParameterError(name, "values must be finite")
    if n < 2:
        raise InvalidParameterError("A", f"{n} sample(s): step_gain and ground_scale need at least 2")
    if a.min() < 0.0:
        raise InvalidParameterError("A", f"amplitudes must be >= 0, got {a.min():g}")
    if b.min() <= 0.0:
        raise InvalidParameterError("B", f"frequencies must be > 0 per mm, got {b.min():g}")
    for name, v in (("sa_um", s_a), ("sq_um", s_q)):
        if v.min() <= 0.0:
            raise InvalidParameterError(name, f"roughness must be > 0 um, got {v.min():g}")
    if np.any(s_q < s_a * (1 - 1e-9)):
        raise InvalidParameterError("sq_um", "Sq is at least Sa for any surface; a row has Sq < Sa (columns swapped?)")
    model = _roughness_model(base, a, b, size_mm, threads)
    measured = np.stack([s_a, s_q], axis=1)

    def residual(p: FloatArray) -> FloatArray:
        return (model(float(p[0]), float(p[1])) / measured - 1.0).ravel()

    res = optimize.least_squares(residual, np.array([1.0, 1.0]), bounds=([0.0, 0.0], [50.0, 10.0]), diff_step=1e-4,
                                 x_scale=np.array([1.0, 0.3]))
    k, s = (float(v) for v in res.x)
    cov, dof = _covariance(res.jac, res.fun, 2, "sa_um")
    se = np.sqrt(np.diag(cov))
    t = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))
    fitted = model(k, s)
    log.info("surface fit: step_gain %.4g, ground_scale %.4g, rms relative residual %.3g", k, s,
             math.sqrt(np.mean(res.fun**2)))
    names = ("step_gain", "ground_scale")
    return SurfaceFit(
        step_gain=k, ground_scale=s,
        stderr={name: float(v) for name, v in zip(names, se, strict=True)},
        ci95={name: (float(v - t * e), float(v + t * e)) for name, v, e in zip(names, res.x, se, strict=True)},
        dof=dof, amplitude=a, frequency=b, sa_um=s_a, sq_um=s_q, model_sa_um=fitted[:, 0], model_sq_um=fitted[:, 1],
        rms_relative=float(math.sqrt(np.mean(res.fun**2))),
    )


__all__ = [
    "LUONGO2020_TABLE1",
    "SAMPLE_MM",
    "UNFITTED_CELL",
    "CureLawFit",
    "SurfaceFit",
    "fit_cure_law",
    "fit_surface",
    "model_roughness",
]
