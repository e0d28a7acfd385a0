"""The printed-surface model: calibration, ground noise, membrane clamp, sampling; what the height fields must show."""

import math

import numpy as np
import pytest
from scipy import ndimage

from gamut.dlp import DLPPrinter, ground_noise, make_pattern, printed_surface, sa_um, sq_um
from gamut.dlp.noise import noise_plane
from gamut.dlp.surface import step_overshoot
from gamut.errors import InvalidParameterError
from gamut.profiles import load_profile

P0 = DLPPrinter()  # the published model of DESIGN section 5: no over-shoot, the published ground noise
P = DLPPrinter.from_profile(load_profile("dlp").dlp)  # calibrated to Luongo et al. 2020 Table 1


def noise_field(amplitude, ground, size=(1.0, 1.0)):
    return printed_surface(make_pattern("noise", amplitude=amplitude, frequency=32.0), P, size, ground=ground)


def test_model_is_tau_times_clamped_printed_height_plus_ground():
    pat = make_pattern("noise", amplitude=0.625, frequency=32.0)
    hf = printed_surface(pat, P0, (0.5, 0.4), origin_mm=(1.0, -2.0))
    x, y = hf.x_um, hf.y_um
    assert hf.shape == (round(400 / 7.54), round(500 / 7.54)) and hf.spacing_um == 7.54 and not hf.periodic
    assert x[0] == pytest.approx(1000.0 + 3.77) and y[0] == pytest.approx(-2000.0 + 3.77)
    wanted = pat.relative_height(x[None, :], y[:, None])
    ground = (2 / 3 * noise_plane(x[None, :] / 50, y[:, None] / 50) + 1 / 9 * noise_plane(x[None, :] / 25, y[:, None] / 25)
              + 1 / 12 * noise_plane(x[None, :] / 2, y[:, None] / 2))
    expected = 18.0 * np.clip(P.cure_height(P.exposure(wanted)) + ground, 0.0, 1.0)
    assert np.max(np.abs(hf.heights_um - expected)) < 1e-9
    assert np.array_equal(ground_noise(x[None, :], y[:, None]), ground)


def test_membrane_clamp_bounds_the_heights():
    hf = printed_surface(make_pattern("noise", amplitude=5.0, frequency=32.0), P0, (1.0, 1.0))
    assert hf.heights_um.min() == 0.0 and hf.heights_um.max() == 18.0  # clamped both ways at this amplitude
    low = DLPPrinter(membrane=(0.2, 0.7), step_gain=0.0)
    h = printed_surface(make_pattern("noise", amplitude=5.0, frequency=32.0), low, (1.0, 1.0)).heights_um
    assert h.min() == pytest.approx(0.2 * 18) and h.max() == pytest.approx(0.7 * 18)


def test_without_ground_the_heights_are_the_cured_grey_levels():
    hf = printed_surface(make_pattern("noise", amplitude=0.8, frequency=32.0), P0, (1.0, 1.0), ground=False)
    levels = np.unique(hf.heights_um / 18.0)
    assert np.allclose(levels, P.cure_height(P.exposure(levels)))  # each height is f of a grey level k / 255
    assert hf.heights_um.max() <= P.reachable_height_um + 1e-12  # a full exposure is the most it grows


def test_sa_and_sq_rise_with_the_amplitude():
    for ground in (False, True):
        sa = [sa_um(noise_field(a, ground).heights_um) for a in (0.1, 0.3, 0.6, 1.0)]
        sq = [sq_um(noise_field(a, ground).heights_um) for a in (0.1, 0.3, 0.6, 1.0)]
        assert np.all(np.diff(sa) > 0) and np.all(np.diff(sq) > 0), (ground, sa, sq)
        assert all(q >= a for a, q in zip(sa, sq, strict=True))


def test_ground_noise_dominates_at_small_amplitude():
    own = sa_um(noise_field(0.05, False).heights_um)
    with_ground = sa_um(noise_field(0.05, True).heights_um)
    assert own > 0.0 and with_ground > 5.0 * own  # the printer's roughness is the floor
    # at A = 0 the surface is the ground noise alone, mean at half a layer
    flat = noise_field(0.0, True).heights_um
    assert sa_um(flat) == pytest.approx(with_ground, rel=0.1) and flat.mean() == pytest.approx(9.0, abs=0.5)


def peak_wavelengths(h, spacing):
    spec = np.abs(np.fft.rfft2(h - h.mean()))
    spec[0, 0] = 0.0
    ky, kx = np.unravel_index(np.argmax(spec), spec.shape)
    fy = np.fft.fftfreq(h.shape[0], d=spacing)[ky]
    fx = np.fft.rfftfreq(h.shape[1], d=spacing)[kx]
    return (1 / abs(fx) if fx else math.inf), (1 / abs(fy) if fy else math.inf)


@pytest.mark.parametrize(("lu", "lv"), [(150.0, 50.0), (60.0, 120.0)])
def test_sinusoid_height_field_has_the_asked_wavelengths(lu, lv):
    hf = printed_surface(make_pattern("sinusoid", lambda_u_um=lu, lambda_v_um=lv), P, (1.5, 1.2), ground=False)
    wx, wy = peak_wavelengths(hf.heights_um, hf.spacing_um)
    # within one frequency bin of the patch: 1 / L
    assert abs(1 / wx - 1 / lu) <= 1 / (hf.shape[1] * hf.spacing_um) + 1e-12
    assert abs(1 / wy - 1 / lv) <= 1 / (hf.shape[0] * hf.spacing_um) + 1e-12


