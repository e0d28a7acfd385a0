"""Recipes issued by matches: ids resolve, files download with their media types and parse, unknowns are 404."""

from __future__ import annotations

import io
import json
import struct
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from api.recipes import RecipeStore
from tests.api.gamut_fixture import SPEC, assert_error, dlp_entry, gamut_client, polyjet_entry, write_store
from workers.catalog import Catalog
from workers.layout import dome_seed

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Iterator[tuple[httpx.Client, Path]]:
    tmp = tmp_path_factory.mktemp("recipes")
    store = write_store(str(tmp / "store"))
    with gamut_client(store, tmp) as c:
        yield c, tmp


def best(client: httpx.Client, target: dict, printer: str = "any") -> dict:
    r = client.post("/v1/match", json={"target": target, "printer": printer, "k": 1})
    assert r.status_code == 200, r.text
    return dict(r.json()["matches"][0])


def check_stl(data: bytes) -> int:
    """Return the triangle count of a binary STL after checking its size, 80 + 4 + 50 n bytes."""
    (n,) = struct.unpack_from("<I", data, 80)
    assert n > 0 and len(data) == 84 + 50 * n
    return int(n)


def test_a_polyjet_recipe_is_the_swept_dome(served):
    client, _ = served
    m = best(client, polyjet_entry(30.0, 0.4))
    r = client.get(f"/v1/recipes/{m['recipe_id']}")
    assert r.status_code == 200, r.text
    recipe = r.json()
    assert recipe["recipe_id"] == m["recipe_id"]
    assert (recipe["printer"], recipe["family"], recipe["profile"]) == ("polyjet", "polyjet_isotropic", "polyjet-black")
    assert recipe["params"] == m["params"] and recipe["alpha"] == pytest.approx(m["params"]["alpha"])
    # the sweep's dome: its seed, facet count and radius
    assert recipe["dome"]["seed"] == dome_seed(SPEC["seed"], "polyjet_isotropic", {"m": 30.0})
    assert recipe["dome"]["facets"] == SPEC["dome"]["facets"]
    assert recipe["files"] == ["dome.stl", "dome.3mf", "tile.stl", "recipe.json"]
    types = {"dome.stl": "model/stl", "dome.3mf": "model/3mf", "tile.stl": "model/stl", "recipe.json": "application/json"}
    for name, media_type in types.items():
        f = client.get(f"/v1/recipes/{m['recipe_id']}/files/{name}")
        assert f.status_code == 200 and f.headers["content-type"].split(";")[0] == media_type
        head = client.head(f"/v1/recipes/{m['recipe_id']}/files/{name}")  # what a download manager asks first
        assert head.status_code == 200 and head.content == b"" and head.headers["content-type"] == f.headers["content-type"]
        assert int(head.headers["content-length"]) == len(f.content)
        if name.endswith(".stl"):
            check_stl(f.content)
        elif name.endswith(".3mf"):
            with zipfile.ZipFile(io.BytesIO(f.content)) as z:
                assert "3D/3dmodel.model" in z.namelist()
        else:
            assert json.loads(f.content)["params"] == m["params"]


def test_a_dlp_recipe(served):
    client, _ = served
    m = best(client, dlp_entry(3.0, 50.0), printer="dlp")
    recipe = client.get(f"/v1/recipes/{m['recipe_id']}").json()
    assert (recipe["printer"], recipe["family"], recipe["params"]) == ("dlp", "dlp_noise", {"A": 3.0, "B": 50.0})
    # printed by the sweep's dlp profile, whose ground noise every prediction includes
    assert recipe["profile"]["name"] == "dlp" and recipe["profile"]["ground_octaves"]
    assert "ground" not in recipe["params"]
    assert recipe["size_mm"] == pytest.approx(SPEC.get("dlp", {}).get("size_mm", [2.0, 2.0]), abs=0.05)
    png = client.get(f"/v1/recipes/{m['recipe_id']}/files/layer.png")
    assert png.headers["content-type"] == "image/png" and png.content.startswith(PNG_SIGNATURE)
    archive = client.get(f"/v1/recipes/{m['recipe_id']}/files/stack.zip")
    assert archive.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(archive.content)) as z:
        pngs = [n for n in z.namelist() if n.endswith(".png")]
        assert len(pngs) == recipe["layers"]
        assert z.read(pngs[-1]).startswith(PNG_SIGNATURE)


