"""docs/http-api.md agrees with the OpenAPI schema: every route, its operation id and every status it documents."""

from __future__ import annotations

import re
from pathlib import Path

from api.app import create_app
from api.settings import Settings

PAGE = Path(__file__).resolve().parents[2] / "docs" / "http-api.md"
ROW = re.compile(r"^\| `(GET|POST|HEAD) (/[^`]*)` \| `(\w+)` \| .* \| ([^|]+) \|$")


def documented() -> dict[tuple[str, str], tuple[str, set[str]]]:
    """(method, path) -> (operation id, statuses) from the page's routes table."""
    out = {}
    for line in PAGE.read_text(encoding="utf-8").splitlines():
        m = ROW.match(line)
        if m:
            out[(m[1].lower(), m[2])] = (m[3], set(re.findall(r"\b[1-5]\d\d\b", m[4])))
    return out


def test_the_routes_table_is_the_schema():
    schema = create_app(Settings(db_url="sqlite://"), store=None, rate=None).openapi()
    table = documented()
    ops = {(method, path): op for path, methods in schema["paths"].items() for method, op in methods.items()}
    assert set(table) == set(ops)
    for key, (operation_id, statuses) in table.items():
        op = ops[key]
        assert op["operationId"] == operation_id, key
        assert statuses <= set(op["responses"]), (key, statuses - set(op["responses"]))
        success = {s for s in op["responses"] if s.startswith("2")}
        assert success <= statuses, (key, "success status not documented")
        assert {"429", "500"} <= set(op["responses"])  # what the page says every route may answer


def test_the_errors_table_names_statuses_the_schema_documents():
    schema = create_app(Settings(db_url="sqlite://"), store=None, rate=None).openapi()
    text = PAGE.read_text(encoding="utf-8")
    section = text[text.index("## Errors"):text.index("## Authentication and limits")]
    statuses = set(re.findall(r"^\| (\d{3}) \|", section, flags=re.M))
    in_schema = {s for methods in schema["paths"].values() for op in methods.values() for s in op["responses"]}
    assert statuses - {"405"} <= in_schema  # 405 is any route's answer to another method, in no operation
    assert {"401", "404", "413", "422", "429", "503", "500"} <= statuses
