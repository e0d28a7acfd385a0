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
* DLP: ``lens`` and ``size_mm`` (its ``dlp`` section).

Storage: the catalog has no recipes table yet, so issued recipes live in
memory and on disk under ``folder``: ``<folder>/<id>/request.json`` at
issue time (a restarted service still resolves the id), and the files in
``<folder>/<id>/files/`` once asked for.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import tempfile
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from api.errors import ApiError
from gamut.recipes import DLP_FAMILIES, POLYJET_FAMILIES, Recipe, make_recipe
from workers.layout import dome_seed

logger = logging.getLogger(__name__)

#: file name suffix -> media type
MEDIA_TYPES = {".stl": "model/stl", ".3mf": "model/3mf", ".png": "image/png", ".zip": "application/zip",
               ".json": "application/json"}
#: built recipes kept in memory (a dome is a few hundred kB)
MAX_BUILT = 64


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
        if "lens" in dlp:
            out["lens"] = dlp["lens"]
        if "size_mm" in dlp:
            out["size_mm"] = list(dlp["size_mm"])
        return out
    return {}


def _build(request: Mapping[str, Any]) -> Recipe:
    options = dict(request["options"])
    if request["printer"] == "dlp":
        from gamut.dlp.printer import DLPPrinter

        if "lens" in options:
            options["printer"] = DLPPrinter(lens=options.pop("lens"))
        if "size_mm" in options:
            options["size_mm"] = tuple(options["size_mm"])
    return make_recipe(request["printer"], request["family"], request["params"], **options)


class RecipeStore:
    """Issued recipes: requests in memory and on disk, recipes built and files written when first asked for.

    Parameters
    ----------
    folder : path, optional
        Where the recipes live (created at the first issue); default a temporary folder, made at the first issue and
        removed by :meth:`close`.
    """

    def __init__(self, folder: str | Path | None = None) -> None:
        self._given = Path(folder) if folder is not None else None
        self._temporary: Path | None = None
        self._lock = threading.Lock()
        self._requests: dict[str, dict[str, Any]] = {}
        self._built: dict[str, Recipe] = {}
        self._files: dict[str, dict[str, Path]] = {}

    @property
    def folder(self) -> Path:
        """The recipes' folder (a temporary one is made at the first use when none was given)."""
        if self._given is not None:
            return self._given
        if self._temporary is None:
            self._temporary = Path(tempfile.mkdtemp(prefix="gamut-recipes-"))
        return self._temporary

    def close(self) -> None:
        """Remove the temporary folder, if one was made; a given folder is kept."""
        with self._lock:
            if self._temporary is not None:
                shutil.rmtree(self._temporary, ignore_errors=True)
                self._temporary = None
                self._requests.clear()
                self._built.clear()
                self._files.clear()

    def issue(self, printer: str, family: str, params: Mapping[str, Any], options: Mapping[str, Any]) -> str:
        """Store what builds a recipe; return its id (the same for the same request). Nothing is built yet."""
        request = {"printer": printer, "family": family, "params": dict(params), "options": dict(options)}
        text = json.dumps(request, sort_keys=True, separators=(",", ":"))
        recipe_id = "r_" + hashlib.blake2b(text.encode(), digest_size=12).hexdigest()
        with self._lock:
            if recipe_id not in self._requests:
                self._requests[recipe_id] = request
                folder = self.folder / recipe_id
                folder.mkdir(parents=True, exist_ok=True)
                (folder / "request.json").write_text(text + "\n")
        return recipe_id

    def _request(self, recipe_id: str) -> dict[str, Any]:
        request = self._requests.get(recipe_id)
        if request is None:
            path = self.folder / recipe_id / "request.json"
            if not (recipe_id.startswith("r_") and recipe_id[2:].isalnum() and path.is_file()):
                raise ApiError(404, f"no recipe {recipe_id!r}: recipe ids come with the matches of POST /v1/match")
            request = json.loads(path.read_text())
            self._requests[recipe_id] = request
        return request

    def recipe(self, recipe_id: str) -> Recipe:
        """Return the recipe ``recipe_id``, built at the first call; 404 naming it when unknown."""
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
