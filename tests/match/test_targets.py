"""Targets on the gamut grid: Lambert limit, reciprocity, energy, NDF normalisation, published microfacet values."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.errors import InvalidParameterError
from gamut.match.quadrature import quadrature_order, symmetry_domain, target_mask, target_table
from gamut.match.targets import (
    AshikhminShirleyTarget,
    BlinnPhongTarget,
    FunctionTarget,
    MicrofacetTarget,
    TabulatedTarget,
    microfacet_ndf,
    smith_lambda,
)
from gamut.simulate import HemisphereGrid, blinn_phong, incidence_directions
from gamut.simulate.fit import ashikhmin_shirley_brdf, blinn_phong_brdf, fit_table
from gamut.simulate.materials import blinn_phong_albedo
from gamut.simulate.reference import analytic_table
from gamut.simulate.table import BRDFTable

GRID = HemisphereGrid(64)
SMALL = HemisphereGrid(32)


def analytic_targets(kd=0.2):
    return [
        BlinnPhongTarget(kd, 0.5, 80.0),
        AshikhminShirleyTarget(kd, 0.6, 20.0, 400.0),
        MicrofacetTarget("ggx", kd, 0.7, 0.1, 0.3),
        MicrofacetTarget.isotropic("beckmann", kd, 0.7, 0.2),
    ]


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("target", [BlinnPhongTarget(0.3, 0.0, 50.0), AshikhminShirleyTarget(0.3, 0.0, 5.0, 50.0),
                                    MicrofacetTarget("ggx", 0.3, 0.0, 0.05, 0.2),
                                    MicrofacetTarget("beckmann", 0.3, 0.0, 0.3, 0.3)])
def test_lambert_limit_is_kd_over_pi_in_every_bin(target):
    table = target_table(target, incidence_directions([0, 40, 80]), SMALL)
    np.testing.assert_array_equal(table, np.full((3, SMALL.size), 0.3 / np.pi))


direction = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.02, 1)).map(unit)


@given(direction, direction)
@settings(max_examples=200, deadline=None)
def test_reciprocity(wi, wo):
    for t in analytic_targets():
        a, b = t.brdf(wi[None], wo[None])[0], t.brdf(wo[None], wi[None])[0]
        assert a == pytest.approx(b, rel=1e-12, abs=1e-300)


def energy_extremes():
    out = []
    for m in (1.0, 10.0, 1000.0, 1e5):
        out.append(BlinnPhongTarget(0.0, 1.0 / blinn_phong_albedo(m), m))
    out += [AshikhminShirleyTarget(0.0, 1.0, nu, nv) for nu, nv in ((1.0, 1.0), (10.0, 1e4), (1e3, 1e3))]
    for model in ("ggx", "beckmann"):
        out += [MicrofacetTarget(model, 0.0, 1.0, au, av) for au, av in ((0.002, 0.002), (0.01, 0.3), (1.0, 1.0))]
    out.append(MicrofacetTarget("ggx", 0.4, 0.6, 0.05, 0.05))
    return out


@pytest.mark.parametrize("target", energy_extremes(), ids=repr)
def test_albedo_at_most_one(target):
    """Directional albedo sum_k T_k Omega_perp_k <= 1 at the extremes of the valid parameters (0 to 80 deg)."""
    table = target_table(target, incidence_directions([0, 45, 80]), GRID)
    albedo = table @ GRID.projected_solid_angle
    assert np.all(albedo <= 1.0 + 2e-4), albedo
    assert np.all(albedo > 0.0)


def test_narrow_lobe_integrates_to_its_albedo():
    """A GGX lobe narrower than a bin (alpha = 0.01) at normal incidence: Smith's G = 1 near the peak, so albedo ~ 1."""
    table = target_table(MicrofacetTarget("beckmann", 0.0, 1.0, 0.01, 0.01), incidence_directions([0, 30]), GRID)
    assert table @ GRID.projected_solid_angle == pytest.approx([1.0, 1.0], abs=2e-4)


