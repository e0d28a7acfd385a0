"""``gamut dlp pattern`` and ``gamut dlp stack``, run as a user runs them (a subprocess)."""

import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from gamut.dlp import DLPPrinter, make_pattern, printed_surface
from gamut.dlp.roughness import sa_um, sq_um
from gamut.io.layerstack import read_sl1
from gamut.io.png import read_png
from gamut.profiles import load_profile

GAMUT = shutil.which("gamut") or str(Path(sys.executable).with_name("gamut"))


def run(*args, cwd=None):
    return subprocess.run([GAMUT, "dlp", *args], capture_output=True, text=True, cwd=cwd, timeout=300, check=False)


def test_noise_pattern_writes_heights_layer_image_and_report(tmp_path):
    hf, png, rep = tmp_path / "hf.npy", tmp_path / "layer.png", tmp_path / "r.json"
    r = run("pattern", "--pattern", "noise", "--A", "0.625", "--B", "32", "--size-mm", "2x2", "--lens", "1x",
            "--out-heights", str(hf), "--out-png", str(png), "--report", str(rep))
    assert r.returncode == 0, r.stderr
    report = json.loads(rep.read_text())
    assert json.loads(r.stdout) == report
    for key in ("pitch_um", "shape", "sa_um", "sq_um", "pattern", "seconds"):
        assert key in report
    heights = np.load(hf)
    assert report["pitch_um"] == 7.54 and report["pattern"] == "noise" and report["ground"] is True
    assert list(heights.shape) == report["shape"] == [265, 265]  # round(2000 / 7.54)
    assert report["sa_um"] == pytest.approx(sa_um(heights)) and report["sq_um"] == pytest.approx(sq_um(heights))
    # the printer of the shipped dlp profile (calibrated to Luongo et al. 2020 Table 1) printed it
    calibrated = DLPPrinter.from_profile(load_profile("dlp").dlp)
    assert report["profile"] == "dlp" and report["step_gain"] == calibrated.step_gain > 0
    expected = printed_surface(make_pattern("noise", amplitude=0.625, frequency=32.0), calibrated, (2.0, 2.0)).heights_um
    assert np.allclose(heights, expected, atol=1e-9)
    image = read_png(png)
    assert image.values.shape == (265, 265) and image.pitch_um == 7.54
    assert float(image.text["width_mm"]) == pytest.approx(265 * 7.54e-3) and image.text["pattern"] == "noise"


def test_no_ground_is_smoother_and_2x_lens_doubles_the_pitch(tmp_path):
    reports = {}
    for name, extra in (("ground", []), ("no_ground", ["--no-ground"]), ("lens2", ["--lens", "2x"])):
        r = run("pattern", "--pattern", "noise", "--A", "0.2", "--B", "32", "--size-mm", "1x1", *extra)
        assert r.returncode == 0, r.stderr
        reports[name] = json.loads(r.stdout)
    assert reports["no_ground"]["sa_um"] < 0.5 * reports["ground"]["sa_um"]
    assert reports["lens2"]["pitch_um"] == 15.08 and reports["lens2"]["shape"] == [66, 66]


def published_profile(tmp_path):
    """A profile file with the published surface model (no over-shoot, the published ground noise)."""
    data = load_profile("dlp").to_dict()
    data["name"] = "dlp-published"
    data["dlp"].update(step_gain=0.0, ground_scale=1.0)
    path = tmp_path / "dlp-published.json"
    path.write_text(json.dumps(data))
    return str(path)


