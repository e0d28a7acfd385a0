"""POST /v1/svbrdf and GET /v1/jobs/{id}/files/{name} over real HTTP on the synthetic gamut store.

Each label's target is a gamut entry (tests.api.gamut_fixture), so its region must come back matched to that entry;
the job's top layer must hold, per region, that region's recipe's own layer image.
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from PIL import Image

from gamut.dlp import layer_image
from gamut.io.png import decode_png, encode_png
from gamut.recipes import make_recipe
from tests.api.gamut_fixture import assert_error, dlp_entry, gamut_client, polyjet_entry, write_store
from tests.recipes.test_svbrdf import assert_same_grey_levels


@pytest.fixture(scope="module")
def client(tmp_path_factory) -> Iterator[httpx.Client]:
    store = write_store(str(tmp_path_factory.mktemp("gamut") / "store"))
    with gamut_client(store, tmp_path_factory.mktemp("app")) as c:
        yield c


def two_regions() -> np.ndarray:
    labels = np.full((20, 30), 3, dtype=np.uint8)
    labels[:, 15:] = 9
    return labels


def post(client: httpx.Client, labels: bytes | None, targets: object, printer: str = "dlp", size_mm: str = "2,1.5"):
    files = {"labels": ("labels.png", labels, "image/png")} if labels is not None else None
    text = targets if isinstance(targets, str) else json.dumps(targets)
    return client.post("/v1/svbrdf", files=files, data={"targets": text, "printer": printer, "size_mm": size_mm}, timeout=120)


def test_a_dlp_job_matches_each_region_and_holds_its_patterns(client):
    labels = two_regions()
    targets = {"3": dlp_entry(1.0, 10.0), "9": dlp_entry(3.0, 50.0)}
    r = post(client, encode_png(labels), targets)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["printer"] == "dlp" and set(body["files"]) == {"layer.png", "stack.zip", "job.json"}
    regions = {reg["label"]: reg for reg in body["regions"]}
    assert {k: v["pixels"] for k, v in regions.items()} == {3: 300, 9: 300}
    assert regions[3]["match"]["params"] == {"A": 1.0, "B": 10.0}
    assert regions[9]["match"]["params"] == {"A": 3.0, "B": 50.0}
    assert regions[9]["match"]["rank"] == 1 and regions[9]["match"]["error"] < 1e-3
    top = decode_png(client.get(f"/v1/jobs/{body['job_id']}/files/layer.png").content).values
    half = top.shape[1] / 2
    for label, cols in ((3, slice(0, int(half) - 1)), (9, slice(int(half) + 1, None))):
        recipe_json = client.get(f"/v1/recipes/{regions[label]['match']['recipe_id']}").json()
        recipe = make_recipe("dlp", recipe_json["family"], recipe_json["params"])
        size = (top.shape[1] * recipe.printer.pitch_um / 1000, top.shape[0] * recipe.printer.pitch_um / 1000)
        single = layer_image(recipe.pattern, recipe.printer, size).values
        assert_same_grey_levels(top[:, cols], single[:, cols])
    r = client.get(f"/v1/jobs/{body['job_id']}/files/stack.zip")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"


def test_a_polyjet_job_places_each_regions_domes(client):
    labels = two_regions()
    targets = {"3": polyjet_entry(30.0, 0.3), "9": polyjet_entry(100.0, 0.7)}
    r = post(client, encode_png(labels), targets, printer="polyjet", size_mm="30,20")
    assert r.status_code == 200, r.text
    body = r.json()
    assert set(body["files"]) == {"job.stl", "placement.json"}
    regions = {reg["label"]: reg for reg in body["regions"]}
    assert regions[3]["match"]["params"]["m"] == 30.0 and regions[9]["match"]["params"]["m"] == 100.0
    placement = client.get(f"/v1/jobs/{body['job_id']}/files/placement.json").json()
    fractions = {reg["label"]: reg["covered_fraction"] for reg in placement["regions"]}
    # denser region, denser domes (the edge bands are bounded in tests/recipes/test_svbrdf.py)
    assert fractions[9] > 1.5 * fractions[3]
    for d in placement["domes"]:
        assert (d["x_mm"] >= 15.0) == (d["label"] == 9)
    r = client.get(f"/v1/jobs/{body['job_id']}/files/job.stl")
    assert r.status_code == 200 and r.headers["content-type"] == "model/stl"


def test_errors_name_the_field(client, tmp_path):
    png = encode_png(two_regions())
    good = {"3": dlp_entry(1.0, 10.0), "9": dlp_entry(3.0, 50.0)}
    assert_error(post(client, b"not a png", good), 422, "labels")
    assert_error(post(client, None, good), 422, "labels")
    assert_error(post(client, png, {"3": good["3"]}), 422, "targets.9")
    assert_error(post(client, png, {**good, "9": {**good["9"], "ks": -1}}), 422, "targets.9.ks")
    assert_error(post(client, png, {**good, "9": {"model": "beckmann", "kd": 0.1, "ks": 0.5}}), 422, "targets.9.alpha")
    assert_error(post(client, png, "{not json"), 422, "targets")
    assert_error(post(client, png, good, size_mm="2"), 422, "size_mm")
    assert_error(post(client, png, good, size_mm="-1,2"), 422, "size_mm")
    assert_error(post(client, png, good, printer="sla"), 422, "printer")
    assert_error(client.get("/v1/jobs/j_nope/files/layer.png"), 404)


def saved(image: Image.Image) -> bytes:
    out = io.BytesIO()
    image.save(out, "PNG")
    return out.getvalue()


def test_a_filename_with_a_semicolon_survives(client):
    targets = {"3": dlp_entry(1.0, 10.0), "9": dlp_entry(3.0, 50.0)}
    for filename in ("my;labels.png", "a; name=targets.png"):  # the hand-made parser cut the first, renamed the second
        r = client.post("/v1/svbrdf", files={"labels": (filename, encode_png(two_regions()), "image/png")},
                        data={"targets": json.dumps(targets), "printer": "dlp", "size_mm": "2,1.5"}, timeout=120)
        assert r.status_code == 200, r.text
        assert r.json()["label_map"] == {"filename": filename, "mode": "L", "width": 30, "height": 20}


def test_palette_rgb_and_1_bit_maps_label_by_index_colour_and_bit(client):
    index = two_regions()  # labels 3 (left) and 9 (right)
    palette = Image.fromarray(index, mode="L").convert("P")
    palette.putpalette([0] * 9 + [200, 30, 30] + [0] * 15 + [30, 30, 200] + [0] * (768 - 30))
    rgb = np.zeros((*index.shape, 3), np.uint8)
    rgb[index == 3], rgb[index == 9] = (255, 0, 0), (0, 0, 255)
    bits = index == 9
    cases = [(saved(palette), {"3": dlp_entry(1.0, 10.0), "9": dlp_entry(3.0, 50.0)}, {3: "3", 9: "9"}),
             (saved(Image.fromarray(rgb)), {"#FF0000": dlp_entry(1.0, 10.0), str(0x0000FF): dlp_entry(3.0, 50.0)},
              {0xFF0000: "#ff0000", 0x0000FF: "255"}),
             (saved(Image.fromarray(bits)), {"0": dlp_entry(1.0, 10.0), "1": dlp_entry(3.0, 50.0)}, {0: "0", 1: "1"})]
    for png, targets, keys in cases:
        r = post(client, png, targets)
        assert r.status_code == 200, r.text
        regions = {reg["label"]: reg for reg in r.json()["regions"]}
        assert {k: v["target_key"] for k, v in regions.items()} == keys
        left, right = sorted(keys, key=lambda k: k != next(iter(keys)))
        assert regions[left]["pixels"] == regions[right]["pixels"] == 300
        assert regions[left]["match"]["params"] == {"A": 1.0, "B": 10.0}
        assert regions[right]["match"]["params"] == {"A": 3.0, "B": 50.0}
    r = post(client, cases[1][0], {"#ff0000": dlp_entry(1.0, 10.0)})
    assert_error(r, 422, "targets.#0000ff")
    assert "255 = #0000ff" in r.json()["error"]["message"]


def test_a_footprint_larger_than_the_build_area_or_the_mesh_bound_is_refused_at_once(client):
    start = time.perf_counter()
    r = post(client, encode_png(np.zeros((1, 1), np.uint8)), {"0": polyjet_entry(30.0, 0.9)}, printer="polyjet",
             size_mm="300,300")  # 6438 domes: 11 s and a 490 MiB STL before
    err = assert_error(r, 422, "size_mm")
    assert "triangles: more than a job may have (1000000" in err["message"]
    assert time.perf_counter() - start < 5.0
    err = assert_error(post(client, encode_png(two_regions()), {"3": polyjet_entry(30.0, 0.3), "9": polyjet_entry(30.0, 0.3)},
                            printer="polyjet", size_mm="500,100"), 422, "size_mm")
    assert "490 x 390 mm" in err["message"]
    err = assert_error(post(client, encode_png(two_regions()), {"3": dlp_entry(1.0, 10.0), "9": dlp_entry(1.0, 10.0)},
                            size_mm="40,10"), 422, "size_mm")
    assert "projector" in err["message"]


def test_more_labels_than_a_job_takes_are_refused(client):
    rgb = np.zeros((1, 257, 3), np.uint8)
    rgb[0, :, 2] = np.arange(257) % 256
    rgb[0, 256, 1] = 1
    targets = {str(k): dlp_entry(1.0, 10.0) for k in range(257)}  # 0x000000..0x0000ff and 0x000100
    err = assert_error(post(client, saved(Image.fromarray(rgb)), targets), 422, "labels")
    assert "257 distinct labels" in err["message"]


def test_a_form_field_past_the_part_limit_is_a_422_about_the_form(client):
    """Starlette refuses a text field over 1 MiB (400 from its form parser): answered as the invalid form it is."""
    r = post(client, encode_png(two_regions()), "x" * (1024 * 1024 + 10))
    err = assert_error(r, 422)
    assert err["message"].startswith("the multipart form cannot be read") and "JSON" not in err["message"]
