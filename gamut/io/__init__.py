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
=====================  ==========================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.io.stl import read_stl, write_stl
from gamut.io.threemf import read_3mf, write_3mf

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


__all__ = ["MESH_FORMATS", "read_3mf", "read_stl", "write_3mf", "write_mesh", "write_stl"]
