"""Build a PolyJet dome: normals -> balanced polytope -> mesh in millimetres.

DESIGN section 4.1. The pipeline:

1. facet normals: symmetric blue noise following the NDF's per-solid-angle
   density (:mod:`gamut.ndf.blue_noise`), or i.i.d. draws for comparison;
2. the dome polytope {n_i . x <= h_i, z >= z_base} with all facet areas equal:
   Minkowski's problem solved by Newton (:mod:`gamut.dome.minkowski`) from the
   smooth dome (:mod:`gamut.dome.smooth`), or the paper's corrected iteration
   (:mod:`gamut.dome.baseline`);
3. translate so the base lies on z = 0 with the dome axis at x = y = 0, scale
   so the footprint fits the asked radius, triangulate.

The footprint radius is the largest distance of a base vertex from the axis:
the dome fits inside the circle of that radius, which is what the hexagonal
lattice of DESIGN section 4.2 needs for domes not to overlap. The base polygon
has about sqrt(N) sides, so its area is slightly less than pi R^2; the dome
reports both. An anisotropic dome's footprint is elongated along the axis of
the larger exponent (the flatter direction), with an aspect ratio close to
sqrt((n_u + 1) / (n_v + 1)) (the affine picture of :mod:`gamut.dome.smooth`),
so it covers less of its circle: ``footprint_extent_mm`` reports both
half-widths.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from gamut.dome.baseline import balance_baseline
from gamut.dome.minkowski import solve_minkowski
from gamut.dome.polytope import Polytope, face_triangles
from gamut.dome.smooth import smooth_dome_offsets
from gamut.errors import InvalidParameterError
from gamut.ndf import NDF
from gamut.ndf.base import FloatArray
from gamut.ndf.blue_noise import blue_noise_normals, iid_normals

log = logging.getLogger(__name__)

MIN_FACETS = 8
MAX_FACETS = 20000

Balancer = Literal["newton", "baseline"]
Sampling = Literal["ccvt", "iid"]


@dataclass(frozen=True)
class Dome:
    """A balanced dome and its mesh, in millimetres.

    Attributes
    ----------
    ndf : NDF
        The target normal distribution.
    requested_facets : int
    normals : (N, 3) float
        Facet normals (unit, upper hemisphere), base excluded.
    areas : (N,) float [mm^2]
        Facet areas; 0 for a facet that vanished.
    base_area : float [mm^2]
    vertices : (V, 3) float [mm]
        Base on z = 0, axis on x = y = 0.
    triangles : (T, 3) int
        Outward-wound triangles of the watertight surface.
    triangle_facet : (T,) int
        Facet index of each triangle; ``N`` for the base.
    radius_mm : float [mm]
        Footprint radius (largest base-vertex distance from the axis).
    height_mm : float [mm]
    balancer : str
        ``"newton"`` or ``"baseline"``.
    iterations : int
        Balancing iterations.
    seconds_sampling, seconds_balancing : float [s]
    """

    ndf: NDF
    requested_facets: int
    normals: FloatArray
    areas: FloatArray
    base_area: float
    vertices: FloatArray
    triangles: np.ndarray
    triangle_facet: np.ndarray
    radius_mm: float
    height_mm: float
    balancer: str
    iterations: int
    seconds_sampling: float
    seconds_balancing: float

    @property
    def facets(self) -> int:
        """Number of facets with non-zero area (base excluded)."""
        return int(np.count_nonzero(self.areas > 0.0))

    @property
    def area_cv(self) -> float:
        """Coefficient of variation (std / mean) of the non-zero facet areas [dimensionless]."""
        a = self.areas[self.areas > 0.0]
        return float(np.std(a) / np.mean(a))

    @property
    def footprint_area_mm2(self) -> float:
        """Area of the base polygon [mm^2]."""
        return self.base_area

    @property
    def footprint_extent_mm(self) -> tuple[float, float]:
        """Half-widths of the footprint along x and y [mm]."""
        xy = self.vertices[self.vertices[:, 2] == 0.0, :2]
        return float(np.abs(xy[:, 0]).max()), float(np.abs(xy[:, 1]).max())


def check_facets(facets: int) -> None:
    """Raise :class:`InvalidParameterError` unless MIN_FACETS <= facets <= MAX_FACETS."""
    if not (MIN_FACETS <= facets <= MAX_FACETS):
        raise InvalidParameterError("facets", f"must be an integer in [{MIN_FACETS}, {MAX_FACETS}], got {facets}")


def facet_normals(ndf: NDF, facets: int, *, seed: int = 0, sampling: Sampling = "ccvt") -> FloatArray:
    """Draw ``facets`` symmetric facet normals (N, 3) for ``ndf`` (blue noise by default)."""
    check_facets(facets)
    if sampling == "ccvt":
        return blue_noise_normals(ndf, facets, seed=seed).normals
    if sampling == "iid":
        return iid_normals(ndf, facets, seed=seed)
    raise InvalidParameterError("sampling", f"must be 'ccvt' or 'iid', got {sampling!r}")


def build_dome(
    ndf: NDF,
    facets: int,
    radius_mm: float = 2.0,
    *,
    seed: int = 0,
    sampling: Sampling = "ccvt",
    balancer: Balancer = "newton",
    normals: FloatArray | None = None,
) -> Dome:
    """Build the dome for ``ndf`` with ``facets`` equal-area facets.

    Parameters
    ----------
    ndf : NDF
        Target normal distribution.
    facets : int
        Number of facets, 8 to 20000 (the paper: 100 to 1000).
    radius_mm : float [mm]
        Footprint radius, > 0 (the paper: about 2 mm).
    seed : int
        Seed of the normal sampling; the dome is a pure function of the arguments.
    sampling : {"ccvt", "iid"}
        Blue-noise (default) or i.i.d. normals.
    balancer : {"newton", "baseline"}
        Minkowski-Newton (default, exact areas) or the paper's corrected
        iteration (stops at 1 % RMS area error).
    normals : (N, 3) float, optional
        Use these normals instead of sampling (they must sum to zero
        horizontally).

    Raises
    ------
    InvalidParameterError
        For a facet count or radius out of range, or an unknown option.
    """
    check_facets(facets)
    if not (np.isfinite(radius_mm) and radius_mm > 0.0):
        raise InvalidParameterError("radius_mm", f"must be > 0, got {radius_mm!r}")
    t0 = time.perf_counter()
    nrm = facet_normals(ndf, facets, seed=seed, sampling=sampling) if normals is None else np.asarray(normals, float)
    t1 = time.perf_counter()
    if balancer == "newton":
        h0, hb = smooth_dome_offsets(nrm, ndf)
        all_n = np.concatenate([nrm, [[0.0, 0.0, -1.0]]])
        targets = np.concatenate([np.ones(len(nrm)), [float(np.sum(nrm[:, 2]))]])
        res = solve_minkowski(all_n, targets, np.concatenate([h0, [hb]]))
        poly, iterations = res.polytope, res.iterations
    elif balancer == "baseline":
        base = balance_baseline(nrm)
        poly, iterations = base.polytope, base.iterations
    else:
        raise InvalidParameterError("balancer", f"must be 'newton' or 'baseline', got {balancer!r}")
    t2 = time.perf_counter()
    dome = _to_millimetres(poly, ndf, facets, radius_mm, balancer, iterations, t1 - t0, t2 - t1)
    log.info(
        "dome %s %s: %d facets, CV %.2e, %d %s iterations, %.2f s",
        ndf.name, ndf.params(), dome.facets, dome.area_cv, iterations, balancer, t2 - t0,
    )
    return dome


def _to_millimetres(
    poly: Polytope, ndf: NDF, requested: int, radius_mm: float, balancer: str, iterations: int, ts: float, tb: float
) -> Dome:
    """Place the polytope (base face last) on z = 0, centre and scale it, and triangulate."""
    base = len(poly.normals) - 1
    tri, face = face_triangles(poly)
    verts = poly.vertices.copy()
    on_base = np.unique(tri[face == base])
    verts[:, 2] += poly.offsets[base]  # base plane -z <= h_b moves to z = 0
    verts[:, :2] -= verts[on_base, :2].mean(axis=0)
    scale = radius_mm / float(np.max(np.linalg.norm(verts[on_base, :2], axis=1)))
    verts *= scale
    verts[on_base, 2] = 0.0  # exact zeros on the base
    areas = poly.areas * scale**2
    return Dome(
        ndf=ndf,
        requested_facets=requested,
        normals=poly.normals[:base].copy(),
        areas=areas[:base],
        base_area=float(areas[base]),
        vertices=verts,
        triangles=tri,
        triangle_facet=face,
        radius_mm=float(np.max(np.linalg.norm(verts[on_base, :2], axis=1))),
        height_mm=float(verts[:, 2].max()),
        balancer=balancer,
        iterations=iterations,
        seconds_sampling=ts,
        seconds_balancing=tb,
    )
