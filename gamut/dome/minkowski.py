"""Minkowski's problem: the convex polytope with given face normals and areas.

DESIGN section 4.1. Given unit normals n_i and target areas A_i > 0 with
sum_i A_i n_i = 0 (closure), there is a convex polytope, unique up to
translation, whose face i has normal n_i and area A_i [Minkowski1897]_. With
the targets normalised to sum 1 it minimises the convex function

    Phi(h) = sum_i A_i h_i - log V(h),    grad_i Phi = A_i - F_i(h) / V(h),

over the support numbers h (F_i the face areas, V the volume of
{x : n_i . x <= h_i}). Convexity follows from Brunn-Minkowski (log V is
concave in h); at the minimum F_i = V A_i and sum_i A_i h_i = 3.

We minimise Phi by Newton's method with the exact sparse Hessian

    d^2 Phi / dh_i dh_j = -H_ij / V + F_i F_j / V^2,    H_ij = dF_i/dh_j,

(see :mod:`gamut.dome.polytope` for H) and a backtracking Armijo line search.
Phi is invariant under translations (h_i -> h_i + n_i . t), which makes the
Hessian singular in three directions; we remove them by holding the support
numbers of three faces with independent normals fixed in each step, which
selects one member of the family of equivalent Newton steps, and we re-centre
the polytope on its centroid after each step. A face that has vanished
(F_i = 0) contributes nothing to the Hessian; its gradient A_i > 0 says move
its plane inward, and we move it just inside the current polytope so that it
appears with a small area.

Notes
-----
Rouiller et al. (2013) balance the areas by r_i <- r_i - alpha (a_i - M),
which as printed grows large faces; :mod:`gamut.dome.baseline` implements the
corrected iteration for comparison. Newton here converges quadratically,
typically in 10 to 30 iterations at 1000 faces.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from gamut.dome.polytope import Polytope, polytope
from gamut.errors import GeometryError, InvalidParameterError, SolverError
from gamut.ndf.base import FloatArray

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MinkowskiResult:
    """The solved polytope and how the solver got there.

    Attributes
    ----------
    polytope : Polytope
        Centred on its centroid, scaled so that sum_i A_i h_i = 3 with the
        normalised targets (volume and areas are then consistent: F_i = V A_i).
    iterations : int
        Newton iterations.
    evaluations : int
        Polytope constructions (one per line-search trial).
    area_error : float
        Final max_i |F_i / (V A_i) - 1| [dimensionless].
    history : list of float
        ``area_error`` after each iteration.
    """

    polytope: Polytope
    iterations: int
    evaluations: int
    area_error: float
    history: list[float] = field(default_factory=list)


def closure_defect(normals: FloatArray, areas: FloatArray) -> float:
    """Return |sum_i A_i n_i| / sum_i A_i, 0 for a closable set of faces."""
    return float(np.linalg.norm(areas @ normals) / np.sum(areas))


def _pinned_faces(normals: FloatArray, active: np.ndarray) -> np.ndarray:
    """Pick three active faces with well-conditioned, independent normals."""
    idx = np.flatnonzero(active)
    nrm = normals[idx]
    a = idx[np.argmax(np.abs(nrm[:, 2]))]
    cross_a = np.cross(normals[a], nrm)
    b = idx[np.argmax(np.linalg.norm(cross_a, axis=1))]
    c = idx[np.argmax(np.abs(np.cross(normals[a], normals[b]) @ nrm.T))]
    return np.array([a, b, c])


def _phi(targets: FloatArray, p: Polytope) -> float:
    return float(targets @ p.offsets - np.log(p.volume))


def solve_minkowski(
    normals: FloatArray,
    target_areas: FloatArray,
    offsets0: FloatArray | None = None,
    *,
    tol: float = 1e-9,
    max_iter: int = 200,
) -> MinkowskiResult:
    """Find support numbers h whose polytope has face areas proportional to the targets.

    Parameters
    ----------
    normals : (F, 3) float
        Unit face normals; they must surround the origin.
    target_areas : (F,) float
        Target areas, > 0, in any unit; only their ratios matter.
    offsets0 : (F,) float, optional
        Starting support numbers (origin strictly inside). Default: all equal.
    tol : float
        Stop when max_i |F_i / (V A_i) - 1| < tol.
    max_iter : int
        Newton iteration limit.

    Raises
    ------
    InvalidParameterError
        If a target is not positive or the targets do not close
        (|sum A_i n_i| > 1e-9 sum A_i: Newton could not reach its tolerance).
    SolverError
        If the tolerance is not reached within ``max_iter`` iterations.
    """
    n = np.asarray(normals, dtype=np.float64)
    a = np.asarray(target_areas, dtype=np.float64)
    if np.any(~(a > 0.0)):
        raise InvalidParameterError("target_areas", "every target area must be > 0")
    a = a / a.sum()
    defect = closure_defect(n, a)
    if defect > 1e-9:
        raise InvalidParameterError(
            "normals",
            f"area-weighted normals do not sum to zero (defect {defect:.2e}); "
            "no closed polytope has these normals and areas (sample the normals symmetrically)",
        )
    h = np.ones(len(n)) if offsets0 is None else np.asarray(offsets0, dtype=np.float64).copy()
    h *= 3.0 / float(a @ h)
    p = polytope(n, h)
    evaluations = 1
    history: list[float] = []
    for it in range(1, max_iter + 1):
        # re-centre: translation leaves Phi unchanged and keeps the origin inside
        c = p.centroid()
        h = p.offsets - n @ c
        # faces that vanished: move their planes just inside the polytope
        dead = ~p.active
        if np.any(dead):
            verts = p.vertices - c
            support = np.max(n[dead] @ verts.T, axis=1)
            h[dead] = support - 1e-3 * np.abs(support).clip(min=1e-3 * float(np.mean(h)))
        p = polytope(n, h)
        evaluations += 1
        v = p.volume
        err = float(np.max(np.abs(p.areas / (v * a) - 1.0)))
        history.append(err)
        log.debug("newton %d: area error %.3e, %d vanished", it, err, int(np.sum(~p.active)))
        if err < tol:
            return MinkowskiResult(p, it, evaluations, err, history)
        grad = a - p.areas / v
        step = _newton_step(p, grad)
        slope = float(grad @ step)
        if not slope < 0.0:  # numerical trouble: fall back to steepest descent
            step, slope = -grad, -float(grad @ grad)
        phi0 = _phi(a, p)
        t = 1.0
        while True:
            trial = h + t * step
            if np.all(trial > 0.0):
                try:
                    q = polytope(n, trial)
                    evaluations += 1
                    if _phi(a, q) <= phi0 + 1e-4 * t * slope:
                        p = q
                        break
                except GeometryError:
                    pass
            t *= 0.5
            if t < 1e-12:
                raise SolverError(f"Minkowski solver: line search failed at iteration {it} (area error {err:.2e})")
    raise SolverError(f"Minkowski solver did not converge in {max_iter} iterations (area error {history[-1]:.2e})")


def _newton_step(p: Polytope, grad: FloatArray) -> FloatArray:
    """Solve the Newton system with three support numbers held fixed (removes translations)."""
    v = p.volume
    nfaces = len(grad)
    pins = _pinned_faces(p.normals, p.active)
    free = np.setdiff1d(np.flatnonzero(p.active), pins)
    s = (-p.area_hessian() / v).tocsc()[free][:, free]
    f = p.areas[free] / v
    g = grad[free]
    # (S + f f^T) x = -g by Sherman-Morrison on a sparse LU of S
    lu = spla.splu(sp.csc_matrix(s))
    y = lu.solve(-g)
    z = lu.solve(f)
    x = y - z * (f @ y) / (1.0 + f @ z)
    step = np.zeros(nfaces)
    step[free] = x
    return step
