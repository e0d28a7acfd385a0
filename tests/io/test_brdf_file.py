"""read_brdf: the format told by content, bytes and paths read alike, luminance broadcast and NaN-free, MERL cells
filled, and every hostile file (overflowing extents, empty axes, non-finite or unphysical values, wrong sizes)
refused as InvalidParameterError("file") naming the file, promptly and in memory bounded by the file's size."""

import struct
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gamut.errors import InvalidParameterError
from gamut.io import BRDFFile, read_brdf
from gamut.io.brdf_zarr import FormatError
from gamut.io.merl import MAX_MERL_BRDF, MERL_SCALE, MerlBRDF, fill_missing_merl, merl_cell_directions, read_merl, write_merl
from gamut.io.rgl import read_rgl_bsdf, write_rgl_bsdf
from gamut.io.tensor_file import read_tensor_file, tensor_file_from_bytes, write_tensor_file

KD = np.array([0.6, 0.4, 0.2])
Y709 = np.array([0.2126, 0.7152, 0.0722])
MERL_BYTES = 12 + 3 * 90 * 90 * 180 * 8


def lambert(wi, wo):
    return np.tile(KD / np.pi, (len(wi), 1))


def lobe(wi, wo):
    """A Blinn-Phong-like lobe plus Lambert, RGB [1/sr]."""
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    v = KD / np.pi + 2.0 * np.clip(h[:, 2:], 0, 1) ** 50
    return v


