"""Clear domes traced through: energy conservation, Fresnel-only reflection over a black base, reciprocity, and the
flat slab against the coated-diffuse closed form (real Mitsuba ray tracing)."""

import numpy as np
import pytest

from gamut.dome import build_dome
from gamut.errors import InvalidParameterError
from gamut.ndf import make_ndf
from gamut.simulate import HemisphereGrid, incidence_directions, lambert, simulate_brdf
from gamut.simulate.geometry import BASE_GAP, dome_lattice_tile, footprint_cap, slab_tile
from gamut.simulate.materials import Material, clear_dielectric, coat_equivalent, fresnel_dielectric
from gamut.simulate.polyjet import model_difference
from gamut.simulate.reference import analytic_table
from gamut.simulate.table import BRDFTable

CLEAR = clear_dielectric(1.5)
GRID = HemisphereGrid(16)


@pytest.fixture(scope="module")
def dome():
    return build_dome(make_ndf("blinn-phong", m=10.0), 300, 2.0, seed=0)


def test_clear_domes_are_closed_by_their_footprint(dome):
    tile = dome_lattice_tile(dome, 0.9069, CLEAR, lambert(0.5))
    assert len(tile.materials) == 3 and tile.materials[2] == tile.materials[0]
    n = tile.face_normals()
    caps = tile.face_material == 2
    assert np.all(np.isclose(n[caps, 2], 1.0))  # the base under each dome faces up, into the dome
    assert np.allclose(tile.vertices[tile.faces[caps]][..., 2], 0.0)
    base = tile.face_material == 0
    assert np.allclose(tile.vertices[tile.faces[base]][..., 2], -BASE_GAP)
    # each dome's surface plus its cap is watertight: every edge shared by exactly two triangles
    keep = dome.triangle_facet < len(dome.normals)
    cv, ct = footprint_cap(dome.vertices, dome.triangles[keep])
    v = np.concatenate([dome.vertices, cv])
    t = np.concatenate([dome.triangles[keep], ct + len(dome.vertices)])
    key = np.round(v, 9)
    _, ids = np.unique(key, axis=0, return_inverse=True)
    t = ids.ravel()[t]
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)
    # the footprint's area
    cap = cv[ct]
    area = 0.5 * np.abs(np.cross(cap[:, 1] - cap[:, 0], cap[:, 2] - cap[:, 0])[:, 2]).sum()
    assert area == pytest.approx(dome.footprint_area_mm2, rel=1e-9)
    # opaque domes keep the old geometry: base at z = 0, two materials
    opaque = dome_lattice_tile(dome, 0.9069, lambert(0.1), lambert(0.5))
    assert len(opaque.materials) == 2 and np.allclose(opaque.vertices[opaque.faces[opaque.face_material == 0]][..., 2], 0.0)


@pytest.mark.parametrize("alpha", [0.3, 0.9069])
def test_white_base_under_clear_domes_returns_all_the_light(dome, alpha):
    """Clear (non-absorbing) domes over a white Lambertian base: every path leaves (or is stopped by max_bounces)."""
    wi = incidence_directions([0.0, 45.0, 75.0])
    t = simulate_brdf(dome_lattice_tile(dome, alpha, CLEAR, lambert(1.0)), wi, paths=100_000, grid=GRID)
    total = t.albedo() + np.asarray(t.attrs["truncated"])
    assert np.all(np.abs(total - 1.0) < 4 * t.albedo_stderr() + 1e-4)
    assert np.all(np.asarray(t.attrs["truncated"]) < 1e-3)
    assert np.all(t.brdf >= 0.0)


def test_stair_stepped_clear_domes_are_one_closed_body_and_return_all_the_light(dome):
    """Printed layers: the layers are united into one solid (no terrace hidden inside the dome), closed by its footprint."""
    from gamut.simulate.geometry import terraced_solid

    v, t = terraced_solid(dome, 0.016)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # watertight
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    volume = np.sum(np.einsum("ij,ij->i", v[t[:, 0]], n)) / 6.0
    assert 0.0 < volume < dome.footprint_area_mm2 * dome.height_mm  # outward, and less than its bounding prism
    wi = incidence_directions([0.0, 60.0])
    tile = dome_lattice_tile(dome, 0.9069, CLEAR, lambert(1.0), layer_mm=0.016)
    caps = tile.face_material == 2
    assert np.all(np.isclose(tile.face_normals()[caps, 2], 1.0)) and np.allclose(tile.vertices[tile.faces[caps]][..., 2], 0.0)
    r = simulate_brdf(tile, wi, paths=100_000, grid=GRID)
    total = r.albedo() + np.asarray(r.attrs["truncated"])
    assert np.all(np.abs(total - 1.0) < 4 * r.albedo_stderr() + 1e-4)


def _first_fresnel_reflection(dome, alpha, w):
    """alpha sum_j A_j (n_j.wi)+ F(n_j.wi) / (A_fp cos theta_i) over the facets whose mirror direction is upward."""
    keep = dome.areas > 0
    n, a = dome.normals[keep], dome.areas[keep]
    c = n @ w
    r = 2.0 * c[:, None] * n - w
    lit = (c > 0) & (r[:, 2] > 0)
    return alpha * np.sum(a[lit] * c[lit] * fresnel_dielectric(c[lit], 1.5)) / (dome.footprint_area_mm2 * w[2])


