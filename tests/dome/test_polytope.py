"""Polytope bookkeeping: areas, volume and the area Hessian against independent references."""

import numpy as np
import pytest
import trimesh

from gamut.dome.polytope import face_triangles, polytope
from gamut.errors import GeometryError


def random_normals(n, seed):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_cube():
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    p = polytope(n, np.array([0.5, 0.5, 1.0, 1.0, 1.5, 1.5]))
    np.testing.assert_allclose(p.areas, [6, 6, 3, 3, 2, 2])
    assert p.volume == pytest.approx(6.0)
    np.testing.assert_allclose(p.centroid(), 0.0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_areas_volume_against_trimesh(seed):
    n = random_normals(300, seed)
    h = 1.0 + 0.2 * np.random.default_rng(seed + 10).random(300)
    p = polytope(n, h)
    tri, face = face_triangles(p)
    mesh = trimesh.Trimesh(p.vertices, tri, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_convex
    assert mesh.volume == pytest.approx(p.volume, rel=1e-10)
    per_face = np.bincount(face, mesh.area_faces, minlength=len(n))
    np.testing.assert_allclose(per_face, p.areas, rtol=1e-9, atol=1e-12)
    # triangles carry their face's normal (the combinatorics, not normal matching, assigned them)
    np.testing.assert_allclose(mesh.face_normals, n[face], atol=1e-8)
    # closure: a closed surface's area-weighted normals sum to zero
    assert np.linalg.norm(p.areas @ n) < 1e-10 * p.areas.sum()


def test_area_hessian_matches_central_differences():
    n = random_normals(200, 3)
    h = np.ones(200)
    p = polytope(n, h)
    hess = p.area_hessian().toarray()
    eps = 1e-5
    for j in [0, 17, 101]:
        hp, hm = h.copy(), h.copy()
        hp[j] += eps
        hm[j] -= eps
        fd = (polytope(n, hp).areas - polytope(n, hm).areas) / (2 * eps)
        np.testing.assert_allclose(hess[:, j], fd, atol=1e-7 * np.abs(fd).max())
    # Euler: the areas are homogeneous of degree 2 in h, so H h = 2 F
    np.testing.assert_allclose(hess @ h, 2 * p.areas, rtol=1e-9, atol=1e-12)


def test_redundant_plane_has_zero_area():
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0], [0.6, 0.0, 0.8]])
    p = polytope(n, np.array([1, 1, 1, 1, 1, 1, 5.0]))
    assert p.areas[-1] == 0.0 and not p.active[-1]
    assert p.volume == pytest.approx(8.0)


def test_unbounded_and_origin_outside_are_refused():
    up = random_normals(50, 4)
    up[:, 2] = np.abs(up[:, 2])
    with pytest.raises(GeometryError, match="unbounded"):
        polytope(up, np.ones(50))
    with pytest.raises(GeometryError, match="strictly inside"):
        polytope(random_normals(50, 5), np.r_[-1.0, np.ones(49)])
