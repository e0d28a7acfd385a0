"""Binary STL and 3MF: round trips, layout, and what slicers read back."""

import struct
import zipfile

import numpy as np
import pytest
import trimesh

from gamut.dome import build_dome
from gamut.errors import InvalidParameterError
from gamut.io import read_3mf, read_stl, write_mesh
from gamut.ndf import BlinnPhong


@pytest.fixture(scope="module")
def dome():
    return build_dome(BlinnPhong(100.0), 300, 2.0)


def test_stl_round_trip(tmp_path, dome):
    path = tmp_path / "dome.stl"
    write_mesh(path, dome.vertices, dome.triangles)
    data = path.read_bytes()
    assert len(data) == 84 + 50 * len(dome.triangles)
    assert struct.unpack("<I", data[80:84])[0] == len(dome.triangles)
    corners, normals = read_stl(path)
    np.testing.assert_allclose(corners, dome.vertices[dome.triangles], atol=1e-6)  # float32 in mm
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert np.all(np.einsum("ij,ij->i", cross, normals) > 0)  # stored normals agree with the winding
    mesh = trimesh.load(path, file_type="stl")  # merges the repeated corners as a slicer does
    assert mesh.is_watertight and mesh.volume > 0
    assert mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-9)


def test_3mf_round_trip(tmp_path, dome):
    path = tmp_path / "dome.3mf"
    write_mesh(path, dome.vertices, dome.triangles, name="a <dome> & co")
    with zipfile.ZipFile(path) as zf:
        assert {"[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"} <= set(zf.namelist())
    v, t, unit = read_3mf(path)
    assert unit == "millimeter"
    np.testing.assert_array_equal(t, dome.triangles)
    np.testing.assert_allclose(v, dome.vertices, rtol=1e-8, atol=1e-9)
    assert trimesh.Trimesh(v, t, process=False).is_watertight


def test_unknown_format_is_refused_and_nothing_written(tmp_path, dome):
    with pytest.raises(InvalidParameterError, match=r"use \.stl or \.3mf"):
        write_mesh(tmp_path / "dome.obj", dome.vertices, dome.triangles)
    assert list(tmp_path.iterdir()) == []


def test_truncated_stl_is_detected(tmp_path, dome):
    path = tmp_path / "dome.stl"
    write_mesh(path, dome.vertices, dome.triangles)
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ValueError, match="not a binary STL"):
        read_stl(path)