@pytest.mark.parametrize("theta", [0.0, 20.0, 45.0, 70.0])
def test_a_lobe_far_narrower_than_a_bin_is_found_off_the_pole(theta):
    """Blinn-Phong m = 1e5 (width 0.006 rad against 64 x 64 bins of 0.04 rad): most bins start at one sub-cell, the
    ones around the mirror direction at the lobe's order; the lobe's albedo comes back to 1e-3 whatever the incidence."""
    from gamut.match.quadrature import LOBE_AWARE_MIN_BINS
    from gamut.simulate import HemisphereGrid

    grid = HemisphereGrid(64)
    target = BlinnPhongTarget(0.0, 0.9, 1e5)
    wi = incidence_directions([theta, 10.0], [30.0, 0.0])  # two rows: a table the lobe-aware start is used for
    assert len(wi) * grid.size >= LOBE_AWARE_MIN_BINS
    albedo = float(target_table(target, wi, grid)[0] @ grid.projected_solid_angle)
    # the lobe's own directional albedo, by a fine quadrature around the mirror direction alone
    mirror = wi[0] * np.array([-1.0, -1.0, 1.0])
    u = np.cross(mirror, [0.0, 0.0, 1.0]) if theta else np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(mirror, u)
    t = np.linspace(-0.05, 0.05, 801)
    a, b = np.meshgrid(t, t)
    wo = mirror + a[..., None] * u + b[..., None] * v
    jac = 1.0 / np.linalg.norm(wo, axis=-1) ** 3  # d omega of a tangent-plane cell at unit distance
    wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    f = target.specular(np.broadcast_to(wi[0], wo.shape), wo)
    expected = float(np.sum(f * np.maximum(wo[..., 2], 0.0) * jac) * (t[1] - t[0]) ** 2)
    assert albedo == pytest.approx(expected, rel=1e-3)


@pytest.mark.parametrize("target", [AshikhminShirleyTarget(0.0, 0.9, 1e5, 100.0),
                                    MicrofacetTarget("ggx", 0.0, 0.9, 0.003, 0.15)], ids=repr)
def test_an_elongated_narrow_lobe_is_not_lost_along_its_length(target):
    """Narrow across (0.006 rad), long along (0.2 rad): the region started at the lobe's order runs out to the lobe's
    length, so the far bins along it are not sampled once and missed (the width alone lost 8 % of the row's power).
    Against every bin started at the lobe's order (sub = 8): each bin within 2e-5 of the incident power."""
    from gamut.simulate import HemisphereGrid

    grid = HemisphereGrid(64)
    wi = incidence_directions([20.0, 50.0], [0.0, 30.0])
    aware, fixed = target_table(target, wi, grid), target_table(target, wi, grid, sub=8)
    psa = grid.projected_solid_angle
    assert np.max(np.abs(aware - fixed) * psa) < 2e-5
    assert np.abs((aware - fixed) @ psa).max() < 2e-5


@pytest.mark.parametrize(("target", "most"), [(AshikhminShirleyTarget(0.0, 0.9, 20.0, 1e4), 30.0),
                                              (AshikhminShirleyTarget(0.0, 0.9, 1e4, 20.0), 30.0),
                                              (MicrofacetTarget("ggx", 0.0, 0.9, 0.004, 0.2), 100.0),
                                              (MicrofacetTarget("beckmann", 0.0, 0.9, 0.2, 0.004), 100.0)], ids=repr)
def test_an_elongated_lobe_starts_fine_in_a_band_not_the_hemisphere(target, most):
    """Narrow across (0.008 to 0.02 rad), long along (0.4 rad): the bins near the lobe are taken along u and v apart,
    on the half vector (a band along the lobe), not within six lengths of the mirror direction in every direction
    (the whole hemisphere: 62 to 66 evaluations a bin for these Ashikhmin-Shirley lobes, 229 to 254 for these
    microfacet ones; now 19 to 22 and 41 to 65); the table as good as every bin at the lobe's order (sub = 8)."""
    from gamut.simulate import HemisphereGrid

    grid = HemisphereGrid(64)
    wi = incidence_directions([20.0, 50.0], [0.0, 30.0])
    calls = []

    class Counted(type(target)):
        def specular(self, w_in, w_out):
            calls.append(int(np.prod(np.broadcast_shapes(np.shape(w_in), np.shape(w_out))[:-1])))
            return super().specular(w_in, w_out)

    aware = target_table(Counted(**{f.name: getattr(target, f.name) for f in dataclasses.fields(target)}), wi, grid)
    assert sum(calls) / (len(wi) * grid.size) < most
    fixed = target_table(target, wi, grid, sub=8)
    assert np.max(np.abs(aware - fixed) * grid.projected_solid_angle) < 2e-5


