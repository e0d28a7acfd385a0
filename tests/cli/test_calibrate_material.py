"""``gamut calibrate material`` as a user runs it: measured samples in, a material file out (subprocesses)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from gamut.io.merl import write_merl
from gamut.simulate.material_fit import sample_directions
from gamut.simulate.materials import Material, blinn_phong
from tests.cli.test_cli import run

#: a glossy black plastic like the paper's VeroBlack+: 1 % diffuse, a sharp and a broad lobe
KD, LOBES = 0.01, [(0.04, 3000.0), (0.02, 150.0)]
NOISE = 0.03  # lognormal, like a goniometer's 3 % repeatability


def _angles(w):
    return np.degrees(np.arccos(np.clip(w[:, 2], -1, 1))), np.degrees(np.arctan2(w[:, 1], w[:, 0]))


def write_csv(path, material: Material, noise: float = NOISE, seed: int = 0):
    wi, wo = sample_directions()
    value = material.eval(wi, wo) * np.exp(np.random.default_rng(seed).normal(0.0, noise, len(wi)))
    (ti, pi), (to, po) = _angles(wi), _angles(wo)
    rows = ["theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value"]
    rows += [",".join(repr(float(x)) for x in row) for row in zip(ti, pi, to, po, value, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return len(value)


def test_csv_samples_give_back_the_material_they_were_made_from(tmp_path):
    samples, out = tmp_path / "veroblack.csv", tmp_path / "dome.json"
    n = write_csv(samples, blinn_phong(KD, LOBES))
    r = run("calibrate", "material", str(samples), "--lobes", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    assert json.loads(r.stdout) == {k: m[k] for k in ("name", "kd", "lobes", "rms_log_error", "samples")}
    assert m["name"] == "veroblack" and m["samples"] == n
    assert m["kd"] == pytest.approx(KD, rel=0.05)
    for (ks, e), (ks0, e0) in zip(m["lobes"], LOBES, strict=True):
        assert ks == pytest.approx(ks0, rel=0.05) and e == pytest.approx(e0, rel=0.05)
    # the residual of a right model is the noise: RMS of the log noise is its sigma
    assert m["rms_log_error"] == pytest.approx(NOISE, rel=0.15)
    prov = m["provenance"]
    assert prov["sha256"] == hashlib.sha256(samples.read_bytes()).hexdigest() and prov["source"] == "veroblack.csv"
    assert prov["measured"] is True and "ln(" in prov["fit_metric"] and prov["format"] == "csv" and prov["date"]
    Material.from_dict({k: m[k] for k in ("name", "kd", "lobes")})  # a valid, energy-conserving material


def test_merl_file_in_the_database_layout_gives_back_its_material(tmp_path):
    kd, lobes = 0.05, [(0.05, 300.0), (0.03, 20.0)]
    mat = blinn_phong(kd, lobes)
    path = write_merl(tmp_path / "grey-plastic.binary", lambda wi, wo: np.repeat(mat.eval(wi, wo)[:, None], 3, axis=1))
    out = tmp_path / "m.json"
    r = run("calibrate", "material", str(path), "--out", str(out), "--name", "grey")
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    assert m["name"] == "grey" and m["provenance"]["format"] == "merl" and m["provenance"]["channel"] == "luminance"
    # nearest-cell lookup of the MERL table is the only error: a few per cent
    assert m["kd"] == pytest.approx(kd, rel=0.03)
    for (ks, e), (ks0, e0) in zip(m["lobes"], lobes, strict=True):
        assert ks == pytest.approx(ks0, rel=0.05) and e == pytest.approx(e0, rel=0.05)
    assert m["rms_log_error"] < 0.05 and m["samples"] > 2000


def test_rgl_file_gives_back_its_material(tmp_path):
    from gamut.io.rgl import write_rgl_bsdf

    mat = blinn_phong(0.1, [(0.2, 100.0), (0.05, 8.0)])
    path = write_rgl_bsdf(tmp_path / "plastic.bsdf", lambda wi, wo: np.repeat(mat.eval(wi, wo)[:, None], 3, axis=1),
                          alpha=0.2, resolution=64)
    out = tmp_path / "m.json"
    r = run("calibrate", "material", str(path), "--out", str(out), "--channel", "green")
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    assert m["provenance"]["format"] == "rgl" and m["provenance"]["channel"] == "green"
    # the file's bilinear interpolation on its warped grid is the error: a few per cent, most on the broad lobe
    assert m["kd"] == pytest.approx(0.1, rel=0.05)
    assert m["lobes"][0] == pytest.approx([0.2, 100.0], rel=0.03)
    assert m["lobes"][1] == pytest.approx([0.05, 8.0], rel=0.15)


def test_one_lobe_fit_of_one_lobe_data(tmp_path):
    samples, out = tmp_path / "s.csv", tmp_path / "m.json"
    write_csv(samples, blinn_phong(0.2, [(0.3, 60.0)]), noise=0.0)
    r = run("calibrate", "material", str(samples), "--lobes", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    assert len(m["lobes"]) == 1
    assert m["kd"] == pytest.approx(0.2, rel=1e-3) and m["lobes"][0] == pytest.approx([0.3, 60.0], rel=1e-3)
    assert m["rms_log_error"] < 1e-4


@pytest.mark.parametrize(("content", "args", "option"), [
    ("theta_i_deg,phi_i_deg,theta_o_deg,value\n10,0,10,1\n", (), "SAMPLES"),  # a column missing
    ("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value\n10,0,10,180,-1\n", (), "SAMPLES"),  # negative BRDF
    ("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value\n95,0,10,180,1\n", (), "SAMPLES"),  # below the horizon
    ("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value\n10,0,x,180,1\n", (), "SAMPLES"),  # not a number
    ("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value\n10,0,10,180,1\n", (), "SAMPLES"),  # too few samples
    ("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value\n10,0,10,180,1\n", ("--lobes", "3"), "--lobes"),
    ("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value\n10,0,10,180,1\n", ("--channel", "uv"), "--channel"),
])
def test_bad_input_exits_2_naming_the_option_and_writes_nothing(tmp_path, content, args, option):
    samples, out = tmp_path / "s.csv", tmp_path / "m.json"
    samples.write_text(content)
    r = run("calibrate", "material", str(samples), "--out", str(out), *args)
    assert r.returncode == 2
    assert r.stderr.startswith(f"error: {option}: ")
    assert not out.exists()


def test_bad_files_exit_2(tmp_path):
    out = tmp_path / "m.json"
    other = tmp_path / "s.txt"
    other.write_text("1,2,3\n")
    cases = [(str(other), "--out", str(out), "SAMPLES"), (str(tmp_path / "absent.csv"), "--out", str(out), "SAMPLES"),
             (str(other), "--out", str(tmp_path / "m.yaml"), "--out")]
    (tmp_path / "bad.binary").write_bytes(b"\x00" * 40)
    cases.append((str(tmp_path / "bad.binary"), "--out", str(out), "SAMPLES"))
    for samples, flag, target, option in cases:
        r = run("calibrate", "material", samples, flag, target)
        assert r.returncode == 2, (samples, r.stderr)
        assert r.stderr.startswith(f"error: {option}: "), r.stderr
    assert not out.exists()
