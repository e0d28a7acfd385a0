"""Materials: Fresnel, energy conservation, reciprocity, validation (numpy side)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.errors import InvalidParameterError
from gamut.simulate.materials import (
    Material,
    blinn_phong,
    dielectric,
    fresnel_dielectric,
    fresnel_diffuse_external,
    lambert,
)


def test_fresnel_normal_and_grazing():
    for eta in (1.33, 1.5, 2.0):
        assert fresnel_dielectric(np.array(1.0), eta) == pytest.approx(((eta - 1) / (eta + 1)) ** 2, rel=1e-12)
        assert fresnel_dielectric(np.array(0.0), eta) == pytest.approx(1.0)
    # Brewster's angle: p-polarised reflectance vanishes, so F = Rs / 2
    eta = 1.5
    tb = np.arctan(eta)
    ct = np.cos(np.arcsin(np.sin(tb) / eta))
    rs = ((np.cos(tb) - eta * ct) / (np.cos(tb) + eta * ct)) ** 2
    assert fresnel_dielectric(np.array(np.cos(tb)), eta) == pytest.approx(rs / 2, rel=1e-12)


def test_diffuse_fresnel_published_value():
    """Hemispherical average of the external Fresnel reflectance of n = 1.5: 0.0918 (e.g. Walter et al.; d'Eon)."""
    assert fresnel_diffuse_external(1.5) == pytest.approx(0.0918, abs=5e-4)


MATERIALS = [
    lambert(0.8),
    blinn_phong(0.2, [(0.5, 100.0), (0.2, 10.0)]),
    blinn_phong(0.0, [(0.99, 2000.0)]),
    dielectric(1.5, 0.9),
    dielectric(1.5, 0.0),
    blinn_phong(0.2, [(0.5, 100.0), (0.2, 10.0)], name="schlick", lobe_fresnel="schlick"),
    blinn_phong(0.0, [(1.0, 4.0)], name="schlick-white", lobe_fresnel="schlick"),
]


@pytest.mark.parametrize("mat", MATERIALS, ids=lambda m: m.name)
@pytest.mark.parametrize("theta_deg", [0.0, 45.0, 75.0])
def test_albedo_at_most_one(mat, theta_deg):
    assert mat.albedo(np.cos(np.radians(theta_deg)), samples=1_000_000) <= 1.0 + 2e-3


@pytest.mark.parametrize("m", [1.0, 4.0, 10.0, 100.0])
def test_blinn_phong_albedo_formula_and_its_maximum(m):
    """a(m) at normal incidence matches quadrature, and no incidence reflects more."""
    from gamut.simulate.materials import blinn_phong_albedo

    lobe = Material("lobe", lobes=((1.0 / blinn_phong_albedo(m), m),))
    assert lobe.albedo(1.0, samples=1_000_000) == pytest.approx(1.0, abs=1e-3)
    for theta in (20.0, 50.0, 80.0):
        assert lobe.albedo(np.cos(np.radians(theta)), samples=250_000) < 1.0


def test_a_lobe_that_would_create_energy_is_refused():
    with pytest.raises(InvalidParameterError, match="energy"):
        blinn_phong(0.0, [(1.0, 10.0)])  # reflects 7.5 % more than it receives at normal incidence


def test_coated_albedo_is_exact():
    """Diffuse albedo of the coat: (1 - F_i) rho (1 - F_int) / (1 - rho F_int)."""
    m = dielectric(1.5, 0.7)
    for ci in (1.0, 0.5):
        fi = float(fresnel_dielectric(np.array(ci), 1.5))
        expected = fi + (1 - fi) * 0.7 * (1 - m.f_int) / (1 - 0.7 * m.f_int)
        assert m.albedo(ci, samples=1_000_000) == pytest.approx(expected, rel=2e-4)


unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.01, 1)).map(lambda v: np.array(v) / np.linalg.norm(v))


@given(unit, unit)
@settings(max_examples=200, deadline=None)
def test_reciprocity(wi, wo):
    for mat in MATERIALS:
        assert mat.eval(wi, wo) == pytest.approx(mat.eval(wo, wi), rel=1e-12, abs=1e-300)


def test_round_trip_dict():
    for mat in MATERIALS:
        assert Material.from_dict(mat.to_dict()) == mat


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kd": 1.2}, "kd"),
        ({"kd": 0.6, "lobes": ((0.6, 10.0),)}, "ks"),
        ({"lobes": ((0.1, -1.0),)}, "m"),
        ({"rho": 0.5}, "rho"),
        ({"eta": 1.5, "kd": 0.2}, "eta"),
        ({"lobes": ((0.1, 1.0),) * 3}, "lobes"),
    ],
)
def test_invalid_materials(kwargs, name):
    with pytest.raises(InvalidParameterError) as err:
        Material("x", **kwargs)
    assert err.value.name == name


# -- the Fresnel option of the glossy lobes ---------------------------------------------------------------------------

