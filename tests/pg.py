"""A fresh PostgreSQL schema for a test (GAMUT_TEST_POSTGRES_URL; CI points it at the local server)."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import text
from sqlalchemy.engine import make_url

POSTGRES_URL = os.environ.get("GAMUT_TEST_POSTGRES_URL")
SKIP_REASON = "PostgreSQL: set GAMUT_TEST_POSTGRES_URL (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/test)"


@contextmanager
def postgres_schema(base_url: str) -> Iterator[str]:
    """Yield the URL of a new, empty schema on ``base_url`` (``search_path`` in the URL); drop it afterwards."""
    from workers.catalog.engine import create_catalog_engine

    schema = f"gamut_test_{uuid.uuid4().hex[:12]}"
    admin = create_catalog_engine(base_url)
    try:
        with admin.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        url = make_url(base_url).update_query_dict({"options": f"-csearch_path={schema}"})
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.begin() as conn:
            conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        admin.dispose()
