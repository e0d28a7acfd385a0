"""Targets with Schlick's Fresnel factor over HTTP: the field is taken, changes the match, and is refused by name."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from gamut.client.targets import parse_target
from gamut.errors import InvalidParameterError
from tests.api.gamut_fixture import assert_error, gamut_client, write_store

GGX = {"model": "ggx", "kd": 0.02, "ks": 0.04, "alpha": 0.2}


@pytest.fixture(scope="module")
def client(tmp_path_factory) -> Iterator[httpx.Client]:
    tmp = tmp_path_factory.mktemp("fresnel")
    with gamut_client(write_store(str(tmp / "gamut.zarr")), tmp) as c:
        yield c


def _match(client: httpx.Client, target: dict) -> dict:
    r = client.post("/v1/match", json={"target": target, "printer": "any", "k": 1})
    assert r.status_code == 200, r.text
    return dict(r.json()["matches"][0])


def test_a_schlick_target_is_the_library_target_with_schlick(client: httpx.Client) -> None:
    plain, schlick = _match(client, GGX), _match(client, {**GGX, "fresnel": "schlick"})
    assert _match(client, {**GGX, "fresnel": "none"})["error"] == plain["error"]
    assert schlick["error"] != plain["error"]


def test_an_unknown_fresnel_is_a_422_naming_the_field(client: httpx.Client) -> None:
    r = client.post("/v1/match", json={"target": {**GGX, "fresnel": "dielectric"}, "printer": "any", "k": 1})
    assert_error(r, 422, "target.fresnel")


def test_the_cli_spelling_takes_fresnel() -> None:
    assert parse_target("ggx:kd=0.02,ks=0.04,alpha=0.2,fresnel=schlick") == {**GGX, "fresnel": "schlick"}
    with pytest.raises(InvalidParameterError, match="fresnel"):
        parse_target("ggx:kd=0.02,ks=0.04,alpha=0.2,fresnel=glass")
