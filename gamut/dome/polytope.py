"""Convex polytopes given by face normals and support numbers.

A polytope here is P(h) = {x : n_i . x <= h_i for all i}, the n_i unit
normals and h_i the support numbers [any length unit]. The dome of DESIGN
section 4.1 is such a polytope: its facets plus one base face with normal
(0, 0, -1).

We compute P(h) through its polar: with the origin strictly inside (all
h_i > 0), the points q_i = n_i / h_i have a convex hull whose facets are the
vertices of P and whose vertices are the faces of P that do not vanish. Qhull
triangulates the hull, so every vertex of P comes with exactly three face
indices (the "dual facets" of DESIGN section 4.1), and every edge of the hull
is an edge of P between two faces. Which face an edge or vertex belongs to
therefore comes from the combinatorics, never from matching normals (the
normals of a specular dome differ by less than a degree).

Face areas come from the edges [Lasserre1983]_:

    F_i = 1/2 sum_j l_ij (h_j - h_i cos theta_ij) / sin theta_ij,

the volume from V = 1/3 sum_i h_i F_i, and the derivatives of the areas used
by the Minkowski solver from

    dF_i/dh_j = l_ij / sin theta_ij  (i != j adjacent),
    dF_i/dh_i = -sum_j l_ij cot theta_ij,

with l_ij the length of the edge shared by faces i and j and theta_ij the
angle between their normals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull, QhullError

from gamut.errors import GeometryError
from gamut.ndf.base import FloatArray

IntArray = np.ndarray


@dataclass(frozen=True)
class Polytope:
    """A bounded convex polytope with its face bookkeeping.

    Attributes
    ----------
    normals : (F, 3) float
        Unit outward face normals.
    offsets : (F,) float [length]
        Support numbers h_i, relative to the origin of ``vertices``.
    vertices : (V, 3) float [length]
        Vertex positions; vertex t is where faces ``vertex_faces[t]`` meet.
    vertex_faces : (V, 3) int
        The three faces through each vertex (Qhull's triangulated dual).
    edge_faces : (E, 2) int
        The two faces on either side of each edge.
    edge_lengths : (E,) float [length]
    areas : (F,) float [length^2]
        Face areas; 0 for a face that vanished (its plane does not touch P).
    volume : float [length^3]
    """

    normals: FloatArray
    offsets: FloatArray
    vertices: FloatArray
    vertex_faces: IntArray
    edge_faces: IntArray
    edge_lengths: FloatArray
    areas: FloatArray
    volume: float

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of faces with non-zero area."""
        return self.areas > 0.0

    def support(self, directions: FloatArray) -> FloatArray:
        """Return the support function max_v d . v [length] for directions (..., 3)."""
        return np.asarray(np.max(directions @ self.vertices.T, axis=-1), dtype=np.float64)

    def centroid(self) -> FloatArray:
        """Return the centroid of the solid [length] (pyramids from the vertex mean)."""
        ref = self.vertices.mean(axis=0)
        # tetrahedra (ref, v0, v1, v2) over the triangulated boundary
        tri, _ = face_triangles(self)
        a, b, c = (self.vertices[tri[:, k]] - ref for k in range(3))
        vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        cent = ref + (a + b + c) / 4.0
        return np.asarray((vol[:, None] * cent).sum(axis=0) / vol.sum(), dtype=np.float64)

    def area_hessian(self) -> sp.csr_matrix:
        """Return the sparse matrix dF_i/dh_j [length] (module docstring)."""
        i, j = self.edge_faces[:, 0], self.edge_faces[:, 1]
        cos = np.einsum("ij,ij->i", self.normals[i], self.normals[j])
        sin = np.sqrt(np.clip(1.0 - cos * cos, 1e-300, None))
        off = self.edge_lengths / sin
        cot = self.edge_lengths * cos / sin
        n = len(self.normals)
        diag = -np.bincount(i, cot, minlength=n) - np.bincount(j, cot, minlength=n)
        rows = np.concatenate([i, j, np.arange(n)])
        cols = np.concatenate([j, i, np.arange(n)])
        vals = np.concatenate([off, off, diag])
        return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def polytope(normals: FloatArray, offsets: FloatArray) -> Polytope:
    """Intersect the halfspaces n_i . x <= h_i; the origin must lie strictly inside.

    Parameters
    ----------
    normals : (F, 3) float
        Unit normals. They must positively span R^3 (else P is unbounded).
    offsets : (F,) float [length]
        Support numbers, all > 0.

    Raises
    ------
    GeometryError
        If an offset is not positive, or the intersection is unbounded or
        degenerate.
    """
    n = np.asarray(normals, dtype=np.float64)
    h = np.asarray(offsets, dtype=np.float64)
    if np.any(~np.isfinite(h)) or np.any(h <= 0.0):
        raise GeometryError("the origin must lie strictly inside the polytope (every offset > 0)")
    dual = n / h[:, None]
    try:
        hull = ConvexHull(dual)
    except QhullError as exc:  # flat or otherwise degenerate
        raise GeometryError(f"degenerate polytope: {exc}".splitlines()[0]) from exc
    eq = hull.equations  # a . q + b = 0, outward a, b < 0 when 0 is inside
    if np.any(eq[:, 3] >= -1e-14 * np.abs(eq[:, :3]).sum(axis=1)):
        raise GeometryError("unbounded polytope: the face normals do not surround the origin")
    vertices = -eq[:, :3] / eq[:, 3:4]
    simplices = hull.simplices.astype(np.int64)
    neighbors = hull.neighbors.astype(np.int64)

    # Each hull edge is opposite vertex k of triangle t and shared with neighbors[t, k].
    t_idx = np.repeat(np.arange(len(simplices)), 3)
    k_idx = np.tile(np.arange(3), len(simplices))
    nb = neighbors[t_idx, k_idx]
    keep = t_idx < nb
    t_idx, k_idx, nb = t_idx[keep], k_idx[keep], nb[keep]
    fa = simplices[t_idx, (k_idx + 1) % 3]
    fb = simplices[t_idx, (k_idx + 2) % 3]
    edge_faces = np.stack([fa, fb], axis=1)
    lengths = np.asarray(np.linalg.norm(vertices[t_idx] - vertices[nb], axis=1), dtype=np.float64)

    # Lasserre's area formula from the edges (see module docstring).
    cos = np.einsum("ij,ij->i", n[fa], n[fb])
    sin = np.sqrt(np.clip(1.0 - cos * cos, 1e-300, None))
    dist_a = (h[fb] - h[fa] * cos) / sin  # in-plane distance of face a's foot point to the edge
    dist_b = (h[fa] - h[fb] * cos) / sin
    raw = 0.5 * (np.bincount(fa, lengths * dist_a, minlength=len(n)) + np.bincount(fb, lengths * dist_b, minlength=len(n)))
    present = np.zeros(len(n), dtype=bool)
    present[hull.vertices] = True
    areas = np.asarray(np.where(present, np.clip(raw, 0.0, None), 0.0), dtype=np.float64)
    volume = float(np.dot(h, areas) / 3.0)
    if not volume > 0.0:
        raise GeometryError("empty polytope")
    return Polytope(n, h, vertices, simplices, edge_faces, lengths, areas, volume)


def face_polygons(p: Polytope) -> tuple[IntArray, IntArray, IntArray]:
    """Return each face's vertices in counter-clockwise order seen from outside.

    Returns
    -------
    order : (3V,) int
        Vertex indices, grouped by face and ordered around it.
    face_of : (3V,) int
        The face each entry of ``order`` belongs to (sorted).
    starts : (F + 1,) int
        Face i's vertices are ``order[starts[i]:starts[i + 1]]``.
    """
    nv = len(p.vertex_faces)
    face_of = p.vertex_faces.reshape(-1)
    vert = np.repeat(np.arange(nv), 3)
    nrm = p.normals[face_of]
    # an orthonormal in-plane basis per face
    helper = np.where(np.abs(nrm[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    e1 = np.cross(helper, nrm)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(nrm, e1)
    counts = np.bincount(face_of, minlength=len(p.normals))
    centre = np.zeros((len(p.normals), 3))
    np.add.at(centre, face_of, p.vertices[vert])
    centre /= np.maximum(counts, 1)[:, None]
    d = p.vertices[vert] - centre[face_of]
    ang = np.arctan2(np.einsum("ij,ij->i", d, e2), np.einsum("ij,ij->i", d, e1))
    idx = np.lexsort((ang, face_of))
    starts = np.concatenate([[0], np.cumsum(counts)])
    return vert[idx], face_of[idx], starts


def face_triangles(p: Polytope) -> tuple[IntArray, IntArray]:
    """Fan-triangulate the faces.

    Returns
    -------
    triangles : (T, 3) int
        Vertex indices, counter-clockwise seen from outside (outward normals).
    face : (T,) int
        The face each triangle belongs to.
    """
    order, face_of, starts = face_polygons(p)
    # fan from each face's first vertex: triangles (v0, v_k, v_k+1), k = 1 .. count - 2
    start = starts[face_of]
    pos = np.arange(len(order)) - start
    count = starts[face_of + 1] - start
    valid = (pos >= 1) & (pos <= count - 2)
    idx = np.flatnonzero(valid)
    tri = np.stack([order[start[idx]], order[idx], order[idx + 1]], axis=1)
    return tri, face_of[valid]
