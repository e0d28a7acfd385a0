"""Patterns: the formulas of DESIGN section 5, their ranges, and the front door."""

import math

import numpy as np
import pytest

from gamut.dlp.noise import noise_plane
from gamut.dlp.patterns import (
    PATTERNS,
    NoisePattern,
    RidgePattern,
    SinusoidPattern,
    make_pattern,
    noise_pattern,
    ridge_pattern,
    sinusoid_pattern,
)
from gamut.dlp.printer import DLPPrinter
from gamut.errors import InvalidParameterError

X = np.linspace(-500.0, 1500.0, 401)[None, :]  # um
Y = np.linspace(-200.0, 800.0, 201)[:, None]


@pytest.mark.parametrize("amplitude", [0.0, 0.625, 2.0, 50.0])
def test_noise_pattern_is_the_clamped_scaled_noise_in_the_unit_interval(amplitude):
    i = noise_pattern(amplitude, 32.0, X / 1000, Y / 1000)
    assert i.shape == (201, 401) and np.all((i >= 0) & (i <= 1))
    expected = np.clip(amplitude / 2 * noise_plane(32e-3 * X, 32e-3 * Y) + 0.5, 0, 1)
    assert np.array_equal(i, expected)
    if amplitude == 0.0:
        assert np.all(i == 0.5)
    if amplitude == 50.0:
        assert np.mean((i == 0) | (i == 1)) > 0.5  # mostly clamped


def test_noise_frequency_scales_the_pattern():
    """B is cells per millimetre: the B = 16 pattern at p equals the B = 32 pattern at p / 2."""
    a = noise_pattern(0.6, 16.0, X / 1000, Y / 1000)
    b = noise_pattern(0.6, 32.0, X / 2000, Y / 2000)
    assert np.max(np.abs(a - b)) < 1e-12


def test_sinusoid_formula_range_and_orientation():
    i = sinusoid_pattern(X, Y, 150.0, 50.0)
    assert np.all((i >= 0) & (i <= 1)) and i.max() > 0.95 and i.min() < 0.05
    assert np.allclose(i, 0.5 * np.sin(2 * np.pi * X / 150) * np.sin(2 * np.pi * Y / 50) + 0.5)
    # rotating the pattern by 90 deg swaps the roles of x and y: I_90(x, y) = I_0(y, -x)
    r = sinusoid_pattern(X, Y, 150.0, 50.0, math.pi / 2)
    assert np.allclose(r, sinusoid_pattern(Y, -X, 150.0, 50.0), atol=1e-12)


def test_ridges_height_slope_and_placement():
    theta, pitch = math.radians(10.0), 100.0
    x = np.linspace(0.0, 400.0, 4001)
    i = ridge_pattern(x, 0.0, pitch, theta, tau_um=18.0, top=0.9)
    h = (pitch / 2) * math.tan(theta) / 18.0
    assert i.max() == pytest.approx((0.9 + h) / 2) and i.min() == pytest.approx((0.9 - h) / 2)
    slope = np.diff(i) / np.diff(x) * 18.0  # um per um
    assert np.allclose(np.abs(slope[np.abs(np.abs(slope) - math.tan(theta)) < 1e-3]), math.tan(theta))
    assert np.mean(np.isclose(np.abs(slope), math.tan(theta))) > 0.99  # facets everywhere but at the kinks
    assert np.allclose(ridge_pattern(x + pitch, 0.0, pitch, theta, tau_um=18.0, top=0.9), i)  # period P
    # at 90 deg the profile runs along y
    assert np.allclose(ridge_pattern(0.0, x, pitch, theta, math.pi / 2, tau_um=18.0, top=0.9), i, atol=1e-12)


def test_ridges_taller_than_the_reachable_height_are_refused():
    with pytest.raises(InvalidParameterError) as exc:
        RidgePattern(100.0, math.radians(30.0))  # 28.9 um
    assert exc.value.name == "inclination" and "reachable" in exc.value.message
    top = DLPPrinter().reachable_fraction
    ok = RidgePattern(100.0, math.atan(2 * 18.0 * top / 100.0))  # exactly the reachable height
    assert ok.height_um == pytest.approx(DLPPrinter().reachable_height_um)


def test_make_pattern_builds_each_pattern_and_names_bad_parameters():
    assert isinstance(make_pattern("noise", amplitude=0.5, frequency=32), NoisePattern)
    assert isinstance(make_pattern("sinusoid", lambda_u_um=150, lambda_v_um=50, orientation=None), SinusoidPattern)
    ridges = make_pattern("ridges", pitch_um=100, inclination=0.1, tau_um=20.0, top=0.8)
    assert isinstance(ridges, RidgePattern) and ridges.tau_um == 20.0 and ridges.top == 0.8
    assert set(PATTERNS) == {"noise", "sinusoid", "ridges"}
    for name, params, bad in [
        ("noise", {"amplitude": -0.1, "frequency": 32}, "amplitude"),
        ("noise", {"amplitude": 0.5, "frequency": 0}, "frequency"),
        ("noise", {"amplitude": 0.5}, "frequency"),
        ("noise", {"amplitude": 0.5, "frequency": 3, "orientation": 1.0}, "orientation"),
        ("sinusoid", {"lambda_u_um": 0, "lambda_v_um": 50}, "lambda_u_um"),
        ("ridges", {"pitch_um": 100, "inclination": math.pi / 2}, "inclination"),
        ("ridges", {"pitch_um": -1, "inclination": 0.1}, "pitch_um"),
        ("waves", {}, "pattern"),
    ]:
        with pytest.raises(InvalidParameterError) as exc:
            make_pattern(name, **params)
        assert exc.value.name == bad, (name, params)


def test_patterns_report_their_parameters():
    p = make_pattern("sinusoid", lambda_u_um=150, lambda_v_um=50)
    assert p.name == "sinusoid" and p.params() == {"lambda_u_um": 150.0, "lambda_v_um": 50.0, "orientation": 0.0}
    assert np.array_equal(p.relative_height(X, Y), sinusoid_pattern(X, Y, 150.0, 50.0))
