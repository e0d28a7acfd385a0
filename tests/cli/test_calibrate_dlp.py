"""``gamut calibrate dlp``: profiles fitted to a gradient print and to measured roughness; refusals exit 2."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from gamut.cli.main import app
from gamut.dlp import DLPPrinter
from gamut.dlp.calibrate import LUONGO2020_TABLE1
from gamut.profiles import load_profile

runner = CliRunner()


def calibrate(*args):
    return runner.invoke(app, ["calibrate", "dlp", *args])


LEVELS = np.linspace(0.0, 1.0, 26)


def write_gradient(path, rng, law=(16.0, 11.5, -0.02), sigma_um=0.25, levels=LEVELS):
    printer = DLPPrinter(alpha_um=law[0], beta_um=law[1], gamma=law[2])
    h = np.asarray(printer.cure_height(levels)) * 18.0
    h = np.where(h > 0, np.maximum(h + rng.normal(0, sigma_um, h.size), 1e-3), 0.0)
    path.write_text("grey,height_um\n" + "".join(f"{float(g)!r},{float(v)!r}\n" for g, v in zip(levels, h, strict=True)))
    return path


def test_gradient_fit_writes_a_loadable_profile_whose_intervals_cover_the_truth(tmp_path):
    grad = write_gradient(tmp_path / "g.csv", np.random.default_rng(4))
    out = tmp_path / "lab-dlp.json"
    r = calibrate("--gradient", str(grad), "--out", str(out))
    assert r.exit_code == 0, r.output
    profile = load_profile(str(out))
    assert profile.printer == "dlp" and profile.name == "lab-dlp"
    printer = DLPPrinter.from_profile(profile.dlp)
    prov = profile.section_provenance("dlp")
    for key, truth in (("alpha_um", 16.0), ("beta_um", 11.5), ("gamma", -0.02)):
        lo, hi = prov["ci95"][key]
        assert lo <= truth <= hi and lo <= getattr(printer, key) <= hi
    assert prov["measured"] is True and len(prov["residuals"]) == 26 and len(prov["sha256"]) == 64
    # the rest of the base profile is kept
    shipped = load_profile("dlp")
    assert (profile.dlp["step_gain"], profile.dlp["ground_scale"]) == (shipped.dlp["step_gain"], shipped.dlp["ground_scale"])
    assert profile.raw_materials == shipped.raw_materials


def test_roughness_and_gradient_together(tmp_path):
    grad = write_gradient(tmp_path / "g.csv", np.random.default_rng(5), law=(17.71, 10.24, -0.01))
    rough = tmp_path / "r.csv"
    rough.write_text("A,B,sa_um,sq_um\n" + "".join(f"{a},{b},{sa},{sq}\n" for a, b, sa, sq in LUONGO2020_TABLE1))
    out = tmp_path / "both.json"
    r = calibrate("--roughness", str(rough), "--gradient", str(grad), "--base-profile", "dlp", "--out", str(out))
    assert r.exit_code == 0, r.output
    profile = load_profile(str(out))
    surface = profile.section_provenance("dlp.surface")
    assert [row["A"] for row in surface["residuals"]] == [c[0] for c in LUONGO2020_TABLE1]
    assert all(abs(row["residual_sq"]) < 0.2 for row in surface["residuals"])
    k, s = profile.dlp["step_gain"], profile.dlp["ground_scale"]
    shipped = load_profile("dlp").dlp
    assert k == pytest.approx(shipped["step_gain"], abs=3 * surface["stderr"]["step_gain"])
    assert s == pytest.approx(shipped["ground_scale"], abs=3 * surface["stderr"]["ground_scale"])
    assert json.loads(r.stdout)["surface"]["step_gain"] == k


@pytest.mark.parametrize(
    ("text", "option", "words"),
    [
        ("grey,height\n0.5,3\n", "--gradient", "lacks height_um"),
        ("grey,height_um\n0.2,1\n0.5,11\n1.0,17.8\n", "--gradient", "at least 4"),
        ("grey,height_um\n0.2,0\n0.5,0\n1.0,0\n", "--gradient", "no level grew"),
        ("grey,height_um\n0.2,1\n0.4,nan\n0.6,12\n0.8,15\n1.0,17.8\n", "--gradient", "finite"),
        ("grey,height_um\n0.2,1\n0.4,abc\n", "--gradient", "must be numbers"),
        ("grey,height_um\n", "--gradient", "no rows"),
    ],
)
def test_bad_gradient_files_exit_2_naming_the_option(tmp_path, text, option, words):
    path = tmp_path / "g.csv"
    path.write_text(text)
    out = tmp_path / "o.json"
    r = calibrate(option, str(path), "--out", str(out))
    assert r.exit_code == 2 and r.stderr.startswith(f"error: {option}:") and words in r.stderr, r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "option"),
    [
        ([], "--roughness"),  # nothing to calibrate
        (["--roughness", "missing.csv"], "--roughness"),
        (["--gradient", "G", "--base-profile", "polyjet-black"], "--base-profile"),
        (["--gradient", "G", "--base-profile", "no-such-profile"], "--base-profile"),
        (["--gradient", "G", "--name", "bad name!"], "--name"),
    ],
)
def test_bad_options_exit_2(tmp_path, args, option):
    grad = write_gradient(tmp_path / "g.csv", np.random.default_rng(1))
    args = [str(grad) if a == "G" else str(tmp_path / a) if a.endswith(".csv") else a for a in args]
    r = calibrate(*args, "--out", str(tmp_path / "o.json"))
    assert r.exit_code == 2 and r.stderr.startswith(f"error: {option}:"), r.stderr
    r = calibrate("--gradient", str(grad), "--out", str(tmp_path / "o.txt"))
    assert r.exit_code == 2 and r.stderr.startswith("error: --out:")


def test_bad_roughness_rows_exit_2(tmp_path):
    rough = tmp_path / "r.csv"
    rough.write_text("A,B,sa_um,sq_um\n1,16,3.0,2.0\n2,32,4.0,5.0\n")  # Sq < Sa in the first row
    r = calibrate("--roughness", str(rough), "--out", str(tmp_path / "o.json"))
    assert r.exit_code == 2 and r.stderr.startswith("error: --roughness:") and "Sq" in r.stderr
