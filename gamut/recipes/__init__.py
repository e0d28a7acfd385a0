"""Print recipes: how to print a gamut point, with the files a printer takes (DESIGN section 9).

One front door, :func:`make_recipe`, over one builder per printer:

===========  ===================================  ============================================  =============================
printer      families                             builder                                       files
===========  ===================================  ============================================  =============================
``polyjet``  ``polyjet_isotropic``,               :func:`~gamut.recipes.polyjet.polyjet_recipe`  ``dome.stl``, ``dome.3mf``,
             ``polyjet_anisotropic``                                                            ``tile.stl``, ``recipe.json``
``dlp``      ``dlp_noise``, ``dlp_sinusoid``,     :func:`~gamut.recipes.dlp.dlp_recipe`          ``layer.png``, ``stack.zip``,
             ``dlp_ridges``                                                                     ``recipe.json``
===========  ===================================  ============================================  =============================

Parameters are the family's axes (:data:`gamut.families.FAMILIES`, the
registry sweeps read too), angles in degrees, and each builder makes its
geometry with :meth:`gamut.families.Family.geometry`, the function that
built what the sweep simulated. Each recipe is a frozen dataclass with
``to_dict()`` (JSON-ready), ``write_files(folder)`` and ``geometry``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from gamut.errors import InvalidParameterError
from gamut.families import families_of
from gamut.recipes.dlp import DLP_FAMILIES, DLPRecipe, dlp_recipe
from gamut.recipes.polyjet import POLYJET_FAMILIES, PolyJetRecipe, polyjet_recipe
from gamut.recipes.tile import TileLayout, TileMesh, tile_layout, tile_mesh

Recipe = PolyJetRecipe | DLPRecipe

RECIPES: dict[str, tuple[Callable[..., Recipe], tuple[str, ...]]] = {
    "polyjet": (polyjet_recipe, families_of("polyjet")),
    "dlp": (dlp_recipe, families_of("dlp")),
}
"""printer -> (builder, families)."""


def make_recipe(printer: str, family: str, params: Mapping[str, Any], /, **options: Any) -> Recipe:
    """Return the recipe for the gamut point ``params`` of ``family`` on ``printer``.

    Parameters
    ----------
    printer : str
        ``polyjet`` or ``dlp`` (a key of :data:`RECIPES`).
    family : str
        One of the printer's families.
    params : mapping
        The family's parameters (sweep axis names; angles in degrees).
    **options
        Passed to the builder: :func:`~gamut.recipes.polyjet.polyjet_recipe`
        (``profile``, ``facets``, ``radius_mm``, ``seed``, ``quantise``,
        ``tile_mm``, ``plate_mm``) or :func:`~gamut.recipes.dlp.dlp_recipe`
        (``profile`` and ``lens``, or ``printer``, a :class:`~gamut.dlp.DLPPrinter`:
        the three leading arguments are positional-only, so this keyword reaches
        the builder; ``size_mm``, ``layers``).

    Raises
    ------
    InvalidParameterError
        For an unknown printer, a family of another printer, or what the builder refuses (naming the field).
    """
    try:
        builder, families = RECIPES[printer]
    except KeyError:
        raise InvalidParameterError("printer", f"unknown printer {printer!r}; choose one of {', '.join(RECIPES)}") from None
    if family not in families:
        raise InvalidParameterError("family", f"{family!r} is not a {printer} family; choose one of {', '.join(families)}")
    return builder(family, params, **options)


__all__ = [
    "DLP_FAMILIES",
    "POLYJET_FAMILIES",
    "RECIPES",
    "DLPRecipe",
    "PolyJetRecipe",
    "Recipe",
    "TileLayout",
    "TileMesh",
    "dlp_recipe",
    "make_recipe",
    "polyjet_recipe",
    "tile_layout",
    "tile_mesh",
]
