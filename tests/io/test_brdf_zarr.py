"""The gamut.brdf/1 table file: round trip, labelled dims for xarray, atomic replace, format errors."""

import json

import numpy as np
import pytest
import xarray as xr

from gamut.io.brdf_zarr import FORMAT, FormatError, read_brdf_table, write_brdf_table
from gamut.simulate import HemisphereGrid, incidence_directions
from gamut.simulate.table import BRDFTable


def make_table(seed=0):
    grid = HemisphereGrid(8)
    wi = incidence_directions([0.0, 45.0], [0.0, 30.0])
    rng = np.random.default_rng(seed)
    return BRDFTable(rng.random((2, grid.size)), rng.random((2, grid.size)) * 1e-3, wi, grid,
                     {"paths": 1000, "seed": seed, "geometry": {"kind": "flat"}, "albedo_stderr": [0.1, 0.2]})


def test_round_trip(tmp_path):
    t = make_table()
    write_brdf_table(tmp_path / "t.zarr", t, extra={"brdf_eq1": t.brdf * 2})
    r = read_brdf_table(tmp_path / "t.zarr")
    assert np.array_equal(r.brdf, t.brdf) and np.array_equal(r.brdf_stderr, t.brdf_stderr)
    assert np.array_equal(r.wi_dir, t.wi_dir) and r.grid.n == 8
    assert r.attrs["format"] == FORMAT and r.attrs["seed"] == 0 and r.attrs["geometry"] == {"kind": "flat"}


def test_xarray_sees_labelled_dimensions(tmp_path):
    t = make_table()
    write_brdf_table(tmp_path / "t.zarr", t, extra={"brdf_eq1": t.brdf})
    ds = xr.open_zarr(tmp_path / "t.zarr")
    assert ds["brdf"].dims == ("wi", "wo")
    assert ds["wi_dir"].dims == ("wi", "xyz") and ds["wo_dir"].dims == ("wo", "xyz")
    assert ds["wo_solid_angle"].dims == ("wo",)
    assert "theta_i_deg" in ds.coords
    assert np.allclose(ds["theta_i_deg"].values, [0.0, 45.0])
    assert ds["brdf"].attrs["units"] == "1/sr"
    # the stored directions are unit vectors and the solid angles cover the hemisphere
    assert np.allclose(np.linalg.norm(ds["wo_dir"].values, axis=1), 1.0)
    assert ds["wo_solid_angle"].values.sum() == pytest.approx(2 * np.pi)
    assert ds["wo_projected_solid_angle"].values.sum() == pytest.approx(np.pi)


def test_rewrite_replaces_and_leaves_no_temporaries(tmp_path):
    write_brdf_table(tmp_path / "t.zarr", make_table(0), extra={"brdf_eq1": make_table(0).brdf})
    write_brdf_table(tmp_path / "t.zarr", make_table(1))
    r = read_brdf_table(tmp_path / "t.zarr")
    assert r.attrs["seed"] == 1
    assert not (tmp_path / "t.zarr" / "brdf_eq1").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.zarr"]


def test_not_a_table(tmp_path):
    import zarr

    zarr.open_group(str(tmp_path / "other.zarr"), mode="w").attrs["format"] = "something"
    with pytest.raises(FormatError, match=FORMAT):
        read_brdf_table(tmp_path / "other.zarr")
    with pytest.raises(FormatError):
        read_brdf_table(tmp_path / "missing.zarr")


def test_netcdf_export_with_nested_attributes(tmp_path):
    """xarray's to_netcdf takes the file: nested attributes (geometry, materials, bools, None) are stored as JSON text,
    and read_brdf_table gives them back as they were."""
    t = make_table()
    t = t.with_attrs(geometry={"kind": "domes", "alpha": 0.6, "lattice": {"spacing_mm": 4.1}},
                     materials=[{"name": "base", "kd": 0.1, "lobes": [[0.04, 300.0]]}], ground=True, note=None,
                     albedo_stderr=[0.1, 0.2])
    write_brdf_table(tmp_path / "t.zarr", t)
    ds = xr.open_zarr(tmp_path / "t.zarr")
    ds.to_netcdf(tmp_path / "t.nc", engine="scipy")
    back = xr.open_dataset(tmp_path / "t.nc", engine="scipy")
    assert np.array_equal(back["brdf"].values, t.brdf)
    assert back["brdf"].dims == ("wi", "wo") and back["brdf"].attrs["units"] == "1/sr"
    assert json.loads(back.attrs["geometry"]) == {"kind": "domes", "alpha": 0.6, "lattice": {"spacing_mm": 4.1}}
    assert set(back.attrs["json_attrs"].split()) == {"geometry", "materials", "ground", "note"}
    back.close()
    r = read_brdf_table(tmp_path / "t.zarr")
    assert r.attrs["geometry"]["lattice"] == {"spacing_mm": 4.1} and r.attrs["ground"] is True and r.attrs["note"] is None
    assert r.attrs["materials"][0]["lobes"] == [[0.04, 300.0]] and r.attrs["albedo_stderr"] == [0.1, 0.2]
    assert "json_attrs" not in r.attrs
