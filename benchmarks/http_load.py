"""HTTP match throughput and latency: POST /v1/match over loopback, against GET /v1/health as the baseline.

    python benchmarks/http_load.py [--seconds 30] [--fresh-seconds 15] [--health-seconds 5] [--connections 8]
                                   [--k 5] [--workers 1 2] [--rate 300] [--rate-seconds 15] [--client lean|httpx]
                                   [--stores synthetic PATH ...] [--trees DIR ...] [--keepalive N ...]
                                   [--no-predicted]

The service is the real ``gamut serve`` (a subprocess: ``gamut serve --store S
--db sqlite:///... --recipes-dir D --workers W --rate 0 --no-access-log``: no
rate limit, since all the load comes from one address, and no access log),
over each of ``--stores``: ``synthetic`` is the benchmark store of
:mod:`tests.api.gamut_fixture` (polyjet_isotropic 3 x 5 and dlp_noise 4 x 2
tables on a 16 x 16 grid at 3 incidences) written in a temporary folder; a
path is a sweep's store (``gamut sweep run --preset small --store PATH``: five
families on a 64 x 64 grid). ``--trees`` names code checkouts to serve from
(each server runs with ``PYTHONPATH`` at that checkout, e.g. a
``git worktree`` of an older commit; default: this one), so the same client,
stores and load compare two versions of the service side by side in one run.
``--keepalive`` names values of ``GAMUT_KEEPALIVE_REQUESTS`` to serve with
(answers a keep-alive connection gets before it is closed; 0: never).
Every (store, tree, workers, keepalive) combination is measured in turn, in
the same run, so the figures compare on the same machine and load.

This process is the load generator, on the same cores as the service. By
default it is :mod:`benchmarks.loadgen` (``--client lean``): asyncio
streams over keep-alive connections writing request bytes made before the
phase starts, a few tens of microseconds of CPU a request, as a compiled
tool such as wrk would cost. ``--client httpx`` drives the same phases from
threads with one httpx client each (what a Python caller pays: about 1.5 ms
of CPU a match request, which on two cores is taken from the service).
Before the phases: a wait until every worker has started (the service's processes idle), then a warm-up
of 20 requests per worker over ``--connections`` connections at once.

Two mixes of match targets, all inside the gamut (``k`` = 5, metric log):

* ``mixed``: half drawn from 8 fixed targets (4 polyjet entries between sweep
  points, 4 dlp entries) and repeated throughout, half fresh (below): what
  popular queries cost where the service keeps answers (older versions did).
* ``fresh``: every target new: a polyjet entry at a random ``m`` in [10, 100]
  and ``alpha`` in [0.1, 0.9], or a dlp entry at random ``A`` in [1, 3],
  ``B`` in [10, 50] and ``ground``: every request evaluates its target and
  solves its densities (the cost of the matcher itself). Fresh targets never
  repeat within a run.

Two ways of loading it: closed loop (``--connections`` connections, each
sending its next request as soon as the last is answered: the service's
capacity, with the latency of a saturated queue), and open loop at
``--rate`` (300) requests per second, evenly spaced, on up to 4 x
``--connections`` connections, each request's latency counted from when it
was due (so waiting for a free connection is charged to the service): the
latency at the goal's throughput.

Prints, per worker count and phase, the requests per second, p50 and p99
latency, the non-200 answers and the service's CPU time per request (all its
processes, from ``/proc``), with the issue's goals (>= 300 requests/s with p99
<= 50 ms) marked "met" / "NOT met". Under the open loop the throughput goal
is met when the service kept up with the offered rate: every request
answered 200, the phase's requests per second at least 97 % of the rate
(the last answers come after the last request was due).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: the synthetic store of tests/api

from benchmarks import loadgen

GOAL_RPS = 300.0
GOAL_P99_MS = 50.0
FIXED = 8


def start_server(store: str, port: int, folder: Path, workers: int, tree: Path | None = None,
                 extra_env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Start ``gamut serve`` over ``store`` on ``127.0.0.1:port`` with ``workers`` processes, from checkout ``tree``.

    The ``GAMUT_*`` variables of this process are not passed on; ``extra_env`` is added.
    """
    cmd = [sys.executable, "-m", "gamut.cli.main", "serve", "--store", store, "--db", f"sqlite:///{folder / 'catalog.db'}",
           "--recipes-dir", str(folder / "recipes"), "--port", str(port), "--workers", str(workers), "--rate", "0",
           "--no-access-log"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAMUT_")}
    env |= extra_env or {}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    return subprocess.Popen(cmd, env=env, cwd=tree)  # noqa: S603


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_ready(base_url: str, server: subprocess.Popen, timeout: float = 180.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise SystemExit(f"the server exited with {server.returncode}")
        try:
            if httpx.get(f"{base_url}/v1/health", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise SystemExit(f"the server did not answer within {timeout:g} s")


def random_target(rng: np.random.Generator) -> dict:
    from tests.api.gamut_fixture import dlp_entry, polyjet_entry

    if rng.random() < 0.5:
        return polyjet_entry(float(rng.uniform(10.0, 100.0)), float(rng.uniform(0.1, 0.9)))
    return dlp_entry(float(rng.uniform(1.0, 3.0)), float(rng.uniform(10.0, 50.0)))


def fixed_targets() -> list[dict]:
    from tests.api.gamut_fixture import dlp_entry, polyjet_entry

    return [polyjet_entry(m, a) for m, a in ((10.0, 0.2), (30.0, 0.4), (50.0, 0.6), (100.0, 0.8))] + [
        dlp_entry(a, b) for a, b in ((1.0, 10.0), (2.0, 30.0), (3.0, 50.0), (1.5, 20.0))]


def drive(base_url: str, seconds: float, connections: int, request: Callable[[httpx.Client, np.random.Generator], httpx.Response]
          ) -> tuple[np.ndarray, int, float]:
    """Send requests back to back from ``connections`` threads for ``seconds``; return (latencies [s], non-200, wall [s])."""
    latencies: list[list[float]] = [[] for _ in range(connections)]
    failures = [0] * connections
    start = threading.Barrier(connections + 1)
    stop = threading.Event()

    def worker(i: int) -> None:
        rng = np.random.default_rng(1000 + i)
        with httpx.Client(base_url=base_url, timeout=30.0, limits=httpx.Limits(max_connections=1)) as client:
            start.wait()
            while not stop.is_set():
                t0 = time.perf_counter()
                response = request(client, rng)
                latencies[i].append(time.perf_counter() - t0)
                failures[i] += response.status_code != 200

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(connections)]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    return np.concatenate([np.asarray(x) for x in latencies]), sum(failures), wall


def drive_at(base_url: str, seconds: float, rate: float, connections: int,
             request: Callable[[httpx.Client, np.random.Generator], httpx.Response]) -> tuple[np.ndarray, int, float]:
    """Send requests at ``rate`` per second (open loop, evenly spaced) from up to ``connections`` threads for ``seconds``.

    Request ``i`` is due at ``t0 + i / rate``; its latency runs from that time, not from when a free thread sent it,
    so a service that falls behind is charged for the wait (no coordinated omission). Returns as :func:`drive`.
    """
    latencies: list[list[float]] = [[] for _ in range(connections)]
    failures = [0] * connections
    total = int(seconds * rate)
    counter = iter(range(total))
    lock = threading.Lock()
    start = threading.Barrier(connections + 1)
    t0_box: list[float] = []

    def worker(i: int) -> None:
        rng = np.random.default_rng(2000 + i)
        with httpx.Client(base_url=base_url, timeout=30.0, limits=httpx.Limits(max_connections=1)) as client:
            start.wait()
            while True:
                with lock:
                    n = next(counter, None)
                if n is None:
                    return
                due = t0_box[0] + n / rate
                pause = due - time.perf_counter()
                if pause > 0:
                    time.sleep(pause)
                response = request(client, rng)
                latencies[i].append(time.perf_counter() - due)
                failures[i] += response.status_code != 200

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(connections)]
    for t in threads:
        t.start()
    t0_box.append(time.perf_counter() + 0.05)
    start.wait()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0_box[0]
    return np.concatenate([np.asarray(x) for x in latencies]), sum(failures), wall


def report(name: str, latencies: np.ndarray, failures: int, wall: float, goals: bool, server_cpu: float = 0.0,
           offered: float | None = None) -> None:
    """Print a phase's figures; under an offered (open-loop) load the throughput goal is met where the rate offered is
    at least the goal's and the service kept up with it: every request answered 200, the last within 3 % of the
    phase's length after it was due (``rps >= 0.97 offered``)."""
    rps = len(latencies) / wall
    p50, p99 = 1e3 * np.percentile(latencies, 50), 1e3 * np.percentile(latencies, 99)
    line = (f"{name:<16} {len(latencies):>7} requests in {wall:5.1f} s: {rps:8.1f} requests/s, p50 {p50:6.2f} ms, "
            f"p99 {p99:6.2f} ms, non-200 {failures}, server CPU {1e3 * server_cpu / max(len(latencies), 1):5.2f} ms/request")
    if goals:
        rps_ok = rps >= GOAL_RPS if offered is None else (offered >= GOAL_RPS and failures == 0 and rps >= 0.97 * offered)
        p99_ok = p99 <= GOAL_P99_MS
        line += (f"\n{'':<16} goals: >= {GOAL_RPS:g} requests/s {'met' if rps_ok else 'NOT met'}, "
                 f"p99 <= {GOAL_P99_MS:g} ms {'met' if p99_ok else 'NOT met'}")
    print(line, flush=True)


def wait_idle(server: subprocess.Popen[bytes], timeout: float = 300.0, busy: float = 0.05) -> None:
    """Wait until the service's processes use less than ``busy`` of a core over a second: all of them have started.

    A worker answers only once its startup (reading the gamut, building its matcher and reach) is over, so the
    first answer to ``/v1/health`` means one worker is up, and the others may still be loading, on the cores the
    phases are measured on.
    """
    deadline = time.monotonic() + timeout
    last = tree_cpu(server.pid)
    while time.monotonic() < deadline:
        time.sleep(1.0)
        now = tree_cpu(server.pid)
        if now - last < busy:
            return
        last = now
    raise SystemExit(f"the server was still busy starting after {timeout:g} s")


def warm_up(base_url: str, targets: list[dict], args: argparse.Namespace) -> None:
    """Send ``targets`` over ``args.connections`` connections at once, so that every worker gets its first requests."""
    from concurrent.futures import ThreadPoolExecutor

    def send(part: list[dict]) -> None:
        with httpx.Client(base_url=base_url, timeout=120.0) as client:  # its own connection
            for target in part:
                client.post("/v1/match", content=match_body(target, args.k),
                            headers={"content-type": "application/json"}).raise_for_status()

    n = max(1, args.connections)
    with ThreadPoolExecutor(n) as pool:
        list(pool.map(send, [targets[i::n] for i in range(n)]))


def tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) of process ``pid`` and its children so far (Linux ``/proc``; 0 elsewhere)."""
    total = 0.0
    try:
        pids = [pid, *(int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split())]
        for p in pids:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return 0.0
    return total


def targets_of(kind: str, n: int, seed: int) -> list[dict]:
    """``n`` targets of a mix (``mixed`` or ``fresh``, module docstring), drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    fixed = fixed_targets()
    if kind == "fresh":
        return [random_target(rng) for _ in range(n)]
    return [fixed[int(rng.integers(len(fixed)))] if rng.random() < 0.5 else random_target(rng) for _ in range(n)]


