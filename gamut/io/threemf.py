"""3MF meshes (3D Manufacturing Format core specification 1.x).

A 3MF file is a zip package with ``[Content_Types].xml``, ``_rels/.rels``
pointing at the model part, and ``3D/3dmodel.model``: one ``<object>`` with a
``<mesh>`` of ``<vertices>`` and ``<triangles>`` (indices, counter-clockwise
seen from outside), ``unit="millimeter"``, and one ``<build><item>``.
Coordinates are written with 9 significant digits (sub-nanometre at the
dome sizes in use).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from gamut.io.atomic import atomic_write

CORE_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"

_CONTENT_TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
  <Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
  <Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"""

_RELS = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
  <Relationship Target="/3D/3dmodel.model" Id="rel0"
    Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"""


def write_3mf(path: str | Path, vertices: np.ndarray, triangles: np.ndarray, *, name: str = "gamut mesh") -> None:
    """Write ``triangles`` (T, 3) over ``vertices`` (V, 3) [mm] as a 3MF package, atomically."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    vert_xml = "\n".join(f'<vertex x="{x:.9g}" y="{y:.9g}" z="{z:.9g}"/>' for x, y, z in v)
    tri_xml = "\n".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in t)
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<model unit="millimeter" xml:lang="en-US" xmlns="{CORE_NS}">\n'
        f'<metadata name="Title">{escape(name)}</metadata>\n'
        '<metadata name="Application">gamut</metadata>\n'
        '<resources>\n<object id="1" type="model">\n<mesh>\n'
        f"<vertices>\n{vert_xml}\n</vertices>\n<triangles>\n{tri_xml}\n</triangles>\n"
        "</mesh>\n</object>\n</resources>\n"
        '<build>\n<item objectid="1"/>\n</build>\n</model>\n'
    )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("[Content_Types].xml", _CONTENT_TYPES)
        zf.writestr("_rels/.rels", _RELS)
        zf.writestr("3D/3dmodel.model", model)
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())


def read_3mf(path: str | Path) -> tuple[np.ndarray, np.ndarray, str]:
    """Read the first mesh object of a 3MF file; return vertices (V, 3), triangles (T, 3) and the unit."""
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("3D/3dmodel.model"))  # noqa: S314
    ns = {"m": CORE_NS}
    mesh = root.find("m:resources/m:object/m:mesh", ns)
    if mesh is None:
        raise ValueError(f"{path}: no mesh object in the 3MF model")
    verts = np.array([[float(e.get(k, "nan")) for k in ("x", "y", "z")] for e in mesh.findall("m:vertices/m:vertex", ns)])
    tris = np.array([[int(e.get(k, "-1")) for k in ("v1", "v2", "v3")] for e in mesh.findall("m:triangles/m:triangle", ns)])
    return verts, tris, root.get("unit", "millimeter")
