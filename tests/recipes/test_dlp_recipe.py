"""DLP recipes: predicted roughness, calibrated layer images and the SL1 stack a resin printer takes."""

import json
import math
import zipfile

import numpy as np
import pytest

from gamut.dlp import DLPPrinter, make_pattern, printed_surface
from gamut.errors import InvalidParameterError
from gamut.io.layerstack import read_sl1
from gamut.io.png import read_png
from gamut.profiles import load_profile
from gamut.recipes import dlp_recipe, make_recipe
from gamut.recipes.dlp import profile_printer

SIZE = (0.6, 0.45)  # mm: 80 x 60 pixels at the 1x lens's 7.54 um


def _independent_sa_sq(heights):
    z = np.asarray(heights, float)
    dev = z - z.sum() / z.size
    return np.abs(dev).sum() / z.size, math.sqrt((dev * dev).sum() / z.size)


def test_predicted_roughness_is_that_of_the_printed_surface():
    recipe = dlp_recipe("dlp_noise", {"A": 1.5, "B": 32.0}, size_mm=SIZE)
    assert recipe.printer == profile_printer("dlp")  # the default dlp profile, ground noise and all
    field = printed_surface(make_pattern("noise", amplitude=1.5, frequency=32.0), recipe.printer, SIZE)
    sa, sq = _independent_sa_sq(field.heights_um)
    assert recipe.sa_um == pytest.approx(sa, rel=1e-12)
    assert recipe.sq_um == pytest.approx(sq, rel=1e-12)
    assert 0.0 < recipe.sa_um <= recipe.sq_um  # Cauchy-Schwarz
    lo, hi = recipe.height_range_um
    assert lo < hi
    assert recipe.to_dict()["predicted"]["sa_um"] == recipe.sa_um


def test_every_prediction_carries_the_printer_s_ground_noise():
    """A print always has the printer's own roughness: the prediction is the surface with it, never without."""
    recipe = dlp_recipe("dlp_sinusoid", {"lambda_u_um": 120.0, "lambda_v_um": 90.0}, size_mm=SIZE)
    pattern = make_pattern("sinusoid", lambda_u_um=120.0, lambda_v_um=90.0)
    with_ground = printed_surface(pattern, recipe.printer, SIZE).heights_um
    ideal = printed_surface(pattern, recipe.printer, SIZE, ground=False).heights_um
    assert recipe.sq_um == pytest.approx(_independent_sa_sq(with_ground)[1], rel=1e-12)
    assert recipe.sq_um != pytest.approx(_independent_sa_sq(ideal)[1], rel=1e-3)
    assert recipe.to_dict()["profile"]["ground_octaves"] == [list(o) for o in recipe.printer.ground_octaves]
    assert "ground" not in recipe.to_dict()["params"]


def test_a_flat_pattern_is_as_rough_as_the_printer_itself():
    """A = 0 asks for one grey level everywhere; what remains is the printer's ground noise, its roughness floor."""
    recipe = dlp_recipe("dlp_noise", {"A": 0.0, "B": 32.0}, size_mm=SIZE)
    floor = printed_surface(make_pattern("noise", amplitude=0.0, frequency=32.0), recipe.printer, SIZE).heights_um
    assert recipe.sa_um == pytest.approx(_independent_sa_sq(floor)[0], rel=1e-12) and recipe.sa_um > 0.1
    rough = dlp_recipe("dlp_noise", {"A": 2.0, "B": 32.0}, size_mm=SIZE)
    assert rough.sa_um > recipe.sa_um


@pytest.mark.parametrize("ground", [True, False, "yes"])
def test_ground_is_not_a_recipe_parameter(ground):
    with pytest.raises(InvalidParameterError, match="profile") as err:
        dlp_recipe("dlp_noise", {"A": 1.0, "B": 32.0, "ground": ground}, size_mm=SIZE)
    assert err.value.name == "ground"