def test_sinusoid_and_ridges(tmp_path):
    hf = tmp_path / "s.npy"
    published = published_profile(tmp_path)
    r = run("pattern", "--pattern", "sinusoid", "--lambda-u-um", "150", "--lambda-v-um", "50", "--size-mm", "1.5x1.5",
            "--no-ground", "--out-heights", str(hf), "--profile", published)
    assert r.returncode == 0, r.stderr
    h = np.load(hf)
    spec = np.abs(np.fft.rfft2(h - h.mean()))
    ky, kx = np.unravel_index(np.argmax(spec), spec.shape)
    assert abs(np.fft.rfftfreq(h.shape[1], 7.54)[kx] - 1 / 150) < 1 / (h.shape[1] * 7.54)
    assert abs(abs(np.fft.fftfreq(h.shape[0], 7.54)[ky]) - 1 / 50) < 1 / (h.shape[0] * 7.54)
    r = run("pattern", "--pattern", "ridges", "--pitch-um", "100", "--inclination-deg", "10", "--orientation-deg", "0",
            "--size-mm", "1x1", "--no-ground", "--supersample", "2", "--profile", published)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["profile"] == "dlp-published" and rep["step_gain"] == 0.0
    assert rep["params"] == {"pitch_um": 100.0, "inclination_deg": pytest.approx(10.0), "orientation_deg": 0.0}
    assert rep["sample_um"] == pytest.approx(3.77) and rep["max_um"] - rep["min_um"] == pytest.approx(
        50 * math.tan(math.radians(10)), rel=0.05)


def test_stack_writes_an_sl1_archive(tmp_path):
    out = tmp_path / "sample.zip"
    r = run("stack", "--pattern", "noise", "--A", "0.625", "--B", "32", "--size-mm", "10x10", "--layers", "3",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["layers"] == 3 and rep["footprint_px"] == [1326, 1326] and rep["format"] == "sl1"
    arc = read_sl1(out)
    assert arc.config["jobDir"] == "sample" and arc.config["numFast"] == "3" and float(arc.config["layerHeight"]) == 0.018
    assert arc.settings["display_pixels_x"] == "2560" and arc.settings["display_pixels_y"] == "1600"
    col, row = rep["offset_px"]
    assert all(layer.shape == (1600, 2560) for layer in arc.layers)
    assert np.all(arc.layers[0][row:row + 1326, col:col + 1326] == 255) and np.count_nonzero(arc.layers[1]) == 1326**2
    top = arc.layers[2][row:row + 1326, col:col + 1326]
    assert 50 < top.mean() < 230 and len(np.unique(top)) > 50  # the greyscale pattern
    with zipfile.ZipFile(out) as zf:
        assert sorted(zf.namelist()) == ["config.ini", "prusaslicer.ini", "sample00000.png", "sample00001.png", "sample00002.png"]


NOISE = ["--pattern", "noise", "--A", "0.5", "--B", "32"]
BAD = [
    (["pattern", "--pattern", "noise", "--A", "-0.1", "--B", "32"], "--A"),
    (["pattern", "--pattern", "noise", "--A", "0.5", "--B", "0"], "--B"),
    (["pattern", "--pattern", "noise", "--A", "0.5"], "--B"),
    (["pattern", *NOISE, "--size-mm", "20x5"], "--size-mm"),
    (["pattern", *NOISE, "--size-mm", "two"], "--size-mm"),
    (["pattern", "--pattern", "waves"], "--pattern"),
    (["pattern", *NOISE, "--lens", "3x"], "--lens"),
    (["pattern", "--pattern", "ridges", "--pitch-um", "100", "--inclination-deg", "40"], "--inclination-deg"),
    (["pattern", *NOISE, "--out-png", "{tmp}/no/such/layer.png"], "--out-png"),
    (["pattern", *NOISE, "--out-heights", "{tmp}/hf.txt"], "--out-heights"),
    (["stack", *NOISE, "--layers", "0", "--out", "{tmp}/s.zip"], "--layers"),
    (["stack", *NOISE, "--size-mm", "10x13", "--out", "{tmp}/s.zip"], "--size-mm"),
    (["stack", *NOISE, "--out", "{tmp}/s.stl"], "--out"),
    (["pattern", *NOISE, "--profile", "polyjet-black"], "--profile"),
    (["pattern", *NOISE, "--profile", "{tmp}/missing.json"], "--profile"),
]


@pytest.mark.parametrize(("args", "option"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_exits_2_names_the_option_and_writes_nothing(tmp_path, args, option):
    before = sorted(os.listdir(tmp_path))
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if args[0] == "pattern":
        args += ["--report", str(tmp_path / "r.json")]
        if "--out-png" not in args:
            args += ["--out-png", str(tmp_path / "layer.png")]
    r = run(*args)
    assert r.returncode == 2
    assert option in r.stderr
    assert r.stdout == ""
    assert sorted(os.listdir(tmp_path)) == before
