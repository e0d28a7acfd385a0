"""Stair-stepped domes: a dome as a PolyJet printer builds it, layer by layer (DESIGN section 4.2).

A printer deposits layers of thickness ``tau``; layer ``k`` (``k tau <= z <=
(k + 1) tau``) is the dome's cross-section at the layer's mid-height
``(k + 1/2) tau``, extruded over the layer (what a slicer samples). The
printed surface is therefore a stack of prisms: vertical walls round each
section and a flat terrace on top of each. Rouiller et al. 2013 observed
that this stair-stepping made printed lobes sharper than the simulated
ones; simulating the terraced surface shows the effect.

Each section of the convex dome ``{x : n_j . x <= h_j, z >= 0}`` is a convex
polygon, found as a 2D half-space intersection around its Chebyshev centre.
The mesh of a layer is its walls plus its *whole* top polygon (a fan): the
part of a terrace under the next layer is enclosed by that layer's walls
and can never be reached from outside, so it needs no hole cut.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from gamut.dome.build import Dome
from gamut.errors import GeometryError, InvalidParameterError
from gamut.ndf.base import FloatArray

MAX_LAYERS = 5000


def facet_planes(dome: Dome) -> tuple[FloatArray, FloatArray]:
    """Return unit normals (N, 3) and offsets (N,) [mm] of the dome's non-vanished facets, ``n . x <= h``."""
    n_facets = len(dome.normals)
    normals, offsets = [], []
    for j in range(n_facets):
        tri = dome.triangles[dome.triangle_facet == j]
        if len(tri) == 0:
            continue
        normals.append(dome.normals[j])
        offsets.append(float(dome.normals[j] @ dome.vertices[tri[0, 0]]))
    return np.asarray(normals), np.asarray(offsets)


def section(normals: FloatArray, offsets: FloatArray, z: float) -> FloatArray | None:
    """Return the dome's cross-section at height ``z`` [mm]: a counter-clockwise convex polygon (K, 2), or None above the dome."""
    a = normals[:, :2]
    b = offsets - normals[:, 2] * z
    lateral = np.linalg.norm(a, axis=1) > 1e-12
    if np.any(b[~lateral] <= 0.0):
        return None  # above a horizontal facet
    a, b = a[lateral], b[lateral]
    norms = np.linalg.norm(a, axis=1)
    # Chebyshev centre: maximise r subject to a . c + r |a| <= b
    res = linprog(c=[0.0, 0.0, -1.0], A_ub=np.column_stack([a, norms]), b_ub=b,
                  bounds=[(None, None), (None, None), (0.0, None)], method="highs")
    if not res.success or res.x[2] <= 1e-9:
        return None
    hs = HalfspaceIntersection(np.column_stack([a, -b]), res.x[:2])
    pts = hs.intersections
    hull = ConvexHull(pts)
    return np.asarray(pts[hull.vertices])  # scipy orders 2D hull vertices counter-clockwise


def terraced_dome(dome: Dome, layer_mm: float) -> tuple[FloatArray, np.ndarray]:
    """Return the stair-stepped surface of ``dome`` at layer thickness ``layer_mm``: (vertices [mm], triangles).

    The surface has no base face (it stands on z = 0). Layers whose mid-height
    is above the dome are not printed; a dome lower than half a layer raises.

    Parameters
    ----------
    dome : Dome
    layer_mm : float [mm]
        Layer thickness, > 0 (PolyJet: 0.016 to 0.032 mm).
    """
    if not (np.isfinite(layer_mm) and layer_mm > 0.0):
        raise InvalidParameterError("layer_mm", f"must be > 0, got {layer_mm!r}")
    n_layers = int(np.floor(dome.height_mm / layer_mm + 0.5))
    if n_layers > MAX_LAYERS:
        raise InvalidParameterError("layer_mm", f"gives {n_layers} layers for a {dome.height_mm:.3g} mm dome "
                                                f"(at most {MAX_LAYERS})")
    normals, offsets = facet_planes(dome)
    verts: list[FloatArray] = []
    tris: list[np.ndarray] = []
    count = 0
    for k in range(n_layers):
        poly = section(normals, offsets, (k + 0.5) * layer_mm)
        if poly is None:
            break
        z0, z1 = k * layer_mm, (k + 1) * layer_mm
        m = len(poly)
        lo = np.column_stack([poly, np.full(m, z0)])
        hi = np.column_stack([poly, np.full(m, z1)])
        centre = np.array([[*poly.mean(axis=0), z1]])
        verts += [lo, hi, centre]
        i = np.arange(m)
        j = (i + 1) % m
        walls = np.concatenate([np.column_stack([i, j, m + j]), np.column_stack([i, m + j, m + i])])
        top = np.column_stack([np.full(m, 2 * m), m + i, m + j])
        tris.append(np.concatenate([walls, top]) + count)
        count += 2 * m + 1
    if not tris:
        raise GeometryError(f"dome of height {dome.height_mm:.3g} mm is lower than half a layer ({layer_mm} mm)")
    return np.concatenate(verts), np.concatenate(tris)
