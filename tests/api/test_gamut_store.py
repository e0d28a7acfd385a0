"""Reading a gamut store: a store created and filled by workers.store (synthetic tables, no simulation) loads back exactly.

Only printable tables are read: the comparison arrays of an ideal printer (``reference/``) never, and of an old store
with a ``ground`` axis only its ``ground = true`` slice.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from api.gamut_store import GamutStoreError, load_gamut
from gamut.errors import GamutError
from gamut.io.attrs import decode_attrs
from gamut.match.gamut import Matcher
from gamut.match.targets import FunctionTarget
from tests.match.test_gamut import GRID, WI, WI_ANISO, aniso_target, dlp_target, synthetic_gamut
from workers.spec import parse_spec
from workers.store import FORMAT, consolidate_store, create_gamut, write_block

SPEC = {
    "name": "synthetic", "seed": 3, "incidence_deg": [0, 30, 60], "azimuth_deg": [0, 90], "paths": 1000, "bins": 16,
    "families": {
        "polyjet_isotropic": {"m": [10, 30, 100], "alpha": [0.1, 0.3, 0.5, 0.7, 0.9]},
        "polyjet_anisotropic": {"nu": [30, 100], "nv": [30, 100], "alpha": [0.1, 0.3, 0.5, 0.7, 0.9]},
        "dlp_noise": {"A": [1, 3], "B": [10, 30, 50, 70]},
    },
}
#: the ideal printer's tables, written to the comparison group: the printable ones without their diffuse floor
IDEAL_KD_SHIFT = 0.08


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> str:
    """The synthetic gamut of tests/match written in the sweep's layout; polyjet_isotropic[m = 30, alpha = 0.5] left NaN."""
    location = str(tmp_path_factory.mktemp("gamut") / "store")
    spec = parse_spec(SPEC)
    create_gamut(location, spec, sweep_id=1)
    for fam in synthetic_gamut().families:
        tables = fam.tables.copy()
        if fam.family == "polyjet_isotropic":
            tables[1, 2] = np.nan
        start = (0,) * (tables.ndim - 2)
        write_block(location, fam.family, start, tables.shape[:-2], tables, 0.01 * np.nan_to_num(tables))
    consolidate_store(location)
    return location


def test_families_axes_and_tables_load_back(store):
    gamut = load_gamut(store)
    assert gamut.grid == GRID
    assert [f.family for f in gamut.families] == ["polyjet_isotropic", "polyjet_anisotropic", "dlp_noise"]
    expected = {f.family: f for f in synthetic_gamut().families}
    for fam in gamut.families:
        ref = expected[fam.family]
        assert (fam.printer, fam.profile) == (ref.printer, "polyjet-black" if ref.printer == "polyjet" else "dlp")
        assert fam.axis_names == ref.axis_names
        for (_, values), (_, ref_values) in zip(fam.axes, ref.axes, strict=True):
            np.testing.assert_array_equal(values, ref_values)
            assert values.dtype == np.float64
        assert fam.tables.shape == ref.tables.shape and fam.tables.dtype == np.float32
        np.testing.assert_allclose(fam.wi_dir, WI_ANISO if fam.family == "polyjet_anisotropic" else WI, atol=1e-12)
        ok = fam.complete
        np.testing.assert_allclose(fam.tables[ok], ref.tables[ok], rtol=1e-6)  # float32 storage
        assert fam.stderr is None
    assert gamut.summary()["missing"] == 1
    assert not gamut.family("polyjet_isotropic").complete[1, 2]


def test_stderr_and_a_family_subset(store):
    gamut = load_gamut(store, families=["dlp_noise"], with_stderr=True)
    (fam,) = gamut.families
    assert fam.family == "dlp_noise" and fam.stderr is not None
    np.testing.assert_allclose(fam.stderr, 0.01 * fam.tables, rtol=1e-6)
    with pytest.raises(GamutStoreError, match="dlp_ridges"):
        load_gamut(store, families=["dlp_ridges"])


