"""How good a dome is: mesh integrity and the fit of its normals to the NDF.

The goodness of fit is measured on the mesh itself, from its triangles'
normals and areas (not from the normals the builder was given), as
Kolmogorov-Smirnov distances between the area-weighted empirical
distribution of the facets and the NDF's per-solid-angle distribution (the
facets have equal areas, so their normals follow that density, DESIGN section
4): one on cos theta, one on the azimuth folded into [0, pi/2]
(:func:`gamut.ndf.fold_azimuth`; both NDFs are mirror-symmetric, so folding
loses nothing).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gamut.ndf import NDF, fold_azimuth
from gamut.ndf.base import FloatArray, azimuth


def triangle_normals_areas(vertices: FloatArray, triangles: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Return unit normals (T, 3) and areas (T,) [unit^2] of triangles (right-hand winding)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    cr = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cr, axis=1)
    return cr / np.where(area2 > 0.0, area2, 1.0)[:, None], 0.5 * area2


def edge_manifold_defects(triangles: np.ndarray) -> int:
    """Count directed edges that do not appear exactly once with a twin in reverse.

    Zero means the surface is closed (watertight) and consistently oriented.
    """
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    key_fwd = e[:, 0] * (triangles.max() + 1) + e[:, 1]
    key_rev = e[:, 1] * (triangles.max() + 1) + e[:, 0]
    uniq, counts = np.unique(key_fwd, return_counts=True)
    dup = int(np.sum(counts != 1))
    missing = int(np.sum(~np.isin(key_rev, uniq)))
    return dup + missing


def weighted_ks(values: FloatArray, weights: FloatArray, cdf: Callable[[FloatArray], FloatArray]) -> float:
    """Return the KS distance sup |F_w(x) - F(x)| of a weighted sample from a CDF."""
    order = np.argsort(values)
    v = values[order]
    w = weights[order] / np.sum(weights)
    upper = np.cumsum(w)
    lower = upper - w
    f = cdf(v)
    return float(max(np.max(np.abs(upper - f)), np.max(np.abs(f - lower))))


def mesh_facet_distribution(vertices: FloatArray, triangles: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Return the normals and areas of a dome mesh's triangles that face up (n_z > 0)."""
    n, a = triangle_normals_areas(vertices, triangles)
    up = n[:, 2] > 1e-9
    return n[up], a[up]


def ks_cos_theta(vertices: FloatArray, triangles: np.ndarray, ndf: NDF) -> float:
    """KS distance of the mesh's area-weighted cos theta from the NDF's [dimensionless]."""
    n, a = mesh_facet_distribution(vertices, triangles)
    return weighted_ks(n[:, 2], a, ndf.cdf_cos_theta)


def ks_phi(vertices: FloatArray, triangles: np.ndarray, ndf: NDF) -> float:
    """KS distance of the mesh's area-weighted folded azimuth from the NDF's [dimensionless]."""
    n, a = mesh_facet_distribution(vertices, triangles)
    return weighted_ks(fold_azimuth(azimuth(n)), a, ndf.cdf_phi_folded)
