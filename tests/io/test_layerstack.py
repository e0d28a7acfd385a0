"""SL1 layer-stack archives: the layout PrusaSlicer writes and UVtools reads."""

import zipfile

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.io.layerstack import LayerStackFormatError, read_sl1, write_sl1
from gamut.io.png import decode_png


def frames(count=5, shape=(40, 64)):
    bulk = np.zeros(shape, dtype=np.uint8)
    bulk[10:30, 20:50] = 255
    top = bulk.copy()
    top[10:30, 20:50] = np.arange(30, dtype=np.uint8)[None, :] * 8
    return [bulk] * (count - 1) + [top], bulk, top


def test_archive_layout_and_round_trip(tmp_path):
    fs, _, top = frames()
    path = tmp_path / "sample.sl1"
    seen = []
    write_sl1(path, fs, pitch_um=7.54, layer_height_um=18.0, job_name="sample", exposure_s=5.0, first_exposure_s=30.0,
              fade_layers=2, notes={"gamut_pattern": "noise"}, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(i, 5) for i in range(1, 6)]
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        assert names[:2] == ["config.ini", "prusaslicer.ini"]
        assert names[2:] == [f"sample{i:05d}.png" for i in range(5)]
        assert all(zf.getinfo(n).compress_type == zipfile.ZIP_STORED for n in names[2:])
        assert decode_png(zf.read("sample00004.png")).pitch_um == 7.54
    arc = read_sl1(path)
    c, s = arc.config, arc.settings
    assert c["action"] == "print" and c["jobDir"] == "sample" and c["numFast"] == "5" and c["numSlow"] == "0"
    assert float(c["layerHeight"]) == 0.018 and float(c["expTime"]) == 5.0 and float(c["expTimeFirst"]) == 30.0
    assert c["numFade"] == "2" and float(c["printTime"]) == pytest.approx(2 * 30 + 3 * 5)
    lit_mm3 = (4 * 600 + np.count_nonzero(top)) * 0.00754**2 * 0.018
    assert float(c["usedMaterial"]) == pytest.approx(lit_mm3 / 1000, rel=1e-5)  # ml
    assert s["printer_technology"] == "SLA" and s["display_pixels_x"] == "64" and s["display_pixels_y"] == "40"
    assert float(s["display_width"]) == pytest.approx(64 * 7.54e-3, rel=1e-5) and s["display_orientation"] == "landscape"
    assert "gamut_pattern=noise" in s["printer_notes"] and "gamut_pitch_um=7.54" in s["printer_notes"]
    assert len(arc.layers) == 5 and arc.pitch_um == 7.54
    assert all(np.array_equal(a, b) for a, b in zip(arc.layers, fs, strict=True))


def test_shared_bulk_frames_are_encoded_once(tmp_path):
    fs, _, _ = frames(30)
    write_sl1(tmp_path / "a.zip", fs, pitch_um=7.54, layer_height_um=18.0)
    with zipfile.ZipFile(tmp_path / "a.zip") as zf:
        bodies = {zf.read(n) for n in zf.namelist() if n.endswith(".png")}
    assert len(bodies) == 2


def test_bad_stacks_are_refused_and_write_nothing(tmp_path):
    fs, _, _ = frames()
    cases = [
        ({"frames": []}, "layers"),
        ({"job_name": "a b"}, "job_name"),
        ({"pitch_um": 0.0}, "pitch_um"),
        ({"fade_layers": 5}, "fade_layers"),
        ({"frames": [*fs[:-1], np.zeros((3, 3), dtype=np.uint8)]}, "frames"),
    ]
    for kwargs, name in cases:
        args = {"frames": fs, "pitch_um": 7.54, "layer_height_um": 18.0, **kwargs}
        with pytest.raises(InvalidParameterError) as exc:
            write_sl1(tmp_path / "x.sl1", args.pop("frames"), **args)
        assert exc.value.name == name
    assert list(tmp_path.iterdir()) == []


def test_reader_refuses_archives_that_are_not_sl1(tmp_path):
    path = tmp_path / "other.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("config.ini", "numFast = 1\n")
    with pytest.raises(LayerStackFormatError, match=r"prusaslicer\.ini"):
        read_sl1(path)


# what PrusaSlicer's SL1 importer reads (src/libslic3r/Format/SL1.cpp: get_raster_params, get_slice_params): without any
# of these it throws "Invalid SL1 file"
IMPORTER_KEYS = ("display_pixels_x", "display_pixels_y", "display_width", "display_height", "display_mirror_x",
                 "display_mirror_y", "display_orientation", "layer_height", "initial_layer_height")


def test_prusaslicer_importer_keys_and_the_true_raster(tmp_path):
    """A full 2560 x 1600 frame at the 1x pitch: the importer's keys are there and describe that raster, not a Prusa SL1's
    1440 x 2560 portrait display; PrusaSlicer's own key names (sla_material_settings_id, expUserProfile)."""
    frame = np.zeros((1600, 2560), dtype=np.uint8)
    frame[700:900, 1200:1400] = 200
    write_sl1(tmp_path / "job.sl1", [frame, frame], pitch_um=7.54, layer_height_um=18.0, material="resin X")
    arc = read_sl1(tmp_path / "job.sl1")
    c, s = arc.config, arc.settings
    assert all(k in s for k in IMPORTER_KEYS)
    assert (int(s["display_pixels_x"]), int(s["display_pixels_y"])) == (2560, 1600)
    assert float(s["display_width"]) == pytest.approx(2560 * 7.54e-3, rel=1e-5)
    assert float(s["display_height"]) == pytest.approx(1600 * 7.54e-3, rel=1e-5)
    assert s["display_orientation"] == "landscape" and s["display_mirror_x"] == "0" and s["display_mirror_y"] == "0"
    assert float(s["initial_layer_height"]) == float(s["layer_height"]) == 0.018
    assert s["sla_material_settings_id"] == c["materialName"] == "resin X" and "material_settings_id" not in s
    assert s["sla_print_settings_id"] == c["printProfile"] and s["printer_settings_id"] == c["printerProfile"]
    assert c["expUserProfile"] == "0"
    assert c["printerModel"] == s["printer_model"] == "gamut-dlp-2560x1600"  # not "SL1": not a Prusa display


def test_two_x_lens_records_its_pitch(tmp_path):
    frame = np.zeros((1600, 2560), dtype=np.uint8)
    write_sl1(tmp_path / "job.sl1", [frame], pitch_um=15.08, layer_height_um=18.0)
    s = read_sl1(tmp_path / "job.sl1").settings
    assert float(s["display_width"]) == pytest.approx(2560 * 15.08e-3, rel=1e-5) and "gamut_pitch_um=15.08" in s["printer_notes"]
