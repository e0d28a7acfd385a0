"""The main job: the quickstart gamut on the embedded default, example queries on both printers, recipes, files, plots.

:func:`run_quickstart` does, in ``out/``:

1. ``gamut sweep run --preset quickstart`` (44 tables made for matching the examples) on a LocalCluster into
   ``out/quickstart.zarr``, recorded in the SQLite
   catalog ``out/gamut.db`` (a completed sweep is found and not recomputed);
2. starts the HTTP service (:func:`api.app.create_app`) on a free loopback port, in this process;
3. asks it, through the SDK (:class:`gamut.client.Client`), for the best match of each example target of
   :data:`EXAMPLES` -- glossy and satin plastics for the PolyJet printer, glossy and matte resins for DLP,
   and an anisotropic target on either -- and downloads each match's recipe and files into
   ``out/<example>/``, with two figures of the target (black) against the match (orange, dashed):
   ``lobes.png``, the BRDF [1/sr] along the in-plane and cross-plane slices of every incidence on one
   logarithmic scale (:func:`gamut.plot.lobe_figure`), and ``lobes_polar.png``, both over the exit
   hemisphere on one colour scale (:func:`gamut.plot.polar_figure`); the caption states the match's
   error and limits;
4. writes ``out/matches.json``, prints a table of the matches, and stops the service and the cluster: nothing
   is left running.

The examples are dark plastics and resins as a user would describe them: a few per cent of specular reflection
at normal incidence with Schlick's Fresnel factor (``fresnel: schlick``), so that, like the illustrative
``polyjet-black`` and ``dlp`` profiles' materials, they brighten towards grazing incidence. Their limits say where
the ``quickstart`` gamut does not reach them (the glossy resin is sharper than the DLP noise's roughest-to-smoothest
range makes).
Every answer is an entry the printer makes: the DLP ones carry the dlp profile's ground noise (there is no
ideal-printer entry to match, docs/realisable-gamut.md), so a glossy resin may be limited as too specular.
"""

from __future__ import annotations

import json
import logging
import socket
import textwrap
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

EXAMPLES: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("glossy-black-plastic", "polyjet", {"model": "ggx", "kd": 0.02, "ks": 0.04, "alpha": 0.1, "fresnel": "schlick"}),
    ("satin-black-plastic", "polyjet", {"model": "ggx", "kd": 0.02, "ks": 0.04, "alpha": 0.2, "fresnel": "schlick"}),
    ("glossy-resin", "dlp", {"model": "ggx", "kd": 0.0, "ks": 0.04, "alpha": 0.2, "fresnel": "schlick"}),
    ("matte-resin", "dlp", {"model": "beckmann", "kd": 0.0, "ks": 0.04, "alpha": 0.4, "fresnel": "schlick"}),
    ("brushed", "any", {"model": "ashikhmin-shirley", "kd": 0.02, "ks": 0.04, "nu": 20.0, "nv": 100.0,
                        "fresnel": "schlick"}),
)
"""(name, printer, target) of the example queries."""


@contextmanager
def running_service(app: Any) -> Iterator[str]:
    """Serve ``app`` with uvicorn on a free loopback port in a thread; yield its URL; stop it on exit."""
    import uvicorn

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on", ws="none", http="h11",
                                           loop="asyncio"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started:
            if not thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the HTTP service did not start")
            time.sleep(0.02)
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(30)
        sock.close()


def _target_object(target: dict[str, Any]) -> Any:
    from gamut.match import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget

    p = {k: v for k, v in target.items() if k != "model"}
    if target["model"] == "blinn-phong":
        return BlinnPhongTarget(**p)
    if target["model"] == "ashikhmin-shirley":
        return AshikhminShirleyTarget(**p)
    return MicrofacetTarget.isotropic(target["model"], p["kd"], p["ks"], p["alpha"], p.get("fresnel", "none"))


def _plot(folder: Path, target: dict[str, Any], match: Any, bins: int) -> list[Path]:
    from gamut.match import target_table
    from gamut.plot import lobe_figure, polar_figure
    from gamut.simulate.bins import HemisphereGrid

    grid = HemisphereGrid(bins)
    wi = np.asarray(match.predicted.wi, float)
    predicted = np.asarray(match.predicted.brdf, float)
    wanted = target_table(_target_object(target), wi, grid)
    params = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in match.params.items())
    limits = "; ".join(match.limits) or "none (inside the gamut)"
    caption = (f"match: {match.printer} {match.family} ({params}); error {match.error:.4f} ({match.metric} metric, "
               f"0 = identical); limits: {limits}")
    paths = [folder / "lobes.png", folder / "lobes_polar.png"]
    for path, figure in zip(paths, (lobe_figure, polar_figure), strict=True):
        fig = figure(grid, wi, [wanted, predicted], labels=("target", "match"), caption=textwrap.fill(caption, 150))
        fig.savefig(path, dpi=100)
    return paths