#: set by ``--no-predicted``: ask for the answers without their predicted tables (``"predicted": false``)
LEAN = False


def match_body(target: dict, k: int) -> bytes:
    """The JSON body of a ``POST /v1/match`` for ``target`` (``"predicted": false`` under ``--no-predicted``)."""
    return json.dumps({"target": target, "k": k, **({"predicted": False} if LEAN else {})}).encode()


def run_phase(args: argparse.Namespace, port: int, server: subprocess.Popen[bytes], name: str, kind: str, seconds: float,
              rate: float | None, seed: int) -> None:
    """Drive one phase (closed loop where ``rate`` is None, else open loop at ``rate``) and print its figures."""
    n = int(max(seconds * (rate or GOAL_RPS * 4), 64))  # enough that fresh targets do not come round
    pool = targets_of(kind, n, seed) if kind != "health" else []
    gc.collect()
    gc.freeze()  # a full collection of this process mid-phase would pause the load generator for ~0.1 s
    try:
        result = drive_phase(args, port, kind, seconds, rate, pool, server)
    finally:
        gc.unfreeze()
    report(name, *result[:-1], goals=kind != "health", server_cpu=result[-1], offered=rate)


def drive_phase(args: argparse.Namespace, port: int, kind: str, seconds: float, rate: float | None, pool: list[dict],
                server: subprocess.Popen[bytes]) -> tuple[Any, ...]:
    """Drive one phase; return the load generator's figures and the CPU time of the server over the phase [s]."""
    cpu0 = tree_cpu(server.pid)
    if args.client == "lean":
        if kind == "health":
            reqs = [loadgen.get("127.0.0.1", port, "/v1/health")]
        else:
            reqs = [loadgen.post_json("127.0.0.1", port, "/v1/match", match_body(t, args.k)) for t in pool]
        per = max(1, len(reqs) // args.connections)
        if rate is None:
            result = loadgen.closed_loop("127.0.0.1", port, seconds, args.connections,
                                         lambda i: reqs[i * per:(i + 1) * per] or reqs)
        else:
            result = loadgen.open_loop("127.0.0.1", port, seconds, rate, reqs, 4 * args.connections)
    else:
        counter = iter(range(10**12))
        lock = threading.Lock()

        def request(client: httpx.Client, _rng: np.random.Generator) -> httpx.Response:
            if kind == "health":
                return client.get("/v1/health")
            with lock:
                i = next(counter)
            return client.post("/v1/match", content=match_body(pool[i % len(pool)], args.k),
                               headers={"content-type": "application/json"})

        base_url = f"http://127.0.0.1:{port}"
        result = (drive(base_url, seconds, args.connections, request) if rate is None
                  else drive_at(base_url, seconds, rate, 2 * args.connections, request))
    return (*result, tree_cpu(server.pid) - cpu0)


def measure(args: argparse.Namespace, store: str, folder: Path, workers: int, tree: Path | None = None,
            keepalive: int | None = None) -> None:
    """Start ``gamut serve --workers workers`` over ``store`` (from ``tree``), warm it up and run every phase against it.

    ``keepalive``: the server's ``GAMUT_KEEPALIVE_REQUESTS`` (None: its default).
    """
    port = free_port()
    base_url = f"http://127.0.0.1:{port}"
    folder.mkdir()
    server = start_server(store, port, folder, workers, tree,
                          None if keepalive is None else {"GAMUT_KEEPALIVE_REQUESTS": str(keepalive)})
    try:
        wait_ready(base_url, server)
        wait_idle(server)  # every worker has started (one answering /v1/health says nothing of the others)
        warm_up(base_url, targets_of("mixed", 20 * workers, 0), args)
        recycle = "" if keepalive is None else f", GAMUT_KEEPALIVE_REQUESTS={keepalive}"
        print(f"\ngamut serve --workers {workers} (uvicorn) on {base_url}, store {store}, code {tree or 'this checkout'}"
              f"{recycle}", flush=True)
        seed = 1000 * workers  # fresh targets never repeat across phases
        run_phase(args, port, server, "GET /v1/health", "health", args.health_seconds, None, seed)
        run_phase(args, port, server, "match, mixed", "mixed", args.seconds, None, seed + 1)
        run_phase(args, port, server, "match, fresh", "fresh", args.fresh_seconds, None, seed + 2)
        if args.rate > 0:
            run_phase(args, port, server, f"mixed at {args.rate:g}/s", "mixed", args.rate_seconds, args.rate, seed + 3)
            run_phase(args, port, server, f"fresh at {args.rate:g}/s", "fresh", args.rate_seconds, args.rate, seed + 4)
    finally:
        server.terminate()
        server.wait(30)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=30.0, help="duration of the mixed match load [s]")
    parser.add_argument("--fresh-seconds", type=float, default=15.0, help="duration of the fresh-target match load [s]")
    parser.add_argument("--health-seconds", type=float, default=5.0, help="duration of the health baseline [s]")
    parser.add_argument("--connections", type=int, default=8, help="concurrent keep-alive connections (closed loop)")
    parser.add_argument("--k", type=int, default=5, help="matches per request")
    parser.add_argument("--no-predicted", action="store_true",
                        help='ask "predicted": false (answers without their tables; a 64 x 64 answer is ~3 MB with them)')
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="gamut serve --workers values to measure")
    parser.add_argument("--rate", type=float, default=300.0,
                        help="offered load of the open-loop phases [requests/s]; 0: closed loop only")
    parser.add_argument("--rate-seconds", type=float, default=15.0, help="duration of each open-loop phase [s]")
    parser.add_argument("--client", choices=("lean", "httpx"), default="lean",
                        help="load generator: lean (benchmarks/loadgen.py, prepared bytes) or httpx (threads)")
    parser.add_argument("--stores", nargs="+", default=["synthetic"],
                        help="gamut stores to serve: 'synthetic' (the benchmark store, written here) or a store's path")
    parser.add_argument("--trees", type=Path, nargs="+", default=[None],
                        help="code checkouts to serve from, each in turn (default: this one)")
    parser.add_argument("--keepalive", type=int, nargs="+", default=[None],
                        help="GAMUT_KEEPALIVE_REQUESTS values to serve with, each in turn (default: the service's)")
    args = parser.parse_args()
    global LEAN
    LEAN = args.no_predicted

    from tests.api.gamut_fixture import write_store

    print(f"client: {args.client}; closed loop: {args.connections} keep-alive connections; open loop: {args.rate:g} "
          f"requests/s; k = {args.k}, metric log; mixed: 50 % of {FIXED} fixed in-gamut targets (4 polyjet, 4 dlp), "
          "50 % fresh; fresh: every target new", flush=True)
    with tempfile.TemporaryDirectory(prefix="gamut-bench-http-") as tmp:
        stores = [write_store(str(Path(tmp) / "store")) if s == "synthetic" else str(Path(s).resolve()) for s in args.stores]
        for i, store in enumerate(stores):
            for j, tree in enumerate(args.trees):
                for workers in args.workers:
                    for n, keepalive in enumerate(args.keepalive):
                        measure(args, store, Path(tmp) / f"serve-{i}-{j}-{workers}-{n}", workers,
                                None if tree is None else tree.resolve(), keepalive)


if __name__ == "__main__":
    main()