def test_the_same_match_issues_the_same_recipe_and_it_survives_a_restart(served):
    client, tmp = served
    a = best(client, polyjet_entry(100.0, 0.7))
    b = best(client, polyjet_entry(100.0, 0.7))
    assert a["recipe_id"] == b["recipe_id"]
    assert not (tmp / "recipes" / "recipes" / a["recipe_id"]).exists()  # the catalog holds it; nothing is built yet
    catalog = Catalog(f"sqlite:///{tmp / 'catalog.db'}")  # the served app's
    fresh = RecipeStore(tmp / "recipes", catalog=lambda: catalog)  # a restarted service reads it back from the catalog
    try:
        assert fresh.recipe(a["recipe_id"]).to_dict()["params"] == a["params"]
    finally:
        fresh.close()
        catalog.dispose()


def test_unknown_recipes_and_files_are_404_naming_them(served):
    client, _ = served
    err = assert_error(client.get("/v1/recipes/r_000000000000000000000000"), 404, "recipe_id")
    assert "r_000000000000000000000000" in err["message"]
    assert_error(client.get("/v1/recipes/..%2F..%2Fetc"), 404)
    m = best(client, polyjet_entry(10.0, 0.3))
    err = assert_error(client.get(f"/v1/recipes/{m['recipe_id']}/files/layer.png"), 404, "name")
    assert client.head(f"/v1/recipes/{m['recipe_id']}/files/layer.png").status_code == 404
    assert "layer.png" in err["message"] and "dome.stl" in err["message"]
    assert_error(client.get(f"/v1/recipes/{m['recipe_id']}/files/..%2Frecipe.json"), 404)


def test_an_internal_error_has_the_error_body_without_internals(served):
    client, tmp = served
    m = best(client, polyjet_entry(10.0, 0.5))
    assert client.get(f"/v1/recipes/{m['recipe_id']}").status_code == 200  # its files are written
    (tmp / "recipes" / "recipes" / m["recipe_id"] / "files" / "recipe.json").write_text('{"printer": "polyjet", "fam')
    err = assert_error(client.get(f"/v1/recipes/{m['recipe_id']}"), 500)
    assert err["code"] == "internal_error" and "JSONDecodeError" not in err["message"] and str(tmp) not in err["message"]


def test_a_recorded_ideal_printer_request_is_refused_and_a_printable_one_built(served):
    """Requests recorded while ground was a sweep axis: ground = false (an ideal printer) is never a recipe."""
    client, tmp = served
    catalog = Catalog(f"sqlite:///{tmp / 'catalog.db'}")  # the served app's, as an older worker recorded them
    older = RecipeStore(tmp / "older", catalog=lambda: catalog)
    try:
        ideal = older.issue("dlp", "dlp_noise", {"A": 1.0, "B": 10.0, "ground": False}, {"size_mm": [0.5, 0.5]})
        printable = older.issue("dlp", "dlp_noise", {"A": 1.0, "B": 10.0, "ground": True}, {"size_mm": [0.5, 0.5]})
    finally:
        older.close()
        catalog.dispose()
    err = assert_error(client.get(f"/v1/recipes/{ideal}"), 422, "params.ground")
    assert err["code"] == "not_printable" and "no printer makes" in err["message"]
    assert client.get(f"/v1/recipes/{ideal}/files/layer.png").status_code == 422
    recipe = client.get(f"/v1/recipes/{printable}")
    assert recipe.status_code == 200, recipe.text
    assert recipe.json()["params"] == {"A": 1.0, "B": 10.0}


def test_a_match_whose_recipes_cannot_be_recorded_is_a_503_and_is_not_kept(tmp_path):
    """The recipes are written off the match thread, but still before the answer: with the catalog's recipes table
    migrated away the match is a 503 (no id answered that nobody can resolve), the answer is not kept, and once the
    catalog is whole again the same request is matched afresh and its ids resolve."""
    from sqlalchemy import create_engine

    from workers.catalog.migrate import downgrade, upgrade

    store = write_store(str(tmp_path / "store"))
    body = {"target": polyjet_entry(30.0, 0.4), "k": 2}
    with gamut_client(store, tmp_path) as client:
        assert client.get("/v1/sweeps").status_code == 200  # the embedded catalog is made and migrated
        engine = create_engine(f"sqlite:///{tmp_path / 'catalog.db'}")
        downgrade(engine, "0001")
        r = client.post("/v1/match", json=body)
        assert_error(r, 503)
        assert "catalog" in r.json()["error"]["message"]
        assert client.post("/v1/match", json=body).status_code == 503  # not answered from a kept answer either
        upgrade(engine)
        engine.dispose()
        r = client.post("/v1/match", json=body)
        assert r.status_code == 200, r.text
        for m in r.json()["matches"]:
            assert client.get(f"/v1/recipes/{m['recipe_id']}").json()["params"] == m["params"]
