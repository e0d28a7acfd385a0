"""``gamut dome``: build one balanced dome, write its mesh, report and facet table."""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from gamut.cli.errors import check_writable, fail, fail_invalid
from gamut.cli.options import ndf_from_options
from gamut.dome import Dome, build_dome, dome_report
from gamut.dome.build import check_facets
from gamut.errors import InvalidParameterError
from gamut.io import MESH_FORMATS, write_mesh
from gamut.io.atomic import atomic_write


def facet_table_csv(dome: Dome) -> str:
    """Return the facet table as CSV: ``facet, nx, ny, nz, area_mm2`` (base excluded)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["facet", "nx", "ny", "nz", "area_mm2"])
    for i, (n, a) in enumerate(zip(dome.normals, dome.areas, strict=True)):
        w.writerow([i, f"{n[0]:.12g}", f"{n[1]:.12g}", f"{n[2]:.12g}", f"{a:.12g}"])
    return buf.getvalue()


def dome_command(
    out: Annotated[Path, typer.Option("--out", help="Mesh file; .stl (binary) or .3mf, in millimetres.")],
    ndf: Annotated[str, typer.Option("--ndf", help="NDF model: blinn-phong or ashikhmin-shirley.")] = "blinn-phong",
    m: Annotated[float | None, typer.Option("--m", help="Blinn-Phong exponent (> 0).")] = None,
    nu: Annotated[float | None, typer.Option("--nu", help="Ashikhmin-Shirley exponent along x (>= 0).")] = None,
    nv: Annotated[float | None, typer.Option("--nv", help="Ashikhmin-Shirley exponent along y (>= 0).")] = None,
    facets: Annotated[int, typer.Option("--facets", help="Number of facets (>= 8).")] = 1000,
    radius_mm: Annotated[float, typer.Option("--radius-mm", help="Footprint radius [mm].")] = 2.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the normal sampling.")] = 0,
    balancer: Annotated[str, typer.Option("--balancer", help="newton (exact areas) or baseline (paper's iteration).")] = "newton",
    report: Annotated[Path | None, typer.Option("--report", help="Write the JSON report here.")] = None,
    table: Annotated[Path | None, typer.Option("--table", help="Write the facet table (CSV) here.")] = None,
) -> None:
    """Build a dome whose facet normals follow an NDF, with equal facet areas."""
    # every check before any work, so that bad input writes nothing
    model = ndf_from_options(ndf, m, nu, nv)
    if balancer not in ("newton", "baseline"):
        fail("--balancer", f"must be newton or baseline, got {balancer!r}")
    if not (np.isfinite(radius_mm) and radius_mm > 0.0):
        fail("--radius-mm", f"must be > 0, got {radius_mm:g}")
    if out.suffix.lower() not in MESH_FORMATS:
        fail("--out", f"unknown mesh format {out.suffix or '(none)'!r}; use .stl or .3mf")
    for option, path in (("--out", out), ("--report", report), ("--table", table)):
        if path is not None:
            check_writable(option, path)
    try:
        check_facets(facets)
    except InvalidParameterError as exc:
        fail_invalid(exc)

    t0 = time.perf_counter()
    dome = build_dome(model, facets, radius_mm, seed=seed, balancer=balancer)  # type: ignore[arg-type]
    seconds = time.perf_counter() - t0
    rep = dome_report(dome, seconds)
    write_mesh(out, dome.vertices, dome.triangles, name=f"gamut dome {model.name} {model.params()}")
    text = json.dumps(rep, indent=2) + "\n"
    if report is not None:
        with atomic_write(report, "w") as fh:
            fh.write(text)
    if table is not None:
        with atomic_write(table, "w") as fh:
            fh.write(facet_table_csv(dome))
    typer.echo(text, nl=False)