def test_schlick_lobe_brightens_towards_grazing_and_stays_below_one():
    """Plastics brighten towards grazing incidence; the plain Blinn-Phong lobe darkens (about cos^2 theta_i)."""
    thetas = np.radians([0.0, 30.0, 60.0, 75.0, 85.0])
    schlick = blinn_phong(0.01, [(0.04, 1000.0)], lobe_fresnel="schlick")
    plain = blinn_phong(0.01, [(0.04, 1000.0)])
    a_s = np.array([schlick.albedo(np.cos(t), samples=1_000_000) for t in thetas])
    a_p = np.array([plain.albedo(np.cos(t), samples=1_000_000) for t in thetas])
    # flat to 30 degrees (Schlick's factor is 1.001 there, the max(cos) term costs 1 %), then rising; never above 1
    assert a_s[1] == pytest.approx(a_s[0], rel=0.02)
    assert np.all(np.diff(a_s[1:]) > 0) and np.all(a_s <= 1.0)
    assert a_s[0] == pytest.approx(0.05, abs=1e-3)  # ks at normal incidence (+ kd)
    assert a_s[3] > 3 * a_s[0]  # Schlick's factor at 75 degrees: 1 + b (1 - cos)^5 = 4.4
    assert np.all(np.diff(a_p) < 0)
    assert a_p[2] - 0.01 == pytest.approx(0.04 * 0.25, rel=0.05)  # cos^2(60 deg) of the lobe


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(1.0, 300.0), st.floats(1.0, 300.0),
       st.floats(0.0, 89.0))
@settings(max_examples=20, deadline=None)
def test_schlick_lobes_never_reflect_more_than_they_receive(kd, k1, k2, m1, m2, theta):
    total = kd + k1 + k2
    if total > 1.0:
        kd, k1, k2 = kd / total, k1 / total, k2 / total
    mat = blinn_phong(kd, [(k1, m1), (k2, m2)], lobe_fresnel="schlick")
    assert mat.albedo(np.cos(np.radians(theta)), samples=160_000) <= 1.0 + 2e-3


def test_schlick_energy_rule_and_names():
    blinn_phong(0.0, [(1.0, 10.0)], lobe_fresnel="schlick")  # allowed: its albedo is at most ks
    with pytest.raises(InvalidParameterError, match="energy"):
        blinn_phong(0.5, [(0.6, 10.0)], lobe_fresnel="schlick")
    with pytest.raises(InvalidParameterError) as err:
        blinn_phong(0.5, [(0.1, 10.0)], lobe_fresnel="fresnel")
    assert err.value.name == "lobe_fresnel"
    mat = blinn_phong(0.1, [(0.1, 10.0)], lobe_fresnel="schlick")
    assert Material.from_dict(mat.to_dict()) == mat and mat.to_dict()["lobe_fresnel"] == "schlick"
    assert "lobe_fresnel" not in blinn_phong(0.1, [(0.1, 10.0)]).to_dict()  # old materials' dictionaries unchanged


def test_plain_lobes_are_the_design_formula_bitwise():
    """Without the option the lobe is DESIGN section 6's formula, bit for bit (tables stored before stay valid)."""
    rng = np.random.default_rng(3)
    ci, co, ch = rng.random((3, 1000))
    mat = blinn_phong(0.2, [(0.5, 100.0), (0.2, 10.0)])
    f = np.full(1000, 0.2 / np.pi)
    f = f + 0.5 * (100.0 + 8.0) / (8.0 * np.pi) * ch**100.0
    f = f + 0.2 * (10.0 + 8.0) / (8.0 * np.pi) * ch**10.0
    assert np.array_equal(mat.eval_cos(ci, co, ch), f)
    assert np.array_equal(mat.parameter_vector()[:9], [0.0, 0.2, 0.5, 100.0, 0.2, 10.0, 1.0, 0.0, 0.0])


def test_kernel_samples_the_schlick_lobes_as_numpy_evaluates_them():
    """The Dr.Jit sampler and weights reproduce Material.eval for the schlick lobes (chi-square over the bins)."""
    from gamut.simulate import HemisphereGrid, flat_tile, incidence_directions, simulate_brdf
    from gamut.simulate.reference import analytic_table

    mat = blinn_phong(0.1, [(0.3, 60.0), (0.2, 8.0)], lobe_fresnel="schlick")
    grid = HemisphereGrid(32)
    wi = incidence_directions([5.0, 50.0, 80.0], [10.0, 40.0, -120.0])
    table = simulate_brdf(flat_tile(mat), wi, paths=1_000_000, grid=grid)
    ref = analytic_table(mat, wi, grid, sub=6)
    ok = table.brdf_stderr > 0
    z = (table.brdf - ref)[ok] / table.brdf_stderr[ok]
    assert 0.7 < np.mean(z**2) < 1.3
    for i, w in enumerate(wi):
        assert table.albedo()[i] == pytest.approx(mat.albedo(w[2], samples=1_000_000), abs=4 * table.albedo_stderr()[i] + 2e-3)
