"""End-to-end sweeps through the real CLI, a real Dask cluster and a real catalog (issue 5's invariants).

Each test runs ``gamut sweep ...`` as a subprocess on the small spec of
``conftest.py`` and compares the store's arrays byte for byte with an
uninterrupted one-worker run (the ``reference`` fixture).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest
import zarr

from gamut.io.attrs import decode_attrs
from tests.pg import POSTGRES_URL, postgres_schema
from tests.workers.conftest import (
    FAMILIES,
    SPEC,
    TABLES,
    UNITS,
    assert_identical,
    catalog,
    cli_env,
    read_arrays,
    run_cli,
    start_cli,
    write_spec,
)

pytestmark = pytest.mark.timeout(300)


def _run(tmp_path: Path, *extra: str, env: dict[str, str] | None = None, spec: Path | None = None,
         ) -> tuple[subprocess.CompletedProcess[str], str, str]:
    spec = spec or write_spec(tmp_path / "spec.yaml")
    store, db = str(tmp_path / "g.zarr"), f"sqlite:///{tmp_path / 'cat.db'}"
    return run_cli("sweep", "run", str(spec), "--store", store, "--db", db, *extra, env=env), store, db


def _wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _done(db: str, sweep_id: int = 1) -> int:
    try:
        c = catalog(db)
    except Exception:  # the driver has not created the catalog yet
        return 0
    try:
        return sum(s.status == "done" for s in c.shards(sweep_id))
    except Exception:
        return 0
    finally:
        c.dispose()


def _leftovers(store: str) -> list[str]:
    return [str(p) for p in Path(store).rglob("*") if p.name.endswith(".partial") or p.name.startswith(".")]


@pytest.mark.slow
def test_two_workers_give_the_same_bytes_as_one(tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    r, store, db = _run(tmp_path, "--workers", "2")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["status"], out["units_computed"], out["tables_computed"], out["workers"]) == ("completed", UNITS, TABLES, 2)
    assert_identical(read_arrays(store), reference)
    c = catalog(db)
    rec = c.get_sweep(1)
    assert rec.status == "completed" and rec.tables_done == TABLES and rec.counts["done"] == UNITS
    assert len({s.worker for s in c.shards(1)}) == 2  # both workers took units
    c.dispose()
    # the same command again resumes the finished sweep: nothing to compute, nothing rewritten
    again = run_cli("sweep", "run", str(tmp_path / "spec.yaml"), "--store", store, "--db", db)
    assert again.returncode == 0, again.stderr
    assert (json.loads(again.stdout)["sweep_id"], json.loads(again.stdout)["units_computed"]) == (1, 0)
    # another spec into that store is refused, and the store keeps its bytes
    other = write_spec(tmp_path / "other.yaml", seed=6)
    refused = run_cli("sweep", "run", str(other), "--store", store, "--db", db)
    assert refused.returncode == 2 and "--store" in refused.stderr and "gamut sweep resume 1" in refused.stderr
    assert_identical(read_arrays(store), reference)


def test_store_is_labelled_and_holds_physical_tables(reference: dict[str, np.ndarray], tmp_path: Path) -> None:
    import xarray as xr

    r, store, _ = _run(tmp_path, "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert_identical(read_arrays(store), reference)  # a second one-worker run: the same bytes
    ds = xr.open_zarr(store)  # consolidated: no warning under filterwarnings=error
    assert ds["polyjet_isotropic"].dims == ("m", "alpha", "wi", "wo")
    assert ds["polyjet_anisotropic"].dims == ("nu", "nv", "alpha", "wi_aniso", "wo")
    assert ds["dlp_noise"].dims == ("A", "B", "wi", "wo")
    assert ds["dlp_ridges"].dims == ("pitch_um", "inclination_deg", "wi_aniso", "wo")
    assert ds["alpha"].values.tolist() == [0.4, 0.9069] and ds["B"].values.tolist() == [16.0, 32.0]
    assert "ground" not in ds and "reference" not in zarr.open_group(store, mode="r")  # no comparison asked for
    assert all(decode_attrs(ds[f].attrs)["printable"] is True for f in FAMILIES)  # JSON text: netCDF has no bool
    assert ds["B"].attrs["units"] == "1/mm" and ds["polyjet_isotropic"].attrs["units"] == "1/sr"
    # wi_aniso: normal incidence once, then 40 deg at azimuths 0 and 90
    assert ds["theta_i_aniso_deg"].values.tolist() == [0, 40, 40] and ds["phi_i_aniso_deg"].values.tolist() == [0, 0, 90]
    np.testing.assert_allclose(np.linalg.norm(ds["wi_aniso_dir"].values, axis=1), 1.0, atol=1e-12)
    # the bins' projected solid angles sum to pi exactly (DESIGN section 6), and every table conserves energy
    omega = ds["wo_projected_solid_angle"].values
    assert math.isclose(omega.sum(), math.pi, rel_tol=1e-12)
    for fam in FAMILIES:
        v, se = ds[fam].values, ds[f"{fam}_stderr"].values
        # the splitting estimator is unbiased, not positive: a bin may dip below 0, never beyond its noise
        assert np.all(np.isfinite(v)) and np.all(v >= -5.0 * se), fam
        albedo = (v * omega).sum(axis=-1)
        assert albedo.max() < 1.0 and albedo.min() > 0.0, fam
    # the dark polyjet-black domes reflect a few percent; the resin's Fresnel reflection is ~4 % at normal incidence on
    # a flat, a little more on tilted facets, and less where the steeper relief (B = 32) sends it back into the resin
    a = (ds["dlp_noise"].values * omega).sum(-1)[..., 0]
    assert np.all((a > 0.02) & (a < 0.06)), a
    assert a[0, 1] < a[0, 0]  # twice the frequency, twice the slopes: more of the reflection is masked


def test_table_in_store_is_the_library_table_at_its_coordinates(reference: dict[str, np.ndarray]) -> None:
    """The sweep labels each table with the parameters it was simulated with (m=300, alpha=0.4 here)."""
    from gamut.dome.build import build_dome
    from gamut.ndf import make_ndf
    from gamut.profiles import load_profile
    from gamut.simulate.bins import HemisphereGrid
    from gamut.simulate.gonio import incidence_directions
    from gamut.simulate.polyjet import simulate_domes
    from workers.layout import dome_seed, table_seed

    mats = load_profile("polyjet-black").materials()
    ndf = make_ndf("blinn-phong", m=300.0)
    dome = build_dome(ndf, 80, 2.0, seed=dome_seed(5, "polyjet_isotropic", {"m": 300.0}))
    t = simulate_domes(ndf, 0.4, mats["dome"], mats["base"], incidence_directions([0, 40]), facets=80, dome=dome,
                       paths=50000, seed=table_seed(5, "polyjet_isotropic", {"m": 300.0, "alpha": 0.4}),
                       grid=HemisphereGrid(16), eq1=False).table
    assert reference["polyjet_isotropic"][1, 0].tobytes() == t.brdf.astype(np.float32).tobytes()
    assert reference["polyjet_isotropic_stderr"][1, 0].tobytes() == t.brdf_stderr.astype(np.float32).tobytes()


@pytest.mark.slow
def test_failing_unit_is_recorded_and_the_rest_completes_then_resume_fills_it(
        tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    env = cli_env(GAMUT_FAULT_UNITS="polyjet_isotropic/1")
    r, store, db = _run(tmp_path, "--workers", "2", env=env)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert out["status"] == "failed" and out["units_computed"] == UNITS - 1
    assert [(f["family"], f["index"]) for f in out["failed"]] == [("polyjet_isotropic", 1)]
    assert "InjectedFault" in out["failed"][0]["error"] and "polyjet_isotropic/1" in out["failed"][0]["error"]
    assert "gamut sweep resume 1" in r.stderr
    got = read_arrays(store)
    assert np.all(np.isnan(got["polyjet_isotropic"][1]))  # never computed: NaN, not a black table
    for k in got:
        if k.startswith("polyjet_isotropic"):
            assert got[k][0].tobytes() == reference[k][0].tobytes()
        else:
            assert got[k].tobytes() == reference[k].tobytes()
    s = run_cli("sweep", "status", "1", "--db", db, "--json")
    assert s.returncode == 0, s.stderr
    st = json.loads(s.stdout)
    assert st["status"] == "failed" and st["units"]["done"] == UNITS - 1 and st["units"]["failed"] == 1
    assert st["failed"][0]["index"] == 1 and "injected fault" in st["failed"][0]["error"]
    human = run_cli("sweep", "status", "1", "--db", db)
    assert "failed polyjet_isotropic/1" in human.stdout and "done 7" in human.stdout
    # the cause is gone: resume computes exactly the failed unit, and the store equals the clean run
    r2 = run_cli("sweep", "resume", "1", "--db", db, "--workers", "1")
    assert r2.returncode == 0, r2.stderr
    out2 = json.loads(r2.stdout)
    assert (out2["status"], out2["units_computed"], out2["tables_computed"]) == ("completed", 1, 2)
    assert_identical(read_arrays(store), reference)
    c = catalog(db)
    retried = [s for s in c.shards(1) if s.status == "done" and s.attempts == 2]
    assert [(s.family, s.index) for s in retried] == [("polyjet_isotropic", 1)] and retried[0].error is None
    c.dispose()


@pytest.mark.slow
def test_a_unit_that_kills_its_worker_ends_as_killed_worker(tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    env = cli_env(GAMUT_FAULT_UNITS="dlp_ridges/0:kill", DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="1")
    # allowed-failures 1: the unit's second worker death ends it; the units that shared no worker slot with it finish
    r, store, _ = _run(tmp_path, "--workers", "2", env=env)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert [(f["family"], f["index"]) for f in out["failed"]] == [("dlp_ridges", 0)]
    assert out["failed"][0]["error"].startswith("KilledWorker")
    assert out["units_computed"] == UNITS - 1
    got = read_arrays(store)
    assert got["dlp_noise"].tobytes() == reference["dlp_noise"].tobytes()
    assert np.all(np.isnan(got["dlp_ridges"][0]))
    assert got["dlp_ridges"][1].tobytes() == reference["dlp_ridges"][1].tobytes()


def _worker_processes(driver: psutil.Process) -> list[psutil.Process]:
    """The Dask worker processes the driver's nannies spawned (not the multiprocessing resource tracker)."""
    out = []
    for p in driver.children(recursive=True):
        try:
            if "spawn_main" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.Error:
            continue
    return out