@pytest.mark.parametrize("target", [BlinnPhongTarget(0.0, 0.9, 40.0), AshikhminShirleyTarget(0.0, 0.9, 500.0, 60.0),
                                    MicrofacetTarget.isotropic("ggx", 0.0, 0.9, 0.1)], ids=repr)
def test_a_lobe_scaled_by_a_weight_integrates_to_the_scaled_table(target):
    """The refinement's tolerance follows the row's power, so ``ks`` scales the table exactly: what the sweep's tables
    (linear in alpha) need for an entry to match itself."""
    wi = incidence_directions([0.0, 30.0, 60.0], [0.0, 0.0, 40.0])
    full = target_table(target, wi, GRID)
    for weight in (0.5, 0.02):
        np.testing.assert_allclose(target_table(dataclasses.replace(target, ks=weight), wi, GRID), weight / target.ks * full,
                                   rtol=1e-12, atol=1e-300)


def test_a_wide_lobe_costs_a_few_evaluations_per_bin():
    """Blinn-Phong m = 30 on 64 x 64 bins at six incidences: one and two sub-cells a side (5 evaluations) in most bins,
    the horizon ring at two and four, refinement where the estimate asks; at most 8 a bin on average (the fixed
    start at two and four sub-cells was 20)."""
    from gamut.simulate import HemisphereGrid

    grid = HemisphereGrid(64)
    calls = []

    class Counted(BlinnPhongTarget):
        def specular(self, wi, wo):
            calls.append(int(np.prod(np.broadcast_shapes(np.shape(wi), np.shape(wo))[:-1])))
            return super().specular(wi, wo)

    wi = incidence_directions([0.0, 15.0, 30.0, 45.0, 60.0, 75.0], [10.0] * 6)  # off the plane: no mirror savings
    target_table(Counted(0.0, 0.5, 30.0), wi, grid)
    assert 5.0 <= sum(calls) / (len(wi) * grid.size) <= 8.0


