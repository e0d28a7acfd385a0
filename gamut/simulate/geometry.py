"""Periodic tiles of printable microgeometry for the simulator (DESIGN sections 4.2, 5 and 6).

A :class:`Tile` is one period ``[0, Lx) x [0, Ly)`` of a surface that repeats
in x and y, as a triangle mesh in *tile units* (chosen per tile so the
numbers stay near 1 in float32), with a material index per face. The mesh
extends a little beyond the cell so that a segment that ends exactly on a
wall still finds the surface; the kernel wraps paths at the walls
(:mod:`gamut.simulate.kernel`), so no neighbour tiles are replicated.

Builders:

* :func:`flat_tile`: a plane (the analytic references);
* :func:`heightfield_tile`: a periodic height field on a square grid of
  pitch ``P`` (DLP surfaces, random-cosine Beckmann surfaces), each grid
  square split into two triangles;
* :func:`dome_lattice_tile`: the PolyJet hexagonal dome lattice at density
  ``alpha`` over the base plane (DESIGN section 4.2), optionally
  stair-stepped at the printer's layer thickness;
* :func:`slab_tile`: a flat clear slab over a base (the closed form the
  coat model is exact for).

Clear bodies. A dome (or slab) of a *clear* dielectric
(:func:`gamut.simulate.materials.clear_dielectric`) is traced through: the
light that a facet transmits travels inside the body to the base under it or
to another facet (seen from inside). The body is closed by the base under
it, a face of its own material index facing up (into the body): for a dome
lattice, each dome's footprint polygon at z = 0 (material 2, the base
material seen from inside the dome), and the base between the domes is
lowered by :data:`BASE_GAP` so that the two never coincide.

Density. ``alpha`` is the fraction of the base covered by dome footprints:
``alpha = 2 A_fp / (Lx Ly)`` for the rectangular cell of two domes. The hex
lattice is stretched by the footprint's half-widths (an affine hex lattice),
so elongated anisotropic footprints pack as densely as round ones, and
``alpha = pi / (2 sqrt 3) = 0.9069`` (:data:`ALPHA_MAX`, the one density
constant, defined with the families in :mod:`gamut.families`) makes the
footprints' ellipses (half-widths ``ax, ay``) touch; a density up to 0.9069
(ALPHA_MAX to four decimals) is accepted and built at ALPHA_MAX. The base
polygon pokes out of that ellipse at its extreme vertices, so near the
maximum neighbouring domes overlap very slightly (measured at 1000 facets
and alpha = 0.9069: 3e-4 of the cell is covered twice); the surface is then
their union and the covered fraction is
``alpha`` to within that.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gamut.dome.build import Dome
from gamut.errors import InvalidParameterError
from gamut.families import ALPHA_MAX
from gamut.ndf.base import FloatArray
from gamut.simulate.materials import Material

BASE_GAP = 1.0e-5
"""Depth [tile units] of the base between clear domes below their footprints (20 nm at a 2 mm dome radius)."""


@dataclass(frozen=True)
class Tile:
    """One period of a periodic surface, with its materials.

    Attributes
    ----------
    vertices : (V, 3) float [tile units]
    faces : (F, 3) int
        Counter-clockwise seen from above the surface (normals point out).
    face_material : (F,) int
        Index into ``materials``.
    materials : tuple of Material
    period : (float, float) [tile units]
        ``Lx, Ly``.
    z_top : float [tile units]
        A plane above every vertex where paths start and end.
    unit_um : float [um]
        Length of one tile unit.
    description : dict
        What the tile is (kind, parameters), recorded in the table's attributes.
    """

    vertices: FloatArray
    faces: np.ndarray
    face_material: np.ndarray
    materials: tuple[Material, ...]
    period: tuple[float, float]
    z_top: float
    unit_um: float
    description: dict[str, Any] = field(default_factory=dict)

    @property
    def n_faces(self) -> int:
        """Number of triangles."""
        return len(self.faces)

    def face_normals(self) -> FloatArray:
        """Return unit normals of the faces (F, 3)."""
        a = self.vertices[self.faces[:, 1]] - self.vertices[self.faces[:, 0]]
        b = self.vertices[self.faces[:, 2]] - self.vertices[self.faces[:, 0]]
        n = np.cross(a, b)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _rectangle(x0: float, x1: float, y0: float, y1: float, z: float) -> tuple[FloatArray, np.ndarray]:
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def flat_tile(material: Material) -> Tile:
    """Return a flat surface of ``material`` (unit square cell, 1 tile unit = 1 um)."""
    v, f = _rectangle(-0.25, 1.25, -0.25, 1.25, 0.0)
    return Tile(v, f, np.zeros(len(f), int), (material,), (1.0, 1.0), 1e-3, 1.0, {"kind": "flat"})


def slab_tile(interface: Material, base: Material, thickness: float = 0.5) -> Tile:
    """Return a flat slab of ``thickness`` [tile units] of a clear ``interface`` over a ``base`` (1 tile unit = 1 um).

    Material 0 is the base (the slab's floor, z = 0, seen from inside), 1 the
    slab's top face (z = ``thickness``).
    """
    if not interface.clear:
        raise InvalidParameterError("interface", f"material {interface.name!r} is not a clear dielectric")
    if not (np.isfinite(thickness) and thickness > 0.0):
        raise InvalidParameterError("thickness", f"must be > 0, got {thickness!r}")
    bv, bf = _rectangle(-0.25, 1.25, -0.25, 1.25, 0.0)
    tv, tf = _rectangle(-0.25, 1.25, -0.25, 1.25, float(thickness))
    v = np.concatenate([bv, tv])
    f = np.concatenate([bf, tf + len(bv)])
    mats = np.concatenate([np.zeros(len(bf), int), np.ones(len(tf), int)])
    desc = {"kind": "slab", "thickness": float(thickness)}
    return Tile(v, f, mats, (base, interface), (1.0, 1.0), float(thickness) + 1e-3, 1.0, desc)


def footprint_cap(vertices: FloatArray, triangles: np.ndarray) -> tuple[FloatArray, np.ndarray]:
    """Close an open dome surface (no base face) with its footprint polygon, facing up (into the dome).

    The boundary of the surface (edges used by one triangle) is the convex
    footprint polygon at z = 0; it is fanned from its centroid. Returns the
    cap's vertices (boundary vertices plus the centroid, last) and triangles
    indexing them.
    """
    tri = np.asarray(triangles)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]
    if len(boundary) < 3:
        raise InvalidParameterError("dome_mesh", "the dome surface has no open footprint to close")
    ids = np.unique(boundary)
    remap = {int(k): i for i, k in enumerate(ids)}
    pts = np.asarray(vertices, float)[ids]
    centre = pts.mean(axis=0)
    faces = np.array([[remap[int(a)], remap[int(b)], len(ids)] for a, b in boundary])
    out = np.concatenate([pts, centre[None, :]])
    n = np.cross(out[faces[:, 1]] - out[faces[:, 0]], out[faces[:, 2]] - out[faces[:, 0]])
    faces = np.where((n[:, 2] < 0.0)[:, None], faces[:, ::-1], faces)
    return out, faces


def terraced_solid(dome: Dome, layer_mm: float) -> tuple[FloatArray, np.ndarray]:
    """Return the stair-stepped dome as one closed solid (vertices [mm], outward triangles), base face included.

    :func:`gamut.dome.terrace.terraced_dome` keeps each layer's whole top
    polygon (the part under the next layer cannot be seen from outside); a
    clear dome is seen from inside too, so here the layers (closed prisms of
    the same sections) are united by manifold3d's exact boolean [Smith2007]_
    and only the real surface remains: walls, the uncovered ring of each
    terrace, the top, and the footprint at z = 0.
    """
    import manifold3d

    from gamut.dome.terrace import facet_planes, section
    from gamut.errors import GeometryError

    normals, offsets = facet_planes(dome)
    solids = []
    for k in range(int(np.floor(dome.height_mm / layer_mm + 0.5))):
        poly = section(normals, offsets, (k + 0.5) * layer_mm)
        if poly is None:
            break
        m = len(poly)
        lo = np.column_stack([poly, np.full(m, k * layer_mm)])
        hi = np.column_stack([poly, np.full(m, (k + 1) * layer_mm)])
        v = np.concatenate([lo, hi, [[*poly.mean(axis=0), k * layer_mm], [*poly.mean(axis=0), (k + 1) * layer_mm]]])
        i = np.arange(m)
        j = (i + 1) % m
        t = np.concatenate([np.column_stack([i, j, m + j]), np.column_stack([i, m + j, m + i]),
                            np.column_stack([np.full(m, 2 * m + 1), m + i, m + j]),
                            np.column_stack([np.full(m, 2 * m), j, i])])
        solids.append(manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.ascontiguousarray(v, dtype=np.float64),
                                                            tri_verts=np.ascontiguousarray(t, dtype=np.uint64))))
    if not solids:
        raise GeometryError(f"dome of height {dome.height_mm:.3g} mm is lower than half a layer ({layer_mm} mm)")
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    if union.status() != manifold3d.Error.NoError:
        raise GeometryError(f"the union of the dome's layers failed: {union.status()}")
    mesh = union.to_mesh64()
    return np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3], np.asarray(mesh.tri_verts, dtype=np.int64)


def check_heights(heights_um: FloatArray, pitch_um: float) -> FloatArray:
    """Validate a height field (2D, finite, at least 2 x 2) and its pitch (> 0); return it as float64."""
    h = np.asarray(heights_um)
    if h.ndim != 2:
        raise InvalidParameterError("heights", f"must be a 2D array of heights in um, got {h.ndim} dimensions")
    if min(h.shape) < 2:
        raise InvalidParameterError("heights", f"needs at least 2 x 2 samples, got {h.shape}")
    if not np.issubdtype(h.dtype, np.number) or np.issubdtype(h.dtype, np.complexfloating):
        raise InvalidParameterError("heights", f"must hold real numbers, got dtype {h.dtype}")
    h = h.astype(float)
    if not np.all(np.isfinite(h)):
        raise InvalidParameterError("heights", f"holds {int(np.count_nonzero(~np.isfinite(h)))} NaN or infinite values")
    if not (np.isfinite(pitch_um) and pitch_um > 0.0):
        raise InvalidParameterError("pitch_um", f"must be > 0, got {pitch_um!r}")
    return h


def heightfield_tile(heights_um: FloatArray, pitch_um: float, material: Material) -> Tile:
    """Return the periodic surface ``z = h[j, i]`` at ``(i P, j P)``, repeating every ``nx P`` by ``ny P``.

    Parameters
    ----------
    heights_um : (ny, nx) float [um]
        Heights on a square grid; row ``j`` is ``y = j P``, column ``i`` is ``x = i P``.
        The field is taken as periodic (the last column neighbours the first).
    pitch_um : float [um]
        Grid pitch P, > 0.
    material : Material

    Notes
    -----
    One tile unit is one pitch. Each grid square is split along the same
    diagonal; the mesh carries one extra ring of samples (wrapped) beyond the
    cell.
    """
    h = check_heights(heights_um, pitch_um)
    ny, nx = h.shape
    z = h / pitch_um
    z = z - z.min()
    jj = np.arange(-1, ny + 2)
    ii = np.arange(-1, nx + 2)
    zz = z[np.ix_(jj % ny, ii % nx)]
    X, Y = np.meshgrid(ii.astype(float), jj.astype(float))
    v = np.stack([X.ravel(), Y.ravel(), zz.ravel()], axis=1)
    w = len(ii)
    q = (np.arange(len(jj) - 1)[:, None] * w + np.arange(w - 1)[None, :]).ravel()
    f = np.concatenate([np.stack([q, q + 1, q + w + 1], 1), np.stack([q, q + w + 1, q + w], 1)])
    z_top = float(z.max()) + 1e-3
    desc = {"kind": "heightfield", "shape": [ny, nx], "pitch_um": float(pitch_um)}
    return Tile(v, f, np.zeros(len(f), int), (material,), (float(nx), float(ny)), z_top, float(pitch_um), desc)


def lattice_cell(dome: Dome, alpha: float) -> tuple[float, float]:
    """Cell size ``(Lx, Ly)`` [mm] of the two-dome rectangular cell of the hex lattice at density ``alpha``."""
    check_alpha(alpha)
    ax, ay = dome.footprint_extent_mm
    alpha = min(alpha, ALPHA_MAX)
    d = np.sqrt(2.0 * dome.footprint_area_mm2 / (alpha * np.sqrt(3.0) * ax * ay))
    return float(d * ax), float(d * np.sqrt(3.0) * ay)


def check_alpha(alpha: float) -> None:
    """Raise unless ``0 < alpha <= 0.9069``: :data:`ALPHA_MAX` as printed to four decimals (:data:`gamut.families.ALPHA`).

    Raises
    ------
    InvalidParameterError
        (``alpha``) for a density that is not a finite number in that range.
    """
    from gamut.families import ALPHA

    ALPHA.check(alpha)


def dome_lattice_tile(
    dome: Dome, alpha: float, dome_material: Material, base_material: Material, *,
    layer_mm: float | None = None, dome_mesh: tuple[FloatArray, np.ndarray] | None = None,
) -> Tile:
    """Return the hexagonal lattice of ``dome`` at density ``alpha`` over a base plane.

    Parameters
    ----------
    dome : Dome
        Base on z = 0, axis at the origin [mm].
    alpha : float
        Covered fraction of the base, in (0, 0.9069].
    dome_material, base_material : Material
        f_s on the domes, f_b on the base between them. A clear
        ``dome_material`` (:func:`~gamut.simulate.materials.clear_dielectric`)
        makes clear domes, traced through, over ``base_material`` (see the
        module notes).
    layer_mm : float, optional [mm]
        Stair-step the domes at this layer thickness (see
        :func:`gamut.dome.terrace.terraced_dome`).
    dome_mesh : (vertices [mm], triangles), optional
        Use this dome surface (no base face) instead of the dome's own.

    Notes
    -----
    One tile unit is the dome's footprint radius. Material 0 is the base, 1
    the domes, and for clear domes 2 the base under each dome (seen from inside).
    """
    lx_mm, ly_mm = lattice_cell(dome, alpha)
    scale = dome.radius_mm
    closed = None
    if dome_material.clear and dome_mesh is None and layer_mm is not None:
        if not (np.isfinite(layer_mm) and layer_mm > 0.0):
            raise InvalidParameterError("layer_mm", f"must be > 0, got {layer_mm!r}")
        closed = terraced_solid(dome, layer_mm)
        sv, st = closed
        a = sv[st[:, 1]] - sv[st[:, 0]]
        b = sv[st[:, 2]] - sv[st[:, 0]]
        down = (np.cross(a, b)[:, 2] < 0.0) & np.all(np.abs(sv[st][..., 2]) < 1e-12, axis=1)
        dome_mesh = (sv, np.concatenate([st[~down], st[down][:, ::-1]]))
        n_cap = int(down.sum())
    elif dome_mesh is None:
        if layer_mm is not None:
            from gamut.dome.terrace import terraced_dome

            dome_mesh = terraced_dome(dome, layer_mm)
        else:
            keep = dome.triangle_facet < len(dome.normals)
            dome_mesh = (dome.vertices, dome.triangles[keep])
    dv, dt = dome_mesh
    dv = np.asarray(dv, float) / scale
    dt = np.asarray(dt)
    mat_of = np.ones(len(dt), int)
    clear = dome_material.clear
    if closed is not None:  # the terraced solid's footprint, turned to face into the dome: material 2
        mat_of[len(dt) - n_cap:] = 2
    elif clear:  # close each dome with its footprint, facing into the dome, material 2
        cv, ct = footprint_cap(dv, dt)
        ct = ct + len(dv)
        dv = np.concatenate([dv, cv])
        dt = np.concatenate([dt, ct])
        mat_of = np.concatenate([mat_of, np.full(len(ct), 2)])
    lx, ly = lx_mm / scale, ly_mm / scale
    ax, ay = (e / scale for e in dome.footprint_extent_mm)
    margin = 0.05 * min(lx, ly)
    verts, faces, mats = [], [], []
    bv, bf = _rectangle(-margin - ax, lx + margin + ax, -margin - ay, ly + margin + ay, -BASE_GAP if clear else 0.0)
    verts.append(bv)
    faces.append(bf)
    mats.append(np.zeros(len(bf), int))
    count = 4
    for cx0, cy0 in ((0.0, 0.0), (0.5 * lx, 0.5 * ly)):
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                cx, cy = cx0 + i * lx, cy0 + j * ly
                if cx + ax < -margin or cx - ax > lx + margin or cy + ay < -margin or cy - ay > ly + margin:
                    continue
                verts.append(dv + np.array([cx, cy, 0.0]))
                faces.append(dt + count)
                mats.append(mat_of)
                count += len(dv)
    v = np.concatenate(verts)
    desc = {
        "kind": "dome_lattice", "alpha": float(alpha), "ndf": dome.ndf.name, "ndf_params": dome.ndf.params(),
        "facets": dome.facets, "radius_mm": dome.radius_mm, "height_mm": dome.height_mm,
        "cell_mm": [lx_mm, ly_mm], "layer_mm": layer_mm,
    }
    materials: tuple[Material, ...] = (base_material, dome_material)
    if clear:
        desc["dome_body"] = "clear, traced"
        materials = (base_material, dome_material, base_material)
    return Tile(v, np.concatenate(faces), np.concatenate(mats), materials, (lx, ly),
                float(dv[:, 2].max()) + 1e-4, scale * 1000.0, desc)