def test_a_match_over_the_loaded_gamut(store):
    m = Matcher(load_gamut(store))
    (best,) = m.match(aniso_target(100.0, 30.0, 0.6))
    assert (best.family, best.params["nu"], best.params["nv"]) == ("polyjet_anisotropic", 100.0, 30.0)
    assert best.params["alpha"] == pytest.approx(0.6, abs=1e-3)
    assert best.error < 1e-4  # float32 tables
    (dlp,) = m.match(dlp_target(3.0, 50.0), printer="dlp")
    assert dlp.params == {"A": 3.0, "B": 50.0} and dlp.profile == "dlp"


def test_a_folder_that_is_not_a_gamut_store(tmp_path):
    import zarr

    with pytest.raises(GamutStoreError, match="no Zarr group"):
        load_gamut(str(tmp_path))
    with pytest.raises(GamutStoreError, match="no Zarr group"):
        load_gamut(str(tmp_path / "absent"))
    other = tmp_path / "table"
    zarr.open_group(str(other), mode="w", zarr_format=3).attrs["format"] = "gamut.brdf/1"
    with pytest.raises(GamutStoreError, match="not a gamut store") as info:
        load_gamut(str(other))
    assert isinstance(info.value, GamutError)


def table_target(table: np.ndarray) -> FunctionTarget:
    """Piecewise constant over the exit bins at each incidence of ``WI``: its bin averages are ``table``."""

    def f(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        wi, wo = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
        row = np.argmax(wi @ WI.T, axis=-1)
        k = GRID.bin_index(wo)
        return np.where(k >= 0, table[row, np.maximum(k, 0)], 0.0)

    return FunctionTarget(f)


@pytest.fixture(scope="module")
def compared(tmp_path_factory) -> str:
    """A store holding the printable dlp_noise and, under reference/, an ideal printer's (a darker diffuse floor)."""
    location = str(tmp_path_factory.mktemp("gamut") / "compared")
    spec = parse_spec({**SPEC, "families": {"dlp_noise": SPEC["families"]["dlp_noise"]},
                       "compare": {"ideal_printer": True}})
    create_gamut(location, spec, sweep_id=2)
    fam = synthetic_gamut().family("dlp_noise")
    ideal = fam.tables - IDEAL_KD_SHIFT / np.pi
    assert ideal.min() > 0.0
    for name, tables in (("dlp_noise", fam.tables), ("reference/dlp_noise", ideal)):
        write_block(location, name, (0, 0), tables.shape[:-2], tables, 0.01 * tables)
    consolidate_store(location)
    return location


def test_the_ideal_printer_is_stored_apart_and_never_loaded(compared):
    import xarray as xr

    gamut = load_gamut(compared)
    assert [f.family for f in gamut.families] == ["dlp_noise"]
    np.testing.assert_allclose(gamut.families[0].tables, synthetic_gamut().family("dlp_noise").tables, rtol=1e-6)
    # the comparison is there for whoever asks for it by its group, labelled as what it is
    ref = xr.open_zarr(compared, group="reference")
    assert ref["dlp_noise"].dims == ("A", "B", "wi", "wo")
    assert decode_attrs(ref.attrs)["printable"] is False and decode_attrs(ref["dlp_noise"].attrs)["ground_noise"] is False
    assert decode_attrs(xr.open_zarr(compared)["dlp_noise"].attrs)["printable"] is True


def test_a_whole_gamut_store_exports_to_netcdf_with_its_attributes(compared, tmp_path):
    """netCDF holds only strings and numbers as attributes: the spec, the claim and the flags are JSON text there."""
    import xarray as xr

    top = xr.open_zarr(compared)
    path = tmp_path / "gamut.nc"
    top.to_netcdf(path)
    with xr.open_dataset(path) as back:
        attrs = decode_attrs(dict(back.attrs))
        assert attrs["spec"] == decode_attrs(dict(top.attrs))["spec"] and attrs["spec"]["name"] == attrs["name"]
        assert attrs["sweep_id"] == 2 and attrs["format"] == FORMAT
        assert decode_attrs(dict(back["dlp_noise"].attrs))["printable"] is True
        np.testing.assert_array_equal(back["dlp_noise"].values, top["dlp_noise"].values)
    xr.open_zarr(compared, group="reference").to_netcdf(tmp_path / "reference.nc")


def test_the_matcher_never_offers_an_ideal_printer_entry(compared):
    """A target equal to an ideal-printer table comes back as a printable one, at a distance: never as itself."""
    gamut = load_gamut(compared)
    printable = gamut.families[0].tables
    m = Matcher(gamut)
    for i, j in ((0, 0), (1, 2)):
        ideal = printable[i, j] - IDEAL_KD_SHIFT / np.pi
        results = m.match(table_target(ideal), k=8)
        assert len(results) == 8  # every printable entry, and nothing else
        assert {(r.params["A"], r.params["B"]) for r in results} == {(a, b) for a in (1.0, 3.0) for b in (10.0, 30.0, 50.0, 70.0)}
        assert all(set(r.params) == {"A", "B"} for r in results)
        assert results[0].error > 1e-3
        # while the printable table itself comes back exactly
        (best,) = m.match(table_target(printable[i, j]))
        assert best.error < 1e-5


def write_legacy_store(location: str, ground: list[bool]) -> np.ndarray:
    """A store as sweeps wrote it while ``ground`` was an axis: dlp_noise[A, B, ground, wi, wo], a boolean coordinate."""
    import zarr

    from workers.store import FORMAT

    fam = synthetic_gamut().family("dlp_noise")
    tables = np.stack([fam.tables - (0.0 if g else IDEAL_KD_SHIFT / np.pi) for g in ground], axis=2)
    group = zarr.open_group(location, mode="w", zarr_format=3)
    group.attrs.update({"format": FORMAT, "bins": GRID.n})
    for name, values, dims in (("A", fam.axes[0][1], ["A"]), ("B", fam.axes[1][1], ["B"]),
                               ("ground", np.asarray(ground), ["ground"]), ("wi_dir", WI, ["wi", "xyz"])):
        a = group.create_array(name, shape=values.shape, dtype=values.dtype, dimension_names=dims)
        a[...] = values
    for name in ("dlp_noise", "dlp_noise_stderr"):
        a = group.create_array(name, shape=tables.shape, dtype="float32", dimension_names=["A", "B", "ground", "wi", "wo"],
                               fill_value=np.nan)
        a[...] = tables if name == "dlp_noise" else 0.01 * tables
        a.attrs.update({"printer": "dlp", "profile": "dlp"})
    return tables


def test_an_old_store_with_a_ground_axis_keeps_only_what_the_printer_makes(tmp_path, caplog):
    location = str(tmp_path / "old")
    tables = write_legacy_store(location, [True, False])
    with caplog.at_level(logging.WARNING, logger="api.gamut_store"):
        gamut = load_gamut(location, with_stderr=True)
    (fam,) = gamut.families
    assert fam.axis_names == ("A", "B")
    np.testing.assert_array_equal(fam.tables, tables[:, :, 0].astype(np.float32))
    np.testing.assert_array_equal(fam.stderr, (0.01 * tables[:, :, 0]).astype(np.float32))
    assert any("ground = true" in r.getMessage() and "re-sweep" in r.getMessage() for r in caplog.records)
    # the ideal half is not offered: its entries come back as printable ones, at a distance
    (best,) = Matcher(gamut).match(table_target(tables[1, 2, 1].astype(float)))
    assert set(best.params) == {"A", "B"} and best.error > 1e-3


def test_an_old_store_of_ideal_tables_only_is_refused(tmp_path):
    location = str(tmp_path / "ideal")
    write_legacy_store(location, [False])
    with pytest.raises(GamutStoreError, match=r"ideal-printer tables.*re-sweep"):
        load_gamut(location)


def test_the_service_offers_no_ideal_printer_entry(compared, tmp_path):
    """Over HTTP: an ideal-printer table sent back as a tabulated target comes back as printable entries only."""
    from tests.api.gamut_fixture import gamut_client

    gamut = load_gamut(compared)
    printable = gamut.families[0].tables.astype(float)
    ideal = printable[1, 2] - IDEAL_KD_SHIFT / np.pi
    wi = np.repeat(WI, GRID.size, axis=0)
    wo = np.tile(GRID.centres, (len(WI), 1))
    samples = [{"wi": a.tolist(), "wo": b.tolist(), "value": float(v)} for a, b, v in zip(wi, wo, ideal.ravel(), strict=True)]
    with gamut_client(compared, tmp_path) as client:
        printers = client.get("/v1/printers").json()["printers"]
        assert [[f["family"] for f in p["families"]] for p in printers] == [["dlp_noise"]]
        r = client.post("/v1/match", json={"target": {"model": "tabulated", "samples": samples}, "k": 8})
        assert r.status_code == 200, r.text
        matches = r.json()["matches"]
        assert len(matches) == 8 and all(m["family"] == "dlp_noise" and set(m["params"]) == {"A", "B"} for m in matches)
        assert matches[0]["error"] > 1e-3  # the ideal table itself is not there to be found
        recipe = client.get(f"/v1/recipes/{matches[0]['recipe_id']}").json()
        assert recipe["profile"]["ground_octaves"] and "ground" not in recipe["params"]


# -- damaged data -------------------------------------------------------------------------------------


def _copy(store: str, tmp_path) -> str:
    import shutil

    return str(shutil.copytree(store, tmp_path / "copy"))


def _shard(location: str, family: str, *coords: int) -> Path:
    path = Path(location, family, "c", *map(str, coords), "0", "0")
    assert path.is_file(), path
    return path


def test_flipped_bytes_in_one_shard_never_reach_a_match_and_the_rest_is_served(store, tmp_path, caplog):
    location = _copy(store, tmp_path)
    clean = load_gamut(store)
    path = _shard(location, "polyjet_isotropic", 2, 4)  # the table at m = 100, alpha = 0.9
    data = bytearray(path.read_bytes())
    # 64 bytes inside the chunk's compressed data, past the blosc header (the shard index is at the end): without a
    # checksum these decode without an error into other numbers
    for k in range(64):
        data[160 + k] ^= 0xFF
    path.write_bytes(bytes(data))
    with caplog.at_level(logging.ERROR, logger="api.gamut_store"):
        gamut = load_gamut(location)
    fam, ref = gamut.families[0], clean.families[0]
    assert fam.family == "polyjet_isotropic"
    assert np.all(np.isnan(fam.tables[2, 4])) and not fam.complete[2, 4]  # not served
    keep = np.ones(fam.shape, bool)
    keep[2, 4] = False
    np.testing.assert_array_equal(fam.tables[keep], ref.tables[keep])  # every other table is, bit for bit
    for other, other_ref in zip(gamut.families[1:], clean.families[1:], strict=True):
        np.testing.assert_array_equal(other.tables, other_ref.tables)
    assert any("m[2:3], alpha[4:5] of polyjet_isotropic is damaged" in r.getMessage()
               and "gamut sweep verify 1 --repair" in r.getMessage() for r in caplog.records), caplog.text
    # the damaged table's own BRDF, asked for, is answered by another table of the gamut
    (best,) = Matcher(gamut).match(table_target(ref.tables[2, 4].astype(float)))
    assert best.params != {"m": 100.0, "alpha": 0.9} and best.error > 0


def test_a_damaged_chunk_header_does_not_stop_the_service(store, tmp_path):
    from tests.api.gamut_fixture import gamut_client

    location = _copy(store, tmp_path)
    path = _shard(location, "dlp_noise", 1, 3)
    data = bytearray(path.read_bytes())
    data[:16] = b"\x00" * 16  # the blosc header of the shard's first chunk
    path.write_bytes(bytes(data))
    with gamut_client(location, tmp_path) as client:
        r = client.get("/v1/gamut")
        assert r.status_code == 200, r.text
    gamut = load_gamut(location)
    dlp = next(f for f in gamut.families if f.family == "dlp_noise")
    assert int((~dlp.complete).sum()) == 1 and not dlp.complete[1, 3]


# -- the memory-mapped copy -----------------------------------------------------------------------------


def _mapped(a: np.ndarray) -> bool:
    """Whether ``a`` is a view of a memory map."""
    import mmap

    while a is not None:
        if isinstance(a, np.memmap | mmap.mmap):
            return True
        a = getattr(a, "base", None)
    return False


def test_a_table_cache_serves_the_same_tables_memory_mapped_and_decodes_once(store, tmp_path):
    cache = tmp_path / "tables"
    clean = load_gamut(store)
    first = load_gamut(store, table_cache=cache)
    files = sorted(cache.rglob("*.npy"))
    assert [p.stem.rsplit("-", 1)[0] for p in files] == sorted(f.family for f in clean.families)
    assert not list(cache.rglob("*.partial"))
    for fam, ref in zip(first.families, clean.families, strict=True):
        assert _mapped(fam.tables) and not fam.tables.flags.writeable
        np.testing.assert_array_equal(fam.tables, ref.tables)  # NaN where not computed included
    stamps = [p.stat().st_mtime_ns for p in files]
    second = load_gamut(store, table_cache=cache)  # another worker process: the same files, not written again
    assert [p.stat().st_mtime_ns for p in sorted(cache.rglob("*.npy"))] == stamps
    (a,) = Matcher(first).match(aniso_target(100.0, 30.0, 0.5))
    (b,) = Matcher(second).match(aniso_target(100.0, 30.0, 0.5))
    assert a.params == b.params and a.error == b.error < 1e-5


def test_a_store_written_since_gets_a_new_copy_and_the_old_one_goes(store, tmp_path):
    location = _copy(store, tmp_path)
    cache = tmp_path / "tables"
    before = load_gamut(location, table_cache=cache)
    assert np.all(np.isnan(before.families[0].tables[1, 2]))
    old = set(cache.rglob("*.npy"))
    fam = synthetic_gamut().families[0]  # the sweep resumed: the missing table is written
    write_block(location, fam.family, (1, 2), (2, 3), fam.tables[1:2, 2:3], 0.01 * fam.tables[1:2, 2:3])
    after = load_gamut(location, table_cache=cache)
    np.testing.assert_array_equal(after.families[0].tables[1, 2], fam.tables[1, 2].astype(np.float32))
    new = set(cache.rglob("*.npy"))
    assert len(new) == len(old) == 3 and len(new - old) == 1  # polyjet_isotropic's copy replaced, the others kept
    np.testing.assert_array_equal(before.families[0].tables[0], after.families[0].tables[0])  # old map still readable


def test_a_damaged_shard_is_nan_and_its_family_is_not_kept(store, tmp_path, caplog):
    """The damaged family is served from a copy of this process's alone (NaN where the shard failed), not kept: the
    next start reads the store again (the shard may have been a sweep's, half written, or a transient error)."""
    location = _copy(store, tmp_path)
    path = _shard(location, "polyjet_isotropic", 2, 4)
    data = bytearray(path.read_bytes())
    for k in range(64):
        data[160 + k] ^= 0xFF
    path.write_bytes(bytes(data))
    cache = tmp_path / "tables"
    with caplog.at_level(logging.ERROR, logger="api.gamut_store"):
        gamut = load_gamut(location, table_cache=cache)
    fam = gamut.families[0]
    assert np.all(np.isnan(fam.tables[2, 4])) and not fam.complete[2, 4]
    assert np.isfinite(fam.tables[2, 3]).all() and _mapped(fam.tables)
    assert any("m[2:3], alpha[4:5] of polyjet_isotropic is damaged" in r.getMessage() for r in caplog.records)
    kept = sorted(p.name.rsplit("-", 1)[0] for p in cache.rglob("*.npy"))
    assert kept == ["dlp_noise", "polyjet_anisotropic"] and not list(cache.rglob("*.partial"))


def test_a_file_url_store_is_cached_by_its_folder(store, tmp_path):
    """``file://`` names the same folder: its files fingerprint the copy (an empty walk would never see a write)."""
    location = _copy(store, tmp_path)
    cache = tmp_path / "tables"
    load_gamut(f"file://{location}", table_cache=cache)
    old = set(cache.rglob("*.npy"))
    assert len(old) == 3
    fam = synthetic_gamut().families[0]
    write_block(location, fam.family, (1, 2), (2, 3), fam.tables[1:2, 2:3], 0.01 * fam.tables[1:2, 2:3])
    after = load_gamut(f"file://{location}", table_cache=cache)
    assert np.isfinite(after.families[0].tables[1, 2]).all() and len(set(cache.rglob("*.npy")) - old) == 1


def test_a_table_cache_another_user_can_write_is_refused(store, tmp_path):
    cache = tmp_path / "shared"
    cache.mkdir()
    cache.chmod(0o777)
    with pytest.raises(GamutStoreError, match="GAMUT_TABLE_CACHE"):
        load_gamut(store, table_cache=cache)