def test_the_printer_of_a_profile():
    """profile_printer reads the profile's dlp section: calibration, projector, grey depth, membrane, ground noise."""
    prof = load_profile("dlp").dlp
    printer = profile_printer("dlp", lens="2x")
    assert (printer.alpha_um, printer.beta_um, printer.gamma, printer.tau_um) == (
        prof["alpha_um"], prof["beta_um"], prof["gamma"], prof["tau_um"])
    assert printer.lens == "2x" and printer.pitch_um == 15.08 and printer.name == "dlp"
    assert printer.grey_levels == prof["grey_levels"] and list(printer.projector_px) == list(prof["projector"])
    assert len(printer.ground_octaves) >= 1
    with pytest.raises(InvalidParameterError, match="polyjet") as err:
        profile_printer("polyjet-black")
    assert err.value.name == "profile"


def _wanted_bytes(printer, shape, relative):
    """Grey bytes from the published calibration, written out: f^-1(H) = exp((tau H - alpha) / beta) + gamma."""
    ny, nx = shape
    x = (np.arange(nx) + 0.5) * printer.pitch_um
    y = (np.arange(ny) + 0.5) * printer.pitch_um
    h = relative(x[None, :], y[:, None])
    g = np.where(h > 0.0, np.exp((18.0 * h - 17.71) / 10.24) - 0.01, 0.0)
    return h, np.round(np.clip(g, 0.0, 1.0) * 255.0)


@pytest.fixture(scope="module")
def sinusoid(tmp_path_factory):
    recipe = dlp_recipe("dlp_sinusoid", {"lambda_u_um": 100.0, "lambda_v_um": 60.0}, size_mm=SIZE, layers=4)
    return recipe, recipe.write_files(tmp_path_factory.mktemp("dlp"))


def test_layer_png_holds_calibrated_grey_at_the_projector_pitch(sinusoid):
    recipe, files = sinusoid
    image = read_png(files["layer.png"])
    nx, ny = round(SIZE[0] * 1000 / 7.54), round(SIZE[1] * 1000 / 7.54)
    assert image.values.dtype == np.uint8 and image.values.shape == (ny, nx)
    assert recipe.pixels == (nx, ny)
    assert image.pitch_um == 7.54
    assert float(image.text["width_mm"]) == pytest.approx(nx * 7.54 / 1000) and float(image.text["height_mm"]) == pytest.approx(
        ny * 7.54 / 1000)

    def relative(x, y):
        return 0.5 * np.sin(2 * np.pi * x / 100.0) * np.sin(2 * np.pi * y / 60.0) + 0.5

    h, expected = _wanted_bytes(recipe.printer, (ny, nx), relative)
    np.testing.assert_array_equal(image.values, expected)
    # and what those grey levels cure is the wanted height to within half an 8-bit step of f, where it is reachable
    g = image.values / 255.0
    cured = np.where(g > math.exp(-17.71 / 10.24) - 0.01, (17.71 + 10.24 * np.log(np.maximum(g + 0.01, 1e-300))) / 18.0, 0.0)
    reachable = (g > 0.2) & (g < 1.0)
    # mean value theorem: |f(g) - f(g*)| <= max |f'| x |g - g*|, |g - g*| <= half a grey step, and f' = beta / (tau (g - gamma))
    # is largest at the lower end of the interval
    step = 10.24 / (18.0 * (g - 0.5 / 255.0 + 0.01)) * (0.5 / 255.0)
    assert np.all(np.abs(cured - h)[reachable] <= step[reachable] * (1 + 1e-9))
    assert np.count_nonzero(reachable) > 0.5 * h.size


def test_stack_is_an_sl1_archive_of_the_layers(sinusoid):
    recipe, files = sinusoid
    with zipfile.ZipFile(files["stack.zip"]) as zf:
        names = zf.namelist()
        assert {"config.ini", "prusaslicer.ini"} <= set(names)
        pngs = sorted(n for n in names if n.endswith(".png"))
        assert len(pngs) == recipe.layers == 4
    archive = read_sl1(files["stack.zip"])
    assert archive.config["numFast"] == "4" and float(archive.config["layerHeight"]) == pytest.approx(0.018)
    assert archive.settings["display_pixels_x"] == "2560" and archive.settings["display_pixels_y"] == "1600"
    assert archive.pitch_um == 7.54
    nx, ny = recipe.pixels
    top = archive.layers[-1]
    col, row = (2560 - nx) // 2, (1600 - ny) // 2  # footprint centred in the frame
    np.testing.assert_array_equal(top[row:row + ny, col:col + nx], read_png(files["layer.png"]).values)
    assert np.count_nonzero(top) == np.count_nonzero(read_png(files["layer.png"]).values)
    for bulk in archive.layers[:-1]:  # full exposure on the footprint, black elsewhere
        assert np.all(bulk[row:row + ny, col:col + nx] == 255) and np.count_nonzero(bulk) == nx * ny
    saved = json.loads(files["recipe.json"].read_text())
    assert saved["calibration"] == {"alpha_um": 17.71, "beta_um": 10.24, "gamma": -0.01, "tau_um": 18.0}
    assert saved["pattern"] == {"name": "sinusoid", "lambda_u_um": 100.0, "lambda_v_um": 60.0, "orientation_deg": 0.0}


