"""Every entry of a real sweep is a valid tabulated target and matches itself first through ``POST /v1/match``.

A tiny real sweep (``gamut sweep run`` in a subprocess: Mitsuba, the splitting estimator, Zarr, the catalog)
over all five families; each stored table is sent back as the samples ``(wi, bin centre, value)`` of a
tabulated target. The service must accept it (every stored value is >= 0) and answer with the entry itself at
distance ~0.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
import yaml

from api.gamut_store import load_gamut
from gamut.match.gamut import Gamut
from tests.api.gamut_fixture import gamut_client
from tests.workers.conftest import run_cli

pytestmark = pytest.mark.timeout(900)

SPEC: dict[str, Any] = {
    "name": "self-match",
    "seed": 3,
    "incidence_deg": [0, 40],
    "azimuth_deg": [0, 90],
    "paths": 20000,
    "bins": 16,
    "dome": {"facets": 80},
    "dlp": {"size_mm": [0.4, 0.4]},
    "families": {
        "polyjet_isotropic": {"m": [10, 300], "alpha": [0.4, 0.9069], "shard": {"alpha": 2}},
        "polyjet_anisotropic": {"nu": [5, 50], "nv": [50], "alpha": [0.4, 0.9069], "shard": {"alpha": 2}},
        "dlp_noise": {"A": [1.0, 3.0], "B": [32]},
        "dlp_sinusoid": {"lambda_u_um": [60, 240], "lambda_v_um": [120]},
        "dlp_ridges": {"pitch_um": [40, 80], "inclination_deg": [10]},
    },
}
FAMILY_COUNT = 5
#: the store is float32 and the service reads it back: the entry's own distance is rounding, not noise
SELF_ERROR = 1e-6


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    d = tmp_path_factory.mktemp("sweep")
    spec = d / "spec.yaml"
    spec.write_text(yaml.safe_dump(SPEC), encoding="utf-8")
    r = run_cli("sweep", "run", str(spec), "--store", str(d / "g.zarr"), "--db", f"sqlite:///{d / 'cat.db'}",
                "--workers", "1", timeout=800)
    assert r.returncode == 0, r.stderr
    return str(d / "g.zarr")


@pytest.fixture(scope="module")
def gamut(store: str) -> Gamut:
    return load_gamut(store)


@pytest.fixture(scope="module")
def client(store: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    with gamut_client(store, tmp_path_factory.mktemp("app")) as c:
        yield c


def entries(gamut: Gamut) -> Iterator[tuple[str, dict[str, float], np.ndarray, np.ndarray]]:
    """(family, params, wi_dir, table) of every stored entry."""
    for fam in gamut.families:
        for position in np.ndindex(*fam.shape):
            yield fam.family, fam.params(position), fam.wi_dir, np.asarray(fam.tables[position], float)


def test_every_stored_value_is_a_brdf_value(gamut: Gamut) -> None:
    assert len(gamut.families) == FAMILY_COUNT
    for fam in gamut.families:
        assert np.all(np.isfinite(fam.tables)), fam.family
        assert np.all(fam.tables >= 0.0), f"{fam.family}: min {fam.tables.min()}"


def test_every_entry_matches_itself_first(gamut: Gamut, client: httpx.Client) -> None:
    wo = gamut.grid.centres
    checked = 0
    for family, params, wi_dir, table in entries(gamut):
        samples = [{"wi": wi.tolist(), "wo": o.tolist(), "value": float(v)}
                   for wi, row in zip(wi_dir, table, strict=True) for o, v in zip(wo, row, strict=True)]
        r = client.post("/v1/match", json={"target": {"model": "tabulated", "samples": samples}, "k": 2})
        assert r.status_code == 200, f"{family} {params}: {r.text}"
        best, second = r.json()["matches"]
        assert best["family"] == family, (family, params, best["family"], best["params"])
        for axis, value in params.items():
            assert best["params"][axis] == pytest.approx(value, rel=1e-6, abs=1e-6), (family, params, best["params"])
        assert best["error"] < SELF_ERROR, (family, params, best["error"])
        assert second["error"] > best["error"]
        checked += 1
    assert checked == sum(fam.n_tables for fam in gamut.families)
