"""``gamut serve`` as a subprocess: its one settings object, the rate shared by its workers, no open public port."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.api.gamut_fixture import free_port, stop, write_store


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    return write_store(str(tmp_path_factory.mktemp("serve") / "gamut.zarr"))


def _env(**extra: str) -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("GAMUT_")} | {"PYTHONWARNINGS": "ignore", **extra}


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.7", "example.org"])  # noqa: S104 - what is refused
def test_a_public_host_without_an_api_key_is_refused(store: str, tmp_path: Path, host: str) -> None:
    r = subprocess.run([sys.executable, "-m", "gamut.cli.main", "serve", "--store", store, "--host", host, "--port",
                        str(free_port()), "--db", f"sqlite:///{tmp_path / 'c.db'}"], env=_env(), capture_output=True,
                       text=True, timeout=60, check=False)
    assert r.returncode == 2, r.stderr
    assert "--host" in r.stderr and "GAMUT_API_KEY" in r.stderr


@pytest.mark.slow  # two worker processes start: about 30 s on a loaded machine
def test_two_workers_share_the_rate_and_burst(store: str, tmp_path: Path) -> None:
    """--workers 2 gives each process half the bucket: over both, at most ``burst`` requests pass at once."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "gamut.cli.main", "serve", "--store", store, "--db",
                             f"sqlite:///{tmp_path / 'c.db'}", "--port", str(port), "--workers", "2", "--rate", "0.001",
                             "--no-access-log"], env=_env(GAMUT_RATE_BURST="4", GAMUT_STORE=str(tmp_path / "none.zarr")),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(300):  # both workers up: the health paths are not metered
            try:
                if httpx.get(f"{url}/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            proc.poll()
            assert proc.returncode is None, "gamut serve exited"
            time.sleep(0.2)
        statuses = []
        for _ in range(16):  # a new connection each time: the kernel hands them to either worker
            with httpx.Client(base_url=url, timeout=10) as c:
                statuses.append(c.get("/v1/printers").status_code)
        assert set(statuses) <= {200, 429}
        assert 1 <= statuses.count(200) <= 4, statuses  # --store, not GAMUT_STORE: the printers answer
    finally:
        stop(proc)
