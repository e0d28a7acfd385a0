"""The DLP printer profile: cure-depth calibration f, its inverse, quantisation, projector geometry."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.dlp.printer import LENS_PITCH_UM, DLPPrinter, bytes_to_grey, cure_height, grey_for_height, grey_to_bytes, quantise_grey
from gamut.errors import InvalidParameterError

P = DLPPrinter()


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=1e-9, max_value=1.0))
def test_f_of_f_inverse_is_the_identity_on_the_unit_interval(h):
    assert float(P.cure_height(P.grey_for_height(h))) == pytest.approx(h, rel=1e-10, abs=1e-12)


def test_f_inverse_of_zero_is_zero_and_f_vanishes_at_and_below_the_threshold():
    th = P.threshold
    assert float(P.grey_for_height(0.0)) == 0.0
    assert float(P.cure_height(th)) == 0.0
    below = np.linspace(-0.5, th, 101)
    assert np.all(P.cure_height(below) == 0.0)
    just_above = P.cure_height(th * (1 + 1e-9))
    assert 0.0 < float(just_above) < 1e-6  # continuous at the threshold: alpha + beta ln(exp(-alpha/beta)) = 0
    assert np.all(np.diff(P.cure_height(np.linspace(th, 1.0, 1000))) > 0)  # strictly increasing above it


def test_published_fit_numbers():
    """DESIGN section 5 with alpha = 17.71 um, beta = 10.24 um, gamma = -0.01, tau = 18 um."""
    assert (P.alpha_um, P.beta_um, P.gamma, P.tau_um) == (17.71, 10.24, -0.01, 18.0)
    assert P.threshold == pytest.approx(math.exp(-17.71 / 10.24) - 0.01)
    assert 0.16 < P.threshold < 0.18  # "about 0.17"
    assert P.reachable_height_um == pytest.approx(17.71 + 10.24 * math.log(1.01))  # a full exposure
    assert 17.7 < P.reachable_height_um < 17.9 < P.tau_um  # "about 17.8 um, not 18"
    assert float(P.grey_for_height(1.0)) > 1.0  # f^-1 exceeds 1 just below I = 1
    assert float(P.exposure(1.0)) == 1.0  # clamped


def test_lens_pitch_and_projector():
    assert LENS_PITCH_UM == {"1x": 7.54, "2x": 15.08}
    assert P.projector_px == (2560, 1600) and P.grey_levels == 256 and P.membrane == (0.0, 1.0)
    assert DLPPrinter(lens="2x").pitch_um == 15.08
    assert P.projector_mm == pytest.approx((2560 * 7.54e-3, 1600 * 7.54e-3))
    assert P.region_px((2.0, 1.0)) == (round(2000 / 7.54), round(1000 / 7.54))
    assert P.region_px((19.3, 12.06)) == (2560, 1599)
    assert DLPPrinter(lens="2x").region_px((38.0, 24.0)) == (2520, 1592)


@pytest.mark.parametrize("levels", [256, 16, 2])
def test_quantisation_error_is_at_most_half_a_grey_step(levels):
    g = np.linspace(0.0, 1.0, 100001)
    q = quantise_grey(g, levels)
    assert np.max(np.abs(q - g)) <= 0.5 / (levels - 1) + 1e-15
    assert len(np.unique(q)) == levels
    assert np.all(np.isclose(q * (levels - 1), np.round(q * (levels - 1))))


@pytest.mark.parametrize("levels", [256, 16])
def test_exposure_is_quantised_clamped_f_inverse_and_bytes_round_trip(levels):
    printer = DLPPrinter(grey_levels=levels)
    h = np.linspace(0.0, 1.2, 5001)
    g = printer.exposure(h)
    assert np.all((g >= 0) & (g <= 1))
    ideal = np.clip(printer.grey_for_height(h), 0, 1)
    assert np.max(np.abs(g - ideal)) <= 0.5 / (levels - 1) + 1e-12
    assert np.array_equal(bytes_to_grey(grey_to_bytes(g)) * (levels - 1), np.round(g * (levels - 1)))
    if levels == 16:
        assert set(np.unique(grey_to_bytes(g))) <= {17 * k for k in range(16)}


def test_printed_height_is_the_wanted_one_within_half_a_grey_step():
    h = np.linspace(0.05, P.reachable_fraction, 2001)
    printed = P.printed_height(h)
    # a half grey step dg moves the height by f'(g) dg = beta / (tau (g - gamma)) dg
    g = P.grey_for_height(h)
    bound = P.beta_um / (P.tau_um * (np.maximum(g - 0.5 / 255, P.threshold) - P.gamma)) * (0.5 / 255)
    assert np.all(np.abs(printed - h) <= bound * 1.0001)


def test_module_functions_take_explicit_constants():
    cal = P.calibration()
    assert float(cure_height(0.5, **cal)) == pytest.approx((17.71 + 10.24 * math.log(0.51)) / 18.0)
    assert float(grey_for_height(0.5, **cal)) == pytest.approx(math.exp((9.0 - 17.71) / 10.24) - 0.01)


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"lens": "3x"}, "lens"),
    ({"grey_levels": 1}, "grey_levels"),
    ({"grey_levels": 300}, "grey_levels"),
    ({"beta_um": 0.0}, "beta_um"),
    ({"tau_um": -1.0}, "tau_um"),
    ({"membrane": (1.0, 0.0)}, "membrane"),
    ({"alpha_um": -50.0}, "alpha_um"),
])
def test_bad_profiles_are_refused_with_the_parameter_name(kwargs, name):
    with pytest.raises(InvalidParameterError) as exc:
        DLPPrinter(**kwargs)
    assert exc.value.name == name


@pytest.mark.parametrize("size", [(0.0, 1.0), (1.0, -2.0), (float("nan"), 1.0), (19.5, 1.0), (1.0, 12.2)])
def test_regions_outside_the_projector_are_refused(size):
    with pytest.raises(InvalidParameterError) as exc:
        P.region_px(size)
    assert exc.value.name == "size_mm"


def test_profile_section_gives_the_printer_and_old_sections_mean_the_published_model():
    from gamut.profiles import load_profile

    shipped = DLPPrinter.from_profile(load_profile("dlp").dlp)
    assert (shipped.alpha_um, shipped.beta_um, shipped.gamma, shipped.tau_um) == (17.71, 10.24, -0.01, 18.0)
    assert shipped.step_gain > 0 and shipped.ground_scale > 0 and shipped.membrane == (0.0, 1.0)
    old = {"alpha_um": 17.71, "beta_um": 10.24, "gamma": -0.01, "tau_um": 18.0, "projector": [2560, 1600],
           "pitch_um": {"1x": 7.54, "2x": 15.08}, "grey_levels": 256, "membrane_clamp": [0.0, 1.0]}
    assert DLPPrinter.from_profile(old) == DLPPrinter()  # written before the surface fit: the published model
    assert DLPPrinter.from_profile({}, lens="2x").pitch_um == 15.08
    with pytest.raises(InvalidParameterError) as exc:
        DLPPrinter.from_profile({"membrane_clamp": "flat"})
    assert exc.value.name == "profile.dlp"
    for key in ("step_gain", "ground_scale"):
        with pytest.raises(InvalidParameterError) as exc:
            DLPPrinter(**{key: -0.1})
        assert exc.value.name == key
