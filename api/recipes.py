"""Recipes issued by matches: ids handed out at once, recipes and their files built at the first request.

A match issues a recipe by storing what builds it, ``(printer, family,
params, options)`` (:func:`gamut.recipes.make_recipe`); the id is a hash of
that, so the same match issues the same id. The options come from the sweep
that made the gamut (the store's group attribute ``spec``), so a recipe
prints what was simulated:

* PolyJet: ``profile`` (the spec's polyjet profile), ``facets``,
  ``radius_mm``, ``quantise`` (its ``dome`` section) and ``seed`` =
  :func:`workers.layout.dome_seed` (spec seed, family, NDF parameters): the
  very dome the sweep simulated.
* DLP: ``profile`` (the spec's dlp profile: calibration, membrane and
  ground noise, as :func:`gamut.recipes.dlp.profile_printer` reads them),
  ``lens`` and ``size_mm`` (its ``dlp`` section).

Only printable entries become recipes: the gamut the matcher searches holds
no ideal-printer tables (:mod:`api.gamut_store`). A request recorded before
ground noise became part of the profile may carry ``ground`` in its
parameters: ``ground = true`` (what the printer makes) is built without it,
``ground = false`` (an ideal printer) is refused, 422 ``not_printable``.

Storage (DESIGN section 7: the catalog holds the recipes issued):

* With a catalog (``catalog=``, what :func:`api.app.create_app` passes),
  :meth:`RecipeStore.issue` only remembers the request in memory and queues
  it; a background thread writes the queue to the catalog's ``recipes`` table
  (:meth:`workers.catalog.Catalog.add_recipes`) every :data:`FLUSH_INTERVAL_S`
  or as soon as :data:`FLUSH_ROWS` rows wait, one transaction per batch of at
  most :data:`FLUSH_ROWS`. Nothing is written to disk at issue time. A failed
  write keeps its rows queued (a warning is logged) and is retried, backing
  off to :data:`MAX_RETRY_S`; :meth:`RecipeStore.close` writes what is still
  queued (into ``request.json`` files, see below, when the catalog refuses).
* An id is resolved from memory, then the catalog, then the
  ``<folder>/<id>/request.json`` of earlier versions (and of stores without a
  catalog); then, since another worker process may have issued it less than
  a flush ago, the catalog is asked again for up to :data:`RESOLVE_WAIT_S`
  before the answer is 404. An unreachable catalog is a 503
  (:class:`workers.catalog.CatalogError`) unless the file holds the id.
* Without a catalog (``RecipeStore(folder)``) the request is written to
  ``<folder>/<id>/request.json`` at issue time, so a restarted store still
  resolves the id.

Either way the recipe's files are built at the first request for them and
written to ``<folder>/<id>/files/``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import shutil
import tempfile
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from workers.catalog import Catalog, CatalogError, IssuedRecipe
from workers.catalog.models import utc_now
from api.errors import ApiError
from gamut.recipes import DLP_FAMILIES, POLYJET_FAMILIES, Recipe, make_recipe
from workers.layout import dome_seed

logger = logging.getLogger(__name__)

#: file name suffix -> media type
MEDIA_TYPES = {".stl": "model/stl", ".3mf": "model/3mf", ".png": "image/png", ".zip": "application/zip",
               ".json": "application/json"}
#: built recipes kept in memory (a dome is a few hundred kB)
MAX_BUILT = 64
#: issued requests kept in memory (about 1 kB each), the oldest forgotten first; with a catalog a forgotten id is
#: read back from it, without one from its request.json
MAX_REMEMBERED = 65536
#: how often the queue of issued recipes is written to the catalog [s]
FLUSH_INTERVAL_S = 0.05
#: the most rows written in one transaction; a queue this long is written at once
FLUSH_ROWS = 256
#: the longest wait between retries of a failed write [s] (doubling from FLUSH_INTERVAL_S)
MAX_RETRY_S = 2.0
#: how long an id not in the catalog is looked for again (another worker's write may be in flight) [s]
RESOLVE_WAIT_S = 1.0
#: the pause between those looks [s]
RESOLVE_POLL_S = 0.1
#: what a recipe id looks like (the only ids looked for on disk: no path separators)
RECIPE_ID = re.compile(r"r_[0-9A-Za-z]+")


def recipe_options(printer: str, family: str, params: Mapping[str, Any], spec: Mapping[str, Any] | None) -> dict[str, Any]:
    """Return the JSON-ready builder options of a recipe for a sweep's gamut point (module docstring).

    Parameters
    ----------
    printer, family : str
    params : mapping
        The gamut point (sweep axis names).
    spec : mapping or None
        The sweep spec (canonical form, :meth:`workers.spec.SweepSpec.to_dict`); ``None``: the builders' defaults.
    """
    spec = spec or {}
    if printer == "polyjet":
        names = POLYJET_FAMILIES[family][1] if family in POLYJET_FAMILIES else ()
        dome = spec.get("dome", {})
        ndf_params = {n: params[n] for n in names if n in params}
        options: dict[str, Any] = {"seed": dome_seed(int(spec.get("seed", 0)), family, ndf_params)}
        if "polyjet" in spec.get("profiles", {}):
            options["profile"] = spec["profiles"]["polyjet"]
        for key in ("facets", "radius_mm", "quantise"):
            if key in dome:
                options[key] = dome[key]
        return options
    if printer == "dlp" and family in DLP_FAMILIES:
        dlp = spec.get("dlp", {})
        out: dict[str, Any] = {}
        if "dlp" in spec.get("profiles", {}):
            out["profile"] = spec["profiles"]["dlp"]
        if "lens" in dlp:
            out["lens"] = dlp["lens"]
        if "size_mm" in dlp:
            out["size_mm"] = list(dlp["size_mm"])
        return out
    return {}


def _build(request: Mapping[str, Any]) -> Recipe:
    options = dict(request["options"])
    params = dict(request["params"])
    if request["printer"] == "dlp":
        from gamut.recipes.dlp import profile_printer

        if "ground" in params:  # recorded before ground noise was the profile's (module notes)
            if params.pop("ground") is not True:
                raise ApiError(422, f"this recipe is for {request['family']} {request['params']}: an ideal printer without "
                                    "ground noise, which no printer makes; match again on a gamut swept since ground noise "
                                    "became part of the dlp profile", code="not_printable", field="params.ground")
        if "profile" in options or "lens" in options:
            options["printer"] = profile_printer(options.pop("profile", None), lens=options.pop("lens", "1x"))
        if "size_mm" in options:
            options["size_mm"] = tuple(options["size_mm"])
    return make_recipe(request["printer"], request["family"], params, **options)


def _canonical(request: Mapping[str, Any]) -> str:
    """Return a request as the JSON text its id hashes (keys sorted, no spaces)."""
    return json.dumps(request, sort_keys=True, separators=(",", ":"))


class RecipeStore:
    """Issued recipes: requests in memory and in the catalog (or on disk), recipes built and files written when asked for.

    Parameters
    ----------
    folder : path, optional
        Where the recipes' files (and, without a catalog, their requests) live; default a temporary folder, made at
        the first use and removed by :meth:`close`.
    catalog : callable returning Catalog, optional
        The catalog that records issued recipes, called at the first write or look-up (and again after it raised, so
        a lazily opened catalog is retried). ``None``: requests are written to ``<folder>/<id>/request.json`` at
        issue time, as before the catalog had a recipes table.
    flush_interval_s : float
        Seconds between writes of the queue to the catalog (> 0); see :data:`FLUSH_INTERVAL_S`.
    flush_rows : int
        Most rows per transaction (>= 1); see :data:`FLUSH_ROWS`.
    resolve_wait_s : float
        How long an id missing from the catalog is looked for again before a 404 [s] (>= 0); see
        :data:`RESOLVE_WAIT_S`.

    Notes
    -----
    Thread-safe: the app issues and resolves from its request threads. The writer thread is a daemon started at the
    first issue; call :meth:`close` at shutdown, or the queue of the last :data:`FLUSH_INTERVAL_S` is lost.
    """

    def __init__(self, folder: str | Path | None = None, *, catalog: Callable[[], Catalog] | None = None,
                 flush_interval_s: float = FLUSH_INTERVAL_S, flush_rows: int = FLUSH_ROWS,
                 resolve_wait_s: float = RESOLVE_WAIT_S) -> None:
        if not flush_interval_s > 0 or flush_rows < 1 or not resolve_wait_s >= 0:
            raise ValueError(f"RecipeStore needs flush_interval_s > 0, flush_rows >= 1 and resolve_wait_s >= 0 "
                             f"(got {flush_interval_s}, {flush_rows}, {resolve_wait_s})")
        self._given = Path(folder) if folder is not None else None
        self._temporary: Path | None = None
        self._catalog = catalog
        self._interval = flush_interval_s
        self._rows = flush_rows
        self._resolve_wait = resolve_wait_s
        self._lock = threading.Lock()
        self._requests: OrderedDict[str, str] = OrderedDict()  # id -> the request's canonical JSON
        self._built: dict[str, Recipe] = {}
        self._files: dict[str, dict[str, Path]] = {}
        self._pending: list[IssuedRecipe] = []
        self._flush_lock = threading.Lock()  # one write of the queue at a time (the thread's, or flush()'s)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._writer: threading.Thread | None = None

    @property
    def folder(self) -> Path:
        """The recipes' folder (a temporary one is made at the first use when none was given)."""
        if self._given is not None:
            return self._given
        if self._temporary is None:
            self._temporary = Path(tempfile.mkdtemp(prefix="gamut-recipes-"))
        return self._temporary

    @property
    def pending(self) -> int:
        """Return how many issued recipes wait to be written to the catalog."""
        with self._lock:
            return len(self._pending)

    def close(self) -> None:
        """Stop the writer thread after writing the queue, then remove the temporary folder, if one was made.

        A queue the catalog refuses even now is written as ``request.json`` files into a given folder (so the ids
        still resolve after a restart), and is lost, with a warning, in a temporary one. A given folder is kept.
        """
        writer, self._writer = self._writer, None
        if writer is not None:
            self._stop.set()
            self._wake.set()
            writer.join()
            self._stop.clear()
        if self._catalog is not None and not self.flush():
            with self._lock:
                left, self._pending = self._pending, []
            if self._given is not None:
                for row in left:
                    self._write_request(row.recipe_id, _canonical(row.request))
                logger.warning("recipes: the catalog refused %d issued recipes at shutdown; they are kept as request.json "
                               "files in %s", len(left), self._given)
            else:
                logger.warning("recipes: the catalog refused %d issued recipes at shutdown; they are lost (no recipes "
                               "folder was given)", len(left))
        with self._lock:
            if self._temporary is not None:
                shutil.rmtree(self._temporary, ignore_errors=True)
                self._temporary = None
                self._requests.clear()
                self._built.clear()
                self._files.clear()

    def issue(self, printer: str, family: str, params: Mapping[str, Any], options: Mapping[str, Any]) -> str:
        """Remember what builds a recipe and queue it for the catalog; return its id (the same for the same request).

        Nothing is built, and with a catalog nothing is written, before this returns.
        """
        request = {"printer": printer, "family": family, "params": dict(params), "options": dict(options)}
        text = _canonical(request)
        recipe_id = "r_" + hashlib.blake2b(text.encode(), digest_size=12).hexdigest()
        with self._lock:
            if recipe_id in self._requests:
                return recipe_id
            self._remember(recipe_id, text)
            if self._catalog is None:
                self._write_request(recipe_id, text)
                return recipe_id
            self._pending.append(IssuedRecipe(recipe_id=recipe_id, request=request, created_at=utc_now()))
            if self._writer is None:
                self._writer = threading.Thread(target=self._write_queue, name="gamut-recipes-writer", daemon=True)
                self._writer.start()
            if len(self._pending) >= self._rows:
                self._wake.set()
        return recipe_id

    def _remember(self, recipe_id: str, text: str) -> None:
        """Keep a request's canonical JSON in memory (under the lock), forgetting the oldest beyond :data:`MAX_REMEMBERED`.

        Kept as text, not as dicts: strings are not tracked by the garbage collector, whose full collections would
        otherwise walk every remembered request (78 ms for 65,536 of them, a latency spike each time). A forgotten
        id that is still queued resolves once the queue is written (``_look_up`` waits for it).
        """
        self._requests[recipe_id] = text
        while len(self._requests) > MAX_REMEMBERED:
            self._requests.popitem(last=False)

    def flush(self) -> bool:
        """Write the queued recipes to the catalog now, in transactions of at most ``flush_rows``.

        Returns
        -------
        bool
            True when the queue is empty (True without a catalog); False when a write failed: its rows stay queued and
            a warning naming the reason is logged.
        """
        if self._catalog is None:
            return True
        with self._flush_lock:
            while True:
                with self._lock:
                    batch = self._pending[: self._rows]
                if not batch:
                    return True
                try:
                    self._catalog().add_recipes(batch)
                except Exception as exc:  # whatever failed, the rows stay queued for the next try
                    logger.warning("recipes: cannot write %d issued recipes to the catalog (kept, retried): %s",
                                   len(batch), exc)
                    return False
                with self._lock:  # issue() only appends, so the batch is still the queue's head
                    del self._pending[: len(batch)]

    def _write_queue(self) -> None:
        """Run the writer thread: flush every ``flush_interval_s`` (or when woken), backing off after a failure."""
        delay = self._interval
        while not self._stop.is_set():
            self._wake.wait(delay)
            self._wake.clear()
            if self._stop.is_set():
                return  # close() flushes what is left
            delay = self._interval if self.flush() else min(2 * delay, MAX_RETRY_S)

    def _write_request(self, recipe_id: str, text: str) -> None:
        folder = self.folder / recipe_id
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "request.json").write_text(text + "\n")

    def _request(self, recipe_id: str) -> dict[str, Any]:
        """Return the request of an issued recipe: memory, catalog, request.json, the catalog again (module docstring)."""
        with self._lock:
            text = self._requests.get(recipe_id)
        if text is not None:
            known: dict[str, Any] = json.loads(text)
            return known
        request = self._look_up(recipe_id) if RECIPE_ID.fullmatch(recipe_id) else None
        if request is None:
            raise ApiError(404, f"no recipe {recipe_id!r}: recipe ids come with the matches of POST /v1/match")
        with self._lock:
            self._remember(recipe_id, _canonical(request))
        return request

    def _look_up(self, recipe_id: str) -> dict[str, Any] | None:
        if self._catalog is None:
            return self._legacy(recipe_id)
        try:
            catalog = self._catalog()
            request = catalog.recipe_request(recipe_id)
        except CatalogError:
            request = self._legacy(recipe_id)
            if request is None:
                raise  # a 503: the catalog may hold it
            return request
        if request is None:
            request = self._legacy(recipe_id)
        deadline = time.monotonic() + self._resolve_wait
        while request is None and time.monotonic() < deadline:
            time.sleep(min(RESOLVE_POLL_S, max(deadline - time.monotonic(), 0.0)))
            request = catalog.recipe_request(recipe_id)
        return request

    def _legacy(self, recipe_id: str) -> dict[str, Any] | None:
        """Return the request in ``<folder>/<id>/request.json`` (earlier versions, stores without a catalog), if any."""
        if self._given is None and self._temporary is None:
            return None  # no folder yet, so no file (and none is made to look)
        path = self.folder / recipe_id / "request.json"
        if not path.is_file():
            return None
        request: dict[str, Any] = json.loads(path.read_text())
        return request

    def recipe(self, recipe_id: str) -> Recipe:
        """Return the recipe ``recipe_id``, built at the first call; 404 naming it when unknown.

        An id another worker issued moments ago may take up to ``resolve_wait_s`` to resolve; an unknown one takes
        that long to be a 404.
        """
        with self._lock:
            built = self._built.get(recipe_id)
        if built is not None:
            return built
        request = self._request(recipe_id)
        recipe = _build(request)  # outside the lock: a dome takes a moment
        with self._lock:
            self._built.setdefault(recipe_id, recipe)
            while len(self._built) > MAX_BUILT:
                self._built.pop(next(iter(self._built)))
        logger.info("recipe %s built: %s %s", recipe_id, request["family"], request["params"])
        return recipe

    def file(self, recipe_id: str, name: str) -> tuple[Path, str]:
        """Return the path and media type of the recipe's file ``name``, writing the files at the first call."""
        recipe = self.recipe(recipe_id)
        names = list(recipe.to_dict()["files"])
        if name not in names:
            raise ApiError(404, f"recipe {recipe_id} has no file {name!r}; it has {', '.join(names)}")
        with self._lock:
            paths = self._files.get(recipe_id)
            if paths is None:
                paths = {k: Path(v) for k, v in recipe.write_files(self.folder / recipe_id / "files").items()}
                self._files[recipe_id] = paths
        path = paths[name]
        return path, MEDIA_TYPES.get(path.suffix, "application/octet-stream")
