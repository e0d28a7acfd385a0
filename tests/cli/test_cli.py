"""The ``gamut`` console script, run as a user runs it (a subprocess)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gamut.io import read_3mf, read_stl

GAMUT = shutil.which("gamut") or str(Path(sys.executable).with_name("gamut"))


def run(*args, cwd=None):
    return subprocess.run([GAMUT, *args], capture_output=True, text=True, cwd=cwd, timeout=300, check=False)


def test_blinn_phong_stl_with_report_and_table(tmp_path):
    out, rep, tab = tmp_path / "dome.stl", tmp_path / "dome.json", tmp_path / "facets.csv"
    r = run("dome", "--ndf", "blinn-phong", "--m", "100", "--facets", "1000", "--radius-mm", "2",
            "--out", str(out), "--report", str(rep), "--table", str(tab))
    assert r.returncode == 0, r.stderr
    report = json.loads(rep.read_text())
    assert json.loads(r.stdout) == report
    for key in ("facets", "requested_facets", "area_cv", "ks_cos_theta", "ks_phi", "radius_mm", "height_mm", "seconds"):
        assert key in report
    assert report["facets"] == report["requested_facets"] == 1000
    assert report["area_cv"] <= 0.01 and report["ks_cos_theta"] <= 0.03 and report["ks_phi"] is None
    assert report["radius_mm"] == pytest.approx(2.0) and report["watertight"] is True
    corners, _ = read_stl(out)
    assert corners[..., 2].max() == pytest.approx(report["height_mm"], rel=1e-6)
    rows = tab.read_text().splitlines()
    assert rows[0] == "facet,nx,ny,nz,area_mm2" and len(rows) == 1001
    areas = np.array([float(r.split(",")[4]) for r in rows[1:]])
    assert areas.std() / areas.mean() == pytest.approx(report["area_cv"], abs=1e-9)


def test_anisotropic_3mf(tmp_path):
    out, rep = tmp_path / "dome.3mf", tmp_path / "dome.json"
    r = run("dome", "--ndf", "ashikhmin-shirley", "--nu", "20", "--nv", "400", "--facets", "1000",
            "--radius-mm", "2", "--out", str(out), "--report", str(rep))
    assert r.returncode == 0, r.stderr
    report = json.loads(rep.read_text())
    assert report["ks_phi"] <= 0.03 and report["ks_cos_theta"] <= 0.03 and report["area_cv"] <= 0.01
    v, _t, unit = read_3mf(out)
    assert unit == "millimeter" and v[:, 2].min() == 0.0


BAD = [
    (["--m", "0"], "--m"),
    (["--m", "-3"], "--m"),
    (["--ndf", "ashikhmin-shirley", "--nu", "-1", "--nv", "10"], "--nu"),
    (["--ndf", "ashikhmin-shirley", "--nu", "10", "--nv", "-0.5"], "--nv"),
    (["--ndf", "ashikhmin-shirley", "--nu", "10"], "--nv"),
    (["--m", "10", "--facets", "7"], "--facets"),
    (["--ndf", "ggx", "--m", "10"], "--ndf"),
    (["--m", "10", "--radius-mm", "0"], "--radius-mm"),
    (["--m", "10", "--out", "{tmp}/no/such/dir/dome.stl"], "--out"),
    (["--m", "10", "--out", "{tmp}/dome.obj"], "--out"),
    (["--m", "10", "--out", "{tmp}"], "--out"),
    (["--m", "10", "--report", "{tmp}/blocker/r.json"], "--report"),
    (["--m", "ten"], "--m"),
    (["--m", "10", "--facets", "many"], "--facets"),
]


@pytest.mark.parametrize(("args", "option"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_exits_2_names_the_option_and_writes_nothing(tmp_path, args, option):
    (tmp_path / "blocker").write_text("a file where a folder should be")
    before = sorted(os.listdir(tmp_path))
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "dome.stl")]
    r = run("dome", *args)
    assert r.returncode == 2
    assert option in r.stderr
    ours = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    if ours:  # our own checks: exactly one line
        assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == before  # nothing written, no temporary files left


def test_demo_writes_meshes_and_table(tmp_path):
    r = run("demo", "--out", str(tmp_path / "out"), "--facets", "200")
    assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "demo.json" in files and sum(f.endswith(".stl") for f in files) == 5 and sum(f.endswith(".3mf") for f in files) == 5
    reports = json.loads((tmp_path / "out" / "demo.json").read_text())
    assert all(rep["area_cv"] < 0.01 and rep["watertight"] for rep in reports)
    assert "blinn-phong" in r.stdout


def test_version_and_help():
    assert run("--version").stdout.strip()
    r = run("dome", "--help")
    assert r.returncode == 0 and "--radius-mm" in r.stdout
