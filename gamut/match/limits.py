"""Why a match is not closer: the target against the reach of a printer's gamut (DESIGN section 8).

A match's error says how far the nearest printable setting is; this module
says *why*, by comparing a few per-incidence statistics of the target with
their range over the computed tables of each family of the printer,
incidence by incidence. Each statistic is a function of one row
``f[k]`` (incidence ``wi``, exit bins ``k`` of the
:class:`~gamut.simulate.bins.HemisphereGrid`, cosine-weighted bin averages
[1/sr]):

=================  ===============================================  ========
statistic          definition                                       unit
=================  ===============================================  ========
``albedo``         ``sum_k f_k Omega_perp_k`` (directional albedo)  1
``peak_f_cos``     ``max_k f_k cos theta_k`` (bin centres)          1/sr
``sharpness``      ``peak_f_cos / albedo``                          1/sr
``anisotropy``     ``sigma_u / sigma_v`` of the lobe                1
=================  ===============================================  ========

``Omega_perp_k`` is the bin's projected solid angle. ``sharpness`` is the
peak of the reflected radiance per unit of reflected power, so it measures
how concentrated the lobe is whatever its brightness: ``1 / pi`` (times the
top bin's ``cos theta``) for a Lambertian row, ``1 / Omega_k`` for a mirror
whose whole lobe falls in one bin. ``anisotropy`` is the ratio of the
power-weighted standard deviations of the exit directions' x (u) and y (v)
components, as :func:`gamut.simulate.table.lobe_widths` defines them, taken
over the row minus its smallest value (the lobe above the diffuse floor,
which would otherwise make every row look round); it is NaN where that lobe
holds less than :data:`LOBE_POWER_FRACTION` of the row's power, or where
either width is below :data:`MIN_WIDTH_BINS` bin pitches ``sqrt(Omega_k)``
(a lobe the grid does not resolve: a mirror's ratio would be the shape of
the bin it falls in), and is compared only where both the target's and the
family's are defined, and only at normal incidence (within
:data:`NORMAL_INCIDENCE_DEG`): there an isotropic BRDF reflects a round
lobe whatever its shape, so the ratio measures anisotropy alone. At oblique
incidence an isotropic lobe is not round either (it is foreshortened along
the plane of incidence by an amount that depends on its shape: an
isotropic dome family's ratio reaches 1.3-1.8 at 60 degrees where a
Blinn-Phong lobe's stays near 1), so a comparison there would call an
isotropic target anisotropic.

Reasons (:func:`explain_limits`), each only where it holds at some
incidence against every family of the printer (each family on its own
incidences), with the worst incidence and both numbers in the message:

* ``too specular``: the target's sharpness exceeds the printer's sharpest table by more than :data:`MARGIN`;
* ``too diffuse``: its sharpness is below the printer's flattest by more than :data:`MARGIN`;
* ``too dark`` / ``too bright``: its albedo lies below the darkest / above the brightest table, by :data:`MARGIN`;
* ``anisotropy beyond the gamut``: its width ratio lies outside the gamut's range by more than the factor
  :data:`ANISOTROPY_MARGIN`;
* ``outside the gamut by error E``: none of the above, and the match's error exceeds
  :data:`OUTSIDE_RELATIVE_ERROR` times the target's own size under the metric, ``|F(target)|`` of
  :func:`gamut.match.metrics.feature_map` (the distance from a black table: both metrics map 0 to 0).

The margins absorb the bin-average quadrature of the targets
(:mod:`gamut.match.targets`) and the Monte Carlo noise of simulated tables
(relative errors of 1e-3 to 1e-2), so a target made from a table of the
gamut, or interpolated between two of them, gets no reason. Pure functions
over tables; the direction convention is that of DESIGN section 3.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

#: relative margin beyond the gamut's range before albedo or sharpness counts as a reason
MARGIN = 0.10
#: factor beyond the gamut's range of width ratios before anisotropy counts as a reason
ANISOTROPY_MARGIN = 1.25
#: the lobe's anisotropy is defined only where the power above the row's floor is at least this fraction of the row's
LOBE_POWER_FRACTION = 0.10
#: a lobe's anisotropy is defined only where both widths are at least this many bin pitches ``sqrt(Omega_k)``
MIN_WIDTH_BINS = 0.6
#: incidences within this angle of the normal are the only ones where anisotropy is compared [deg]
NORMAL_INCIDENCE_DEG = 1.0
#: the generic reason holds when error > this times |F(target)| (module docstring)
OUTSIDE_RELATIVE_ERROR = 0.10
#: tables reduced at once (bounds the float64 working memory)
CHUNK = 256


@dataclass(frozen=True)
class IncidenceStats:
    """The statistics of the module docstring for tables (..., n_wi, n_wo): each array (..., n_wi).

    Attributes
    ----------
    albedo : float array [dimensionless]
    peak_f_cos : float array [1/sr]
    sharpness : float array [1/sr]
        ``peak_f_cos / albedo``; NaN for a black row.
    anisotropy : float array [dimensionless]
        ``sigma_u / sigma_v`` of the lobe above the floor; NaN where undefined.
    """

    albedo: FloatArray
    peak_f_cos: FloatArray
    sharpness: FloatArray
    anisotropy: FloatArray


@lru_cache(maxsize=8)
def _moment_weights(n: int) -> tuple[FloatArray, FloatArray]:
    """``(W, sum W)`` for an ``n x n`` grid: columns ``Omega_k (1, x_k, y_k, x_k^2, y_k^2)`` over its bins, (n^2, 5)."""
    grid = HemisphereGrid(n)
    x, y = grid.centres[:, 0], grid.centres[:, 1]
    w = np.ascontiguousarray(np.stack([np.ones_like(x), x, y, x * x, y * y], axis=1) * grid.projected_solid_angle[:, None])
    w.setflags(write=False)
    totals = w.sum(axis=0)
    totals.setflags(write=False)
    return w, totals


def incidence_stats(tables: ArrayLike, grid: HemisphereGrid) -> IncidenceStats:
    """Compute the per-incidence statistics of ``tables`` (..., n_wi, n_wo) [1/sr] (module docstring).

    Parameters
    ----------
    tables : (..., n_wi, n_wo) float [1/sr]
        Cosine-weighted bin averages on ``grid``, finite and >= 0.
    grid : HemisphereGrid
        Their exit bins.

    Returns
    -------
    IncidenceStats
    """
    t = np.asarray(tables, float)
    if t.ndim < 2 or t.shape[-1] != grid.size:
        raise InvalidParameterError("tables", f"must have shape (..., n_wi, n_wo = {grid.size}), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidParameterError("tables", "must be finite [1/sr]; drop tables not computed yet (NaN)")
    # simulated bins may dip below 0 within their Monte Carlo noise; a lobe's statistics count them as 0
    t = np.maximum(t, 0.0)
    weights, totals = _moment_weights(grid.n)
    peak = np.max(t * grid.centres[:, 2], axis=-1)
    # the lobe above the floor m = min f is (f - m) Omega, so its moments are those of f less m times the weights'
    # sums: one product over the bins for all five (albedo, power, and the lobe's first and second moments in x, y).
    # The subtraction cancels only where the lobe holds a small share of the row, below LOBE_POWER_FRACTION, where
    # its widths are not used.
    moments = t @ weights  # (..., 5)
    floor = t.min(axis=-1)[..., None]
    albedo = moments[..., 0]
    lobe = moments - floor * totals  # [power, sum x, sum y, sum x^2, sum y^2] of the lobe, each weighted by Omega
    power = lobe[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        sharp = np.where(albedo > 0.0, peak / np.where(albedo > 0.0, albedo, 1.0), np.nan)
    safe = np.where(power > 0.0, power, 1.0)
    mean = lobe[..., 1:3] / safe[..., None]
    second = lobe[..., 3:5] / safe[..., None]
    var = np.maximum(second - mean * mean, 0.0)
    su, sv = np.sqrt(var[..., 0]), np.sqrt(var[..., 1])
    resolved = MIN_WIDTH_BINS * math.sqrt(grid.solid_angle)
    defined = (power >= LOBE_POWER_FRACTION * albedo) & (power > 0.0) & (su >= resolved) & (sv >= resolved)
    with np.errstate(divide="ignore", invalid="ignore"):
        aniso = np.where(defined, su / np.where(sv > 0.0, sv, 1.0), np.nan)
    return IncidenceStats(np.asarray(albedo), np.asarray(peak), np.asarray(sharp), np.asarray(aniso))


@dataclass(frozen=True)
class FamilyReach:
    """The range of each statistic over one family's computed tables, per incidence of the family.

    Attributes
    ----------
    family : str
    wi_dir : (n_wi, 3) float
        The family's incidences (toward the light, local frame).
    albedo, sharpness, anisotropy : (n_wi, 2) float
        ``[min, max]`` at each incidence; NaN where no table defines the statistic there.
    tables : int
        The tables the ranges come from (>= 1).
    """

    family: str
    wi_dir: FloatArray
    albedo: FloatArray
    sharpness: FloatArray
    anisotropy: FloatArray
    tables: int


@dataclass(frozen=True)
class GamutReach:
    """What a printer's gamut reaches: the :class:`FamilyReach` of each of its families with computed tables.

    Attributes
    ----------
    printer : str
    families : tuple of FamilyReach
    """

    printer: str
    families: tuple[FamilyReach, ...]


def _range(values: FloatArray) -> tuple[float, float]:
    v = values[np.isfinite(values)]
    return (float(v.min()), float(v.max())) if len(v) else (math.nan, math.nan)


def family_reach(family: str, tables: ArrayLike, wi_dir: ArrayLike, grid: HemisphereGrid) -> FamilyReach:
    """Reduce one family's complete tables (N, n_wi, n_wo) [1/sr] to the per-incidence ranges of :class:`FamilyReach`.

    Parameters
    ----------
    family : str
        Its name, for the messages.
    tables : (N, n_wi, n_wo) float [1/sr]
        Its computed (finite) tables, N >= 1.
    wi_dir : (n_wi, 3) float
        Its incidences.
    grid : HemisphereGrid
        The exit bins.

    Returns
    -------
    FamilyReach
    """
    t = np.asarray(tables)
    w = np.atleast_2d(np.asarray(wi_dir, float))
    if t.ndim != 3 or len(t) == 0 or t.shape[1:] != (len(w), grid.size):
        raise InvalidParameterError("tables", f"must have shape (N >= 1, n_wi = {len(w)}, n_wo = {grid.size}), got {t.shape}")
    parts = [incidence_stats(t[s:s + CHUNK], grid) for s in range(0, len(t), CHUNK)]
    ranges = {}
    for name in ("albedo", "sharpness", "anisotropy"):
        values = np.concatenate([getattr(p, name) for p in parts])
        ranges[name] = np.asarray([_range(values[:, i]) for i in range(len(w))]).reshape(len(w), 2)
    return FamilyReach(family, w, ranges["albedo"], ranges["sharpness"], ranges["anisotropy"], len(t))


def gamut_reach(printer: str, families: Iterable[tuple[str, ArrayLike, ArrayLike]], grid: HemisphereGrid) -> GamutReach:
    """Return the :class:`GamutReach` of ``printer`` from its families' ``(name, complete tables, wi_dir)``.

    Families without a computed table (N = 0) are left out: they reach nothing yet.
    """
    out = tuple(family_reach(name, t, w, grid) for name, t, w in families if len(np.asarray(t)) > 0)
    return GamutReach(printer, out)


def _deg(w: FloatArray) -> str:
    theta = math.degrees(math.acos(min(max(float(w[2]), -1.0), 1.0)))
    if theta < 1e-6:
        return "theta_i = 0 deg"
    phi = math.degrees(math.atan2(float(w[1]), float(w[0]))) % 360.0
    return f"theta_i = {theta:.0f} deg" + (f", phi_i = {phi:.0f} deg" if phi > 1e-6 else "")


def _violations(stats: IncidenceStats, fam: FamilyReach, known: np.ndarray, printer: str) -> dict[str, tuple[float, str]]:
    """Return the worst violation of each reason over one family's incidences: key -> (excess factor > 1, message).

    ``stats``: the target's :func:`incidence_stats` on the family's incidences. Each reason's test runs on every
    incidence at once; of the incidences where it holds, the first with the largest excess is quoted.
    """
    alb, sh, an = (np.asarray(v, float) for v in (stats.albedo, stats.sharpness, stats.anisotropy))
    (alb_lo, alb_hi), (sh_lo, sh_hi), (an_lo, an_hi) = fam.albedo.T, fam.sharpness.T, fam.anisotropy.T
    normal = fam.wi_dir[:, 2] >= math.cos(math.radians(NORMAL_INCIDENCE_DEG))
    with np.errstate(divide="ignore", invalid="ignore"):  # NaN ranges and statistics compare False: no reason
        tests = {
            "dark": (alb < alb_lo * (1.0 - MARGIN), alb_lo / np.maximum(alb, 1e-300)),
            "bright": (alb > alb_hi * (1.0 + MARGIN), alb / alb_hi),
            "specular": (np.isfinite(sh) & (sh > sh_hi * (1.0 + MARGIN)), sh / sh_hi),
            "diffuse": (np.isfinite(sh) & (sh < sh_lo * (1.0 - MARGIN)), sh_lo / sh),
            "anisotropy": (normal & np.isfinite(an) & np.isfinite(an_lo)
                           & ((an > an_hi * ANISOTROPY_MARGIN) | (an < an_lo / ANISOTROPY_MARGIN)),
                           np.maximum(an / an_hi, an_lo / an)),
        }
    where = f"the {printer} gamut ({fam.family})"
    messages = {  # formatted for the one incidence quoted, ``at`` its angles
        "dark": lambda i, at: (f"too dark: the target's albedo {alb[i]:.3g} at {at} is below the darkest entry of "
                               f"{where}, {alb_lo[i]:.3g}"),
        "bright": lambda i, at: (f"too bright: the target's albedo {alb[i]:.3g} at {at} is above the brightest entry of "
                                 f"{where}, {alb_hi[i]:.3g}"),
        "specular": lambda i, at: (f"too specular: the target's peak f cos per unit albedo, {sh[i]:.3g} 1/sr at {at}, "
                                   f"exceeds the sharpest lobe {where} reaches, {sh_hi[i]:.3g} 1/sr"),
        "diffuse": lambda i, at: (f"too diffuse: the target's peak f cos per unit albedo, {sh[i]:.3g} 1/sr at {at}, is "
                                  f"below the flattest entry of {where}, {sh_lo[i]:.3g} 1/sr"),
        "anisotropy": lambda i, at: (f"anisotropy beyond the gamut: the target's lobe width ratio u/v, {an[i]:.3g} at "
                                     f"{at}, lies outside the range of {where}, [{an_lo[i]:.3g}, {an_hi[i]:.3g}]"),
    }
    worst: dict[str, tuple[float, str]] = {}
    for key, (holds, excess) in tests.items():
        holds = holds & known
        if holds.any():
            i = int(np.argmax(np.where(holds, excess, -np.inf)))
            worst[key] = (float(excess[i]), messages[key](i, _deg(fam.wi_dir[i])))
    return worst


def explain_limits(targets: Sequence[ArrayLike], reach: GamutReach, grid: HemisphereGrid, *, error: float,
                   target_size: float, metric: str = "log", masks: Sequence[ArrayLike | None] | None = None) -> list[str]:
    """Return the reasons (module docstring) why a target's best match on ``reach``'s printer is not closer.

    A reason holds for the printer when it holds, at some incidence, against every one of its families (each
    family compared on its own incidences, so a family's range is never applied at an incidence it was not
    simulated at); its message quotes the family that comes nearest, at its worst incidence.

    Parameters
    ----------
    targets : sequence of (n_wi, n_wo) float [1/sr]
        The target evaluated on each family of ``reach.families``, in that order
        (:func:`gamut.match.quadrature.target_table` at the family's ``wi_dir``).
    reach : GamutReach
        The printer's ranges (:func:`gamut_reach`).
    grid : HemisphereGrid
        The exit bins.
    error : float
        The match's distance to the target (unit of ``metric``).
    target_size : float
        ``|F(target)|``, the target's distance from a black table under the same metric and weights.
    metric : str
        The metric's name, for the message.
    masks : sequence of (n_wi, n_wo) arrays or None, optional
        Per family, the bins where the target is known (:func:`gamut.match.quadrature.target_mask`); an incidence
        without a known bin is skipped.

    Returns
    -------
    list of str
        Empty when the target lies within the printer's reach and the error is small.
    """
    reasons = reach_reasons(targets, reach, grid, masks)
    return reasons or outside_reason(error, target_size, metric)


def reach_reasons(targets: Sequence[ArrayLike], reach: GamutReach, grid: HemisphereGrid,
                  masks: Sequence[ArrayLike | None] | None = None,
                  stats: Sequence[IncidenceStats] | None = None) -> list[str]:
    """Return the reasons of :func:`explain_limits` that hold whatever the match: the target beyond the printer's reach.

    They depend on the target and the printer only, so a query computes them once for all its matches.
    ``targets``, ``reach``, ``grid`` and ``masks`` are those of :func:`explain_limits`; ``stats``, optional, the
    :func:`incidence_stats` of each of ``targets`` where the caller has them (families on the same incidences
    share them).
    """
    if len(targets) != len(reach.families) or (masks is not None and len(masks) != len(targets)) or (
            stats is not None and len(stats) != len(targets)):
        raise InvalidParameterError("targets", f"need one table (and mask) per family of the reach ({len(reach.families)}), "
                                               f"got {len(targets)}")
    per_family = []
    for n, (table, fam) in enumerate(zip(targets, reach.families, strict=True)):
        known = np.ones(len(fam.wi_dir), bool)
        if masks is not None and masks[n] is not None:
            known = np.asarray(masks[n], float).sum(axis=-1) > 0.0
        per_family.append(_violations(incidence_stats(table, grid) if stats is None else stats[n], fam, known, reach.printer))
    reasons = []
    for key in ("specular", "diffuse", "dark", "bright", "anisotropy"):
        if per_family and all(key in v for v in per_family):
            reasons.append(min((v[key] for v in per_family), key=lambda x: x[0])[1])
    return reasons


def outside_reason(error: float, target_size: float, metric: str = "log") -> list[str]:
    """Return the last reason of :func:`explain_limits`: the match further than ``OUTSIDE_RELATIVE_ERROR`` of the target size."""
    if target_size > 0.0 and error > OUTSIDE_RELATIVE_ERROR * target_size:
        return [f"outside the gamut by error {error:.3g} ({metric} metric; {100.0 * error / target_size:.0f} % of the "
                f"target's own size {target_size:.3g})"]
    return []
