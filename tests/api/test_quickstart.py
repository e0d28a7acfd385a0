"""The main job end to end on a tiny spec: sweep, service, SDK, recipes, files, plots; nothing left running."""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import psutil

from api.quickstart import EXAMPLES, limited_by, run_quickstart
from gamut.io.png import SIGNATURE
from tests.workers.conftest import SPEC
from workers.spec import parse_spec


def test_quickstart_writes_recipes_files_and_plots_for_both_printers(tmp_path: Path, monkeypatch, capfd) -> None:
    monkeypatch.setenv("GAMUT_RENDER_THREADS", "1")
    spec = parse_spec({**SPEC, "name": "qs", "families": {k: v for k, v in SPEC["families"].items()
                                                          if k in ("polyjet_isotropic", "dlp_noise")}})
    before = {t.ident for t in threading.enumerate()}
    # the embedded cluster listens on loopback only, on free ports: another program holding the dashboard's usual
    # port 8787 changes nothing (it used to make distributed warn, an error under -W error)
    holder = socket.socket()
    with contextlib.suppress(OSError):  # if something else holds it already, that is the same situation
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    try:
        rows = run_quickstart(tmp_path, workers=1, spec=spec)
    finally:
        holder.close()
    assert [r["example"] for r in rows] == [name for name, _, _ in EXAMPLES]
    assert {r["printer"] for r in rows} == {"polyjet", "dlp"}
    for r, (_, printer, _) in zip(rows, EXAMPLES, strict=True):
        assert printer in ("any", r["printer"])
        names = {Path(f).name for f in r["files"]}
        expected = {"dome.stl", "dome.3mf", "tile.stl"} if r["printer"] == "polyjet" else {"layer.png", "stack.zip"}
        assert expected | {"recipe.json", "lobes.png", "lobes_polar.png"} <= names
        for f in r["files"]:
            assert Path(f).stat().st_size > 0
        assert Path(r["files"][-1]).read_bytes()[:8] == SIGNATURE
        assert r["error"] >= 0.0 and r["params"]
        assert r["limited_by"] == limited_by(r["limits"]) and (r["limited_by"] == "sweep grid") == (not r["limits"])
        assert all(isinstance(v, float) for v in r["params"].values())  # print settings only: no ground switch
    assert json.loads((tmp_path / "matches.json").read_text())[0]["example"] == rows[0]["example"]
    # quiet by default: stderr (the cluster's processes included, captured at the file descriptors) holds the progress
    # lines and nothing of the cluster's logging
    err = capfd.readouterr().err
    assert "INFO" not in err and "distributed." not in err and "Port 8787" not in err, err[:2000]
    assert "sweep qs: " in err and "units" in err
    # nothing left running: no server thread, no cluster process
    alive = [t for t in threading.enumerate() if t.ident not in before and t.is_alive() and not t.daemon]
    assert alive == []
    assert [p for p in psutil.Process().children(recursive=True) if "spawn_main" in " ".join(p.cmdline())] == []
    assert [c for c in psutil.Process().net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN] == []


def test_cluster_info_logs_stay_off_a_quiet_console() -> None:
    """What `gamut quickstart` prints: the CLI's root handler at WARNING, as `gamut` without -v sets it up."""
    code = (
        "import logging, sys\n"
        "logging.basicConfig(level=logging.WARNING, stream=sys.stdout, format='%(levelname)s %(name)s: %(message)s')\n"
        "import distributed\n"  # as the sweep's LocalCluster imports it: its logger is at INFO from then on
        "from workers.cli import quiet_cluster_logs\n"
        "quiet_cluster_logs()\n"
        "logging.getLogger('distributed.scheduler').info('State start')\n"
        "logging.getLogger('distributed.scheduler').warning('a real warning')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120).stdout
    assert out == "WARNING distributed.scheduler: a real warning\n"


def test_limited_by_names_the_gamut_only_where_a_limit_applies() -> None:
    assert limited_by([]) == "sweep grid"
    reasons = ["too dark: the target's albedo 0.0303 at theta_i = 60 deg is below the darkest entry (x), 0.071",
               "too specular (peak): more"]
    assert limited_by(reasons) == "gamut: too dark; too specular"
    assert limited_by(["outside the gamut by error 0.0094 (log metric; 40 % of the target)"]) == "grid or shape"
    assert limited_by([*reasons, "outside the gamut by error 0.1"]) == "gamut: too dark; too specular"


def test_an_out_folder_holding_another_store_is_refused_with_exit_2(tmp_path: Path) -> None:
    import subprocess
    import sys

    (tmp_path / "quickstart.zarr").mkdir()
    (tmp_path / "quickstart.zarr" / "data.bin").write_bytes(b"keep")
    r = subprocess.run([sys.executable, "-m", "gamut.cli.main", "quickstart", "--out", str(tmp_path)], capture_output=True,
                       text=True, timeout=300, check=False)
    assert r.returncode == 2 and r.stderr.startswith("error: --out: ") and "Traceback" not in r.stderr
    assert (tmp_path / "quickstart.zarr" / "data.bin").read_bytes() == b"keep"
