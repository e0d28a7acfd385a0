"""Fixtures of the catalog and API tests: one catalog database per test, on SQLite and (when configured) on PostgreSQL.

PostgreSQL runs when GAMUT_TEST_POSTGRES_URL is set (CI sets it); each test
gets a schema of its own (``search_path`` in the URL), dropped afterwards.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy import Engine

from tests.pg import POSTGRES_URL, SKIP_REASON, postgres_schema
from workers.catalog import Catalog
from workers.catalog.engine import create_catalog_engine


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:
    """URL of an empty database: a SQLite file, or a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'catalog.db'}"
        return
    if not POSTGRES_URL:
        pytest.skip(SKIP_REASON)
    with postgres_schema(POSTGRES_URL) as url:
        yield url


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
