"""Domes (DESIGN section 4.1): the issue's quality bar, measured on the mesh."""

import itertools

import numpy as np
import pytest
import trimesh

from gamut.dome import build_dome, dome_report, edge_manifold_defects, facet_normals
from gamut.dome.baseline import balance_baseline
from gamut.dome.quality import triangle_normals_areas
from gamut.errors import InvalidParameterError
from gamut.ndf import AshikhminShirley, BlinnPhong

NDFS = [BlinnPhong(1.0), BlinnPhong(10.0), BlinnPhong(100.0), BlinnPhong(1000.0),
        AshikhminShirley(20.0, 400.0), AshikhminShirley(100.0, 10.0)]


@pytest.fixture(scope="module", params=NDFS, ids=repr)
def dome(request):
    return build_dome(request.param, 1000, 2.0, seed=0)


def test_watertight_and_convex(dome):
    assert edge_manifold_defects(dome.triangles) == 0
    mesh = trimesh.Trimesh(dome.vertices, dome.triangles, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume
    assert mesh.is_convex
    # every vertex lies inside every facet plane (convexity from the planes themselves)
    n, _ = triangle_normals_areas(dome.vertices, dome.triangles)
    offsets = np.einsum("ij,ij->i", n, dome.vertices[dome.triangles[:, 0]])
    assert np.max(dome.vertices @ n.T - offsets) < 1e-9 * dome.radius_mm


def test_no_vanished_facet_and_equal_areas(dome):
    assert dome.facets == dome.requested_facets == 1000
    assert np.all(dome.areas > 0)
    assert dome.area_cv <= 0.01
    # the mesh's own per-facet areas agree with the facet table
    _, a = triangle_normals_areas(dome.vertices, dome.triangles)
    per_facet = np.bincount(dome.triangle_facet, a, minlength=1001)
    np.testing.assert_allclose(per_facet[:1000], dome.areas, rtol=1e-9)
    assert per_facet[1000] == pytest.approx(dome.base_area, rel=1e-9)


def test_normals_follow_the_ndf(dome):
    rep = dome_report(dome, 0.0)
    assert rep["ks_cos_theta"] <= 0.03
    if isinstance(dome.ndf, AshikhminShirley):
        assert rep["ks_phi"] <= 0.03
    # the triangles carry the facet normals they were built for
    n, _ = triangle_normals_areas(dome.vertices, dome.triangles)
    up = dome.triangle_facet < 1000
    np.testing.assert_allclose(n[up], dome.normals[dome.triangle_facet[up]], atol=1e-7)
    np.testing.assert_allclose(n[~up], [[0, 0, -1]] * int((~up).sum()), atol=1e-12)


def test_joint_distribution_fits_and_beats_iid(dome):
    """The 2D KS distance sees the joint (phi, theta) law, which the marginal stratification does not fix.
    Measured at 1000 facets, seed 0: 0.011 to 0.015 (CCVT) against 0.079 (i.i.d.)."""
    ccvt = dome_report(dome, 0.0)["ks_2d"]
    iid = build_dome(dome.ndf, 1000, 2.0, seed=0, sampling="iid")
    assert ccvt <= 0.03
    assert ccvt < 0.5 * dome_report(iid, 0.0)["ks_2d"]


def test_footprint_and_base(dome):
    on_base = np.unique(dome.triangles[dome.triangle_facet == 1000])
    assert np.all(dome.vertices[on_base, 2] == 0.0)
    assert dome.vertices[:, 2].min() == 0.0
    r = np.linalg.norm(dome.vertices[on_base, :2], axis=1)
    assert r.max() == pytest.approx(2.0, rel=1e-12)
    ex, ey = dome.footprint_extent_mm
    params = dome.ndf.params()
    if "m" in params:
        # the footprint is the base polygon: its area sits just under pi R^2
        assert 0.97 * np.pi * 4.0 < dome.base_area < np.pi * 4.0
        assert min(ex, ey) / max(ex, ey) > 0.98
    else:
        # elongated along the axis of the larger exponent, aspect near sqrt((nu+1)/(nv+1))
        assert (ex > ey) == (params["nu"] > params["nv"])
        expected = np.sqrt((params["nu"] + 1) / (params["nv"] + 1))
        assert ex / ey == pytest.approx(expected, rel=0.25)
        assert dome.base_area < np.pi * 4.0 * max(expected, 1 / expected)
    # closure: base area equals the facets' projected area
    assert dome.base_area == pytest.approx(float(dome.areas @ dome.normals[:, 2]), rel=1e-9)
    # symmetric under (x, y) -> (-x, -y): the dome is centred on its axis
    assert np.abs(dome.vertices[:, :2].mean(axis=0)).max() < 1e-9


def test_sharper_lobe_gives_flatter_dome():
    heights = [build_dome(BlinnPhong(m), 200, 2.0).height_mm for m in (1.0, 10.0, 100.0, 1000.0)]
    assert all(a > b for a, b in itertools.pairwise(heights))


@pytest.mark.parametrize("ndf", [AshikhminShirley(0.0, 0.0), AshikhminShirley(1500.0, 1.0), BlinnPhong(1e-3), BlinnPhong(1e4)],
                         ids=repr)
def test_extreme_lobes_balance(ndf):
    d = build_dome(ndf, 1000, 2.0)
    assert d.facets == 1000 and d.area_cv < 1e-6 and edge_manifold_defects(d.triangles) == 0


def test_odd_and_small_counts():
    for n in (8, 9, 101):
        d = build_dome(BlinnPhong(30.0), n, 1.5)
        assert d.facets == n and d.area_cv < 1e-6 and edge_manifold_defects(d.triangles) == 0
        assert np.abs(d.areas @ d.normals[:, :2]).max() < 1e-9


def test_baseline_error_falls_monotonically_and_converges():
    normals = facet_normals(BlinnPhong(100.0), 100, seed=0)
    res = balance_baseline(normals, tol=0.01, max_iter=500)
    hist = np.array(res.history)
    assert np.all(np.diff(hist) < 0.0)
    assert hist[0] > 1.0 and hist[-1] < 0.01  # from the all-equal start to 1 % RMS
    assert np.all(res.polytope.areas[:-1] > 0)


def test_paper_sign_as_printed_grows_the_error():
    """r_i <- r_i - alpha (a_i - M) moves large faces' planes inward: they grow."""
    normals = facet_normals(BlinnPhong(100.0), 100, seed=0)
    printed = balance_baseline(normals, alpha=0.01, max_iter=3, sign=-1.0, tol=0.0)
    assert np.all(np.diff(printed.history) > 0.0)


def test_baseline_and_newton_agree():
    normals = facet_normals(BlinnPhong(10.0), 100, seed=1)
    newton = build_dome(BlinnPhong(10.0), 100, 2.0, normals=normals)
    baseline = build_dome(BlinnPhong(10.0), 100, 2.0, normals=normals, balancer="baseline")
    assert baseline.area_cv < 0.011 and newton.area_cv < 1e-9
    # same unique solution (Minkowski): heights agree to about the baseline's tolerance
    assert baseline.height_mm == pytest.approx(newton.height_mm, rel=0.03)


def test_deterministic():
    a = build_dome(AshikhminShirley(20.0, 400.0), 300, 2.0, seed=3)
    b = build_dome(AshikhminShirley(20.0, 400.0), 300, 2.0, seed=3)
    np.testing.assert_array_equal(a.vertices, b.vertices)


@pytest.mark.parametrize(("kwargs", "name"), [({"facets": 7}, "facets"), ({"radius_mm": 0.0}, "radius_mm"),
                                              ({"balancer": "magic"}, "balancer"), ({"sampling": "sobol"}, "sampling")])
def test_bad_arguments(kwargs, name):
    args = {"facets": 100, "radius_mm": 2.0} | kwargs
    with pytest.raises(InvalidParameterError) as err:
        build_dome(BlinnPhong(10.0), args.pop("facets"), **args)
    assert err.value.name == name
