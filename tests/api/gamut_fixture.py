"""A small synthetic gamut store for the API tests, written without Mitsuba, and a server over it.

The tables are those of :mod:`tests.match.test_gamut`: the paper's Eq. 1 mixtures
``(1 - alpha) kd_base / pi + alpha f_lobe`` of a Lambertian base and Blinn-Phong lobes
(``polyjet_isotropic[m, alpha]``) and Lambert plus Beckmann lobes (``dlp_noise[A, B]``),
on a 16 x 16 grid at 0, 30 and 60 degrees of incidence, written by :mod:`workers.store` as a sweep writes them.
"""

from __future__ import annotations

import socket
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

from api.app import create_app
from api.guards import RateLimit
from api.settings import Settings
from tests.api.test_app import serve
from tests.match.test_gamut import KD_BASE, KD_DLP, KS, beckmann_alpha, synthetic_gamut
from workers.spec import parse_spec
from workers.store import consolidate_store, create_gamut, write_block

SPEC = {
    "name": "api-synthetic", "seed": 11, "incidence_deg": [0, 30, 60], "paths": 1000, "bins": 16, "dome": {"facets": 200},
    "families": {
        "polyjet_isotropic": {"m": [10, 30, 100], "alpha": [0.1, 0.3, 0.5, 0.7, 0.9]},
        "dlp_noise": {"A": [1, 3], "B": [10, 30, 50, 70]},
    },
}
ALPHA_SPACING = 0.2


def free_port() -> int:
    """A TCP port free on loopback now (for a ``gamut serve`` subprocess)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def write_store(location: str) -> str:
    """Write the synthetic gamut store at ``location``; return it."""
    create_gamut(location, parse_spec(SPEC), sweep_id=1)
    for fam in synthetic_gamut().families:
        if fam.family not in SPEC["families"]:
            continue
        start = (0,) * (fam.tables.ndim - 2)
        write_block(location, fam.family, start, fam.tables.shape[:-2], fam.tables, 0.01 * fam.tables)
    consolidate_store(location)
    return location


def polyjet_entry(m: float, alpha: float) -> dict[str, Any]:
    """The Blinn-Phong target equal to the polyjet_isotropic table at (m, alpha) (interpolated between sweep points)."""
    return {"model": "blinn-phong", "kd": (1.0 - alpha) * KD_BASE, "ks": alpha * KS, "m": m}


def dlp_entry(a: float, b: float) -> dict[str, Any]:
    """The Beckmann target equal to the dlp_noise table at (A, B)."""
    return {"model": "beckmann", "kd": KD_DLP, "ks": 0.85, "alpha": beckmann_alpha(a, b)}


@contextmanager
def gamut_client(store: str | None, tmp: Path, *, settings: Settings | None = None, rate: RateLimit | None = None,
                 max_body_bytes: int = 64 * 1024 * 1024) -> Iterator[httpx.Client]:
    """Serve an app over ``store`` (recipes under ``tmp``; no rate limit unless asked) and yield a client."""
    settings = settings or Settings(db_url=f"sqlite:///{tmp / 'catalog.db'}", table_cache=str(tmp / "tables"))
    app = create_app(settings, store=store, recipes_dir=tmp / "recipes", rate=rate, max_body_bytes=max_body_bytes)
    with serve(app) as client:
        yield client


def stop(proc: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
    """Stop a ``gamut serve`` subprocess as a supervisor would: SIGTERM, then SIGKILL after ``timeout`` seconds."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def assert_error(response: httpx.Response, status: int, field: str | None = None) -> dict[str, Any]:
    """Check the one error body (api.errors) with its status and field; return its ``error`` object."""
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/json")
    body = response.json()
    err = body["error"]
    assert set(err) == {"status", "code", "message", "field"}
    assert err["status"] == status and isinstance(err["code"], str) and err["message"]
    assert err["field"] == field, err
    assert "Traceback" not in response.text
    return dict(err)
