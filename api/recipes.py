"""Recipes issued by matches: each id recorded in the catalog before it is answered, files built at the first request.

A match issues a recipe by recording what builds it, ``(printer, family,
params, options)`` (:func:`gamut.recipes.make_recipe`), in the catalog's
``recipes`` table (:meth:`workers.catalog.Catalog.add_recipes`, DESIGN
section 7) before the answer leaves; the id is a hash of that request, so the
same match issues the same id and the insert is idempotent (two processes
recording one id at once store it once). Any worker process then resolves
any id with one read, and an id the catalog does not hold is a 404 at once.
An unreachable catalog is a 503 (:class:`workers.catalog.CatalogError`).
Each process remembers the last :data:`MAX_RECORDED` ids it has recorded (the
catalog never deletes one) and writes only ids new to it, so a match whose
recipes were all issued before costs no catalog transaction.

The options come from the sweep that made the gamut (the store's group
attribute ``spec``), so a recipe prints what was simulated:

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

A recipe's files are built at the first request for them and written whole
(into a temporary folder, then renamed) to ``<folder>/recipes/<id>/files/``,
its ``recipe.json`` among them, which ``GET /v1/recipes/{id}`` answers. The
folder holds at most :data:`MAX_BUILT` built recipes: after each build the
least recently used beyond that are deleted (a read counts as a use), and
are built again if asked for.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from api.errors import ApiError
from gamut.recipes import DLP_FAMILIES, POLYJET_FAMILIES, Recipe, make_recipe
from workers.catalog import Catalog, IssuedRecipe
from workers.catalog.models import utc_now
from workers.layout import dome_seed

logger = logging.getLogger(__name__)

#: file name suffix -> media type
MEDIA_TYPES = {".stl": "model/stl", ".3mf": "model/3mf", ".png": "image/png", ".zip": "application/zip",
               ".json": "application/json"}
#: built recipes kept on disk (a PolyJet dome's files are about 1 MB, a DLP stack's a few MB)
MAX_BUILT = 256
#: recipe ids a process remembers having recorded (about 100 B each), so that issuing them again writes nothing
MAX_RECORDED = 65536
#: what a recipe id looks like: ``r_`` and 24 hex digits (the only ids looked up)
RECIPE_ID = re.compile(r"r_[0-9a-f]{24}")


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


def recipe_id_of(request: Mapping[str, Any]) -> str:
    """Return the id of a recipe request: ``r_`` and the 24 hex digits of BLAKE2b-96 of its canonical JSON."""
    return "r_" + hashlib.blake2b(_canonical(request).encode(), digest_size=12).hexdigest()


class RecipeStore:
    """Issued recipes: requests in the catalog, recipes built and their files written when asked for (module docstring).

    Parameters
    ----------
    folder : path, optional
        Where built recipes' files live (``<folder>/recipes/``); default a temporary folder, made at the first use
        and removed by :meth:`close`.
    catalog : callable returning Catalog
        The catalog that records issued recipes, called at each write or look-up (a lazily opened catalog is so
        retried after a failure).
    max_built : int
        Built recipes kept on disk, >= 1 (:data:`MAX_BUILT`).

    Notes
    -----
    Thread-safe, and safe with other processes on the same folder and catalog.
    """

    def __init__(self, folder: str | Path | None = None, *, catalog: Callable[[], Catalog],
                 max_built: int = MAX_BUILT) -> None:
        if max_built < 1:
            raise ValueError(f"RecipeStore needs max_built >= 1, got {max_built}")
        self._given = Path(folder) if folder is not None else None
        self._temporary: Path | None = None
        self._catalog = catalog
        self._max_built = max_built
        self._lock = threading.Lock()
        self._recorded: OrderedDict[str, None] = OrderedDict()  # ids this process has recorded, oldest first

    @property
    def folder(self) -> Path:
        """The service's data folder (a temporary one is made at the first use when none was given)."""
        if self._given is not None:
            return self._given
        with self._lock:
            if self._temporary is None:
                self._temporary = Path(tempfile.mkdtemp(prefix="gamut-recipes-"))
            return self._temporary

    @property
    def built(self) -> Path:
        """The folder of built recipes, one sub-folder per id."""
        return self.folder / "recipes"

    def close(self) -> None:
        """Remove the temporary folder, if one was made (a given folder is kept)."""
        with self._lock:
            if self._temporary is not None:
                shutil.rmtree(self._temporary, ignore_errors=True)
                self._temporary = None

    def issue(self, printer: str, family: str, params: Mapping[str, Any], options: Mapping[str, Any]) -> str:
        """Record what builds a recipe in the catalog and return its id (the same for the same request)."""
        (recipe_id,) = self.issue_many([(printer, family, params, options)])
        return recipe_id

    def issue_many(self, requests: Iterable[tuple[str, str, Mapping[str, Any], Mapping[str, Any]]]) -> list[str]:
        """Record several recipes in one transaction; return their ids in order. Nothing is built.

        Ids this process has recorded before (the last :data:`MAX_RECORDED`) are not written again; when every id is
        one of them, no transaction is made.

        Raises
        ------
        workers.catalog.CatalogError
            When the catalog cannot be written (a 503): no id is answered that another process could not resolve.
        """
        ids, rows = [], []
        for printer, family, params, options in requests:
            request = {"printer": printer, "family": family, "params": dict(params), "options": dict(options)}
            ids.append(recipe_id_of(request))
            with self._lock:
                known = ids[-1] in self._recorded
                if known:
                    self._recorded.move_to_end(ids[-1])
            if not known:
                rows.append(IssuedRecipe(recipe_id=ids[-1], request=request, created_at=utc_now()))
        if rows:
            self._catalog().add_recipes(rows)  # raises before any id is remembered or answered
            with self._lock:
                for row in rows:
                    self._recorded[row.recipe_id] = None
                while len(self._recorded) > MAX_RECORDED:
                    self._recorded.popitem(last=False)
        return ids

    def _request(self, recipe_id: str) -> dict[str, Any]:
        """Return the request of an issued recipe from the catalog; 404 naming the id when unknown."""
        request = self._catalog().recipe_request(recipe_id) if RECIPE_ID.fullmatch(recipe_id) else None
        if request is None:
            raise ApiError(404, f"no recipe {recipe_id!r}: recipe ids come with the matches of POST /v1/match",
                           field="recipe_id")
        return request

    def recipe(self, recipe_id: str) -> Recipe:
        """Return the recipe ``recipe_id``, built from its request; 404 naming it when unknown."""
        request = self._request(recipe_id)
        recipe = _build(request)
        logger.info("recipe %s built: %s %s", recipe_id, request["family"], request["params"])
        return recipe

    def files(self, recipe_id: str) -> Path:
        """Return the folder of the recipe's files, building and writing them at the first call (module docstring)."""
        files = self.built / recipe_id / "files"
        if (files / "recipe.json").is_file():
            _touch(files.parent)
            return files
        recipe = self.recipe(recipe_id)  # 404 for an unknown id, before anything is written
        self.built.mkdir(parents=True, exist_ok=True)
        partial = Path(tempfile.mkdtemp(prefix=f".{recipe_id}-", dir=self.built))
        recipe.write_files(partial / "files")
        try:
            partial.rename(files.parent)  # whole or absent for every reader
        except OSError:  # another thread or process wrote it first: the same files
            shutil.rmtree(partial, ignore_errors=True)
        self._expire()
        return files

    def to_dict(self, recipe_id: str) -> dict[str, Any]:
        """Return the recipe's ``to_dict()`` (its ``recipe.json``), building its files at the first call."""
        loaded: dict[str, Any] = json.loads((self.files(recipe_id) / "recipe.json").read_text())
        return loaded

    def file(self, recipe_id: str, name: str) -> tuple[Path, str]:
        """Return the path and media type of the recipe's file ``name``, writing the files at the first call."""
        files = self.files(recipe_id)
        names = json.loads((files / "recipe.json").read_text())["files"]
        if name not in names:
            raise ApiError(404, f"recipe {recipe_id} has no file {name!r}; it has {', '.join(names)}", field="name")
        path = files / name
        return path, MEDIA_TYPES.get(path.suffix, "application/octet-stream")

    def _expire(self) -> None:
        """Delete the least recently used built recipes beyond ``max_built`` (another process may delete them too)."""
        def used(entry: os.DirEntry[str]) -> float:
            try:
                return entry.stat().st_mtime
            except FileNotFoundError:
                return 0.0

        with os.scandir(self.built) as it:
            folders = [e for e in it if RECIPE_ID.fullmatch(e.name) and e.is_dir()]
        folders.sort(key=used)
        for old in folders[: max(0, len(folders) - self._max_built)]:
            shutil.rmtree(old.path, ignore_errors=True)


def _touch(folder: Path) -> None:
    """Mark a built recipe as used now (its folder's mtime), for :meth:`RecipeStore._expire`."""
    try:
        os.utime(folder)
    except FileNotFoundError:
        pass
