"""The service's memory per worker process: its tables in each process's memory, or one memory-mapped copy.

    python benchmarks/service_memory.py --store PATH [--workers 2] [--matches 20]

Starts the real ``gamut serve --workers W`` over ``--store`` twice, with
``GAMUT_TABLE_CACHE=memory`` (every process reads the tables into its own
memory) and with a table cache (a temporary folder: the tables decoded once
and memory-mapped by every process); waits for both workers to have built
their matcher (``--matches`` analytic matches, spread over new connections),
then prints each worker's RSS and PSS (``/proc/PID/smaps_rollup``: a page
shared by two processes counts half in each) and their sum, and the time from
start to the first answer. PSS is the figure to add up across workers; RSS
counts shared pages in full in each.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.http_load import fixed_targets, free_port, start_server, wait_ready
from tests.api.gamut_fixture import stop


def memory(pid: int) -> tuple[int, int]:
    """``(RSS, PSS)`` of process ``pid`` [bytes] (Linux ``smaps_rollup``)."""
    fields = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        name, value, *_ = line.split()
        fields[name.rstrip(":")] = int(value) * 1024
    return fields["Rss"], fields["Pss"]


def measure(store: str, workers: int, matches: int, cache: str) -> None:
    """Serve ``store`` with ``GAMUT_TABLE_CACHE=cache``, warm every worker up, print the workers' memory."""
    with tempfile.TemporaryDirectory(prefix="gamut-bench-memory-") as tmp:
        folder = Path(tmp)
        port = free_port()
        env = {"GAMUT_TABLE_CACHE": cache if cache == "memory" else str(folder / "tables")}
        t0 = time.perf_counter()
        server = start_server(store, port, folder, workers, extra_env=env)
        try:
            url = f"http://127.0.0.1:{port}"
            wait_ready(url, server, timeout=1800.0)
            first = time.perf_counter() - t0
            targets = fixed_targets()
            for i in range(matches):  # a new connection each time: the kernel hands them to every worker
                with httpx.Client(base_url=url, timeout=600.0) as c:
                    c.post("/v1/match", json={"target": targets[i % len(targets)], "k": 5, "predicted": False}
                           ).raise_for_status()
            children = [int(p) for p in Path(f"/proc/{server.pid}/task/{server.pid}/children").read_text().split()]
            figures = [memory(p) for p in children]
            label = "in each process's memory" if cache == "memory" else "one memory-mapped copy"
            print(f"\n{store}, {workers} workers, tables {label}; first answer after {first:.0f} s")
            for pid, (rss, pss) in zip(children, figures, strict=True):
                print(f"  worker {pid}: RSS {rss / 2**30:6.2f} GiB, PSS {pss / 2**30:6.2f} GiB")
            print(f"  all workers: PSS {sum(p for _, p in figures) / 2**30:.2f} GiB "
                  f"(RSS summed {sum(r for r, _ in figures) / 2**30:.2f} GiB)", flush=True)
        finally:
            stop(server)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--store", required=True, help="a gamut store (e.g. benchmarks/match.py --write-store PATH)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--matches", type=int, default=20, help="warm-up matches, each on a new connection")
    args = parser.parse_args()
    for cache in ("memory", "cache"):
        measure(args.store, args.workers, args.matches, cache)


if __name__ == "__main__":
    main()
