"""Reading a gamut store: a store created and filled by workers.store (synthetic tables, no simulation) loads back exactly."""

from __future__ import annotations

import numpy as np
import pytest

from api.gamut_store import GamutStoreError, load_gamut
from gamut.errors import GamutError
from gamut.match.gamut import Matcher
from tests.match.test_gamut import GRID, WI, WI_ANISO, aniso_target, dlp_target, synthetic_gamut
from workers.spec import parse_spec
from workers.store import consolidate_store, create_gamut, write_block

SPEC = {
    "name": "synthetic", "seed": 3, "incidence_deg": [0, 30, 60], "azimuth_deg": [0, 90], "paths": 1000, "bins": 16,
    "families": {
        "polyjet_isotropic": {"m": [10, 30, 100], "alpha": [0.1, 0.3, 0.5, 0.7, 0.9]},
        "polyjet_anisotropic": {"nu": [30, 100], "nv": [30, 100], "alpha": [0.1, 0.3, 0.5, 0.7, 0.9]},
        "dlp_noise": {"A": [1, 3], "B": [10, 50], "ground": [False, True]},
    },
}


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
            assert values.dtype == ref_values.dtype  # ground stays boolean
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
    (dlp,) = m.match(dlp_target(3.0, 50.0, False), printer="dlp")
    assert dlp.params == {"A": 3.0, "B": 50.0, "ground": False} and dlp.profile == "dlp"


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
