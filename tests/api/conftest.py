"""Fixtures of the catalog and API tests: one catalog database per test, on SQLite and (when configured) on PostgreSQL.

PostgreSQL runs when GAMUT_TEST_POSTGRES_URL is set (CI sets it); each test
gets a schema of its own (``search_path`` in the URL), dropped afterwards.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.engine import make_url

from api.catalog import Catalog
from api.catalog.engine import create_catalog_engine

POSTGRES_URL = os.environ.get("GAMUT_TEST_POSTGRES_URL")


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:
    """URL of an empty database: a SQLite file, or a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'catalog.db'}"
        return
    if not POSTGRES_URL:
        pytest.skip("PostgreSQL: set GAMUT_TEST_POSTGRES_URL (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/test)")
    schema = f"gamut_test_{uuid.uuid4().hex[:12]}"
    admin = create_catalog_engine(POSTGRES_URL)
    try:
        with admin.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        url = make_url(POSTGRES_URL).update_query_dict({"options": f"-csearch_path={schema}"})
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.begin() as conn:
            conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture
def catalog(db_url: str) -> Iterator[Catalog]:
    """A migrated catalog on the test database."""
    cat = Catalog(db_url)
    try:
        yield cat
    finally:
        cat.dispose()


@pytest.fixture
def raw(db_url: str) -> Iterator[Engine]:
    """An engine on the same database, for SQL that bypasses the repository."""
    engine = create_catalog_engine(db_url)
    try:
        yield engine
    finally:
        engine.dispose()
