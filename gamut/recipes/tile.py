"""A printable tile of the PolyJet dome lattice: whole lattice cells of domes on a base plate (DESIGN sections 4.2 and 9).

The lattice is the one the simulator tiles (:func:`gamut.simulate.geometry.dome_lattice_tile`):
the rectangular two-dome cell ``Lx x Ly`` of :func:`gamut.simulate.geometry.lattice_cell`
at density ``alpha``, with dome axes at ``(i Lx, j Ly)`` and ``((i + 1/2) Lx, (j + 1/2) Ly)``.

Layout. The tile is ``nx x ny`` whole cells, ``nx = max(1, round(tile_mm / Lx))``
(likewise ``ny``), so about ``tile_mm x tile_mm`` and exactly one period of the
simulated surface repeated: tiles laid side by side continue the lattice
seamlessly. The base plate is the box ``[0, nx Lx] x [0, ny Ly] x [0, plate_mm]``
(bottom on the build tray, z = 0); the domes stand on its top face,
``z = plate_mm``.

Clipping. Every dome of the lattice whose footprint reaches into the plate
is placed, and those that cross the plate's edges are **clipped** to it: the
domes whose axes lie on the edges (``x = 0, nx Lx`` or ``y = 0, ny Ly``) leave
halves along the edges and quarters at the corners, and near the densest
packing the next column's domes leave narrow slivers (the base
polygon covers less than its bounding ellipse, so the lattice is slightly
denser than the one where the ellipses touch). Each piece is closed by flat
vertical faces flush with the plate's sides. Pieces whose inscribed ball is
below 1 nm are left out. By periodicity the pieces add up to whole domes, so the footprints cover
exactly ``2 nx ny A_fp = alpha nx Lx ny Ly``: the covered fraction of the plate
is ``alpha`` with no edge deficit (at ``alpha`` = 0.9069 neighbouring footprints
overlap by about 3e-4 of the cell, :mod:`gamut.simulate.geometry`, and the sum
counts that twice, as ``alpha`` does). A clipped dome is the convex polytope
``{n_j . x <= h_j, z >= 0}`` intersected with the plate's half-spaces, computed
as a half-space intersection and triangulated by its convex hull.

Mesh. One watertight solid: the plate and every dome or dome piece (each a
closed, outward-wound polytope) are united by a robust mesh boolean
(manifold3d [Smith2007]_, :func:`solid_union`). The dome bases lie on the
plate's top face, so the union removes them and fuses each dome's rim into
the plate; at the densest packing neighbouring footprints overlap slightly
and are fused too. The result is a single body (one connected shell, Euler
characteristic 2), which is what a slicer and a mesh checker expect of a
printable part; the exposed part of the plate's top covers the fraction
``1 - alpha`` of the plate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from gamut.dome.build import Dome
from gamut.dome.terrace import facet_planes
from gamut.errors import GeometryError, InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.geometry import lattice_cell

_EDGE_MM = 1e-9
"""A dome crossing a plate edge by less than this [mm] counts as inside (float rounding)."""
_SLIVER_MM = 1e-6
"""A dome piece whose inscribed ball is no thicker than this [mm] is left out (it touches the plate's edge at most)."""


@dataclass(frozen=True)
class TileLayout:
    """Where the domes of a lattice tile stand.

    Attributes
    ----------
    cells : (int, int)
        Whole lattice cells ``(nx, ny)``.
    cell_mm : (float, float) [mm]
        The two-dome cell ``(Lx, Ly)``.
    plate_mm : float [mm]
        Plate thickness; the dome bases lie on z = ``plate_mm``.
    centres_mm : (K, 2) float [mm]
        Dome axes on the plate, the whole domes first, then the clipped ones.
    clipped : (K,) bool
        Whether each dome is clipped at the plate's edge.
    """

    cells: tuple[int, int]
    cell_mm: tuple[float, float]
    plate_mm: float
    centres_mm: FloatArray
    clipped: np.ndarray

    @property
    def size_mm(self) -> tuple[float, float]:
        """Plate size ``(nx Lx, ny Ly)`` [mm]."""
        return self.cells[0] * self.cell_mm[0], self.cells[1] * self.cell_mm[1]

    def to_dict(self) -> dict[str, object]:
        """Plain-data summary (recipes): cells, cell and plate sizes [mm], dome counts, clipping rule."""
        return {
            "cells": list(self.cells),
            "cell_mm": list(self.cell_mm),
            "size_mm": list(self.size_mm),
            "plate_thickness_mm": self.plate_mm,
            "domes_whole": int(np.count_nonzero(~self.clipped)),
            "domes_clipped": int(np.count_nonzero(self.clipped)),
            "dome_equivalents": 2 * self.cells[0] * self.cells[1],
            "edges": "domes crossing the plate's edges clipped to it (halves, quarters, slivers)",
        }


def check_tile(tile_mm: float, plate_mm: float) -> None:
    """Raise :class:`InvalidParameterError` unless the tile side and plate thickness [mm] are positive and finite."""
    for name, value in (("tile_mm", tile_mm), ("plate_mm", plate_mm)):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidParameterError(name, f"must be > 0 mm, got {value!r}")


def tile_layout(dome: Dome, alpha: float, *, tile_mm: float = 20.0, plate_mm: float = 1.0) -> TileLayout:
    """Lay out whole lattice cells of ``dome`` at density ``alpha`` over about ``tile_mm`` square (see the module notes).

    Parameters
    ----------
    dome : Dome
        Base on z = 0, axis at the origin [mm].
    alpha : float
        Covered fraction of the base, in (0, 0.9069].
    tile_mm : float [mm]
        Wanted side of the tile, > 0; the tile is the nearest whole number of
        cells along each axis (at least one).
    plate_mm : float [mm]
        Plate thickness, > 0.

    Raises
    ------
    InvalidParameterError
        For ``alpha``, ``tile_mm`` or ``plate_mm`` out of range.
    """
    check_tile(tile_mm, plate_mm)
    lx, ly = lattice_cell(dome, alpha)
    nx, ny = max(1, round(tile_mm / lx)), max(1, round(tile_mm / ly))
    w, h = nx * lx, ny * ly
    corner = [(i * lx, j * ly) for i in range(-1, nx + 2) for j in range(-1, ny + 2)]
    middle = [((i + 0.5) * lx, (j + 0.5) * ly) for i in range(-1, nx + 1) for j in range(-1, ny + 1)]
    centres = np.array(corner + middle, dtype=np.float64)
    ax, ay = dome.footprint_extent_mm
    reach = np.minimum(np.minimum(centres[:, 0] + ax, w) - np.maximum(centres[:, 0] - ax, 0.0),
                       np.minimum(centres[:, 1] + ay, h) - np.maximum(centres[:, 1] - ay, 0.0))
    out = (
        (centres[:, 0] - ax < -_EDGE_MM) | (centres[:, 0] + ax > w + _EDGE_MM)
        | (centres[:, 1] - ay < -_EDGE_MM) | (centres[:, 1] + ay > h + _EDGE_MM)
    )
    planes = facet_planes(dome)
    keep = reach > _SLIVER_MM
    for k in np.flatnonzero(keep & out):  # the footprint, not only its bounding box, must reach into the plate
        cx, cy = centres[k]
        keep[k] = _inscribed(*_clip_halfspaces(planes, (-cx, w - cx, -cy, h - cy)))[1] > _SLIVER_MM
    centres, out = centres[keep], out[keep]
    order = np.argsort(out, kind="stable")
    return TileLayout((nx, ny), (lx, ly), float(plate_mm), centres[order], out[order])


def plate(width: float, depth: float, thickness: float) -> tuple[FloatArray, np.ndarray]:
    """Return the closed box [0, w] x [0, d] x [0, t] [mm], outward-wound: 8 vertices (8, 3) and 12 triangles (12, 3)."""
    v = np.array([[x, y, z] for z in (0.0, thickness) for y in (0.0, depth) for x in (0.0, width)], dtype=np.float64)
    # vertex index = x + 2 y + 4 z (each 0 or 1)
    t = np.array([
        [0, 2, 3], [0, 3, 1],  # bottom, normal -z
        [4, 5, 7], [4, 7, 6],  # top, +z
        [0, 1, 5], [0, 5, 4],  # y = 0, -y
        [2, 6, 7], [2, 7, 3],  # y = d, +y
        [0, 4, 6], [0, 6, 2],  # x = 0, -x
        [1, 3, 7], [1, 7, 5],  # x = w, +x
    ])
    return v, t


def _clip_halfspaces(
    planes: tuple[FloatArray, FloatArray], box: tuple[float, float, float, float]
) -> tuple[FloatArray, FloatArray]:
    """Return ``(a, b)`` of ``a x <= b``: the dome's facets, its base z >= 0, the box x0 <= x <= x1, y0 <= y <= y1."""
    normals, offsets = planes
    x0, x1, y0, y1 = box
    a = np.vstack([normals, [[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]]])
    return a, np.concatenate([offsets, [0.0, -x0, x1, -y0, y1]])


def _inscribed(a: FloatArray, b: FloatArray) -> tuple[FloatArray, float]:
    """Return the Chebyshev centre and radius [mm] of ``a x <= b`` (radius 0 when it is empty)."""
    res = linprog(c=[0.0, 0.0, 0.0, -1.0], A_ub=np.column_stack([a, np.linalg.norm(a, axis=1)]), b_ub=b,
                  bounds=[(None, None)] * 3 + [(0.0, None)], method="highs")
    if not res.success:
        return np.zeros(3), 0.0
    return res.x[:3], float(res.x[3])


def clipped_dome(
    dome: Dome, box: tuple[float, float, float, float], *, planes: tuple[FloatArray, FloatArray] | None = None
) -> tuple[FloatArray, np.ndarray]:
    """Return the dome (axis at the origin) cut to ``x0 <= x <= x1, y0 <= y <= y1`` [mm] as a closed mesh.

    Parameters
    ----------
    dome : Dome
    box : (x0, x1, y0, y1) [mm]
        The clip rectangle in the dome's own frame; it must overlap the footprint.
    planes : (normals, offsets), optional
        The dome's facet planes, :func:`gamut.dome.terrace.facet_planes` (computed if not given).

    Returns
    -------
    vertices (V, 3) [mm], triangles (T, 3)
        The convex polytope dome ∩ box, triangulated by its hull, outward-wound.

    Raises
    ------
    GeometryError
        If the rectangle does not overlap the footprint (no piece thicker than 1 nm).
    """
    a, b = _clip_halfspaces(facet_planes(dome) if planes is None else planes, box)
    inner, radius = _inscribed(a, b)
    if radius <= _SLIVER_MM:
        raise GeometryError(f"the clip rectangle {box} [mm] does not overlap the dome's footprint")
    hs = HalfspaceIntersection(np.column_stack([a, -b]), inner)
    points = np.unique(np.round(hs.intersections, 12), axis=0)
    hull = ConvexHull(points)
    tri = hull.simplices.copy()
    a_, b_, c_ = (points[tri[:, k]] for k in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b_ - a_, c_ - a_), hull.equations[:, :3]) < 0.0
    tri[flip] = tri[flip][:, ::-1]
    return points, tri


