"""File formats: meshes (binary STL, 3MF) and, later, BRDF files and layer images.

:func:`write_mesh` picks the format from the file extension.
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