@pytest.mark.parametrize("orientation_deg", [0.0, 90.0])
def test_ridges_have_the_asked_pitch_and_slope(orientation_deg):
    pitch, incl = 100.0, 10.0
    pat = make_pattern("ridges", pitch_um=pitch, inclination=math.radians(incl), orientation=math.radians(orientation_deg))
    hf = printed_surface(pat, P0, (1.2, 1.2), supersample=2, ground=False)
    h = hf.heights_um if orientation_deg == 0.0 else hf.heights_um.T  # profile along axis 1
    w = hf.x_um if orientation_deg == 0.0 else hf.y_um
    assert np.ptp(h, axis=0).max() < 1e-9  # constant along the ridges
    profile = h[0]
    wx, _ = peak_wavelengths(h, hf.spacing_um)
    assert abs(1 / wx - 1 / pitch) <= 1 / (len(w) * hf.spacing_um)
    # facet slopes by least squares over the middle of each rising and falling facet
    phase = np.mod(w / pitch, 1.0)
    for lo, hi, sign in ((0.1, 0.4, 1.0), (0.6, 0.9, -1.0)):
        sel = (phase > lo) & (phase < hi)
        slope = np.polyfit(phase[sel] * pitch, profile[sel], 1)[0]
        assert sign * slope == pytest.approx(math.tan(math.radians(incl)), rel=0.03)
    assert np.ptp(profile) == pytest.approx(pitch / 2 * math.tan(math.radians(incl)), rel=0.05)


def test_supersampling_refines_the_grid_and_keeps_the_pixel_centres():
    pat = make_pattern("noise", amplitude=0.625, frequency=32.0)
    coarse = printed_surface(pat, P0, (0.3, 0.3))
    fine = printed_surface(pat, P0, (0.3, 0.3), supersample=3)
    assert fine.shape == (3 * coarse.shape[0], 3 * coarse.shape[1]) and fine.spacing_um == pytest.approx(7.54 / 3)
    assert fine.size_mm == pytest.approx(coarse.size_mm)
    assert np.max(np.abs(fine.heights_um[1::3, 1::3] - coarse.heights_um)) < 1e-9  # the middle sample of 3 is the centre


def test_bad_sampling_is_refused():
    pat = make_pattern("noise", amplitude=0.5, frequency=32.0)
    for kwargs, name in (({"supersample": 0}, "supersample"), ({"size_mm": (25.0, 1.0)}, "size_mm"),
                         ({"origin_mm": (math.inf, 0.0)}, "origin_mm")):
        with pytest.raises(InvalidParameterError) as exc:
            printed_surface(pat, P, **{"size_mm": (1.0, 1.0), **kwargs})
        assert exc.value.name == name


def test_calibrated_model_is_the_clamped_relief_over_shooting_at_pixel_scale():
    """height = tau (c + k (c - G_p * c)), c = clamp(f(g) + s ground, lo, hi) (gamut.dlp.surface)."""
    pat = make_pattern("noise", amplitude=2.0, frequency=32.0)
    hf = printed_surface(pat, P, (0.6, 0.5))
    x, y = hf.x_um, hf.y_um
    c = np.clip(P.cure_height(P.exposure(pat.relative_height(x[None, :], y[:, None])))
                + P.ground_scale * ground_noise(x[None, :], y[:, None]), 0.0, 1.0)
    expected = 18.0 * (c + P.step_gain * (c - ndimage.gaussian_filter(c, 1.0, mode="nearest")))
    assert np.max(np.abs(hf.heights_um - expected)) < 1e-9
    assert P.step_gain > 0 and (hf.heights_um.min() < 0.0 or hf.heights_um.max() > 18.0)  # relief beyond one layer


@pytest.mark.parametrize("wavelength_um", [40.0, 80.0, 300.0])
def test_step_overshoot_amplifies_a_sinusoid_by_the_unsharp_mask_transfer_function(wavelength_um):
    """A Gaussian of std sigma passes exp(-2 pi^2 sigma^2 / L^2) of a sinusoid; c + k (c - G c) has gain 1 + k (1 - that)."""
    k, sigma_um, dx = 2.0, 7.54, 7.54 / 8
    x = (np.arange(4096) + 0.5) * dx
    c = np.tile(0.5 + 0.2 * np.sin(2 * np.pi * x / wavelength_um), (3, 1))
    out = step_overshoot(c, k, sigma_um / dx)[1, 600:-600]  # away from the edges
    gain = 1 + k * (1 - math.exp(-2 * math.pi**2 * sigma_um**2 / wavelength_um**2))
    assert np.ptp(out) / np.ptp(c[1, 600:-600]) == pytest.approx(gain, rel=2e-3)
    assert out.mean() == pytest.approx(0.5, abs=2e-3)  # the mean height is kept


def test_step_overshoot_leaves_planes_and_ramps_alone():
    k, i = np.indices((40, 60), dtype=float)
    ramp = 0.01 * i + 0.005 * k + 0.2
    assert np.allclose(step_overshoot(ramp, 3.0, 1.5)[8:-8, 8:-8], ramp[8:-8, 8:-8], atol=1e-12)
    assert np.array_equal(step_overshoot(ramp, 0.0, 1.0), ramp)


def test_calibrated_roughness_does_not_depend_on_the_sampling():
    pat = make_pattern("noise", amplitude=3.0, frequency=32.0)
    one = printed_surface(pat, P, (0.8, 0.8)).heights_um
    two = printed_surface(pat, P, (0.8, 0.8), supersample=2).heights_um
    assert sq_um(two, "plane") == pytest.approx(sq_um(one, "plane"), rel=0.03)
    assert sa_um(two, "plane") == pytest.approx(sa_um(one, "plane"), rel=0.03)