def directions(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def random_pairs(seed, n, max_deg=75.0):
    rng = np.random.default_rng(seed)
    wi = directions(np.radians(rng.uniform(0, max_deg, n)), rng.uniform(-np.pi, np.pi, n))
    wo = directions(np.radians(rng.uniform(0, max_deg, n)), rng.uniform(-np.pi, np.pi, n))
    return wi, wo


@pytest.fixture(scope="module")
def merl_path(tmp_path_factory):
    return write_merl(tmp_path_factory.mktemp("merl") / "glossy.binary", lobe)  # cells below the horizon: missing


@pytest.fixture(scope="module")
def rgl_path(tmp_path_factory):
    return write_rgl_bsdf(tmp_path_factory.mktemp("rgl") / "matte.bsdf", lambert, theta_i=np.radians(np.arange(0, 81, 10)),
                          resolution=16, vndf_resolution=32, description="  a matte test material \n")


@pytest.fixture(scope="module")
def rgl_fields(rgl_path):
    return read_tensor_file(rgl_path)


def rgl_bytes(tmp_path, fields):
    return write_tensor_file(tmp_path / "t.bsdf", fields).read_bytes()


def refused(source, match, name="upload.bin"):
    """read_brdf refuses ``source``: InvalidParameterError for "file", naming ``name``, the message matching."""
    with pytest.raises(InvalidParameterError, match=match) as info:
        read_brdf(source, name=name)
    assert info.value.name == "file" and name in info.value.message
    return info.value.message


# --- the front door ----------------------------------------------------------------------------------------------

def test_bytes_and_path_read_alike(merl_path, rgl_path):
    wi, wo = random_pairs(0, 3000)
    for path, fmt in ((merl_path, "merl"), (rgl_path, "rgl")):
        from_path, from_bytes = read_brdf(path), read_brdf(path.read_bytes(), name=path.name)
        assert isinstance(from_path, BRDFFile) and from_path.format == from_bytes.format == fmt
        assert from_path.name == from_bytes.name and from_path.missing_fraction == from_bytes.missing_fraction
        assert np.array_equal(from_path.luminance(wi, wo), from_bytes.luminance(wi, wo))
        assert np.array_equal(read_brdf(str(path)).luminance(wi, wo), from_path.luminance(wi, wo))  # a str is a path


def test_the_format_is_told_by_content_not_by_name(merl_path, rgl_path):
    assert read_brdf(merl_path.read_bytes(), name="looks-like.bsdf").format == "merl"
    assert read_brdf(bytearray(rgl_path.read_bytes()), name="looks-like.binary").format == "rgl"
    assert read_brdf(memoryview(merl_path.read_bytes())).format == "merl"


def test_names(merl_path, rgl_path):
    assert read_brdf(merl_path).name == "glossy"  # the path's stem
    assert read_brdf(merl_path, name="chrome.binary").name == "chrome"  # the caller's name wins
    assert read_brdf(merl_path.read_bytes()).name == ""
    assert read_brdf(rgl_path, name="x.bsdf").name == "a matte test material"  # the description, stripped
    long = "n" * 1000
    assert read_brdf(merl_path.read_bytes(), name=long + ".binary").name == "n" * 200


def test_merl_luminance_is_the_rec709_luminance_of_the_table(merl_path):
    f = read_brdf(merl_path)
    wi, wo = random_pairs(1, 2000, max_deg=60.0)  # cell centres above the horizon: no filled cells
    expected = lobe(wi, wo) @ Y709
    got = f.luminance(wi, wo)
    # nearest cell, no interpolation: the lobe (exponent 50) varies within a cell; the Lambert part is exact
    assert np.allclose(got, expected, rtol=0.2, atol=1e-3)
    assert np.array_equal(got, read_merl(merl_path).luminance(wi, wo))


def test_rgl_luminance_reproduces_lambert(rgl_path):
    f = read_brdf(rgl_path)
    wi, wo = random_pairs(2, 500, max_deg=60.0)
    assert np.allclose(f.luminance(wi, wo), KD @ Y709 / np.pi, rtol=0.06)  # bilinear on a 16 x 16 grid
    assert np.array_equal(f.luminance(wi, wo), read_rgl_bsdf(rgl_path).luminance(wi, wo))


def test_luminance_broadcasts_and_is_nan_free(merl_path, rgl_path):
    wi = directions(np.radians(30.0), 0.5)  # (3,)
    theta, phi = np.meshgrid(np.radians(np.linspace(0, 89, 6)), np.linspace(-np.pi, np.pi, 5), indexing="ij")
    wo = directions(theta, phi)  # (6, 5, 3)
    for path in (merl_path, rgl_path):
        f = read_brdf(path)
        got = f.luminance(wi, wo)
        assert got.shape == (6, 5)
        assert np.array_equal(got, f.luminance(np.broadcast_to(wi, wo.shape).reshape(-1, 3), wo.reshape(-1, 3)).reshape(6, 5))
        below = f.luminance(wi, wo * [1, 1, -1])
        assert np.all(below == 0)
        odd = f.luminance(np.array([[0.0, 0.0, 0.0], [np.nan, 0, 1]]), np.array([[0.0, 0.0, 1.0], [0, 0, 1]]))
        assert np.all(np.isfinite(odd))
    with pytest.raises(InvalidParameterError, match="length 3"):
        read_brdf(merl_path).luminance(np.zeros((4, 2)), np.zeros((4, 3)))


def test_missing_merl_cells_are_filled_from_smaller_theta_d(merl_path):
    raw = np.frombuffer(merl_path.read_bytes(), "<f8", offset=12).reshape(3, 90, 90, 180).copy()
    raw[:, 10, 60:, 20] = -1.0  # grazing difference angles missing for one (theta_h, phi_d) above the horizon
    data = merl_path.read_bytes()[:12] + raw.tobytes()
    f = read_brdf(data, name="holes.binary")
    read = read_merl(merl_path).table
    assert f.missing_fraction == pytest.approx(np.mean(np.any(raw < 0, axis=0)))
    assert f.missing_fraction > read_brdf(merl_path).missing_fraction > 0
    table = f.brdf.table
    assert not np.any(np.isnan(table))
    np.testing.assert_array_equal(table[:, 10, 60:, 20], np.repeat(read[:, 10, 59:60, 20], 30, axis=1))
    wi, wo = merl_cell_directions()
    got = f.luminance(wi[10, 75, 20], wo[10, 75, 20])
    assert got == pytest.approx(read[:, 10, 59, 20] @ Y709, rel=1e-12)


def test_fill_missing_merl():
    table = np.arange(3 * 90 * 90 * 180, dtype=float).reshape(3, 90, 90, 180)
    table[:, 5, 80:, 7] = np.nan  # grazing difference angles missing for one (theta_h, phi_d)
    table[1, 6, :, 9] = np.nan  # a whole theta_d row missing in one channel: nothing to fill from
    table[2, 7, 0, 3] = np.nan  # the first theta_d missing: nothing smaller to fill from
    filled = fill_missing_merl(table)
    np.testing.assert_array_equal(filled[:, 5, 80:, 7], np.repeat(table[:, 5, 79:80, 7], 10, axis=1))
    assert np.all(filled[1, 6, :, 9] == 0.0) and filled[2, 7, 0, 3] == 0.0
    ok = ~np.isnan(table)
    np.testing.assert_array_equal(filled[ok], table[ok])
    with pytest.raises(InvalidParameterError, match="shape"):
        fill_missing_merl(np.zeros((3, 90, 90)))


# --- hostile files -----------------------------------------------------------------------------------------------

def tensor_with_extents(extents, dtype_code=10, payload=b"\0" * 64):
    """A one-field tensor file (field 'phi_i') claiming ``extents``, backed by ``payload``."""
    name = b"phi_i"
    header_len = 18 + 2 + len(name) + 11 + 8 * len(extents)
    head = b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", 1) + struct.pack("<H", len(name)) + name
    head += struct.pack("<HBQ", len(extents), dtype_code, header_len) + struct.pack(f"<{len(extents)}Q", *extents)
    return head + payload


@pytest.mark.parametrize("extents", [(2**40, 2**40), (2**32, 2**32), (2**64 - 1,), (2**63, 2, 1), (17,)])
def test_extents_that_overflow_or_exceed_the_file_are_refused(tmp_path, extents):
    data = tensor_with_extents(extents)  # 64 bytes of data: room for 16 float32
    too_big = rf"needs bytes .* but the file has {len(data)}|none longer than the file's {len(data)} bytes"
    with pytest.raises(FormatError, match=too_big):
        tensor_file_from_bytes(data, name="huge.bsdf")
    (tmp_path / "huge.bsdf").write_bytes(data)
    with pytest.raises(FormatError, match=r"huge\.bsdf"):  # the path reader too (it raised a bare ValueError)
        read_rgl_bsdf(tmp_path / "huge.bsdf")
    refused(data, too_big, name="huge.bsdf")


@pytest.mark.parametrize("extents", [(0, 2**40), (0, 2**63, 2**63), (2**64 - 1, 0), (0,) * 300])
def test_empty_fields_with_impossible_extents_are_refused(extents):
    data = tensor_with_extents(extents, payload=b"")  # no data needed: the field is empty
    with pytest.raises(FormatError, match="none longer than the file's"):
        tensor_file_from_bytes(data, name="odd.bsdf")
    refused(data, "at most 32 axes", name="odd.bsdf")


def test_a_field_count_the_file_cannot_hold_is_refused_at_once():
    data = b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", 2**32 - 1) + b"\0" * 100
    start = time.perf_counter()
    refused(data, r"claims 4294967295 fields.* at most 7", name="count.bsdf")
    assert time.perf_counter() - start < 1.0


def test_bytes_after_the_last_field_are_refused(tmp_path, rgl_path):
    good = rgl_path.read_bytes()
    assert read_brdf(good).format == "rgl"
    message = refused(good + b"\0" * 64, "64 bytes after the end of the last field", name="padded.bsdf")
    assert str(len(good) + 64) in message


def test_a_duplicated_field_is_refused():
    one = tensor_with_extents((4,), payload=b"\0" * 16)
    # two field entries named 'phi_i' pointing at the same data
    name = b"phi_i"
    entry = struct.pack("<H", len(name)) + name + struct.pack("<HBQ", 1, 10, 0) + struct.pack("<Q", 4)
    header_len = 18 + 2 * len(entry)
    entry = entry.replace(struct.pack("<HBQ", 1, 10, 0), struct.pack("<HBQ", 1, 10, header_len))
    data = b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", 2) + entry + entry + b"\0" * 16
    assert tensor_file_from_bytes(one)["phi_i"].shape == (4,)
    refused(data, "appears twice", name="dup.bsdf")


@pytest.mark.parametrize("axis", ["phi_i", "theta_i", "n"])
def test_an_empty_axis_is_refused_at_read_time(tmp_path, rgl_fields, axis):
    t = dict(rgl_fields)
    if axis == "phi_i":
        t |= {"phi_i": t["phi_i"][:0], "vndf": t["vndf"][:0], "rgb": t["rgb"][:0], "luminance": t["luminance"][:0]}
    elif axis == "theta_i":
        t |= {"theta_i": t["theta_i"][:0], "vndf": t["vndf"][:, :0], "rgb": t["rgb"][:, :0],
              "luminance": t["luminance"][:, :0]}
    else:
        t |= {"rgb": t["rgb"][..., :0, :0], "luminance": t["luminance"][..., :0, :0]}
    path = write_tensor_file(tmp_path / "empty.bsdf", t)
    with pytest.raises(FormatError, match="empty axis"):
        read_rgl_bsdf(path)
    refused(path.read_bytes(), "empty axis", name="empty.bsdf")


def test_one_by_one_tables_are_refused(tmp_path, rgl_fields):
    t = dict(rgl_fields) | {"rgb": rgl_fields["rgb"][..., :1, :1], "luminance": rgl_fields["luminance"][..., :1, :1]}
    refused(rgl_bytes(tmp_path, t), r"at least 2 x 2 vertices", name="tiny.bsdf")


@pytest.mark.parametrize(("field", "value", "match"), [
    ("rgb", np.nan, "non-finite"),
    ("sigma", np.inf, "non-finite"),
    ("theta_i", np.nan, "non-finite"),
    ("rgb", 1e30, "not physical"),
    ("ndf", 1e6, "not physical"),
    ("ndf", -1.0, "densities"),
    ("vndf", -1.0, "densities"),
    ("sigma", 0.0, "sigma"),
])
def test_rgl_values_out_of_range_are_refused(tmp_path, rgl_fields, field, value, match):
    a = rgl_fields[field].copy()
    a.flat[1] = value
    refused(rgl_bytes(tmp_path, dict(rgl_fields) | {field: a}), match, name="bad.bsdf")


def test_rgl_angles_out_of_range_are_refused(tmp_path, rgl_fields):
    theta = rgl_fields["theta_i"] + np.float32(1.0)  # up to 80 degrees + 1 rad
    refused(rgl_bytes(tmp_path, dict(rgl_fields) | {"theta_i": theta}), r"theta_i runs from .* \[0, pi/2\]", name="a.bsdf")


def merl_bytes(raw):
    return np.array([90, 90, 180], "<i4").tobytes() + np.asarray(raw, "<f8").tobytes()


def test_a_merl_file_of_huge_values_is_refused_promptly(tmp_path):
    data = merl_bytes(np.full((3, 90, 90, 180), 1e30))
    start = time.perf_counter()
    message = refused(data, "above the 100000 1/sr", name="huge.binary")
    assert time.perf_counter() - start < 5.0  # one pass over 35 MB (a matcher fed this file ran for 998 s)
    (tmp_path / "huge.binary").write_bytes(data)
    with pytest.raises(FormatError, match="above the 100000 1/sr"):
        read_merl(tmp_path / "huge.binary")
    assert "1.10667e+27 1/sr" in message  # the largest BRDF value: 1e30 x 1.66/1500 (blue)


def test_merl_values_at_the_bound_are_read():
    raw = np.full((3, 90, 90, 180), 1.0)
    raw[2, 0, 0, 0] = MAX_MERL_BRDF / MERL_SCALE[2]  # exactly 1e5 1/sr in blue
    f = read_brdf(merl_bytes(raw), name="peak.binary")
    assert f.brdf.table[2, 0, 0, 0] == pytest.approx(MAX_MERL_BRDF)
    raw[2, 0, 0, 0] *= 1.001
    refused(merl_bytes(raw), "above the 100000 1/sr", name="peak.binary")


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_merl_values_are_refused(tmp_path, value):
    raw = np.ones((3, 90, 90, 180))
    raw[1, 4, 5, 6] = value
    path = tmp_path / "nan.binary"
    path.write_bytes(merl_bytes(raw))
    with pytest.raises(FormatError, match="1 values are NaN or infinite"):
        read_merl(path)
    refused(path.read_bytes(), "NaN or infinite", name="nan.binary")


def test_a_merl_file_with_no_data_is_refused():
    refused(merl_bytes(np.full((3, 90, 90, 180), -1.0)), "every cell is marked missing", name="void.binary")


def test_wrong_sizes_are_refused_with_the_byte_counts(merl_path):
    good = merl_path.read_bytes()
    assert len(good) == MERL_BYTES
    message = refused(good[:-1000], "truncated", name="short.binary")
    assert str(MERL_BYTES - 12 - 1000) in message and str(MERL_BYTES - 12) in message
    message = refused(good + b"\0" * 16, "16 unexpected bytes", name="long.binary")
    assert str(MERL_BYTES + 16) in message and str(MERL_BYTES) in message
    refused(good[:12], "truncated: 0 bytes", name="header.binary")
    refused(b"tensor_file\0\x01", "too short for a tensor-file header", name="stub.bsdf")
    refused(b"\x00\x01 not a brdf" * 10, "neither an RGL .bsdf", name="mystery.binary")
    refused(b"", "neither", name="empty.binary")


def test_messages_name_the_caller_s_name_not_a_path(tmp_path, merl_path):
    path = tmp_path / "gamut-upload-xyz" / "f.binary"
    path.parent.mkdir()
    path.write_bytes(merl_path.read_bytes()[:-8])
    message = refused(path, "truncated", name="my;merl.binary")
    assert "gamut-upload-xyz" not in message and str(tmp_path) not in message
    with pytest.raises(InvalidParameterError, match=r"f\.binary: truncated"):  # a path without a name: its file name
        read_brdf(path)


# --- cost --------------------------------------------------------------------------------------------------------

def test_reading_memory_is_bounded_by_the_file_size(merl_path, rgl_path):
    """Peak memory of read_brdf (numpy reports its allocations to tracemalloc), beside the bytes themselves."""
    for path, factor in ((merl_path, 3.0), (rgl_path, 8.0)):
        data = path.read_bytes()
        tracemalloc.start()
        try:
            f = read_brdf(data, name=path.name)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak <= factor * len(data), (path.name, peak / len(data))
        del f


def test_merl_objects_read_by_read_brdf_are_merl_brdfs(merl_path):
    f = read_brdf(merl_path)
    assert isinstance(f.brdf, MerlBRDF) and f.brdf.name == "glossy" and not np.any(np.isnan(f.brdf.table))
    assert f.missing_fraction == pytest.approx(read_merl(merl_path).missing_fraction)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_damaged_rgl_files_are_refused_or_read_never_crash(rgl_path, data):
    """Random bytes of the header (where the extents and offsets live) replaced, or the file cut: either a clean
    refusal naming the file, or a material whose luminance is finite."""
    good = bytearray(rgl_path.read_bytes())
    header = 18 + 9 * (2 + 12 + 11 + 8 * 5)  # nine fields, names up to 12 bytes, ranks up to 5
    for _ in range(data.draw(st.integers(1, 8))):
        good[data.draw(st.integers(0, header))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.sampled_from([len(good), data.draw(st.integers(0, len(good)))]))
    try:
        f = read_brdf(bytes(good[:cut]), name="damaged.bsdf")
    except InvalidParameterError as exc:
        assert exc.name == "file" and "damaged.bsdf" in exc.message
        return
    wi, wo = random_pairs(7, 50)
    assert np.all(np.isfinite(f.luminance(wi, wo)))


def test_a_signalling_nan_in_an_rgl_field_is_refused_as_non_finite(rgl_path):
    """Found by the property test above: widening a float32 signalling NaN raised FE_INVALID (a RuntimeWarning)."""
    good = rgl_path.read_bytes()
    ten_degrees = np.float32(np.radians(10.0)).tobytes()
    at = good.index(ten_degrees)  # the second value of theta_i
    damaged = good[:at] + np.array([0x7FA00000], "<u4").tobytes() + good[at + 4:]
    assert np.isnan(np.frombuffer(damaged[at:at + 4], "<f4")[0])
    with pytest.raises(InvalidParameterError, match="non-finite") as err:
        read_brdf(damaged, name="snan.bsdf")
    assert err.value.name == "file" and "snan.bsdf" in err.value.message
