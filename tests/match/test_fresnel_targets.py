"""Analytic targets with Schlick's Fresnel factor: F(1) = ks, rising towards grazing, reciprocal, refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match.quadrature import target_table
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget, schlick_fresnel
from gamut.simulate.bins import HemisphereGrid

GRID = HemisphereGrid(32)
TARGETS = (
    lambda fresnel: BlinnPhongTarget(0.02, 0.04, 300.0, fresnel),
    lambda fresnel: AshikhminShirleyTarget(0.02, 0.04, 20.0, 400.0, fresnel),
    lambda fresnel: MicrofacetTarget.isotropic("ggx", 0.02, 0.04, 0.1, fresnel),
    lambda fresnel: MicrofacetTarget("beckmann", 0.0, 0.05, 0.05, 0.3, fresnel),
)


def _direction(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _albedo(target, theta_deg: float) -> float:
    table = target_table(target, _direction(theta_deg)[None], GRID)[0]
    return float(np.sum(table * GRID.centres[:, 2] * GRID.solid_angle))


def test_schlick_is_ks_at_normal_incidence_and_one_at_grazing() -> None:
    n = np.array([0.0, 0.0, 1.0])
    assert schlick_fresnel(n, n, 0.04) == pytest.approx(0.04, abs=1e-15)
    # h.wi = cos 60 deg for a pair 120 deg apart: F = 0.04 + 0.96 / 32
    assert schlick_fresnel(_direction(60, 0), _direction(60, 180), 0.04) == pytest.approx(0.04 + 0.96 * 0.5**5, rel=1e-12)
    # towards grazing: 1 - (1 - f0) 5 cos theta to first order
    assert schlick_fresnel(_direction(89.999, 0), _direction(89.999, 180), 0.04) == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("make", TARGETS)
def test_the_mirror_direction_at_normal_incidence_is_unchanged(make) -> None:
    n = np.array([0.0, 0.0, 1.0])
    assert make("schlick").brdf(n, n) == pytest.approx(float(make("none").brdf(n, n)), rel=1e-12)


@pytest.mark.parametrize("make", TARGETS)
def test_the_specular_peak_brightens_towards_grazing_by_schlicks_factor(make) -> None:
    plain, schlick = make("none"), make("schlick")
    for theta in (30.0, 60.0, 80.0):
        wi, wo = _direction(theta, 0.0), _direction(theta, 180.0)  # mirror pair: h = n, h.wi = cos theta
        f0 = plain.ks
        factor = (f0 + (1 - f0) * (1 - np.cos(np.radians(theta))) ** 5) / f0
        assert schlick.specular(wi, wo) == pytest.approx(float(plain.specular(wi, wo)) * factor, rel=1e-9)


@pytest.mark.parametrize("make", TARGETS)
def test_schlick_targets_are_reciprocal(make) -> None:
    rng = np.random.default_rng(7)
    v = rng.normal(size=(200, 2, 3))
    v[..., 2] = np.abs(v[..., 2])
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    target = make("schlick")
    np.testing.assert_allclose(target.brdf(v[:, 0], v[:, 1]), target.brdf(v[:, 1], v[:, 0]), rtol=1e-12, atol=0)


def test_a_dark_plastic_with_fresnel_keeps_its_albedo_at_grazing_incidence() -> None:
    """What the PolyJet domes do (their lobes carry Schlick's factor) and a Fresnel-free target cannot."""
    plain = MicrofacetTarget.isotropic("ggx", 0.02, 0.04, 0.1)
    schlick = MicrofacetTarget.isotropic("ggx", 0.02, 0.04, 0.1, "schlick")
    assert _albedo(schlick, 0.0) == pytest.approx(_albedo(plain, 0.0), rel=0.02)
    assert _albedo(plain, 75.0) < _albedo(plain, 0.0)
    assert _albedo(schlick, 75.0) > 2.0 * _albedo(schlick, 0.0)
    assert _albedo(schlick, 75.0) < 1.0


@pytest.mark.parametrize("make", [lambda: BlinnPhongTarget(0.1, 0.1, 10, "fresnel"),
                                  lambda: AshikhminShirleyTarget(0.1, 0.1, 10, 10, "dielectric"),
                                  lambda: MicrofacetTarget.isotropic("ggx", 0.1, 0.1, 0.1, "Schlick")])
def test_an_unknown_fresnel_model_is_refused_by_name(make) -> None:
    with pytest.raises(InvalidParameterError) as err:
        make()
    assert err.value.name == "fresnel"
