"""``/v1/recipes``: a recipe issued by a match, and its files."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from api.deps import RecipesDep
from api.downloads import Download
from api.errors import error_response, responses
from api.recipes import RecipeStore
from api.schemas import RecipeOut

router = APIRouter(prefix="/v1/recipes", tags=["recipes"])

_FILE_TYPES = ("model/stl", "model/3mf", "image/png", "application/zip", "application/json")
_UNKNOWN = responses(404, 422, 503, _404="unknown recipe or file")


@router.get("/{recipe_id}", operation_id="recipe", response_model=RecipeOut, responses=_UNKNOWN)
async def get_recipe(recipe_id: str, recipes: RecipesDep) -> RecipeOut:
    """Return the recipe (printer, family, parameters, geometry or pattern, profile) and the names of its files."""
    data = await run_in_threadpool(recipes.to_dict, recipe_id)
    data["recipe_id"] = recipe_id
    return RecipeOut(**data)


@router.get("/{recipe_id}/files/{name}", operation_id="recipe_file", response_class=FileResponse,
            responses={**_UNKNOWN, 200: {"content": {t: {} for t in _FILE_TYPES}, "description": "the file"}})
async def get_recipe_file(recipe_id: str, name: str, recipes: RecipesDep) -> FileResponse:
    """Download one file of a recipe (STL, 3MF, PNG, layer archive, JSON), written at the first request."""
    return await _recipe_file(recipe_id, name, recipes)


@router.head("/{recipe_id}/files/{name}", operation_id="recipe_file_head", response_class=FileResponse,
             responses=_UNKNOWN)
async def head_recipe_file(recipe_id: str, name: str, recipes: RecipesDep) -> FileResponse:
    """Return the headers of a recipe file's download (type, length) without its body."""
    return await _recipe_file(recipe_id, name, recipes)


async def _recipe_file(recipe_id: str, name: str, recipes: RecipeStore) -> Download:
    """Return the recipe's file as a download, written at the first request.

    503 with ``Retry-After`` where newer recipes push its files out before it is sent (the next request writes them
    again).
    """
    path, media_type = await run_in_threadpool(recipes.file, recipe_id, name)
    return Download(path, media_type=media_type, filename=name, missing=lambda: error_response(
        503, f"recipe {recipe_id}'s files were replaced while {name} was asked for; ask again", code="unavailable",
        headers={"Retry-After": "0"}))
