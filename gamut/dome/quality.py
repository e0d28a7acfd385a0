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

import numpy as np

from gamut.dome.build import Dome
from gamut.ndf import NDF, fold_azimuth
from gamut.ndf.base import FloatArray, azimuth, ks_distance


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


def mesh_facet_distribution(vertices: FloatArray, triangles: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Return the normals and areas of a dome mesh's triangles that face up (n_z > 0)."""
    n, a = triangle_normals_areas(vertices, triangles)
    up = n[:, 2] > 1e-9
    return n[up], a[up]


def ks_cos_theta(vertices: FloatArray, triangles: np.ndarray, ndf: NDF) -> float:
    """KS distance of the mesh's area-weighted cos theta from the NDF's [dimensionless]."""
    n, a = mesh_facet_distribution(vertices, triangles)
    return ks_distance(n[:, 2], ndf.cdf_cos_theta, a)


def ks_phi(vertices: FloatArray, triangles: np.ndarray, ndf: NDF) -> float:
    """KS distance of the mesh's area-weighted folded azimuth from the NDF's [dimensionless]."""
    n, a = mesh_facet_distribution(vertices, triangles)
    return ks_distance(fold_azimuth(azimuth(n)), ndf.cdf_phi_folded, a)


def ks_2d(vertices: FloatArray, triangles: np.ndarray, ndf: NDF, grid: int = 64) -> float:
    """Two-dimensional KS distance of the mesh's area-weighted normals from the NDF [dimensionless].

    Each facet normal maps to (u_phi, u_theta) = (F_phi(folded phi),
    cos(theta)^(e(phi) + 1)), the NDF's marginal CDF of the azimuth and its
    conditional CDF of cos theta given the azimuth; under the NDF that pair
    is uniform on the unit square. The figure is the largest difference, over
    the anchored boxes [0, a] x [0, b] on a ``grid`` x ``grid`` lattice,
    between the facets' area fraction in the box and a b. Unlike the 1D
    figures it sees the joint distribution, which the marginal
    stratification of :mod:`gamut.ndf.blue_noise` does not touch.
    """
    n, a = mesh_facet_distribution(vertices, triangles)
    u_phi = ndf.cdf_phi_folded(fold_azimuth(azimuth(n)))
    u_theta = np.clip(n[:, 2], 0.0, 1.0) ** (ndf.exponent(n) + 1.0)
    edges = np.linspace(0.0, 1.0, grid + 1)
    hist, _, _ = np.histogram2d(u_phi, u_theta, bins=[edges, edges], weights=a / a.sum())
    cum = hist.cumsum(axis=0).cumsum(axis=1)
    expected = np.outer(edges[1:], edges[1:])
    return float(np.max(np.abs(cum - expected)))


def dome_report(dome: Dome, seconds: float) -> dict[str, object]:
    """Return the dome's report (the JSON ``gamut dome --report`` writes).

    Keys: ``ndf`` and its parameters, ``facets`` (faces of non-zero area,
    base excluded), ``requested_facets``, ``area_cv``, ``ks_cos_theta``,
    ``ks_phi`` (folded azimuth; ``None`` for isotropic NDFs), ``ks_2d``
    (:func:`ks_2d`, the joint distribution), ``radius_mm``,
    ``height_mm``, ``footprint_area_mm2``, ``vanished_facets``,
    ``watertight``, ``balancer``, ``iterations``, ``seconds``.
    """
    params = dome.ndf.params()
    anisotropic = "nu" in params
    defects = edge_manifold_defects(dome.triangles)
    return {
        "ndf": dome.ndf.name,
        **params,
        "facets": dome.facets,
        "requested_facets": dome.requested_facets,
        "vanished_facets": int(np.count_nonzero(dome.areas <= 0.0)),
        "area_cv": dome.area_cv,
        "ks_cos_theta": ks_cos_theta(dome.vertices, dome.triangles, dome.ndf),
        "ks_phi": ks_phi(dome.vertices, dome.triangles, dome.ndf) if anisotropic else None,
        "ks_2d": ks_2d(dome.vertices, dome.triangles, dome.ndf),
        "radius_mm": dome.radius_mm,
        "height_mm": dome.height_mm,
        "footprint_area_mm2": dome.footprint_area_mm2,
        "footprint_extent_mm": list(dome.footprint_extent_mm),
        "watertight": defects == 0,
        "balancer": dome.balancer,
        "iterations": dome.iterations,
        "seconds": seconds,
    }
