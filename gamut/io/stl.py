"""Binary STL meshes.

Layout: an 80-byte header, a little-endian uint32 triangle count, then per
triangle 12 float32 (normal, three vertices) and a uint16 attribute count
(0). Coordinates in millimetres, the unit slicers assume for STL. Vertex
order is counter-clockwise seen from outside, and the stored normal is the
one that winding implies.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gamut.io.atomic import atomic_write

_RECORD = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def write_stl(path: str | Path, vertices: np.ndarray, triangles: np.ndarray, *, name: str = "gamut mesh") -> None:
    """Write ``triangles`` (T, 3) over ``vertices`` (V, 3) [mm] as a binary STL file, atomically."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    corners = v[t]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(length > 0.0, length, 1.0)
    rec = np.zeros(len(t), dtype=_RECORD)
    rec["normal"] = n
    rec["v"] = corners
    header = f"{name} (gamut, binary STL, mm)".encode("ascii", "replace")[:80].ljust(80, b" ")
    with atomic_write(path) as fh:
        fh.write(header)
        fh.write(np.uint32(len(t)).tobytes())
        fh.write(rec.tobytes())


def read_stl(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a binary STL file; return corner positions (T, 3, 3) [mm] and stored normals (T, 3).

    Raises
    ------
    ValueError
        If the file is shorter or longer than its triangle count says.
    """
    data = Path(path).read_bytes()
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    if len(data) != 84 + count * _RECORD.itemsize:
        raise ValueError(f"{path}: not a binary STL file ({len(data)} bytes for {count} triangles)")
    rec = np.frombuffer(data, _RECORD, count, 84)
    return rec["v"].astype(np.float64), rec["normal"].astype(np.float64)
