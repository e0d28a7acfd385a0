"""File formats (DESIGN sections 7, 9 and 10), one module each.

=====================  ==========================================================
module                 format
=====================  ==========================================================
``stl``, ``threemf``   meshes: binary STL, 3MF (:func:`write_mesh` picks by extension)
``brdf_zarr``          the ``gamut.brdf/1`` BRDF table (a Zarr v3 group)
``merl``               MERL BRDF database ``.binary`` (Matusik et al. 2003)
``tensor_file``        Mitsuba's tensor-file container
``rgl``                RGL material database ``.bsdf`` (Dupuy and Jakob 2018)
``png``, ``layerstack`` DLP layer images and SL1 layer-stack archives
``atomic``             write-then-rename, so a reader never sees half a file
``attrs``              netCDF-safe attributes (nested values as JSON text) of tables and stores
``brdf_file``          :func:`read_brdf`: a MERL or RGL file (bytes or path), format told by content
=====================  ==========================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.io.stl import read_stl, write_stl
from gamut.io.threemf import read_3mf, write_3mf

if TYPE_CHECKING:
    from gamut.io.brdf_file import BRDFFile, read_brdf

MESH_FORMATS = {".stl": write_stl, ".3mf": write_3mf}


def write_mesh(path: str | Path, vertices: np.ndarray, triangles: np.ndarray, *, name: str = "gamut mesh") -> None:
    """Write a triangle mesh [mm] as binary STL or 3MF, chosen by the extension of ``path``.

    Raises
    ------
    InvalidParameterError
        For an extension other than ``.stl`` or ``.3mf``.
    """
    suffix = Path(path).suffix.lower()
    try:
        writer = MESH_FORMATS[suffix]
    except KeyError:
        raise InvalidParameterError("out", f"unknown mesh format {suffix or '(none)'!r}; use .stl or .3mf") from None
    writer(path, vertices, triangles, name=name)


__all__ = ["MESH_FORMATS", "BRDFFile", "read_3mf", "read_brdf", "read_stl", "write_3mf", "write_mesh", "write_stl"]


def __getattr__(name: str) -> Any:
    """``BRDFFile`` and ``read_brdf`` from :mod:`gamut.io.brdf_file`, imported at first use (PEP 562).

    Their readers import zarr (for ``FormatError``), which would add about 0.4 s to every ``import gamut.io``
    (the mesh writers of the CLI).
    """
    if name in ("BRDFFile", "read_brdf"):
        from gamut.io import brdf_file

        return getattr(brdf_file, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
