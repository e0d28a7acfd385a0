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