@pytest.mark.slow
def test_worker_killed_mid_sweep_is_restarted_and_the_sweep_equals_a_clean_run(
        tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    spec = write_spec(tmp_path / "spec.yaml")
    store, db = str(tmp_path / "g.zarr"), f"sqlite:///{tmp_path / 'cat.db'}"
    proc = start_cli("sweep", "run", str(spec), "--store", store, "--db", db, "--workers", "2")
    try:
        driver = psutil.Process(proc.pid)
        _wait_for(lambda: _done(db) >= 1, 120, "a first unit")
        workers = _worker_processes(driver)
        assert len(workers) == 2
        done_at_kill = _done(db)
        workers[0].send_signal(signal.SIGKILL)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert done_at_kill < UNITS, "the worker was killed after the sweep had finished"
    assert proc.returncode == 0, err
    assert json.loads(out)["status"] == "completed"
    assert_identical(read_arrays(store), reference)


@pytest.mark.slow
def test_driver_killed_then_resume_computes_only_the_missing_units(tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    spec = write_spec(tmp_path / "spec.yaml")
    store, db = str(tmp_path / "g.zarr"), f"sqlite:///{tmp_path / 'cat.db'}"
    proc = start_cli("sweep", "run", str(spec), "--store", store, "--db", db, "--workers", "2")
    try:
        _wait_for(lambda: _done(db) >= 2, 120, "two units")
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its embedded cluster, as when its machine dies
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    c = catalog(db)
    done_before = {(s.family, s.index) for s in c.shards(1) if s.status == "done"}
    assert c.get_sweep(1).status == "running"  # nobody recorded the end
    c.dispose()
    st = json.loads(run_cli("sweep", "status", "1", "--db", db, "--json").stdout)
    assert "is gone" in st["note"] and "gamut sweep resume 1" in st["note"]
    assert 2 <= len(done_before) < UNITS
    r = run_cli("sweep", "resume", "1", "--db", db, "--workers", "2")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["status"] == "completed"
    assert out["units_computed"] == UNITS - len(done_before)  # only the missing units
    c = catalog(db)
    for s in c.shards(1):
        assert s.status == "done"
        assert s.attempts == (1 if (s.family, s.index) in done_before else 2), (s.family, s.index, s.attempts)
    c.dispose()
    assert_identical(read_arrays(store), reference)
    assert _leftovers(store) == []


def test_spec_whose_tasks_split_shards_is_refused_before_any_write(tmp_path: Path) -> None:
    families = json.loads(json.dumps(SPEC["families"]))
    families["polyjet_isotropic"] = {"m": [10, 300], "alpha": [0.2, 0.4, 0.6, 0.9069], "shard": {"alpha": 2},
                                     "task": {"alpha": 3}}
    families["polyjet_anisotropic"]["alpha"] = [0.2, 0.4, 0.6, 0.9069]
    spec = write_spec(tmp_path / "bad.yaml", families=families)
    r, store, _ = _run(tmp_path, spec=spec)
    assert r.returncode == 2
    assert "families.polyjet_isotropic.task.alpha" in r.stderr and "split shards" in r.stderr
    assert not Path(store).exists() and not (tmp_path / "cat.db").exists()


def test_bad_input_exits_2_naming_the_field_and_writes_nothing(tmp_path: Path) -> None:
    spec = write_spec(tmp_path / "bad.yaml", paths=10)
    r, store, _ = _run(tmp_path, spec=spec)
    assert r.returncode == 2 and "paths" in r.stderr and ">" not in r.stdout
    assert not Path(store).exists() and not (tmp_path / "cat.db").exists()
    r = run_cli("sweep", "run", "--preset", "huge")
    assert r.returncode == 2 and "--preset" in r.stderr and "small" in r.stderr
    r = run_cli("sweep", "run", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "cannot read" in r.stderr
    # an existing store is never overwritten
    (tmp_path / "taken.zarr").mkdir()
    (tmp_path / "taken.zarr" / "data.bin").write_bytes(b"keep")
    good = write_spec(tmp_path / "good.yaml")
    r = run_cli("sweep", "run", str(good), "--store", str(tmp_path / "taken.zarr"), "--db", f"sqlite:///{tmp_path / 'c.db'}")
    assert r.returncode == 2 and "--store" in r.stderr
    assert (tmp_path / "taken.zarr" / "data.bin").read_bytes() == b"keep"
    r = run_cli("sweep", "status", "7", "--db", f"sqlite:///{tmp_path / 'c.db'}")
    assert r.returncode == 2 and "no sweep 7" in r.stderr
    r = run_cli("sweep", "resume", "7", "--db", f"sqlite:///{tmp_path / 'c.db'}")
    assert r.returncode == 2 and "no sweep 7" in r.stderr
    r = run_cli("sweep", "list", "--db", "nosuchdriver://x")
    assert r.returncode == 2 and "--db" in r.stderr


def test_a_spec_sweeping_ground_is_refused_with_the_way_out(tmp_path: Path) -> None:
    families = {"dlp_noise": {"A": [1.0], "B": [32], "ground": [True, False]}}
    r, store, _ = _run(tmp_path, spec=write_spec(tmp_path / "old.yaml", families=families))
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "families.dlp_noise.ground" in r.stderr
    assert "profile" in r.stderr and "ideal_printer" in r.stderr
    assert not Path(store).exists()


def test_the_ideal_printer_is_simulated_apart_and_never_offered(tmp_path: Path) -> None:
    """compare: {ideal_printer: true}: reference/<family> arrays, same seeds without ground noise; the reader skips them."""
    import xarray as xr

    from api.gamut_store import load_gamut

    families = {"dlp_noise": SPEC["families"]["dlp_noise"], "dlp_ridges": SPEC["families"]["dlp_ridges"]}
    spec = write_spec(tmp_path / "compare.yaml", families=families, compare={"ideal_printer": True})
    r, store, db = _run(tmp_path, "--workers", "1", spec=spec)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["status"], out["units_computed"], out["tables_computed"]) == ("completed", 8, 12)
    c = catalog(db)
    assert {s.family for s in c.shards(1)} == {"dlp_noise", "dlp_ridges", "reference/dlp_noise", "reference/dlp_ridges"}
    c.dispose()
    printable, ideal = xr.open_zarr(store), xr.open_zarr(store, group="reference")
    for fam in families:
        assert ideal[fam].dims == printable[fam].dims and decode_attrs(ideal[fam].attrs)["printable"] is False
        assert decode_attrs(printable[fam].attrs)["printable"] is True
        for axis in printable[fam].dims[:-2]:
            assert ideal[axis].values.tolist() == printable[axis].values.tolist()
        # a different surface: without the printer's ground noise the tables differ far beyond their noise
        p, i = printable[fam].values, ideal[fam].values
        se = np.hypot(printable[f"{fam}_stderr"].values, ideal[f"{fam}_stderr"].values)
        z = np.abs(p - i) / np.maximum(se, 1e-12)
        assert np.all(z.reshape(*z.shape[:-2], -1).max(axis=-1) > 5.0), fam
    # the matcher's gamut is the printable arrays only: every entry is a table a printer makes
    gamut = load_gamut(store)
    assert [f.family for f in gamut.families] == ["dlp_noise", "dlp_ridges"]
    for f in gamut.families:
        np.testing.assert_array_equal(f.tables, printable[f.family].values)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def deployed_db(tmp_path: Path) -> Iterator[str]:
    """The catalog of the deployment: a fresh PostgreSQL schema where GAMUT_TEST_POSTGRES_URL is set, else SQLite."""
    if not POSTGRES_URL:
        yield f"sqlite:///{tmp_path / 'cat.db'}"
        return
    with postgres_schema(POSTGRES_URL) as url:
        yield url


def test_real_topology_scheduler_two_workers_and_the_sweep_client(tmp_path: Path, reference: dict[str, np.ndarray],
                                                                  deployed_db: str) -> None:
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    env = cli_env()
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        for name in ("w1", "w2"):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--name", name,
                 "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        spec = write_spec(tmp_path / "spec.yaml")
        store, db = str(tmp_path / "g.zarr"), deployed_db
        r = run_cli("sweep", "run", str(spec), "--store", store, "--db", db, "--scheduler", address, env=env)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["status"] == "completed" and out["units_computed"] == UNITS
        assert_identical(read_arrays(store), reference)
        c = catalog(db)
        workers = {s.worker for s in c.shards(1)}
        c.dispose()
        assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


@pytest.mark.slow
def test_s3_store_through_an_s3_server_on_loopback(tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    """The same sweep into ``s3://`` (moto's S3 server stands in for MinIO / AWS, which are outside the project)."""
    pytest.importorskip("s3fs")
    from moto.server import ThreadedMotoServer

    port = _free_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port)
    server.start()
    try:
        endpoint = f"http://127.0.0.1:{port}"
        creds = {"AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test", "AWS_DEFAULT_REGION": "us-east-1"}
        import boto3
        import s3fs

        boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1", aws_access_key_id="test",
                     aws_secret_access_key="test").create_bucket(Bucket="gamut")  # noqa: S106 (the stand-in server's keys)
        fs = s3fs.S3FileSystem(key="test", secret="test",  # noqa: S106 (the stand-in server's keys)
                               client_kwargs={"endpoint_url": endpoint, "region_name": "us-east-1"})
        env = cli_env(GAMUT_S3_ENDPOINT_URL=endpoint, **creds)
        spec = write_spec(tmp_path / "spec.yaml")
        r = run_cli("sweep", "run", str(spec), "--store", "s3://gamut/it.zarr", "--db", f"sqlite:///{tmp_path / 'c.db'}",
                    "--workers", "2", env=env)
        assert r.returncode == 0, r.stderr
        opts = {"key": "test", "secret": "test", "client_kwargs": {"endpoint_url": endpoint, "region_name": "us-east-1"}}
        assert_identical(read_arrays("s3://gamut/it.zarr", opts), reference)
        assert fs.exists("gamut/it.zarr/zarr.json")
        # one object per shard: polyjet_isotropic has 2 shards (one per m), each of 2 tables
        shards = [p for p in fs.find("gamut/it.zarr/polyjet_isotropic") if "/c/" in p]
        assert len(shards) == 2
        # the store is consolidated: zarr opens it from one metadata document
        from zarr.storage import FsspecStore

        g = zarr.open_group(FsspecStore.from_url("s3://gamut/it.zarr", storage_options=opts, read_only=True), mode="r",
                            use_consolidated=True)
        assert g.metadata.consolidated_metadata is not None
    finally:
        server.stop()


@pytest.mark.slow
def test_ctrl_c_records_the_sweep_as_interrupted_and_resume_finishes_it(
        tmp_path: Path, reference: dict[str, np.ndarray]) -> None:
    spec = write_spec(tmp_path / "spec.yaml")
    store, db = str(tmp_path / "g.zarr"), f"sqlite:///{tmp_path / 'cat.db'}"
    # one worker: the units run one after another, so 7 of the 8 are still to come when the first is recorded (with
    # two, the rest finished before the interrupt reached the driver, and the test had nothing to test)
    proc = start_cli("sweep", "run", str(spec), "--store", store, "--db", db, "--workers", "1")
    try:
        _wait_for(lambda: _done(db) >= 1, 120, "a first unit")
        proc.send_signal(signal.SIGINT)  # the driver only, as a terminal's Ctrl-C would reach it first
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    c = catalog(db)
    rec = c.get_sweep(1)
    c.dispose()
    if rec.status == "completed":  # the signal came after the last unit: nothing to test this time
        pytest.skip("the sweep finished before the interrupt reached it")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "gamut sweep resume" in err
    assert rec.status == "interrupted" and "KeyboardInterrupt" in (rec.error or "")
    r = run_cli("sweep", "resume", "1", "--db", db, "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["units_computed"] == UNITS - rec.counts["done"]
    assert_identical(read_arrays(store), reference)
    assert _leftovers(store) == []
