"""The paper's area-balancing iteration, with the sign corrected (the baseline).

Rouiller et al. (2013) balance the facet areas of a dome, the Voronoi cell of
the points r_i n_i around the origin cut by the base plane z >= 0, by

    r_i <- r_i - alpha (a_i - M),

a_i the facet areas and M their mean. Moving a plane outward (larger r_i)
*shrinks* its face, so as printed the update grows large faces; the paper's
text states the monotonicity correctly. We implement

    h_i <- h_i + alpha mean(h) (a_i - M) / M,    h_i = r_i / 2,

with the base fixed at z = 0, and a step control that keeps the area error
falling: a step that does not lower the RMS relative area error
sqrt(mean(((a_i - M) / M)^2)) is rejected and alpha halved; an accepted step
grows alpha by 1.25. A face that vanished has a_i = 0 < M, so its plane moves
inward until it appears; we move it at once to just inside the polytope
(the same device as the Newton solver's), else the step control stalls on it.

This converges linearly at best; :mod:`gamut.dome.minkowski` solves the same
problem by Newton's method and is what :func:`gamut.dome.build_dome` uses by
default.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gamut.dome.polytope import Polytope, polytope
from gamut.errors import GeometryError
from gamut.ndf.base import FloatArray

BASE_NORMAL = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class BaselineResult:
    """Outcome of the baseline iteration.

    Attributes
    ----------
    polytope : Polytope
        Dome faces first, the base (normal (0, 0, -1)) last; offsets relative
        to the point (0, 0, ``lift``) of the base plane's frame.
    lift : float
        Height of the polytope's origin above the base plane z = 0.
    iterations : int
        Steps tried (accepted or rejected).
    history : list of float
        RMS relative area error after each accepted step (strictly falling).
    """

    polytope: Polytope
    lift: float
    iterations: int
    history: list[float] = field(default_factory=list)


def _dome_polytope(normals: FloatArray, h: FloatArray) -> tuple[Polytope, float]:
    """Cell {n_i . x <= h_i, z >= 0} around a point on the axis strictly inside it."""
    lift = 0.5 * float(np.min(h / np.clip(normals[:, 2], 1e-12, None)))
    n = np.concatenate([normals, BASE_NORMAL[None]])
    off = np.concatenate([h - normals[:, 2] * lift, [lift]])
    return polytope(n, off), lift


def rms_area_error(areas: FloatArray) -> float:
    """Return sqrt(mean(((a_i - M) / M)^2)), M the mean area [dimensionless]."""
    mean = float(np.mean(areas))
    return float(np.sqrt(np.mean((areas / mean - 1.0) ** 2)))


def balance_baseline(
    normals: FloatArray,
    offsets0: FloatArray | None = None,
    *,
    alpha: float = 0.5,
    tol: float = 1e-2,
    max_iter: int = 500,
    sign: float = 1.0,
) -> BaselineResult:
    """Run the corrected paper iteration until the RMS area error is below ``tol``.

    Parameters
    ----------
    normals : (N, 3) float
        Dome facet normals, upper hemisphere.
    offsets0 : (N,) float, optional
        Starting h_i = r_i / 2, > 0; default all 1 (the paper's start).
    alpha : float
        Initial step [dimensionless, relative to mean(h)].
    tol : float
        Target RMS relative area error (equal to the area CV when no face vanished).
    max_iter : int
        Steps tried at most.
    sign : float
        +1 for the corrected update, -1 for the update as printed in the paper
        (only for demonstrating that it diverges; the step control is then off).
    """
    n = np.asarray(normals, dtype=np.float64)
    h = np.ones(len(n)) if offsets0 is None else np.asarray(offsets0, dtype=np.float64).copy()
    p, lift = _dome_polytope(n, h)
    err = rms_area_error(p.areas[:-1])
    history = [err]
    step = alpha
    it = 0
    while it < max_iter and err >= tol:
        it += 1
        a = p.areas[:-1]
        mean = float(np.mean(a))
        trial = h + sign * step * float(np.mean(h)) * (a - mean) / mean
        dead = a <= 0.0
        if sign > 0.0 and np.any(dead):
            # a vanished face's plane moves inward; skip the steps in which it
            # would still miss the polytope: put it just inside
            support = p.support(n[dead]) + n[dead, 2] * lift
            trial[dead] = np.minimum(trial[dead], support - 1e-3 * float(np.mean(h)))
        try:
            if np.any(trial <= 0.0):
                raise GeometryError("a plane crossed the origin")
            q, q_lift = _dome_polytope(n, trial)
            q_err = rms_area_error(q.areas[:-1])
        except GeometryError:
            q_err = np.inf
        if sign < 0.0 and not np.isfinite(q_err):
            break
        if sign < 0.0 or q_err < err:
            h, p, lift, err = trial, q, q_lift, q_err
            history.append(err)
            step *= 1.25
        else:
            step *= 0.5
            if step < 1e-12:
                break
    return BaselineResult(p, lift, it, history)
