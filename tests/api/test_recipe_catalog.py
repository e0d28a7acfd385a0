"""Issued recipes live in the catalog: written behind the request, read back by any store on it, never lost.

Each test runs on SQLite and on PostgreSQL (``db_url``). Two :class:`RecipeStore`
objects on one database stand for two worker processes (they share no memory);
a failing catalog is a real one whose ``recipes`` table was migrated away.
"""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, select

from workers.catalog import Catalog, CatalogError, IssuedRecipe
from workers.catalog.migrate import downgrade, upgrade
from workers.catalog.models import Recipe
from api.errors import ApiError
from api.recipes import RecipeStore

#: a DLP request of the synthetic gamut (tests/api/gamut_fixture.py): cheap to build
DLP = ("dlp", "dlp_noise", {"A": 3.0, "B": 50.0}, {"size_mm": [1.0, 1.0]})


def dlp(a: float) -> tuple[str, str, dict[str, Any], dict[str, Any]]:
    """The DLP request with noise amplitude ``a`` [um]: another recipe id for each ``a``."""
    return DLP[0], DLP[1], {**DLP[2], "A": a}, DLP[3]


def as_request(issued: tuple[str, str, dict[str, Any], dict[str, Any]]) -> dict[str, Any]:
    printer, family, params, options = issued
    return {"printer": printer, "family": family, "params": params, "options": options}