def test_black_base_only_fresnel_reflections_leave(dome):
    """Over an absorbing base a clear dome returns only what its facets reflect.

    Isolated domes (alpha = 0.05) at normal incidence: the refracted light converges onto the base (the dome is a
    converging lens) and the upward Fresnel reflections escape, so the albedo is exactly the first reflection
    ``alpha sum_j A_j n_j,z F(n_j,z) / A_fp``; at 45 degrees that sum is a lower bound (light can also pass
    through a dome's rim without touching the base) and the light transmitted at the facets an upper one.
    """
    black = Material("black", note="absorbs everything")
    wi = incidence_directions([0.0, 45.0])
    t = simulate_brdf(dome_lattice_tile(dome, 0.05, CLEAR, black), wi, paths=400_000, grid=GRID)
    r0 = _first_fresnel_reflection(dome, 0.05, wi[0])
    assert t.albedo()[0] == pytest.approx(r0, abs=4 * t.albedo_stderr()[0] + 0.01 * r0)
    r45 = _first_fresnel_reflection(dome, 0.05, wi[1])
    assert t.albedo()[1] > r45 - 4 * t.albedo_stderr()[1]
    # nothing but the domes reflects: at most alpha times the lit facets' share of the beam
    keep = dome.areas > 0
    lit = np.clip(dome.normals[keep] @ wi[1], 0, None) * dome.areas[keep] / (dome.footprint_area_mm2 * wi[1, 2])
    assert t.albedo()[1] < 0.05 * lit.sum()
    # a flat slab: only the top face's Fresnel reflection, F(cos theta_i), comes back, all in the mirror bin
    s = simulate_brdf(slab_tile(CLEAR, black), wi, paths=100_000, grid=GRID)
    assert np.all(np.abs(s.albedo() - fresnel_dielectric(wi[:, 2], 1.5)) < 4 * s.albedo_stderr())
    assert np.all(np.count_nonzero(s.brdf, axis=1) == 1)


@pytest.mark.parametrize("albedo", [0.0, 0.6, 1.0])
def test_flat_slab_matches_the_coated_diffuse_closed_form(albedo):
    """A clear slab over a Lambertian base, traced, is the coat model (Fresnel in and out, internal reflections)."""
    wi = incidence_directions([0.0, 45.0, 75.0], [0.0, 30.0, -60.0])
    base = lambert(albedo)
    t = simulate_brdf(slab_tile(CLEAR, base), wi, paths=400_000, grid=GRID)
    coat = coat_equivalent(CLEAR, base)
    ref = analytic_table(coat, wi, GRID, sub=6)
    for i, w in enumerate(wi):
        assert t.albedo()[i] == pytest.approx(coat.albedo(w[2], samples=1_000_000), abs=4 * t.albedo_stderr()[i] + 1e-3)
    if albedo > 0:
        d = model_difference(t, BRDFTable(ref, np.zeros_like(ref), wi, GRID))
        assert np.all(d.corrected < 3 * d.stderr + d.bias_bound + 5e-3)
        z = (t.brdf - ref)[t.brdf_stderr > 0] / t.brdf_stderr[t.brdf_stderr > 0]
        assert 0.7 < np.mean(z**2) < 1.3


def test_clear_dome_table_is_reciprocal(dome):
    """Helmholtz reciprocity of the traced lattice: f(a -> b) = f(b -> a) for two incidences, within the noise."""
    wi = incidence_directions([30.0, 60.0], [0.0, 180.0])
    t = simulate_brdf(dome_lattice_tile(dome, 0.9069, CLEAR, lambert(0.8)), wi, paths=400_000, grid=GRID)
    ab = t.brdf[0, int(GRID.bin_index(wi[1]))]
    ba = t.brdf[1, int(GRID.bin_index(wi[0]))]
    se = np.hypot(t.brdf_stderr[0, int(GRID.bin_index(wi[1]))], t.brdf_stderr[1, int(GRID.bin_index(wi[0]))])
    assert abs(ab - ba) < 4 * se + 0.03 * ab  # 3 %: the two bins average over different 10-degree cells


def test_clear_material_validation():
    with pytest.raises(InvalidParameterError) as err:
        Material("x", clear=True)
    assert err.value.name == "clear"
    with pytest.raises(InvalidParameterError) as err:
        Material("x", eta=1.5, rho=0.5, clear=True)
    assert err.value.name == "clear"
    with pytest.raises(InvalidParameterError):
        slab_tile(lambert(0.5), lambert(0.5))
    with pytest.raises(InvalidParameterError):
        coat_equivalent(lambert(0.5), lambert(0.5))
    assert Material.from_dict(CLEAR.to_dict()) == CLEAR
    assert "clear" not in lambert(0.5).to_dict()  # old materials' dictionaries are unchanged
