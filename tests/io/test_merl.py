"""MERL .binary: the byte layout, the channel scale factors, the index mapping and its inverse, nearest-cell values
bracketing analytic lobes, exact reciprocity, the horizon, missing data, and bad files."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.errors import GamutError
from gamut.io.brdf_zarr import FormatError
from gamut.io.merl import (
    MerlBRDF,
    half_difference_angles,
    merl_cell_directions,
    merl_indices,
    read_merl,
    rgb_luminance,
    write_merl,
)

N = 90 * 90 * 180
KD = np.array([0.6, 0.4, 0.2])


def lambert(wi, wo):
    return np.tile(KD / np.pi, (len(wi), 1))


def raw_file(path, raw, dims=(90, 90, 180)):
    """Write a MERL file byte by byte, independently of write_merl: int32 dims, then float64 channel-planar values."""
    path.write_bytes(np.asarray(dims, "<i4").tobytes() + np.asarray(raw, "<f8").ravel().tobytes())
    return path


def directions(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def random_pairs(rng, n, max_deg=80.0):
    wi = directions(np.radians(rng.uniform(0, max_deg, n)), rng.uniform(-np.pi, np.pi, n))
    wo = directions(np.radians(rng.uniform(0, max_deg, n)), rng.uniform(-np.pi, np.pi, n))
    return wi, wo


@pytest.fixture(scope="module")
def lambert_file(tmp_path_factory):
    return write_merl(tmp_path_factory.mktemp("merl") / "lambert.binary", lambert)


def test_file_layout_and_stored_values(lambert_file):
    data = lambert_file.read_bytes()
    assert len(data) == 12 + 8 * 3 * N
    assert tuple(np.frombuffer(data, "<i4", count=3)) == (90, 90, 180)
    raw = np.frombuffer(data, "<f8", offset=12).reshape(3, N)
    # cell (theta_h=10, theta_d=20, phi_d=30) is above the horizon; stored = BRDF / scale, channel-planar
    i = 30 + 180 * (20 + 90 * 10)
    assert raw[:, i] == pytest.approx(KD / np.pi / (np.array([1.0, 1.15, 1.66]) / 1500.0), rel=1e-12)


def test_channel_scale_factors(tmp_path):
    raw = np.full((3, N), 1500.0)
    raw[1] *= 2.0
    b = read_merl(raw_file(tmp_path / "scale.binary", raw))
    assert np.all(b.table[0] == 1.0) and np.allclose(b.table[1], 2.3) and np.allclose(b.table[2], 1.66)
    wi, wo = random_pairs(np.random.default_rng(0), 50)
    assert np.allclose(b.evaluate(wi, wo), [1.0, 2.3, 1.66])
    assert np.allclose(b.luminance(wi, wo), 0.2126 + 0.7152 * 2.3 + 0.0722 * 1.66)


def test_lambert_round_trip(lambert_file):
    b = read_merl(lambert_file)
    wi, wo = random_pairs(np.random.default_rng(1), 2000)  # cell centres of these are all above the horizon
    assert np.allclose(b.evaluate(wi, wo), KD / np.pi, rtol=1e-12)
    assert np.allclose(rgb_luminance(b.evaluate(wi, wo)), KD @ [0.2126, 0.7152, 0.0722] / np.pi)


def test_index_mapping_inverts_the_cell_centres():
    wi, wo = merl_cell_directions()
    ih, idd, ip = merl_indices(*half_difference_angles(wi.reshape(-1, 3), wo.reshape(-1, 3)))
    i, j, k = np.meshgrid(np.arange(90), np.arange(90), np.arange(180), indexing="ij")
    assert np.array_equal(ih, i.ravel()) and np.array_equal(idd, j.ravel()) and np.array_equal(ip, k.ravel())


def test_index_formulas_of_the_design():
    # the non-linear theta_h index: sqrt(theta_h / (pi/2)) * 90; theta_d linear; phi_d folded by pi; all clamped
    th = np.array([0.0, (0.5 / 90) ** 2 * np.pi / 2, (10.5 / 90) ** 2 * np.pi / 2, np.pi / 2, 2.0])
    ih, _, _ = merl_indices(th, np.zeros(5), np.zeros(5))
    assert list(ih) == [0, 0, 10, 89, 89]
    _, idd, ip = merl_indices(np.zeros(4), np.radians([0.5, 45.5, 89.99, 90.0]), np.radians([-0.5, 0.5, 179.5, 180.0]))
    assert list(idd) == [0, 45, 89, 89] and list(ip) == [179, 0, 179, 179]


def angles_reference(wi, wo):
    """theta_h, theta_d, cos(2 phi_d) computed in an explicit half-vector frame (not the code's rotations)."""
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    th, ph = np.arccos(h[:, 2]), np.arctan2(h[:, 1], h[:, 0])
    x = np.stack([np.cos(th) * np.cos(ph), np.cos(th) * np.sin(ph), -np.sin(th)], axis=-1)
    y = np.stack([-np.sin(ph), np.cos(ph), np.zeros_like(ph)], axis=-1)
    td = np.arccos(np.clip(np.sum(wi * h, axis=-1), -1, 1))
    pd = np.arctan2(np.sum(wi * y, axis=-1), np.sum(wi * x, axis=-1))
    return th, td, np.cos(2 * pd)


def lobe_from_angles(th, td, c2):
    """A positive BRDF-like function, monotone in each of theta_h, theta_d and phi_d within every MERL cell."""
    return (np.cos(np.minimum(th, np.pi / 2)) ** 40 * 40 + 0.1) * (1.0 + np.cos(td)) * (2.0 + c2)


def lobe(wi, wo):
    v = lobe_from_angles(*angles_reference(wi, wo))
    return np.stack([v, 0.5 * v, 0.25 * v], axis=-1)


def test_nearest_cell_brackets_an_analytic_lobe(tmp_path):
    b = read_merl(write_merl(tmp_path / "lobe.binary", lobe))
    wi, wo = random_pairs(np.random.default_rng(2), 3000, max_deg=75.0)
    got = b.evaluate(wi, wo)[:, 0]
    th, td, c2 = angles_reference(wi, wo)
    # the cell containing the query, from the DESIGN formulas; the lobe is monotone in each angle inside a cell,
    # so the value at the cell centre lies between its values at the corners
    ih = np.floor(np.sqrt(th / (np.pi / 2)) * 90)
    idd = np.floor(td / (np.pi / 2) * 90)
    pd = np.arccos(np.clip(c2, -1, 1)) / 2  # phi_d folded into [0, pi/2]: the lobe depends on cos 2 phi_d only
    ip = np.floor(pd / np.pi * 180)
    corners = [lobe_from_angles(((ih + a) / 90) ** 2 * np.pi / 2, (idd + c) / 90 * np.pi / 2, np.cos(2 * (ip + e) / 180 * np.pi))
               for a in (0, 1) for c in (0, 1) for e in (0, 1)]
    lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
    assert np.all(got >= lo * (1 - 1e-12)) and np.all(got <= hi * (1 + 1e-12))
    assert np.allclose(b.evaluate(wi, wo)[:, 1:], got[:, None] * [0.5, 0.25], rtol=1e-12)


unit_angles = st.tuples(st.floats(0.0, 1.55), st.floats(-np.pi, np.pi))
RANDOM_BRDF = MerlBRDF(np.random.default_rng(3).uniform(0.1, 1.0, (3, 90, 90, 180)))  # no symmetry but the fold


@settings(max_examples=300, deadline=None)
@given(unit_angles, unit_angles)
def test_reciprocity_is_exact(a, b):
    brdf = RANDOM_BRDF
    wi, wo = directions(np.array([a[0]]), np.array([a[1]])), directions(np.array([b[0]]), np.array([b[1]]))
    assert np.array_equal(brdf.evaluate(wi, wo), brdf.evaluate(wo, wi))
    assert np.all(brdf.evaluate(wi, wo) > 0)


def test_zero_below_the_horizon():
    brdf = MerlBRDF(np.ones((3, 90, 90, 180)))
    wi, wo = random_pairs(np.random.default_rng(4), 200)
    below = wo * [1, 1, -1]
    assert np.all(brdf.evaluate(wi, below) == 0) and np.all(brdf.evaluate(below, wi) == 0)
    assert np.all(brdf.evaluate(wi, wo) == 1)


def test_missing_data(tmp_path):
    raw = np.full((3, 90, 90, 180), 1500.0)
    raw[0, 5, 6, 7] = -1.0  # red missing in one cell
    raw[:, 8, 9, 10] = -2.0  # all channels missing in another
    b = read_merl(raw_file(tmp_path / "missing.binary", raw))
    assert np.isnan(b.table[0, 5, 6, 7]) and b.table[1, 5, 6, 7] == 1.15
    assert np.isnan(b.table).sum() == 4 and b.missing_fraction == pytest.approx(2 / N)
    wi, wo = merl_cell_directions()
    got = b.evaluate(wi[[5, 8], [6, 9], [7, 10]], wo[[5, 8], [6, 9], [7, 10]])
    assert np.isnan(got[0, 0]) and got[0, 1:] == pytest.approx([1.15, 1.66]) and np.all(np.isnan(got[1]))


def test_writer_marks_cells_below_the_horizon_missing(lambert_file):
    b = read_merl(lambert_file)
    wi, wo = merl_cell_directions()
    below = (wi[..., 2] <= 0) | (wo[..., 2] <= 0)
    assert below.any() and np.array_equal(np.isnan(b.table[0]), below)
    raw = np.frombuffer(lambert_file.read_bytes(), "<f8", offset=12).reshape(3, 90, 90, 180)
    assert np.all(raw[:, below] == -1.0)


def test_write_read_identity_of_a_table(tmp_path):
    table = np.random.default_rng(5).uniform(0.0, 3.0, (3, 90, 90, 180))
    table[1, 0, 0, 0] = np.nan
    back = read_merl(write_merl(tmp_path / "t.binary", MerlBRDF(table)))
    assert np.allclose(back.table, table, rtol=1e-15, equal_nan=True)


def test_bad_files(tmp_path, lambert_file):
    good = lambert_file.read_bytes()
    (tmp_path / "dims.binary").write_bytes(np.array([180, 90, 90], "<i4").tobytes() + good[12:])
    with pytest.raises(FormatError, match=r"dimensions header is \(180, 90, 90\)"):
        read_merl(tmp_path / "dims.binary")
    (tmp_path / "short.binary").write_bytes(good[:-8])
    with pytest.raises(FormatError, match="truncated"):
        read_merl(tmp_path / "short.binary")
    (tmp_path / "tiny.binary").write_bytes(good[:5])
    with pytest.raises(FormatError, match="too short"):
        read_merl(tmp_path / "tiny.binary")
    (tmp_path / "long.binary").write_bytes(good + b"\0" * 8)
    with pytest.raises(FormatError, match="8 unexpected bytes"):
        read_merl(tmp_path / "long.binary")
    assert issubclass(FormatError, GamutError) and issubclass(FormatError, ValueError)