def wait_until(condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


@pytest.fixture
def stores(catalog: Catalog) -> Iterator[Callable[..., RecipeStore]]:
    """Make stores on the test catalog, closed at the end of the test."""
    made: list[RecipeStore] = []

    def make(folder: Path, **kwargs: Any) -> RecipeStore:
        store = RecipeStore(folder, catalog=lambda: catalog, **kwargs)
        made.append(store)
        return store

    yield make
    for store in made:
        store.close()


def test_an_issued_id_is_written_behind_the_request_and_no_file_is(stores, catalog, raw: Engine, tmp_path):
    folder = tmp_path / "recipes"
    store = stores(folder)
    before = datetime.now(UTC)
    recipe_id = store.issue(*DLP)
    assert store.recipe(recipe_id).to_dict()["params"] == DLP[2]  # from memory, before any write
    assert wait_until(lambda: store.pending == 0)
    assert catalog.recipe_request(recipe_id) == as_request(DLP)
    with raw.connect() as conn:
        row = conn.execute(select(Recipe.printer, Recipe.family, Recipe.created_at)).one()
    assert (row.printer, row.family) == ("dlp", "dlp_noise")
    assert before - timedelta(seconds=1) <= row.created_at <= datetime.now(UTC)
    assert not folder.exists()  # nothing on disk until a file is asked for
    path, media_type = store.file(recipe_id, "layer.png")
    assert path.parent == folder / recipe_id / "files" and media_type == "image/png"
    assert not list(folder.rglob("request.json"))


def test_an_id_issued_by_one_store_resolves_in_another_without_shared_memory(stores, tmp_path):
    issuer = stores(tmp_path / "a")
    other = stores(tmp_path / "b", resolve_wait_s=5.0)
    recipe_id = issuer.issue(*DLP)
    # asked at once, before the writer's first flush: the other store looks again until the row is there
    assert other.recipe(recipe_id).to_dict()["params"] == DLP[2]
    assert not list(tmp_path.rglob("request.json"))


def test_a_restarted_store_resolves_the_ids_of_the_closed_one(stores, tmp_path):
    first = stores(tmp_path / "r", flush_interval_s=60.0)  # only close() writes
    ids = [first.issue(*dlp(a)) for a in (1.0, 3.0)]
    assert first.pending == 2
    first.close()
    assert first.pending == 0
    restarted = stores(tmp_path / "r", resolve_wait_s=0.0)
    assert [restarted.recipe(i).to_dict()["params"]["A"] for i in ids] == [1.0, 3.0]


def test_a_failed_write_keeps_the_rows_and_a_later_one_writes_them(stores, catalog, raw, tmp_path, caplog):
    downgrade(raw, "0001")  # no recipes table: every write fails
    store = stores(tmp_path / "r")
    ids = [store.issue(*dlp(a)) for a in (1.0, 2.0, 3.0)]
    assert not store.flush()
    assert store.pending == 3
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("issued recipes to the catalog (kept, retried)" in m for m in warned), warned
    assert store.recipe(ids[0]).to_dict()["params"]["A"] == 1.0  # still served from memory meanwhile
    upgrade(raw)
    assert wait_until(lambda: store.pending == 0)  # the writer thread's retry (backing off to MAX_RETRY_S)
    assert store.flush()
    assert [catalog.recipe_request(i) for i in ids] == [as_request(dlp(a)) for a in (1.0, 2.0, 3.0)]


def test_rows_the_catalog_refuses_at_shutdown_are_kept_as_request_files(stores, catalog, raw, tmp_path):
    downgrade(raw, "0001")
    store = stores(tmp_path / "r", flush_interval_s=60.0)
    recipe_id = store.issue(*DLP)
    store.close()
    assert (tmp_path / "r" / recipe_id / "request.json").is_file()
    upgrade(raw)
    assert stores(tmp_path / "r", resolve_wait_s=0.0).recipe(recipe_id).to_dict()["params"] == DLP[2]
    assert catalog.recipe_request(recipe_id) is None  # resolved from the file, not the catalog


def test_the_same_ids_from_two_stores_are_stored_once(stores, catalog, raw, tmp_path):
    a, b = stores(tmp_path / "a"), stores(tmp_path / "b")
    shared = [a.issue(*dlp(x)) for x in (1.0, 2.0)]
    assert [b.issue(*dlp(x)) for x in (1.0, 2.0)] == shared  # the id is the request's hash
    only_b = b.issue(*dlp(4.0))
    a.close()
    b.close()
    with raw.connect() as conn:
        assert sorted(conn.scalars(select(Recipe.recipe_id))) == sorted([*shared, only_b])
    assert catalog.add_recipes([IssuedRecipe(i, catalog.recipe_request(i) or {}, datetime.now(UTC)) for i in shared]) == 0


def test_concurrent_writers_of_the_same_ids_both_succeed(db_url, catalog, raw):
    # two engines (two processes' catalogs) insert overlapping batches at the same moment, many times
    other = Catalog(db_url, migrate=False)
    now = datetime.now(UTC)
    rows = [IssuedRecipe(f"r_{i:024x}", as_request(dlp(float(i))), now) for i in range(200)]
    added: list[int] = []
    errors: list[BaseException] = []
    try:
        for start in range(0, 200, 20):
            barrier = threading.Barrier(2)

            def write(cat: Catalog, batch: list[IssuedRecipe], barrier: threading.Barrier = barrier) -> None:
                barrier.wait()
                try:
                    added.append(cat.add_recipes(batch))
                except CatalogError as exc:
                    errors.append(exc)

            threads = [threading.Thread(target=write, args=(catalog, rows[start:start + 20])),
                       threading.Thread(target=write, args=(other, rows[start + 10:start + 30]))]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
    finally:
        other.dispose()
    assert errors == []
    assert sum(added) == 200  # each id counted as new by exactly one writer
    with raw.connect() as conn:
        assert len(conn.scalars(select(Recipe.recipe_id)).all()) == 200


def test_an_unknown_id_is_a_404_after_the_wait_and_a_malformed_one_at_once(stores, tmp_path):
    store = stores(tmp_path / "r", resolve_wait_s=0.3)
    for recipe_id, least in (("r_" + "0" * 24, 0.3), ("../../etc", 0.0)):
        start = time.monotonic()
        with pytest.raises(ApiError) as info:
            store.recipe(recipe_id)
        assert info.value.status == 404
        assert info.value.message == f"no recipe {recipe_id!r}: recipe ids come with the matches of POST /v1/match"
        assert least <= time.monotonic() - start < least + 0.25


def test_an_id_of_an_earlier_version_resolves_from_its_request_file(stores, tmp_path):
    legacy = RecipeStore(tmp_path / "r")  # no catalog: request.json at issue time, as gamut wrote before
    recipe_id = legacy.issue(*DLP)
    assert (tmp_path / "r" / recipe_id / "request.json").is_file()
    assert stores(tmp_path / "r", resolve_wait_s=5.0).recipe(recipe_id).to_dict()["params"] == DLP[2]


def test_an_unreachable_catalog_is_an_error_naming_it_and_keeps_the_rows(tmp_path):
    def unreachable() -> Catalog:
        return Catalog("postgresql+psycopg://gamut@127.0.0.1:1/gamut")

    store = RecipeStore(tmp_path / "r", catalog=unreachable, flush_interval_s=60.0)
    recipe_id = store.issue(*DLP)
    assert not store.flush() and store.pending == 1
    with pytest.raises(CatalogError, match=r"127\.0\.0\.1:1"):  # answered 503: the catalog may hold the id
        RecipeStore(tmp_path / "other", catalog=unreachable).recipe(recipe_id)
    store.close()  # the catalog still refuses: kept as a file in the given folder
    assert RecipeStore(tmp_path / "r").recipe(recipe_id).to_dict()["params"] == DLP[2]


def test_two_catalogs_opened_at_once_in_one_process_both_migrate(db_url):
    # an app's recipe writer and another app's request thread may open the same empty catalog together
    opened: list[Catalog] = []
    errors: list[BaseException] = []
    barrier = threading.Barrier(4)

    def open_catalog() -> None:
        barrier.wait()
        try:
            opened.append(Catalog(db_url))
        except CatalogError as exc:
            errors.append(exc)

    threads = [threading.Thread(target=open_catalog) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert errors == []
        assert [c.add_recipes([IssuedRecipe("r_" + "1" * 24, as_request(DLP), datetime.now(UTC))]) for c in opened] \
            == [1, 0, 0, 0]
    finally:
        for c in opened:
            c.dispose()


def test_memory_keeps_the_newest_ids_and_a_forgotten_one_resolves_from_the_catalog(stores, catalog, tmp_path, monkeypatch):
    import api.recipes

    monkeypatch.setattr(api.recipes, "MAX_REMEMBERED", 3)
    store = stores(tmp_path / "recipes")
    ids = [store.issue(*dlp(a)) for a in (1.0, 1.5, 2.0, 2.5, 3.0)]
    assert len(set(ids)) == 5
    assert list(store._requests) == ids[-3:]  # the two oldest are forgotten
    assert wait_until(lambda: store.pending == 0)
    assert store.recipe(ids[0]).to_dict()["params"] == dlp(1.0)[2]  # read back from the catalog
    assert len(store._requests) == 3 and ids[0] in store._requests
    # kept as text: the garbage collector does not walk remembered requests
    assert not any(gc.is_tracked(v) for v in store._requests.values())
