"""``gamut demo``: the main job until the matching service exists.

Builds the domes of the paper's range (Blinn-Phong m = 10, 100, 1000 and two
anisotropic lobes) at 1000 facets, writes their meshes (STL and 3MF),
reports and facet tables under the output folder, and prints a table.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from gamut.cli.dome import facet_table_csv
from gamut.cli.errors import fail, fail_invalid
from gamut.dome import build_dome, dome_report
from gamut.dome.build import check_facets
from gamut.errors import InvalidParameterError
from gamut.io import write_3mf, write_stl
from gamut.io.atomic import atomic_write
from gamut.ndf import make_ndf

DEMO_DOMES: list[tuple[str, dict[str, float]]] = [
    ("blinn-phong", {"m": 10.0}),
    ("blinn-phong", {"m": 100.0}),
    ("blinn-phong", {"m": 1000.0}),
    ("ashikhmin-shirley", {"nu": 20.0, "nv": 400.0}),
    ("ashikhmin-shirley", {"nu": 100.0, "nv": 10.0}),
]


def demo_command(
    out: Annotated[Path, typer.Option("--out", help="Output folder (created).")] = Path("out"),
    facets: Annotated[int, typer.Option("--facets", help="Facets per dome.")] = 1000,
    radius_mm: Annotated[float, typer.Option("--radius-mm", help="Footprint radius [mm].")] = 2.0,
) -> None:
    """Build the demo set of domes and print their figures."""
    try:
        check_facets(facets)
    except InvalidParameterError as exc:
        fail_invalid(exc)
    if not radius_mm > 0.0:
        fail("--radius-mm", f"must be > 0, got {radius_mm:g}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail("--out", f"cannot create {out}: {exc.strerror}")
    console = Console(width=None if sys.stdout.isatty() else 160)  # no wrapping when piped
    table = Table(title=f"gamut demo: domes with {facets} facets, radius {radius_mm:g} mm")
    for col in ("NDF", "params", "facets", "area CV", "KS cos θ", "KS φ", "height mm", "seconds", "mesh"):
        table.add_column(col)
    reports = []
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task("building domes", total=len(DEMO_DOMES))
        for name, params in DEMO_DOMES:
            ndf = make_ndf(name, **params)
            t0 = time.perf_counter()
            dome = build_dome(ndf, facets, radius_mm)
            rep = dome_report(dome, time.perf_counter() - t0)
            stem = f"dome_{name}_" + "_".join(f"{k}{v:g}" for k, v in params.items())
            write_stl(out / f"{stem}.stl", dome.vertices, dome.triangles, name=stem)
            write_3mf(out / f"{stem}.3mf", dome.vertices, dome.triangles, name=stem)
            with atomic_write(out / f"{stem}.json", "w") as fh:
                fh.write(json.dumps(rep, indent=2) + "\n")
            with atomic_write(out / f"{stem}_facets.csv", "w") as fh:
                fh.write(facet_table_csv(dome))
            reports.append(rep)
            ks_phi = rep["ks_phi"]
            table.add_row(
                name, ", ".join(f"{k}={v:g}" for k, v in params.items()), str(rep["facets"]), f"{rep['area_cv']:.1e}",
                f"{rep['ks_cos_theta']:.4f}", "-" if ks_phi is None else f"{ks_phi:.4f}", f"{rep['height_mm']:.3f}",
                f"{rep['seconds']:.2f}", f"{stem}.stl",
            )
            progress.advance(task)
    with atomic_write(out / "demo.json", "w") as fh:
        fh.write(json.dumps(reports, indent=2) + "\n")
    console.print(table)
    console.print(f"wrote meshes, reports and facet tables to {out}/")
