"""Issued recipes live in the catalog: recorded before the id is answered, read back at once by any store on it.

Each test runs on SQLite and on PostgreSQL (``db_url``). Two :class:`RecipeStore`
objects on one database stand for two worker processes (they share no memory);
a failing catalog is a real one whose ``recipes`` table was migrated away.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, select

from api.errors import ApiError
from api.recipes import RecipeStore
from workers.catalog import Catalog, CatalogError
from workers.catalog.migrate import downgrade
from workers.catalog.models import Recipe

#: a DLP request of the synthetic gamut (tests/api/gamut_fixture.py): cheap to build
DLP = ("dlp", "dlp_noise", {"A": 3.0, "B": 50.0}, {"size_mm": [1.0, 1.0]})


def dlp(a: float) -> tuple[str, str, dict[str, Any], dict[str, Any]]:
    """The DLP request with noise amplitude ``a`` [um]: another recipe id for each ``a``."""
    return DLP[0], DLP[1], {**DLP[2], "A": a}, DLP[3]


@pytest.fixture
def stores(catalog: Catalog) -> Iterator[Callable[..., RecipeStore]]:
    """Make stores on the test catalog, closed at the end of the test."""
    made: list[RecipeStore] = []

    def make(folder: Path | None = None, **kwargs: Any) -> RecipeStore:
        store = RecipeStore(folder, catalog=lambda: catalog, **kwargs)
        made.append(store)
        return store

    yield make
    for store in made:
        store.close()


def test_an_issued_id_is_in_the_catalog_when_it_is_answered_and_nothing_is_built(stores, raw: Engine, tmp_path):
    store = stores(tmp_path / "recipes")
    before = datetime.now(UTC)
    recipe_id = store.issue(*DLP)
    with raw.connect() as conn:
        rows = conn.execute(select(Recipe.recipe_id, Recipe.request, Recipe.created_at)).all()
    assert [(r[0], r[1]) for r in rows] == [(recipe_id, dict(zip(("printer", "family", "params", "options"), DLP, strict=True)))]
    created = rows[0][2] if rows[0][2].tzinfo else rows[0][2].replace(tzinfo=UTC)
    assert before - timedelta(seconds=1) <= created <= datetime.now(UTC)  # recorded now, in UTC
    assert not (tmp_path / "recipes").exists()  # nothing built, nothing written to disk
    assert store.issue(*DLP) == recipe_id  # the same request, the same id, one row
    with raw.connect() as conn:
        assert len(conn.execute(select(Recipe.recipe_id)).all()) == 1


def test_an_id_issued_by_one_store_resolves_at_once_in_another(stores, tmp_path):
    a, b = stores(tmp_path / "a"), stores(tmp_path / "b")
    ids = a.issue_many([dlp(1.0), dlp(2.0)])
    assert [b.recipe(i).to_dict()["params"]["A"] for i in ids] == [1.0, 2.0]
    assert b.to_dict(ids[0])["params"] == dlp(1.0)[2]


def test_an_unknown_or_malformed_id_is_a_404_at_once(stores):
    """No wait for another worker's write: an id is answered only once the catalog holds it."""
    store = stores()
    for unknown in ("r_" + "0" * 24, "../../etc/passwd", "r_XYZ"):
        start = time.perf_counter()
        with pytest.raises(ApiError) as err:
            store.recipe(unknown)
        assert err.value.status == 404 and err.value.field == "recipe_id" and unknown in err.value.message
        assert time.perf_counter() - start < 0.5


def test_two_stores_issuing_the_same_ids_at_once_store_each_once(stores, raw: Engine, tmp_path):
    a, b = stores(tmp_path / "a"), stores(tmp_path / "b")
    requests = [dlp(1.0 + 0.1 * i) for i in range(20)]
    out: dict[str, list[str]] = {}
    threads = [threading.Thread(target=lambda s=s, n=n: out.__setitem__(n, s.issue_many(requests)))
               for n, s in (("a", a), ("b", b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert out["a"] == out["b"] and len(set(out["a"])) == 20
    with raw.connect() as conn:
        assert sorted(r[0] for r in conn.execute(select(Recipe.recipe_id))) == sorted(out["a"])


def test_an_unwritable_catalog_answers_no_id(stores, raw: Engine):
    """Without the table no id is issued (the route answers 503): an answered id always resolves."""
    store = stores()
    downgrade(raw, "0001")  # no recipes table: every write fails
    with pytest.raises(CatalogError, match="recipes"):
        store.issue(*DLP)


def test_ids_a_store_recorded_are_not_written_again_and_new_ones_are(stores, raw: Engine, monkeypatch):
    """Issuing recipes this process recorded before makes no catalog write: the catalog (its table migrated away
    after the first issue) is not touched; an id new to the store is still written, and fails here."""
    import api.recipes

    monkeypatch.setattr(api.recipes, "MAX_RECORDED", 2)
    store = stores()
    ids = store.issue_many([dlp(1.0), dlp(2.0)])
    downgrade(raw, "0001")  # from now on every write fails
    assert store.issue_many([dlp(2.0), dlp(1.0), dlp(1.0)]) == [ids[1], ids[0], ids[0]]  # no write made
    with pytest.raises(CatalogError, match="recipes"):
        store.issue_many([dlp(1.0), dlp(3.0)])  # one new id: written with the rest, and the write fails
    assert store.issue(*dlp(1.0)) == ids[0]  # the failed write remembered nothing and forgot nothing


def test_a_store_remembers_a_bounded_number_of_recorded_ids(stores, raw: Engine, monkeypatch):
    """Beyond MAX_RECORDED the least recently issued id is forgotten and written again when issued again."""
    import api.recipes

    monkeypatch.setattr(api.recipes, "MAX_RECORDED", 2)
    store = stores()
    store.issue_many([dlp(1.0), dlp(2.0)])
    store.issue(*dlp(3.0))  # dlp(1.0) is forgotten
    downgrade(raw, "0001")
    assert store.issue_many([dlp(2.0), dlp(3.0)])  # both remembered: no write
    with pytest.raises(CatalogError, match="recipes"):
        store.issue(*dlp(1.0))


def test_built_recipes_are_bounded_least_recently_used_first(stores, tmp_path):
    store = stores(tmp_path / "r", max_built=2)
    first, second, third = store.issue_many([dlp(1.0), dlp(2.0), dlp(3.0)])
    store.files(first)
    time.sleep(0.05)
    store.files(second)
    time.sleep(0.05)
    store.file(first, "layer.png")  # first is used again: second is now the least recently used
    time.sleep(0.05)
    store.files(third)
    assert sorted(p.name for p in (tmp_path / "r" / "recipes").iterdir()) == sorted([first, third])
    path, media_type = store.file(second, "layer.png")  # expired: built again
    assert media_type == "image/png" and path.read_bytes().startswith(b"\x89PNG")
    assert len(list((tmp_path / "r" / "recipes").iterdir())) == 2


def test_a_temporary_folder_is_removed_at_close(stores):
    store = stores()
    recipe_id = store.issue(*DLP)
    folder = store.files(recipe_id)
    assert (folder / "recipe.json").is_file()
    store.close()
    assert not folder.exists()
