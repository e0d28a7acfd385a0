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
from gamut.recipes import dlp_recipe, make_recipe

SIZE = (0.6, 0.45)  # mm: 80 x 60 pixels at the 1x lens's 7.54 um


def _independent_sa_sq(heights):
    z = np.asarray(heights, float)
    dev = z - z.sum() / z.size
    return np.abs(dev).sum() / z.size, math.sqrt((dev * dev).sum() / z.size)


@pytest.mark.parametrize("ground", [True, False])
def test_predicted_roughness_is_that_of_the_printed_surface(ground):
    recipe = dlp_recipe("dlp_noise", {"A": 1.5, "B": 32.0, "ground": ground}, size_mm=SIZE)
    field = printed_surface(make_pattern("noise", amplitude=1.5, frequency=32.0), DLPPrinter(), SIZE, ground=ground)
    sa, sq = _independent_sa_sq(field.heights_um)
    assert recipe.sa_um == pytest.approx(sa, rel=1e-12)
    assert recipe.sq_um == pytest.approx(sq, rel=1e-12)
    assert 0.0 < recipe.sa_um <= recipe.sq_um <= 18.0 / 2  # Cauchy-Schwarz; heights lie in [0, tau]
    lo, hi = recipe.height_range_um
    assert 0.0 <= lo < hi <= 18.0
    assert recipe.to_dict()["predicted"]["sa_um"] == recipe.sa_um and recipe.ground is ground


def test_ground_noise_roughens_the_print():
    rough = dlp_recipe("dlp_sinusoid", {"lambda_u_um": 120.0, "lambda_v_um": 90.0}, size_mm=SIZE)
    smooth = dlp_recipe("dlp_sinusoid", {"lambda_u_um": 120.0, "lambda_v_um": 90.0, "ground": False}, size_mm=SIZE)
    assert rough.ground and not smooth.ground
    assert rough.sq_um != smooth.sq_um


def test_flat_pattern_predicts_zero_roughness():
    recipe = dlp_recipe("dlp_noise", {"A": 0.0, "B": 32.0, "ground": False}, size_mm=SIZE)
    # A = 0: I = 1/2 everywhere, one grey level, one cured height
    assert recipe.sa_um == pytest.approx(0.0, abs=1e-12)
    assert recipe.sq_um == pytest.approx(0.0, abs=1e-12)
    lo, hi = recipe.height_range_um
    assert hi - lo < 1e-12 and lo == pytest.approx(9.0, abs=18.0 / 255)  # half a layer, within a grey step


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
    # ridges of height (P/2) tan theta; a triangle wave's Sq is h / sqrt(12) without ground noise
    flat = make_recipe("dlp", "dlp_ridges", {"pitch_um": 60.0, "inclination_deg": 20.0, "ground": False},
                       size_mm=SIZE)
    h = 30.0 * math.tan(math.radians(20.0))
    assert flat.sq_um == pytest.approx(h / math.sqrt(12.0), rel=0.05)  # 8 pixels per period, 8-bit grey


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
    ("dlp_noise", {"A": 1.0, "B": 32.0, "ground": "yes"}, {}, "ground"),
    ("dlp_noise", {"A": 1.0, "B": 32.0, "pitch_um": 3.0}, {}, "pitch_um"),
    ("dlp_noise", {"A": 1.0, "B": 32.0}, {"size_mm": (30.0, 10.0)}, "size_mm"),
    ("dlp_noise", {"A": 1.0, "B": 32.0}, {"layers": 0}, "layers"),
    ("polyjet_isotropic", {"m": 1.0, "alpha": 0.5}, {}, "family"),
])
def test_unprintable_parameters_are_refused_by_name(family, params, options, field):
    with pytest.raises(InvalidParameterError) as err:
        make_recipe("dlp", family, params, **options)
    assert err.value.name == field