def limited_by(limits: list[str]) -> str:
    """Say what limits a match: the gamut, or the preset's sweep grid (with the lobes' shapes).

    The service's limits (:mod:`gamut.match.limits`) are of two kinds. An attribute of the target beyond every
    entry of the printer (too dark, too bright, too specular, too diffuse, anisotropy beyond the gamut) is a
    limit of the gamut: no finer sweep of the same ranges would remove it (``gamut: ...``). "Outside the gamut
    by error E" says only that no entry is near although every attribute lies within the gamut's ranges: the
    sweep points are too far apart there, or no setting has that lobe shape (``grid or shape``). With no limit
    the match is near, and what error remains comes from the spacing of the sweep points (``sweep grid``).
    """
    attributes = [r for r in limits if not r.startswith("outside the gamut by error")]
    if attributes:
        return "gamut: " + "; ".join(reason.split(":")[0].split(" (")[0] for reason in attributes)
    if limits:
        return "grid or shape"
    return "sweep grid"


def run_quickstart(out: Path, *, workers: int | None = None, spec: Any = None) -> list[dict[str, Any]]:
    """Run the main job into ``out`` (see the module notes); return the matches it printed.

    ``spec`` (a :class:`workers.spec.SweepSpec`) replaces the ``quickstart`` preset (the tests use a tinier one).
    """
    from rich.console import Console
    from rich.table import Table

    from api.app import create_app
    from api.settings import Settings
    from gamut.client import Client
    from workers.cli import quiet_cluster_logs, with_progress
    from workers.driver import run_sweep
    from workers.spec import load_preset

    quiet_cluster_logs()
    out.mkdir(parents=True, exist_ok=True)
    spec = spec or load_preset("quickstart")
    store, db = str(out / f"{spec.name}.zarr"), f"sqlite:///{out / 'gamut.db'}"
    sweep = with_progress(f"sweep {spec.name}", lambda progress: run_sweep(spec, store=store, db_url=db, workers=workers,
                                                                     progress=progress))
    console = Console()
    console.print(f"gamut: sweep {sweep.sweep_id} {sweep.status}, {spec.tables} tables in {store} "
                  f"({sweep.tables} computed now)")
    rows: list[dict[str, Any]] = []
    app = create_app(Settings(store=store, db_url=db), store=store, recipes_dir=out / "recipes")
    with running_service(app) as url, Client(url) as client:
        for name, printer, target in EXAMPLES:
            match = client.match(target, printer=printer, k=1)[0]
            folder = out / name
            folder.mkdir(exist_ok=True)
            recipe = client.recipe(match.recipe_id) if match.recipe_id else {}
            files = []
            for fname in recipe.get("files", []):
                (folder / fname).write_bytes(client.recipe_file(match.recipe_id or "", fname))
                files.append(fname)
            files.extend(p.name for p in _plot(folder, target, match, spec.bins))
            rows.append({"example": name, "printer": match.printer, "family": match.family, "params": match.params,
                         "error": match.error, "metric": match.metric, "recipe_id": match.recipe_id, "limits": match.limits,
                         "limited_by": limited_by(match.limits),
                         "target": target, "files": [str(folder / f) for f in files]})
    (out / "matches.json").write_text(json.dumps(rows, indent=2), encoding="utf-8")
    table = Table("example", "printer", "family", "parameters", "error", "limited by", title="best matches")
    for r in rows:
        params = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r["params"].items())
        table.add_row(r["example"], r["printer"], r["family"].replace("polyjet_", "").replace("dlp_", ""), params,
                      f"{r['error']:.4f}", r["limited_by"])
    console.print(table)
    console.print("limited by: 'gamut' where an attribute of the target lies beyond every entry of the printer (in "
                  "full in matches.json); 'grid or shape' where every attribute is within the gamut's ranges but no "
                  "entry is near (sweep points too far apart, or a lobe shape no setting makes); 'sweep grid' where "
                  "the match is near and its error is the spacing of the sweep points", markup=False)
    console.print(f"recipes, files and lobe plots under {out}/<example>/; all matches in {out / 'matches.json'}")
    return rows
