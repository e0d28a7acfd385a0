"""Sweep throughput: tables per second with 1 and 2 workers, parallel efficiency, scheduler overhead, bytes per table.

    python benchmarks/sweep.py [--paths 200000] [--rounds 2]

Every worker gets one Dr.Jit thread (GAMUT_RENDER_THREADS=1), so "2 workers"
is twice the cores of "1 worker" and the efficiency is
(tables/s at 2) / (2 x tables/s at 1). Both run in this process, alternated
over rounds (the machine is shared and noisy); each figure is the best round.
Overhead per task: (workers x dispatch wall time - sum of the tasks' own
times) / tasks, against the mean task time; and the round trip of an empty
task through the same embedded cluster.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def spec_dict(paths: int) -> dict:
    return {
        "name": "bench", "seed": 1, "incidence_deg": [0, 30, 60], "paths": paths, "bins": 64,
        "dome": {"facets": 400},
        "families": {"polyjet_isotropic": {"m": [5, 20, 50, 100, 300, 1000], "alpha": [0.5, 0.9069]}},
    }


def empty_task_round_trip(workers: int, n: int = 200) -> float:
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, scheduler_kwargs={"dashboard": False}) as cluster, \
            Client(cluster) as client:
        client.gather(client.map(int, range(20), pure=False))  # warm up
        t0 = time.perf_counter()
        client.gather(client.map(int, range(n), pure=False))
        return (time.perf_counter() - t0) / n


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--paths", type=int, default=200_000)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    os.environ["GAMUT_RENDER_THREADS"] = "1"
    import logging

    logging.getLogger("distributed").setLevel(logging.WARNING)
    from workers.driver import run_sweep
    from workers.spec import parse_spec
    from workers.store import stored_bytes

    spec = parse_spec(spec_dict(args.paths))
    best: dict[int, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for workers in (1, 2):
                store = str(Path(tmp) / f"r{r}w{workers}.zarr")
                t0 = time.perf_counter()
                out = run_sweep(spec, store=store, db_url=f"sqlite:///{tmp}/cat.db", workers=workers)
                total = time.perf_counter() - t0
                tasks = out.computed
                row = {
                    "tables_per_s": out.tables / out.seconds, "wall_s": out.seconds, "total_s": total,
                    "task_mean_s": out.task_seconds / tasks,
                    "overhead_per_task_s": (workers * out.seconds - out.task_seconds) / tasks,
                    "bytes_per_table": stored_bytes(store, "polyjet_isotropic") / out.tables,
                    "raw_bytes_per_table": out.results[0].bytes_raw / out.results[0].tables,
                }
                print(f"round {r} workers {workers}: {row['tables_per_s']:.3f} tables/s, dispatch {out.seconds:.2f} s "
                      f"(with cluster start {total:.2f} s), mean task {row['task_mean_s']:.3f} s", flush=True)
                if workers not in best or row["tables_per_s"] > best[workers]["tables_per_s"]:
                    best[workers] = row
    rtt = {w: empty_task_round_trip(w) for w in (1, 2)}
    b1, b2 = best[1], best[2]
    print()
    print(f"spec: {spec.tables} tables (dome lattices, 3 incidences x 64 x 64 bins, {args.paths:,} paths each), "
          f"one table per task, 1 Dr.Jit thread per worker")
    print(f"{'workers':>7} | {'tables/s':>8} | {'mean task s':>11} | {'overhead/task s':>15} | {'overhead %':>10}")
    for w, b in ((1, b1), (2, b2)):
        print(f"{w:>7} | {b['tables_per_s']:8.3f} | {b['task_mean_s']:11.3f} | {b['overhead_per_task_s']:15.4f} | "
              f"{100 * b['overhead_per_task_s'] / b['task_mean_s']:9.2f}%")
    print(f"parallel efficiency at 2 workers: {100 * b2['tables_per_s'] / (2 * b1['tables_per_s']):.1f} %  (goal >= 90 %)")
    print(f"empty-task round trip: {1e3 * rtt[1]:.2f} ms (1 worker), {1e3 * rtt[2]:.2f} ms (2 workers)  "
          f"= {100 * rtt[2] / b2['task_mean_s']:.2f} % of a mean task  (goal <= 5 %)")
    print(f"bytes per table in the store: {b1['bytes_per_table']:,.0f} (brdf + stderr, float32, Blosc-zstd; "
          f"raw {b1['raw_bytes_per_table']:,.0f}, ratio {b1['raw_bytes_per_table'] / b1['bytes_per_table']:.2f})")


if __name__ == "__main__":
    main()
