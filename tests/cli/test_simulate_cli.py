"""``gamut simulate`` and ``gamut fit`` as a user runs them (subprocesses, real Mitsuba)."""

import json

import numpy as np
import pytest

from gamut.io.brdf_zarr import read_brdf_table
from gamut.simulate.reference import random_cosine_heightfield
from tests.cli.test_cli import run


@pytest.fixture(scope="module")
def heights(tmp_path_factory):
    path = tmp_path_factory.mktemp("hf") / "hf.npy"
    # Beckmann roughness 0.2 on a 5 um grid (heights in um)
    np.save(path, random_cosine_heightfield(0.2, n=128, k_min=4, k_max=8, seed=0) * 5.0)
    return path


@pytest.mark.slow
def test_heightfield_table_then_fit(heights, tmp_path):
    out = tmp_path / "brdf.zarr"
    r = run("simulate", "heightfield", str(heights), "--pitch-um", "5", "--material", "mirror",
            "--theta-i-deg", "0,30,60", "--paths", "200000", "--out", str(out))
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["theta_i_deg"] == [0.0, 30.0, 60.0]
    table = read_brdf_table(out)
    assert table.brdf.shape == (3, 4096)
    assert np.allclose(table.albedo(), 1.0, atol=1e-4)  # a mirror surface keeps all the light
    assert table.attrs["geometry"]["pitch_um"] == 5.0 and table.attrs["paths"] == 200000
    f = run("fit", str(out), "--model", "blinn-phong", "--json")
    assert f.returncode == 0, f.stderr
    fit = json.loads(f.stdout)
    # Beckmann alpha 0.2 corresponds to a Blinn-Phong exponent near 2 / alpha^2 - 2 = 48 (Walter et al. 2007)
    assert 25 < fit["params"]["m"] < 100
    assert fit["params"]["ks"] > 0.8
    text = run("fit", str(out), "--model", "ashikhmin-shirley")
    assert text.returncode == 0 and "relative L1" in text.stdout


def test_domes_table_has_eq1_beside_it(tmp_path):
    out = tmp_path / "domes.zarr"
    r = run("simulate", "domes", "--profile", "polyjet-black", "--ndf", "blinn-phong", "--m", "100", "--alpha", "0.7",
            "--facets", "200", "--theta-i-deg", "0,30", "--paths", "100000", "--out", str(out))
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert len(summary["eq1_relative_l1"]) == 2
    import xarray as xr

    ds = xr.open_zarr(out)
    assert ds["brdf_eq1"].dims == ("wi", "wo")
    # nested attributes are JSON text in the file (so that netCDF export works) and dicts again through read_brdf_table
    assert ds.attrs["profile"] == "polyjet-black" and json.loads(ds.attrs["geometry"])["alpha"] == 0.7
    assert read_brdf_table(out).attrs["geometry"]["alpha"] == 0.7


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--pitch-um", "0"], "--pitch-um"),
        (["--pitch-um", "5", "--material", "gold"], "--material"),
        (["--pitch-um", "5", "--theta-i-deg", "0,90"], "--theta-i-deg"),
        (["--pitch-um", "5", "--paths", "10"], "--paths"),
    ],
)
def test_heightfield_bad_options_exit_2_and_write_nothing(heights, tmp_path, args, option):
    out = tmp_path / "b.zarr"
    r = run("simulate", "heightfield", str(heights), *args, "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.startswith(f"error: {option}:")
    assert not out.exists()


@pytest.mark.parametrize("content", ["rank", "nan"])
def test_bad_height_files_exit_2(tmp_path, content):
    path = tmp_path / "h.npy"
    if content == "rank":
        np.save(path, np.zeros(10))
    else:
        a = np.zeros((8, 8))
        a[3, 3] = np.nan
        np.save(path, a)
    r = run("simulate", "heightfield", str(path), "--pitch-um", "5", "--out", str(tmp_path / "b.zarr"))
    assert r.returncode == 2 and r.stderr.startswith("error: HEIGHTS:")
    assert not (tmp_path / "b.zarr").exists()


@pytest.mark.parametrize(
    ("args", "option"),
    [(["--alpha", "0.95", "--m", "10"], "--alpha"), (["--alpha", "0", "--m", "10"], "--alpha"),
     (["--alpha", "0.5"], "--m"), (["--alpha", "0.5", "--m", "10", "--profile", "dlp"], "--profile"),
     (["--alpha", "0.5", "--m", "10", "--theta-i-deg", "-5"], "--theta-i-deg")],
)
def test_domes_bad_options_exit_2(tmp_path, args, option):
    r = run("simulate", "domes", *args, "--out", str(tmp_path / "d.zarr"))
    assert r.returncode == 2
    assert r.stderr.startswith(f"error: {option}:")
    assert not (tmp_path / "d.zarr").exists()


def test_fit_refuses_a_non_table(tmp_path):
    r = run("fit", str(tmp_path / "none.zarr"))
    assert r.returncode == 2 and "does not exist" in r.stderr


def test_dlp_table_records_the_print(tmp_path):
    out = tmp_path / "dlp.zarr"
    r = run("simulate", "dlp", "--pattern", "ridges", "--pitch-um", "100", "--inclination-deg", "10", "--ideal-printer",
            "--size-mm", "0.6x0.6", "--theta-i-deg", "0", "--paths", "100000", "--bins", "32", "--out", str(out))
    assert r.returncode == 0, r.stderr
    table = read_brdf_table(out)
    assert table.attrs["pattern"] == "ridges" and table.attrs["lens"] == "1x" and table.attrs["sa_um"] > 0
    # labelled as the comparison it is: no printer makes a surface without its ground noise
    assert table.attrs["ideal_printer"] is True and table.attrs["printable"] is False
    # the resin's top interface: about 4 % at normal incidence, nothing below the horizon
    assert table.albedo()[0] == pytest.approx(0.04, abs=0.004)


@pytest.mark.parametrize(
    ("args", "option"),
    [(["--A", "-1", "--B", "32"], "--A"), (["--A", "1", "--B", "0"], "--B"),
     (["--A", "1", "--B", "32", "--size-mm", "30x30"], "--size-mm"), (["--pattern", "waves"], "--pattern"),
     (["--A", "1", "--B", "32", "--lens", "3x"], "--lens")],
)
def test_dlp_bad_options_exit_2(tmp_path, args, option):
    r = run("simulate", "dlp", *args, "--out", str(tmp_path / "d.zarr"))
    assert r.returncode == 2
    assert r.stderr.startswith(f"error: {option}:")
    assert not (tmp_path / "d.zarr").exists()


def test_an_existing_table_is_replaced_but_other_folders_are_refused(heights, tmp_path):
    out = tmp_path / "t.zarr"
    args = ["simulate", "heightfield", str(heights), "--pitch-um", "5", "--theta-i-deg", "0", "--paths", "5000", "--bins", "8"]
    assert run(*args, "--seed", "1", "--out", str(out)).returncode == 0
    r = run(*args, "--seed", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert read_brdf_table(out).attrs["seed"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.zarr"]
    other = tmp_path / "other.zarr"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    r = run(*args, "--out", str(other))
    assert r.returncode == 2 and "not a gamut.brdf/1 table" in r.stderr
    assert (other / "keep.txt").read_text() == "mine"


def test_domes_without_eq1_print_strict_json(tmp_path):
    r = run("simulate", "domes", "--m", "10", "--alpha", "0.5", "--facets", "100", "--theta-i-deg", "0", "--paths", "5000",
            "--bins", "8", "--no-eq1", "--out", str(tmp_path / "d.zarr"))
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert "eq1_relative_l1" not in summary
