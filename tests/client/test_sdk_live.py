"""The SDK against the real service: in-process (ASGI transport) and a live ``gamut serve`` on loopback."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import httpx
import pytest
import trimesh

from api.app import create_app
from api.quickstart import running_service
from api.settings import Settings
from gamut.client import AsyncClient, Client, NotFoundError, RetryPolicy, ValidationError
from gamut.io.layerstack import read_sl1
from gamut.io.png import decode_png
from tests.api.gamut_fixture import ALPHA_SPACING, dlp_entry, free_port, polyjet_entry, stop, write_store


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    return write_store(str(tmp_path_factory.mktemp("sdk") / "g.zarr"))


def test_async_client_in_process_finds_a_gamut_entry(store: str, tmp_path: Path) -> None:
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"), store=store, recipes_dir=tmp_path / "r", rate=None)

    async def run() -> None:
        transport = httpx.ASGITransport(app=app)
        async with AsyncClient("http://gamut.local", transport=transport) as c:
            best = (await c.match(polyjet_entry(30.0, 0.4), printer="polyjet", k=3))[0]
            assert best.family == "polyjet_isotropic" and best.params["m"] == 30.0
            assert abs(best.params["alpha"] - 0.4) < ALPHA_SPACING / 2 and best.error < 1e-3
            recipe = await c.recipe(best.recipe_id or "")
            assert "dome.stl" in recipe["files"]
            stl = await c.recipe_file(best.recipe_id or "", "dome.stl")
            assert len(stl) == 84 + 50 * int.from_bytes(stl[80:84], "little")
            with pytest.raises(ValidationError) as info:
                await c.match({"model": "blinn-phong", "kd": 0.1, "ks": 0.2}, k=1)
            assert info.value.field == "target.m"

    asyncio.run(run())



def _check_file(name: str, data: bytes, recipe: dict, path: Path) -> None:
    """Each file type opens in the tool people use for it, byte for byte as the service sent it."""
    path.write_bytes(data)
    if name.endswith(".json"):
        assert json.loads(data) == {k: v for k, v in recipe.items() if k != "recipe_id"}  # JSON, not a Python repr
    elif name.endswith(".stl"):
        mesh = trimesh.load(path, file_type="stl")
        assert mesh.is_watertight and mesh.volume > 0
    elif name.endswith(".3mf"):
        with zipfile.ZipFile(path) as zf:
            assert "3D/3dmodel.model" in zf.namelist()
    elif name.endswith(".png"):
        assert decode_png(data).values.size > 0
    elif name.endswith(".zip"):
        assert read_sl1(path).layers
    else:
        raise AssertionError(f"no check for {name}")


@pytest.mark.parametrize("printer", ["polyjet", "dlp"])
def test_every_recipe_file_through_both_clients_opens_as_its_type(store: str, tmp_path: Path, printer: str) -> None:
    app = create_app(Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}"), store=store, recipes_dir=tmp_path / "r", rate=None)
    target = polyjet_entry(30.0, 0.4) if printer == "polyjet" else dlp_entry(1.0, 32.0)
    with running_service(app) as url:  # real HTTP on loopback
        with Client(url) as c:
            best = c.match(target, printer=printer, k=1)[0]
            recipe = c.recipe(best.recipe_id or "")
            assert recipe["files"]
            for name in recipe["files"]:
                _check_file(name, c.recipe_file(best.recipe_id or "", name), recipe, tmp_path / f"sync-{name}")

        async def run() -> None:
            async with AsyncClient(url) as c:
                for name in recipe["files"]:
                    _check_file(name, await c.recipe_file(best.recipe_id or "", name), recipe, tmp_path / f"async-{name}")

        asyncio.run(run())


def test_sync_client_against_a_live_gamut_serve(store: str, tmp_path: Path) -> None:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAMUT_")} | {"PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen([sys.executable, "-m", "gamut.cli.main", "serve", "--store", store, "--db",
                             f"sqlite:///{tmp_path / 'c.db'}", "--port", str(port), "--recipes-dir", str(tmp_path / "r")],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"http://127.0.0.1:{port}"
        with Client(url, retry=RetryPolicy(retries=40, backoff=0.25, max_backoff=0.25)) as c:  # waits for the start
            assert c.health()["status"] == "ok"
            assert c.gamut()["families"]
            e = polyjet_entry(100.0, 0.5)
            best = c.match(f"blinn-phong:kd={e['kd']!r},ks={e['ks']!r},m=100", printer="polyjet", k=1)[0]
            assert best.family == "polyjet_isotropic" and best.params["m"] == 100.0
            assert set(c.recipe(best.recipe_id or "")["files"]) >= {"dome.stl", "dome.3mf", "tile.stl"}
            with pytest.raises(NotFoundError):
                c.recipe("r_nosuch")
    finally:
        stop(proc, timeout=20)
    assert proc.returncode is not None


def test_serve_refuses_a_store_that_is_not_a_gamut(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "gamut.cli.main", "serve", "--store", str(tmp_path / "none.zarr")],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "--store" in r.stderr and "gamut sweep run" in r.stderr