@dataclass(frozen=True)
class TileMesh:
    """The tile as one watertight solid [mm].

    Attributes
    ----------
    vertices : (V, 3) float [mm]
        Plate bottom on z = 0.
    triangles : (T, 3) int
        Outward-wound, every edge shared by exactly two triangles.
    """

    vertices: FloatArray
    triangles: np.ndarray


def solid_union(parts: Sequence[tuple[ArrayLike, ArrayLike]]) -> tuple[FloatArray, np.ndarray]:
    """Unite closed, outward-wound triangle meshes into one solid with manifold3d's exact boolean [Smith2007]_.

    Parameters
    ----------
    parts : sequence of (vertices (V, 3) [mm], triangles (T, 3) int)
        Each a closed oriented 2-manifold (shared vertices, no open edge).

    Returns
    -------
    vertices (V, 3) float [mm], triangles (T, 3) int
        The union, a closed oriented 2-manifold; coplanar touching faces (a
        dome's base on the plate) are fused away.

    Raises
    ------
    GeometryError
        If a part is not a closed oriented manifold, or the boolean fails.
    """
    import manifold3d

    solids = []
    for k, (v, t) in enumerate(parts):
        verts = np.ascontiguousarray(v, dtype=np.float64)
        tris = np.ascontiguousarray(t, dtype=np.uint64)
        try:
            solids.append(manifold3d.Manifold(manifold3d.Mesh64(vert_properties=verts, tri_verts=tris)))
        except manifold3d.ManifoldError as exc:
            raise GeometryError(f"part {k} of the union is not a closed oriented mesh: {exc}") from exc
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    if union.status() != manifold3d.Error.NoError:
        raise GeometryError(f"the mesh union failed: {union.status()}")
    mesh = union.to_mesh64()
    return np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3], np.asarray(mesh.tri_verts, dtype=np.int64)


def tile_mesh(dome: Dome, layout: TileLayout) -> TileMesh:
    """Build the tile as one solid: the plate united with the domes of ``layout``, clipped at the plate's edges."""
    w, h = layout.size_mm
    z = layout.plate_mm
    whole = (dome.vertices, dome.triangles)  # closed, base included
    planes = facet_planes(dome) if np.any(layout.clipped) else None
    parts = [plate(w, h, z)]
    for (cx, cy), cut in zip(layout.centres_mm, layout.clipped, strict=True):
        v, t = clipped_dome(dome, (-cx, w - cx, -cy, h - cy), planes=planes) if cut else whole
        parts.append((v + np.array([cx, cy, z]), t))
    vertices, triangles = solid_union(parts)
    return TileMesh(vertices, triangles)


__all__ = ["TileLayout", "TileMesh", "check_tile", "clipped_dome", "plate", "solid_union", "tile_layout", "tile_mesh"]
