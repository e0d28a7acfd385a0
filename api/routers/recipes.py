"""``/v1/recipes``: a recipe issued by a match, and its files."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse

from api.deps import RecipesDep
from api.schemas import RecipeOut

router = APIRouter(prefix="/v1/recipes", tags=["recipes"])

_FILE_TYPES = ("model/stl", "model/3mf", "image/png", "application/zip", "application/json")


@router.get("/{recipe_id}", response_model=RecipeOut, responses={404: {"description": "unknown recipe"}})
def get_recipe(recipe_id: str, recipes: RecipesDep) -> RecipeOut:
    """Return the recipe (printer, family, parameters, geometry or pattern, profile) and the names of its files."""
    data = recipes.recipe(recipe_id).to_dict()
    data["recipe_id"] = recipe_id
    return RecipeOut(**data)


@router.get("/{recipe_id}/files/{name}", response_class=FileResponse,
            responses={404: {"description": "unknown recipe or file"}, 200: {"content": {t: {} for t in _FILE_TYPES}}})
def get_recipe_file(recipe_id: str, name: str, recipes: RecipesDep) -> FileResponse:
    """Download one file of a recipe (STL, 3MF, PNG, layer archive, JSON), written at the first request."""
    path, media_type = recipes.file(recipe_id, name)
    return FileResponse(path, media_type=media_type, filename=name)


@router.head("/{recipe_id}/files/{name}", response_class=FileResponse,
             responses={404: {"description": "unknown recipe or file"}})
def head_recipe_file(recipe_id: str, name: str, recipes: RecipesDep) -> FileResponse:
    """Return the headers of a recipe file's download (type, length) without its body."""
    path, media_type = recipes.file(recipe_id, name)
    return FileResponse(path, media_type=media_type, filename=name)
