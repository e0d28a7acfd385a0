"""Shared helpers of the sweep tests: a small spec, the real CLI in a subprocess, the store's arrays."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

GAMUT = [sys.executable, "-m", "gamut.cli.main"]

# 8 units of 1-2 tables over all four kinds of geometry the tasks build (a tiny budget: these tests check the
# plumbing's invariants; the physics of each table is tested in tests/simulate)
SPEC: dict[str, Any] = {
    "name": "it",
    "seed": 5,
    "incidence_deg": [0, 40],
    "azimuth_deg": [0, 90],
    "paths": 50000,
    "bins": 16,
    "dome": {"facets": 80},
    "dlp": {"size_mm": [0.4, 0.4]},
    "families": {
        "polyjet_isotropic": {"m": [10, 300], "alpha": [0.4, 0.9069], "shard": {"alpha": 2}},
        "polyjet_anisotropic": {"nu": [5, 50], "nv": [50], "alpha": [0.4, 0.9069], "shard": {"alpha": 2}},
        "dlp_noise": {"A": [1.0], "B": [16, 32]},
        "dlp_ridges": {"pitch_um": [40, 80], "inclination_deg": [5, 10], "shard": {"inclination_deg": 2}},
    },
}
UNITS = 8
TABLES = 14
FAMILIES = ("polyjet_isotropic", "polyjet_anisotropic", "dlp_noise", "dlp_ridges")


def write_spec(path: Path, **changes: Any) -> Path:
    """Write :data:`SPEC` (with top-level ``changes``) as YAML."""
    spec = json.loads(json.dumps(SPEC))
    spec.update(changes)
    path.write_text(yaml.safe_dump(spec), encoding="utf-8")
    return path


def cli_env(**extra: str) -> dict[str, str]:
    """The environment of a CLI subprocess: one Dr.Jit thread per worker unless told otherwise."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("GAMUT_", "DASK_"))}
    env.update({"GAMUT_RENDER_THREADS": "1", "PYTHONWARNINGS": "ignore"})
    env.update(extra)
    return env


def run_cli(*args: str, env: dict[str, str] | None = None, timeout: float = 300, cwd: Path | None = None,
            ) -> subprocess.CompletedProcess[str]:
    """Run ``gamut ARGS`` and return the finished process (stdout and stderr as text)."""
    return subprocess.run([*GAMUT, *args], capture_output=True, text=True, timeout=timeout, env=env or cli_env(), cwd=cwd,
                          check=False)


def start_cli(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None) -> subprocess.Popen[str]:
    """Start ``gamut ARGS`` in its own process group (so a test can kill it with its workers)."""
    return subprocess.Popen([*GAMUT, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env or cli_env(), cwd=cwd, start_new_session=True)


def read_arrays(store: str, storage_options: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Every family's two arrays in the store, as numpy arrays."""
    import zarr

    if store.startswith("s3://"):
        from zarr.storage import FsspecStore

        root = zarr.open_group(FsspecStore.from_url(store, storage_options=storage_options or {}, read_only=True), mode="r")
    else:
        root = zarr.open_group(store, mode="r")
    return {f"{f}{s}": np.asarray(root[f"{f}{s}"][...]) for f in FAMILIES for s in ("", "_stderr")}


def assert_identical(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    """Byte-identical arrays (NaN where both have NaN)."""
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), f"{k} differs"


def catalog(db: str) -> Any:
    """The catalog at ``db`` (already migrated by the CLI)."""
    from workers.catalog import Catalog

    return Catalog(db, migrate=False)


@pytest.fixture(scope="session")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    """The arrays of an uninterrupted run of :data:`SPEC` on one embedded worker."""
    d = tmp_path_factory.mktemp("reference")
    spec = write_spec(d / "spec.yaml")
    r = run_cli("sweep", "run", str(spec), "--store", str(d / "ref.zarr"), "--db", f"sqlite:///{d / 'cat.db'}", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["tables_computed"] == TABLES
    return read_arrays(str(d / "ref.zarr"))