def fixed_order_table(target, wi_dirs, grid, k):
    """Every bin's specular average at k and k / 2 sub-cells a side with one Richardson step, plus kd / pi: no adaptivity."""
    def average(wi, order):
        d = grid.subcell_directions(order)
        return np.sum(target.specular(wi, d) * d[..., 2], axis=-1) * (grid.solid_angle / order**2) / grid.projected_solid_angle

    return np.stack([target.kd / np.pi + (4.0 * average(wi, k) - average(wi, k // 2)) / 3.0 for wi in wi_dirs])


@pytest.mark.parametrize("target", [MicrofacetTarget.isotropic("beckmann", 0.1, 0.85, 0.05),
                                    MicrofacetTarget("ggx", 0.1, 0.8, 0.03, 0.2), BlinnPhongTarget(0.1, 0.5, 300.0),
                                    AshikhminShirleyTarget(0.1, 0.6, 50.0, 800.0)], ids=repr)
def test_adaptive_quadrature_meets_its_tolerance(target):
    """Against 64 x 64 sub-cells in every bin: each bin's power within 3e-6 of the incident power.

    POWER_TOLERANCE is 1e-6, but the refinement's error estimate is a heuristic: the worst bin here (the GGX lobe
    of alpha 0.03 x 0.2) is 2.2e-6 off, with the refinement tested on successive Richardson values or on plain ones.
    """
    grid, wi = HemisphereGrid(16), incidence_directions([0, 40, 70])
    table = target_table(target, wi, grid)
    reference = fixed_order_table(target, wi, grid, 64)
    assert np.max(np.abs(table - reference) * grid.projected_solid_angle) <= 3e-6


def hemisphere_quadrature(panels=60, nodes=16, n_phi=256):
    """Directions and weights [sr]: composite Gauss-Legendre in theta (dense near the pole), trapezoid in phi."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    edges = (np.pi / 2) * np.linspace(0.0, 1.0, panels + 1) ** 2
    lo, hi = edges[:-1, None], edges[1:, None]
    theta = (0.5 * (hi - lo) * x + 0.5 * (hi + lo)).ravel()
    wt = (0.5 * (hi - lo) * w).ravel()
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    weights = (wt[:, None] * np.sin(t) * (2 * np.pi / n_phi)).ravel()
    return dirs, weights


@pytest.mark.parametrize("model", ["ggx", "beckmann"])
@pytest.mark.parametrize(("au", "av"), [(0.01, 0.01), (0.3, 0.05), (0.5, 0.9), (1.0, 1.0)])
def test_microfacet_ndf_normalisation_and_projected_area(model, au, av):
    """int D cos theta_h = 1, and Heitz 2014's projected-area identity int G1(wo) max(0, wo.h) D dh = cos theta_o."""
    h, dw = hemisphere_quadrature()
    d = microfacet_ndf(h, model, au, av)
    assert np.sum(d * h[:, 2] * dw) == pytest.approx(1.0, abs=1e-6)
    t = MicrofacetTarget(model, 0.0, 1.0, au, av)
    for wo in incidence_directions([20.0, 60.0, 80.0], [30.0, 75.0, 140.0]):
        g1 = t.g1(wo[None])[0]
        assert g1 * np.sum(np.maximum(h @ wo, 0.0) * d * dw) == pytest.approx(wo[2], rel=1e-5)


@pytest.mark.parametrize("model", ["ggx", "beckmann"])
def test_normal_incidence_peak(model):
    """f(n, n) = kd / pi + ks D(n) / 4 with D(n) = 1 / (pi a_u a_v) and G(n) = 1 (Walter 2007 Eqs. 20, 25, 33)."""
    n = np.array([[0.0, 0.0, 1.0]])
    t = MicrofacetTarget(model, 0.1, 0.8, 0.2, 0.4)
    assert t.brdf(n, n)[0] == pytest.approx(0.1 / np.pi + 0.8 / (4.0 * np.pi * 0.2 * 0.4), rel=1e-12)


def test_ggx_g1_is_walters_closed_form():
    """Walter 2007 Eq. 34: G1 = 2 / (1 + sqrt(1 + alpha^2 tan^2 theta)) (isotropic)."""
    theta = np.radians(np.linspace(1, 89, 50))
    w = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    t = MicrofacetTarget.isotropic("ggx", 0.0, 1.0, 0.35)
    np.testing.assert_allclose(t.g1(w), 2.0 / (1.0 + np.sqrt(1.0 + 0.35**2 * np.tan(theta) ** 2)), rtol=1e-12)


def test_beckmann_g1_matches_walters_rational_approximation():
    """Walter 2007 Eq. 27: G1 ~ (3.535 a + 2.181 a^2) / (1 + 2.276 a + 2.577 a^2) for a < 1.6, a = 1 / (alpha tan theta)."""
    a = np.linspace(0.05, 1.59, 80)
    alpha = 0.5
    theta = np.arctan(1.0 / (a * alpha))
    w = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    exact = 1.0 / (1.0 + smith_lambda(w, "beckmann", alpha, alpha))
    approx = (3.535 * a + 2.181 * a**2) / (1.0 + 2.276 * a + 2.577 * a**2)
    np.testing.assert_allclose(exact, approx, atol=4e-3)


def test_anisotropic_lambda_uses_the_projected_roughness():
    """Along +x only alpha_u matters, along +y only alpha_v."""
    w = unit(np.array([[0.6, 0.0, 0.5], [0.0, 0.6, 0.5]]))
    lam = smith_lambda(w, "ggx", 0.2, 0.7)
    assert lam[0] == pytest.approx(smith_lambda(w[:1], "ggx", 0.2, 0.2)[0], rel=1e-12)
    assert lam[1] == pytest.approx(smith_lambda(w[1:], "ggx", 0.7, 0.7)[0], rel=1e-12)


def test_phong_targets_are_the_fit_models():
    rng = np.random.default_rng(3)
    wi, wo = unit(rng.normal(size=(500, 3)) * [1, 1, 0] + [0, 0, 1.2]), unit(rng.normal(size=(500, 3)) * [1, 1, 0] + [0, 0, 1.2])
    np.testing.assert_array_equal(BlinnPhongTarget(0.2, 0.5, 80.0).brdf(wi, wo), blinn_phong_brdf(wi, wo, 0.2, 0.5, 80.0))
    np.testing.assert_array_equal(AshikhminShirleyTarget(0.2, 0.6, 20.0, 400.0).brdf(wi, wo),
                                  ashikhmin_shirley_brdf(wi, wo, 0.2, 0.6, 20.0, 400.0))


def test_blinn_phong_table_agrees_with_the_simulator_reference_and_the_fit():
    """Same bin averages as gamut.simulate.reference.analytic_table; fit_table gets the parameters back."""
    wi = incidence_directions([0, 30, 60])
    table = target_table(BlinnPhongTarget(0.15, 0.6, 60.0), wi, SMALL)
    # the lobe only: the midpoint rule of analytic_table is not exact for the constant kd / pi (see the report)
    ref = analytic_table(blinn_phong(0.0, [(0.6, 60.0)]), wi, SMALL, sub=16)
    np.testing.assert_allclose(table - 0.15 / np.pi, ref, rtol=1e-3, atol=1e-5 * ref.max())
    res = fit_table(BRDFTable(table, np.zeros_like(table), wi, SMALL), "blinn-phong")
    assert res.params["kd"] == pytest.approx(0.15, rel=1e-3)
    assert res.params["ks"] == pytest.approx(0.6, rel=1e-3)
    assert res.params["m"] == pytest.approx(60.0, rel=1e-3)


def test_function_target_integrates_any_brdf():
    t = FunctionTarget(lambda wi, wo: np.full(wi.shape[:-1], 0.25 / np.pi))
    table = target_table(t, incidence_directions([0, 50]), SMALL)
    np.testing.assert_allclose(table, 0.25 / np.pi, rtol=1e-9)
    with pytest.raises(InvalidParameterError, match="function"):
        FunctionTarget(3.0)  # type: ignore[arg-type]


def grid_samples(target, wi_dirs, per_bin=4, seed=0):
    """Samples f(wi, wo) at the grid's incidences, wo spread over every bin (random sub-cell points)."""
    rng = np.random.default_rng(seed)
    wo = SMALL.subcell_directions(4).reshape(-1, 3)
    wis, wos = [], []
    for w in wi_dirs:
        pick = rng.choice(len(wo), size=SMALL.size * per_bin, replace=False)
        wis.append(np.broadcast_to(w, (len(pick), 3)))
        wos.append(wo[pick])
    wi, wo = np.concatenate(wis), np.concatenate(wos)
    return wi, wo, target.brdf(wi, wo)


def test_tabulated_target_reproduces_a_smooth_brdf():
    truth = BlinnPhongTarget(0.3, 0.4, 8.0)
    wi_dirs = incidence_directions([0, 40])
    wi, wo, v = grid_samples(truth, wi_dirs, per_bin=16)  # every point of a 4 x 4 sub-cell lattice
    t = TabulatedTarget(wi, wo, v, reciprocal=False)
    table, mask = target_table(t, wi_dirs, SMALL), target_mask(t, wi_dirs, SMALL)
    assert mask.all()
    np.testing.assert_allclose(table, target_table(truth, wi_dirs, SMALL), rtol=0.01)


def test_tabulated_lambert_is_exact_and_empty_bins_are_filled_and_masked():
    rng = np.random.default_rng(1)
    wi = np.tile([0.0, 0.0, 1.0], (200, 1))
    wo = unit(rng.normal(size=(200, 3)) * [1, 1, 0] + [0, 0, 1.5])
    t = TabulatedTarget(wi, wo, np.full(200, 0.4 / np.pi), reciprocal=False)
    table, mask = target_table(t, wi[:1], SMALL), target_mask(t, wi[:1], SMALL)
    np.testing.assert_allclose(table, 0.4 / np.pi, rtol=1e-12)  # filled bins hold their nearest sample's value
    assert 0 < mask.sum() <= 200
    assert set(np.flatnonzero(mask[0])) == set(SMALL.bin_index(wo).tolist())


def test_tabulated_reciprocity_and_isotropy_fill_incidences():
    truth = BlinnPhongTarget(0.2, 0.5, 20.0)
    grid_wi = incidence_directions([30.0])
    # measured with the light elsewhere and the camera at the grid incidence: reciprocity makes it an incidence
    wo, wi, v = grid_samples(truth, grid_wi, per_bin=4)
    far = wi @ grid_wi[0] < np.cos(np.radians(5.0))
    wo, wi, v = wo[far], wi[far], v[far]
    with pytest.raises(InvalidParameterError, match="wi_tolerance_deg"):
        target_table(TabulatedTarget(wi, wo, v, reciprocal=False), grid_wi, SMALL)
    t = TabulatedTarget(wi, wo, v)
    assert target_mask(t, grid_wi, SMALL).mean() > 0.9
    # measured at azimuth 90 deg: an isotropic BRDF rotated onto the grid's azimuth 0
    wi_rot, wo_rot, v_rot = grid_samples(truth, incidence_directions([30.0], [90.0]), per_bin=16)
    with pytest.raises(InvalidParameterError, match="isotropic"):
        target_table(TabulatedTarget(wi_rot, wo_rot, v_rot, reciprocal=False), grid_wi, SMALL)
    iso = TabulatedTarget(wi_rot, wo_rot, v_rot, reciprocal=False, isotropic=True)
    mask = target_mask(iso, grid_wi, SMALL)
    np.testing.assert_allclose(target_table(iso, grid_wi, SMALL)[mask], target_table(truth, grid_wi, SMALL)[mask], rtol=0.01)


@pytest.mark.parametrize(("make", "field"), [
    (lambda: BlinnPhongTarget(-0.1, 0.5, 10.0), "kd"),
    (lambda: BlinnPhongTarget(0.1, 1.5, 10.0), "ks"),
    (lambda: BlinnPhongTarget(0.1, 0.5, 0.5), "m"),
    (lambda: BlinnPhongTarget(0.5, 0.5, 10.0), "ks"),  # kd + ks a(m) = 1.04 > 1
    (lambda: AshikhminShirleyTarget(0.1, 0.5, 0.0, 10.0), "nu"),
    (lambda: AshikhminShirleyTarget(0.1, 0.5, 10.0, math.inf), "nv"),
    (lambda: MicrofacetTarget("phong", 0.1, 0.5, 0.1, 0.1), "model"),  # type: ignore[arg-type]
    (lambda: MicrofacetTarget("ggx", 0.1, 0.5, 0.0, 0.1), "alpha_u"),
    (lambda: MicrofacetTarget("ggx", 0.1, 0.5, 0.1, 2.0), "alpha_v"),
    (lambda: MicrofacetTarget("ggx", 0.6, 0.5, 0.1, 0.1), "ks"),
    (lambda: TabulatedTarget(np.ones((3, 3)), np.ones((3, 3)), -np.ones(3)), "value"),
    (lambda: TabulatedTarget(np.ones((3, 3)), -np.ones((3, 3)), np.ones(3)), "wo"),
    (lambda: TabulatedTarget(np.ones((3, 3)), np.ones((3, 3)), np.ones(3), wi_tolerance_deg=0.0), "wi_tolerance_deg"),
])
def test_invalid_parameters_name_the_field(make, field):
    with pytest.raises(InvalidParameterError) as err:
        make()
    assert err.value.name == field


def test_bad_incidences():
    with pytest.raises(InvalidParameterError, match="wi_dir"):
        target_table(BlinnPhongTarget(0.1, 0.1, 10.0), np.array([[0.0, 0.0, -1.0]]), SMALL)


@given(st.floats(0.01, 1.5), st.floats(0, 2 * math.pi), st.floats(0.01, 1.5), st.floats(0, 2 * math.pi))
@settings(max_examples=100, deadline=None)
def test_analytic_targets_are_even_in_x_and_y(ti, pi_, to, po):
    """What target_table's mirror shortcut relies on: f(M wi, M wo) = f(wi, wo) for M = diag(+-1, +-1, 1)."""
    wi = np.array([math.sin(ti) * math.cos(pi_), math.sin(ti) * math.sin(pi_), math.cos(ti)])
    wo = np.array([math.sin(to) * math.cos(po), math.sin(to) * math.sin(po), math.cos(to)])
    for t in analytic_targets():
        assert type(t).mirror_symmetric
        f = t.brdf(wi[None], wo[None])[0]
        for m in (np.array([-1.0, 1.0, 1.0]), np.array([1.0, -1.0, 1.0]), np.array([-1.0, -1.0, 1.0])):
            assert t.brdf((m * wi)[None], (m * wo)[None])[0] == pytest.approx(f, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("n", [5, 16])
def test_mirror_domain_maps_every_bin_to_its_mirror_image(n):
    """symmetry_domain of the mirrors in x (element 4), y (5) and both (with the rotation by 180 degrees, 2)."""
    grid = HemisphereGrid(n)
    half = (n + 1) // 2
    for mirror_x, mirror_y, size, elements in ((True, False, n * half, (0, 4)), (False, True, n * half, (0, 5)),
                                               (True, True, half * half, (0, 2, 4, 5))):
        fundamental, expand = symmetry_domain(n, elements)
        assert len(fundamental) == size and len(expand) == n * n
        image = grid.centres[fundamental[expand]]  # each bin's representative
        sign = np.array([-1.0 if mirror_x else 1.0, -1.0 if mirror_y else 1.0, 1.0])
        same = np.all(np.isclose(image, grid.centres, atol=1e-12), axis=1)
        mirrored = np.all(np.isclose(image * np.where(np.isclose(image, grid.centres, atol=1e-12), 1.0, sign),
                                     grid.centres, atol=1e-12), axis=1)
        assert np.all(same | mirrored)
        assert np.all(np.abs(image[:, :2]) == pytest.approx(np.abs(grid.centres[:, :2]), abs=1e-12))


def test_mirrored_tables_equal_the_whole_grid_integration():
    """Incidences in the xz-plane (mirror in y) and at the pole (x and y): the same table as integrating every bin."""

    def unmirrored(t):
        cls = type(type(t).__name__ + "Plain", (type(t),), {"mirror_symmetric": False, "rotation_invariant": False})
        return cls(**{f.name: getattr(t, f.name) for f in dataclasses.fields(t)})

    wi = incidence_directions([0, 35, 70])
    for t in analytic_targets():
        plain = unmirrored(t)
        assert not type(plain).mirror_symmetric
        np.testing.assert_allclose(target_table(t, wi, SMALL), target_table(plain, wi, SMALL), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("target", [BlinnPhongTarget(0.05, 0.5, 200.0), MicrofacetTarget.isotropic("ggx", 0.0, 0.6, 0.08),
                                    AshikhminShirleyTarget(0.0, 0.5, 300.0, 300.0),
                                    AshikhminShirleyTarget(0.0, 0.5, 300.0, 40.0),
                                    MicrofacetTarget("beckmann", 0.1, 0.5, 0.05, 0.2)], ids=repr)
def test_rotated_and_diagonal_incidences_equal_the_whole_grid_integration(target):
    """Azimuths 0, 45, 90, 135, 180 and 270 degrees (the default preset's and their images) and the pole: an isotropic
    target's rows come from the phi = 0 and 45 degree ones (rotations, the diagonal mirror), an anisotropic one's only
    from the mirrors in x and y; every row is the one integrated over every bin."""
    from gamut.match.quadrature import symmetry_group

    theta = [0.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 60.0, 60.0]
    phi = [0.0, 0.0, 45.0, 90.0, 135.0, 180.0, 270.0, 45.0, 90.0]
    wi = incidence_directions(theta, phi)
    cls = type(type(target).__name__ + "Plain", (type(target),), {"mirror_symmetric": False, "rotation_invariant": False})
    plain = cls(**{f.name: getattr(target, f.name) for f in dataclasses.fields(target)})
    assert len(symmetry_group(target)) == (8 if target.rotation_invariant else 4) and symmetry_group(plain) == (0,)
    np.testing.assert_allclose(target_table(target, wi, SMALL), target_table(plain, wi, SMALL), rtol=1e-9, atol=1e-14)


def test_an_isotropic_target_integrates_about_half_the_rows_of_the_default_incidences(monkeypatch):
    """The default preset's 16 incidences (phi 0, 45, 90), the starting orders alone (refinement off): 1/8 + 5/2 + 5/2
    rows' worth of bins for Blinn-Phong (pole, phi = 0 and 45 halved, phi = 90 copied), 1/4 + 5/2 + 5 + 5/2 for an
    Ashikhmin-Shirley lobe with nu != nv (mirrors only)."""
    import gamut.match.quadrature as quadrature
    from gamut.simulate import HemisphereGrid

    monkeypatch.setattr(quadrature, "POWER_TOLERANCE", 1e3)  # no bin refined: the integrations the symmetry leaves

    grid = HemisphereGrid(32)
    wi = incidence_directions([0.0] + [t for t in (15.0, 30.0, 45.0, 60.0, 75.0) for _ in range(3)],
                              [0.0] + [0.0, 45.0, 90.0] * 5)

    def evaluations(target):
        calls = []

        class Counted(type(target)):
            def specular(self, w_in, w_out):
                calls.append(int(np.prod(np.broadcast_shapes(np.shape(w_in), np.shape(w_out))[:-1])))
                return super().specular(w_in, w_out)

        target_table(Counted(**{f.name: getattr(target, f.name) for f in dataclasses.fields(target)}), wi, grid, sub=2)
        return sum(calls)

    iso, aniso = evaluations(BlinnPhongTarget(0.0, 0.5, 30.0)), evaluations(AshikhminShirleyTarget(0.0, 0.5, 30.0, 20.0))
    per_row = grid.size * (2 * 2 + 4 * 4)  # the two starting orders at sub = 2
    def share(*elements):  # the fraction of the bins integrated for an incidence these elements fix
        return len(symmetry_domain(grid.n, elements)[0]) / grid.size

    # a mirror halves an even grid; the diagonal mirror also keeps the diagonal's bins, so a little over half
    assert share(0, 5) == share(0, 4) == 0.5 and 0.5 < share(0, 6) < 0.52 and 0.125 < share(*range(8)) < 0.14
    assert iso / per_row == pytest.approx(share(*range(8)) + 5 * share(0, 5) + 5 * share(0, 6))
    assert aniso / per_row == pytest.approx(share(0, 2, 4, 5) + 5 * share(0, 5) + 5 + 5 * share(0, 4))


def test_a_huge_valued_function_is_integrated_without_refining_every_bin():
    """Values of 1e30: the refinement tolerance follows the row's power, so the first two orders settle every bin."""
    from gamut.simulate import HemisphereGrid, incidence_directions

    grid, wi = HemisphereGrid(64), incidence_directions([0.0, 30.0, 60.0])
    evaluated = []

    def huge(w_in, w_out):
        shape = np.broadcast_shapes(np.shape(w_in), np.shape(w_out))[:-1]
        evaluated.append(int(np.prod(shape)))
        return np.full(shape, 1e30)

    table = target_table(FunctionTarget(huge), wi, grid)
    np.testing.assert_allclose(table, 1e30, rtol=1e-12)
    orders = [quadrature_order(FunctionTarget(huge), grid, float(c)) for c in wi[:, 2]]
    assert sum(evaluated) == sum(grid.size * 5 * k * k for k in orders)  # the two starting orders, nothing refined


def test_a_function_that_never_settles_stops_at_the_refinement_budget():
    """A checkerboard finer than any sub-cell is discontinuous in every bin: refinement stops at REFINE_BUDGET."""
    from gamut.match.quadrature import REFINE_BUDGET
    from gamut.simulate import HemisphereGrid, incidence_directions

    grid, wi = HemisphereGrid(32), incidence_directions([0.0, 45.0])
    evaluated = []

    def checker(w_in, w_out):
        w_in, w_out = np.broadcast_arrays(np.asarray(w_in, float), np.asarray(w_out, float))
        evaluated.append(w_out[..., 0].size)
        return 0.1 + 0.05 * np.sign(np.sin(4000.0 * w_out[..., 0]) * np.sin(4000.0 * w_out[..., 1]))

    target = FunctionTarget(checker, lobe_width=0.5)
    table = target_table(target, wi, grid)
    assert np.all(np.isfinite(table)) and np.all(table >= 0.0)
    start = sum(grid.size * 5 * quadrature_order(target, grid, float(c)) ** 2 for c in wi[:, 2])
    assert start < sum(evaluated) <= start + REFINE_BUDGET * len(wi) * grid.size