def test_angles_are_degrees_in_params_and_radians_in_the_pattern():
    recipe = make_recipe("dlp", "dlp_ridges", {"pitch_um": 60.0, "inclination_deg": 20.0, "orientation_deg": 90.0},
                         size_mm=SIZE)
    assert recipe.pattern.inclination == pytest.approx(math.radians(20.0))
    assert recipe.pattern.orientation == pytest.approx(math.pi / 2)
    assert recipe.pattern_params()["inclination_deg"] == pytest.approx(20.0)
    # the wanted relief: ridges of height (P/2) tan theta, a triangle wave whose Sq is h / sqrt(12)
    ridges = make_recipe("dlp", "dlp_ridges", {"pitch_um": 60.0, "inclination_deg": 20.0}, size_mm=SIZE)
    x = np.linspace(0.0, 600.0, 2401)
    wanted = ridges.printer.tau_um * ridges.pattern.relative_height(x[None, :], x[:, None])
    h = 30.0 * math.tan(math.radians(20.0))
    assert _independent_sa_sq(wanted)[1] == pytest.approx(h / math.sqrt(12.0), rel=0.01)


def test_recipe_uses_the_printer_it_is_given():
    printer = DLPPrinter(lens="2x", grey_levels=16)
    recipe = make_recipe("dlp", "dlp_noise", {"A": 1.0, "B": 16.0}, printer=printer, size_mm=SIZE)
    assert recipe.printer is printer
    assert recipe.pixels == (round(600 / 15.08), round(450 / 15.08))
    assert recipe.to_dict()["profile"]["lens"] == "2x" and recipe.to_dict()["grey_levels"] == 16


@pytest.mark.parametrize(("family", "params", "options", "field"), [
    ("dlp_ridges", {"pitch_um": 50.0, "inclination_deg": 40.0}, {}, "inclination_deg"),  # 21 um > 17.8 um reachable
    ("dlp_ridges", {"pitch_um": 10.0, "inclination_deg": 10.0}, {}, "pitch_um"),  # below two pixels
    ("dlp_sinusoid", {"lambda_u_um": 12.0, "lambda_v_um": 100.0}, {}, "lambda_u_um"),
    ("dlp_sinusoid", {"lambda_u_um": 25.0, "lambda_v_um": 100.0}, {"printer": DLPPrinter(lens="2x")}, "lambda_u_um"),
    ("dlp_noise", {"A": -1.0, "B": 32.0}, {}, "A"),
    ("dlp_noise", {"A": 1.0}, {}, "B"),
    ("dlp_noise", {"A": True, "B": 32.0}, {}, "A"),
    ("dlp_noise", {"A": 1.0, "B": 32.0, "ground": True}, {}, "ground"),
    ("dlp_noise", {"A": 1.0, "B": 32.0, "pitch_um": 3.0}, {}, "pitch_um"),
    ("dlp_noise", {"A": 1.0, "B": 32.0}, {"size_mm": (30.0, 10.0)}, "size_mm"),
    ("dlp_noise", {"A": 1.0, "B": 32.0}, {"layers": 0}, "layers"),
    ("polyjet_isotropic", {"m": 1.0, "alpha": 0.5}, {}, "family"),
])
def test_unprintable_parameters_are_refused_by_name(family, params, options, field):
    with pytest.raises(InvalidParameterError) as err:
        make_recipe("dlp", family, params, **options)
    assert err.value.name == field
