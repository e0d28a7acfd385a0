"""Schemathesis over the whole OpenAPI schema of the service, served over real HTTP on a synthetic gamut store.

Every operation of ``/openapi.json`` gets generated requests, valid and
invalid (schemathesis's default phases: examples, coverage, fuzzing); every
answer must be no server error (``not_a_server_error``), have a documented
status code and content type, and conform to the documented response schema.
The rate limit is off for the run.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import content_type_conformance, response_schema_conformance, status_code_conformance

from api.app import create_app
from api.settings import Settings
from tests.api.gamut_fixture import gamut_client, write_store

#: the checks run on every answer
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def base_url(tmp_path_factory) -> Iterator[str]:
    store = write_store(str(tmp_path_factory.mktemp("gamut") / "store"))
    with gamut_client(store, tmp_path_factory.mktemp("app")) as client:
        yield str(client.base_url).rstrip("/")


#: the schema the app serves at /openapi.json (built from the routes alone: no store or database is opened);
#: loaded at import, as schemathesis's lazy ``from_fixture`` loader does not run under pytest 9
# POST /v1/sweeps starts real sweeps on a Dask cluster (tests/api/test_sweeps_api.py covers it); the fuzz skips it
schema = schemathesis.openapi.from_dict(create_app(Settings(db_url="sqlite://"), store=None, rate=None).openapi()).exclude(
    method="POST", path="/v1/sweeps")


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
def test_every_operation_answers_as_documented(case: schemathesis.Case, base_url: str) -> None:
    case.call_and_validate(base_url=base_url, checks=CHECKS, timeout=30)
