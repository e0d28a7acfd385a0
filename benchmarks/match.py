"""In-process matching at the scale of a real gamut: latency, memory, accuracy against the exact search, and a baseline.

    python benchmarks/match.py [--sizes 345,1e4] [--queries 60] [--accuracy 200] [--lobe-accuracy 10] [--baseline 369fdf8]
                               [--small /tmp/small.zarr] [--write-store PATH --store-size 1e4]

Gamuts: :mod:`benchmarks.synthetic_gamut` (the ``default`` preset's shape: 64 x
64 bins, 6 incidences for the isotropic families and 16 for the anisotropic
ones, its family mix; analytic lobes with Monte Carlo-like noise), at each
``--sizes`` (held in memory up to ``--memmap-above`` tables, memory-mapped
float32 files above it), and the real ``small`` preset where ``--small``
names its store. Per size it prints the matcher's build time and memory (the
reductions it holds, and the process's RSS growth), then p50 / p99 of

* ``new``: :meth:`Matcher.match` of an analytic target never seen (its tables
  integrated, reduced, searched);
* ``repeated``: the same target again (its prepared form from the matcher's cache);
* ``uploaded``: a measured-like target (a :class:`FunctionTarget` over a
  glossy lobe, one with values of 1e30, and a MERL ``.binary`` file of a
  glossy lobe parsed by :func:`gamut.io.read_brdf`) prepared once, the
  parsing and the preparation timed apart, then matched;

for k = 1 and k = 5. The isotropic queries' lobe tables
(:class:`gamut.match.lobe_tables.LobeTables`) are integrated before the
timing, and the time that took is printed apart: a long-running service
has them. ``--baseline COMMIT`` runs the same queries in a
subprocess with the matcher of that commit (a ``git worktree`` in a temporary
folder, removed afterwards) on the same gamut, where it finishes. Accuracy:
on ``--accuracy`` targets at the smallest size, the reduced search against
``Matcher(index="exact", lobe_tables=False)`` (every setting solved exactly,
every target integrated by its quadrature): recall@1 (same family and grid
axes, alpha within 1e-3) and the error ratio; and on ``--lobe-accuracy``
shapes per lobe, the interpolated lobe tables and the quadrature against
tables integrated to 1e-10 of the incident power.

``--write-store PATH`` writes a synthetic gamut of ``--store-size`` tables as
a Zarr gamut store (:mod:`workers.store`'s format, through its writer) that
``gamut serve`` loads, for ``benchmarks/http_load.py``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GOAL_NEW_MS, GOAL_REPEATED_MS, GOAL_UPLOADED_MS = 10.0, 2.0, 50.0


def rss() -> int:
    import psutil

    gc.collect()
    return int(psutil.Process().memory_info().rss)


def targets(n: int, seed: int) -> list:
    """Analytic targets around the synthetic families' reach: Blinn-Phong, Ashikhmin-Shirley, GGX and Beckmann."""
    from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        kd = float(rng.uniform(0.005, 0.05))
        kind = i % 4
        if kind == 0:
            out.append(BlinnPhongTarget(kd, float(rng.uniform(0.05, 0.6)), float(10 ** rng.uniform(0.3, 3.0))))
        elif kind == 1:
            out.append(AshikhminShirleyTarget(kd, float(rng.uniform(0.05, 0.6)), float(10 ** rng.uniform(0.3, 3.0)),
                                              float(10 ** rng.uniform(0.3, 3.0))))
        else:
            out.append(MicrofacetTarget.isotropic("ggx" if kind == 2 else "beckmann", kd, float(rng.uniform(0.1, 0.8)),
                                                  float(10 ** rng.uniform(-1.5, -0.4))))
    return out


def uploaded_targets() -> list:
    """Measured-like targets: a glossy lobe behind a function (what an upload becomes), and a 1e30-valued one."""
    from gamut.match.targets import BlinnPhongTarget, FunctionTarget

    glossy = BlinnPhongTarget(0.01, 0.2, 3000.0)
    return [("glossy function (Blinn-Phong m=3000)", FunctionTarget(glossy.brdf, lobe_width=glossy.lobe_width)),
            ("1e30-valued function", FunctionTarget(lambda wi, wo: np.full(np.broadcast_shapes(wi.shape, wo.shape)[:-1],
                                                                             1e30)))]


def merl_upload(folder: Path) -> tuple[str, bytes]:
    """A MERL ``.binary`` file (33 MB) of a glossy Blinn-Phong material, as a client uploads it."""
    from gamut.io.merl import write_merl
    from gamut.match.targets import BlinnPhongTarget

    lobe = BlinnPhongTarget(0.02, 0.3, 300.0)
    path = write_merl(folder / "glossy.binary", lambda wi, wo: np.repeat(lobe.brdf(wi, wo)[:, None], 3, axis=1))
    return "MERL file (Blinn-Phong m=300)", path.read_bytes()


def percentiles(ms: list[float]) -> str:
    return f"p50 {np.percentile(ms, 50):8.2f} ms  p99 {np.percentile(ms, 99):8.2f} ms"


def time_queries(matcher, queries: list, ks: tuple[int, ...]) -> dict[str, list[float]]:
    """New then repeated matches of each query, for each k (the k = 1 pass uses fresh copies of the targets)."""
    import dataclasses

    out: dict[str, list[float]] = {}
    for k in ks:
        new, rep = [], []
        for q in queries:
            fresh = dataclasses.replace(q) if dataclasses.is_dataclass(q) else q
            if k != ks[0]:  # a new object of equal value hits the cache: evict by using a slightly different target
                fresh = dataclasses.replace(q, kd=q.kd * (1.0 + 1e-9))
            t0 = time.perf_counter()
            matcher.match(fresh, k=k)
            t1 = time.perf_counter()
            matcher.match(fresh, k=k)
            t2 = time.perf_counter()
            new.append(1e3 * (t1 - t0))
            rep.append(1e3 * (t2 - t1))
        out[f"new k={k}"], out[f"repeated k={k}"] = new, rep
    return out


def run_size(n: int, args: argparse.Namespace, folder: Path) -> dict:
    from benchmarks.synthetic_gamut import synthetic_gamut
    from gamut.match.gamut import Matcher

    t0 = time.perf_counter()
    mm = folder / f"g{n}" if n > args.memmap_above else None
    if mm is not None:
        mm.mkdir(exist_ok=True)
    gamut = synthetic_gamut(n, folder=mm)
    t_gen = time.perf_counter() - t0
    tables = sum(f.n_tables for f in gamut.families)
    raw = sum(f.tables.nbytes for f in gamut.families)
    before = rss()
    t0 = time.perf_counter()
    matcher = Matcher(gamut)
    t_build = time.perf_counter() - t0
    grown = rss() - before
    held = sum(r.nbytes for r in matcher.reductions("log") if r is not None)
    print(f"\n== synthetic gamut, {tables:,} tables ({', '.join(f'{f.family} {f.n_tables}' for f in gamut.families)}); "
          f"raw float32 {raw / 2**30:.2f} GiB ({'memory-mapped' if mm else 'in memory'}); generated in {t_gen:.0f} s", flush=True)
    print(f"matcher build {t_build:.1f} s; reductions held {held / 2**20:.1f} MiB; process RSS growth {grown / 2**20:.0f} MiB")
    queries = targets(args.queries, 11)
    for q in queries[:3]:
        matcher.match(q, k=5)  # warm-up: reach, caches
    lobes = matcher.lobe_tables
    if lobes is not None:  # the nodes the queries' isotropic lobes need, integrated before the timing (module docstring)
        before_nodes = lobes.n_nodes
        t0 = time.perf_counter()
        for q in queries:
            lobes.table(q)
        built = lobes.n_nodes - before_nodes
        t_lobes = time.perf_counter() - t0
        print(f"lobe tables: {built} nodes integrated for the queries in {t_lobes:.1f} s "
              f"({1e3 * t_lobes / max(built, 1):.0f} ms a node); {lobes.n_nodes} held, {lobes.nbytes / 2**20:.1f} MiB")
    res = time_queries(matcher, queries[3:], (1, 5))
    for name, ms in res.items():
        print(f"  {name:<16} {percentiles(ms)}", flush=True)
    for label, up in [*uploaded_targets(), merl_upload(folder)]:
        t_parse = 0.0
        if isinstance(up, bytes):  # a file: parsed as the service does at upload (gamut.io.read_brdf), timed apart
            from gamut.io import read_brdf
            from gamut.match.targets import FunctionTarget

            t0 = time.perf_counter()
            up = FunctionTarget(read_brdf(up).luminance)
            t_parse = time.perf_counter() - t0
            label += f", parsed in {t_parse:.2f} s"
        t0 = time.perf_counter()
        prepared = matcher.prepare(up)
        t_prep = time.perf_counter() - t0
        ms = []
        for _ in range(20):
            t0 = time.perf_counter()
            matcher.match(prepared, k=5)
            ms.append(1e3 * (time.perf_counter() - t0))
        res[f"uploaded {label}"] = ms
        print(f"  uploaded, {label}: prepare (once, at upload) {t_prep:.2f} s; match k=5 {percentiles(ms)}", flush=True)
    out = {"tables": tables, "raw_bytes": raw, "held_bytes": held, "rss_growth": grown, "build_s": t_build, "ms": res}
    if args.baseline and n <= args.baseline_max:
        out["baseline"] = baseline(n, args, mm)
    del matcher, gamut
    return out


BASELINE_SCRIPT = r"""
import importlib.util, json, sys, time, dataclasses
import numpy as np
sys.path.insert(0, sys.argv[1])  # the baseline's gamut package first
def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module
syn = load("synthetic_gamut", sys.argv[2] + "/benchmarks/synthetic_gamut.py")
bench = load("bench_match", sys.argv[2] + "/benchmarks/match.py")
import gamut.match.gamut as G
assert G.__file__.startswith(sys.argv[1]), G.__file__
n, queries, folder = int(sys.argv[3]), int(sys.argv[4]), (sys.argv[5] or None)
g = syn.synthetic_gamut(n, folder=folder) if folder is None else None
if g is None:
    import pathlib
    from gamut.match.gamut import FamilyTables, Gamut
    from gamut.simulate.bins import HemisphereGrid
    fams = syn.synthetic_families(n)
    g = Gamut(tuple(FamilyTables(f.name, f.printer, "polyjet-black" if f.printer == "polyjet" else "dlp", f.axes,
                                 np.load(pathlib.Path(folder) / f"{f.name}.npy", mmap_mode="r"), f.wi) for f in fams),
              HemisphereGrid(64))
t0 = time.perf_counter(); m = G.Matcher(g); build = time.perf_counter() - t0
qs = bench.targets(queries + 3, 11)
for q in qs[:3]: m.match(q, k=5)
res = bench.time_queries(m, qs[3:], (5,))
print(json.dumps({"build_s": build, "ms": res}))
"""


def baseline(n: int, args: argparse.Namespace, mm: Path | None) -> dict | None:
    """The same queries with the matcher of ``--baseline`` (a temporary git worktree), in a subprocess."""
    with tempfile.TemporaryDirectory(prefix="gamut-baseline-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.baseline],  # noqa: S603, S607
                       check=True, capture_output=True)
        try:
            r = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT, str(tree), str(ROOT), str(n),  # noqa: S603
                                str(args.baseline_queries), str(mm or "")], capture_output=True, text=True,
                               timeout=args.baseline_timeout, check=False)
        except subprocess.TimeoutExpired:
            print(f"  baseline ({args.baseline}): did not finish within {args.baseline_timeout} s")
            return None
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],  # noqa: S603, S607
                           check=False, capture_output=True)
    if r.returncode != 0:
        print(f"  baseline ({args.baseline}) failed: {r.stderr.strip().splitlines()[-1:]}")
        return None
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"  BASELINE {args.baseline} (same gamut, {args.baseline_queries} queries): build {out['build_s']:.1f} s")
    for name, ms in out["ms"].items():
        print(f"  BASELINE {name:<16} {percentiles(ms)}", flush=True)
    return out


def accuracy(n_targets: int) -> None:
    """Reduced search against the exhaustive exact one on the smallest production-shaped gamut."""
    from benchmarks.synthetic_gamut import synthetic_gamut
    from gamut.match.gamut import Matcher

    gamut = synthetic_gamut(345)
    fast, exact = Matcher(gamut), Matcher(gamut, index="exact", lobe_tables=False)
    hits, ratios, dalpha = 0, [], []
    t_exact = []
    for t in targets(n_targets, 99):
        a = fast.match(t, k=1)[0]
        t0 = time.perf_counter()
        b = exact.match(t, k=1)[0]
        t_exact.append(time.perf_counter() - t0)
        same = a.family == b.family and all(a.params[k] == v for k, v in b.params.items() if k != "alpha")
        if same and "alpha" in b.params:
            dalpha.append(abs(a.params["alpha"] - b.params["alpha"]))
            same = dalpha[-1] <= 1e-3
        hits += same
        ratios.append(a.error / b.error if b.error > 0 else 1.0)
    r = np.asarray(ratios)
    print(f"\n== accuracy on {n_targets} analytic targets, synthetic 345-table gamut, k = 1: reduced search with lobe "
          f"tables vs the exact search with every target integrated (exact: {np.median(t_exact) * 1e3:.0f} ms a query)")
    print(f"  recall@1 {hits / n_targets:.4f} (same family and grid axes, alpha within 1e-3); error ratio reduced/exact: "
          f"median {np.median(r):.6f}, max {r.max():.6f}, share within 1 % {np.mean(r <= 1.01):.4f}; "
          f"|d alpha| median {np.median(dalpha) if dalpha else 0:.2e}, max {max(dalpha) if dalpha else 0:.2e}")
    # every entry's self-match: the entry's own table as the target on its family's incidences
    from gamut.match.targets import FunctionTarget

    bad, count = 0, 0
    for fam in gamut.families:
        flat = fam.tables.reshape(-1, *fam.tables.shape[-2:])
        for p in range(0, len(flat), max(1, len(flat) // 8)):
            table = np.asarray(flat[p], float)
            wi, grid = fam.wi_dir, gamut.grid

            def f(w_in, w_out, table=table, wi=wi, grid=grid):
                w_in, w_out = np.broadcast_arrays(np.asarray(w_in, float), np.asarray(w_out, float))
                row = np.argmax(w_in @ wi.T, axis=-1)
                k = grid.bin_index(w_out)
                return np.where(k >= 0, table[row, np.maximum(k, 0)], 0.0)

            best = fast.match(FunctionTarget(f), printer=fam.printer, k=1)[0]
            pos = np.unravel_index(p, fam.shape)
            count += 1
            bad += not (best.family == fam.family and best.params == fam.params(pos) and best.error < 1e-6)
    print(f"  self-match: {count - bad} of {count} sampled entries come back as themselves (error < 1e-6)")


def lobe_accuracy(n_shapes: int) -> None:
    """Interpolated lobe tables and the per-target quadrature against tables integrated to 1e-10 of the power."""
    from benchmarks.synthetic_gamut import synthetic_gamut
    from gamut.match.gamut import Matcher
    from gamut.match.lobe_tables import LobeTables
    from gamut.match.metrics import distance
    from gamut.match.quadrature import target_table
    from gamut.match.targets import BlinnPhongTarget, MicrofacetTarget

    gamut = synthetic_gamut(345)
    wi, grid = Matcher(gamut, lobe_tables=False)._wi_union, gamut.grid
    lobes = LobeTables(wi, grid)
    rng = np.random.default_rng(5)
    print(f"\n== lobe tables on the gamut's {len(wi)} incidences x {grid.size} bins: log-metric distance to a 1e-10 "
          f"reference as a fraction of the table's size, {n_shapes} shapes per lobe across the valid range, kd = 0.02")
    for name in ("blinn-phong", "ggx", "beckmann"):
        rel_i, rel_q, t_i, t_q = [], [], [], []
        for _ in range(n_shapes):
            if name == "blinn-phong":
                t = BlinnPhongTarget(0.02, 0.5, float(10 ** rng.uniform(0.0, 5.0)))
            else:
                t = MicrofacetTarget.isotropic(name, 0.02, 0.8, float(10 ** rng.uniform(np.log10(0.002), 0.0)))
            lobes.table(t)  # its nodes, integrated before the timing
            t0 = time.perf_counter()
            got = lobes.table(t)
            t1 = time.perf_counter()
            quad = target_table(t, wi, grid)
            t2 = time.perf_counter()
            ref = target_table(t, wi, grid, power_tolerance=1e-10, refine_budget=1 << 20)
            size = distance(ref, 0.0 * ref, wi, grid)
            rel_i.append(distance(np.asarray(got), ref, wi, grid) / size)
            rel_q.append(distance(quad, ref, wi, grid) / size)
            t_i.append(t1 - t0)
            t_q.append(t2 - t1)
        print(f"  {name:<12} interpolated: max {max(rel_i):.1e} median {np.median(rel_i):.1e}, "
              f"{1e3 * np.median(t_i):.2f} ms | quadrature: max {max(rel_q):.1e} median {np.median(rel_q):.1e}, "
              f"{1e3 * np.median(t_q):.2f} ms")
    print(f"  {lobes.n_nodes} nodes held, {lobes.nbytes / 2**20:.1f} MiB")


def write_store(path: str, n: int) -> None:
    """Write a synthetic gamut of ``n`` tables as a gamut store (workers.store's writer) that gamut serve loads."""
    from benchmarks.synthetic_gamut import synthetic_families
    from workers.spec import load_preset, parse_spec
    from workers.store import consolidate_store, create_gamut, write_block

    fams = synthetic_families(n)
    raw = load_preset("default").to_dict()
    raw["name"] = f"synthetic-{n}"
    raw["families"] = {f.name: {name: [float(v) for v in values] for name, values in f.axes} for f in fams}
    for f in raw["families"].values():
        f["shard"] = {}
    spec = parse_spec(raw)
    create_gamut(path, spec, 0)
    for f in fams:
        block = np.empty((*f.shape, len(f.wi), 64 * 64), np.float32)
        f.fill(block)
        write_block(path, f.name, (0,) * (block.ndim), block.shape, block, np.zeros_like(block))
    consolidate_store(path)
    print(f"wrote {sum(f.n_tables for f in fams):,} synthetic tables to {path}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", default="345,1e4", help="synthetic gamut sizes in tables, e.g. 345,1e4,1e5")
    parser.add_argument("--queries", type=int, default=60, help="analytic queries per size")
    parser.add_argument("--accuracy", type=int, default=200, help="targets of the accuracy check (0: skip)")
    parser.add_argument("--lobe-accuracy", type=int, default=10,
                        help="shapes per lobe of the lobe tables' accuracy check (0: skip)")
    parser.add_argument("--baseline", default="369fdf8", help="commit whose matcher is the baseline ('' to skip)")
    parser.add_argument("--baseline-queries", type=int, default=15)
    parser.add_argument("--baseline-max", type=float, default=1e4, help="largest size the baseline runs on")
    parser.add_argument("--baseline-timeout", type=int, default=1800)
    parser.add_argument("--memmap-above", type=float, default=2e4, help="sizes above this are memory-mapped files")
    parser.add_argument("--small", default="", help="the store of a real 'small' preset sweep, if one exists")
    parser.add_argument("--write-store", default="", help="only write a synthetic gamut store here (Zarr), then exit")
    parser.add_argument("--store-size", type=float, default=1e4)
    args = parser.parse_args()
    if args.write_store:
        write_store(args.write_store, int(args.store_size))
        return
    sizes = sorted({int(float(s)) for s in args.sizes.split(",") if s.strip()})
    print(f"{os.cpu_count()} CPU cores; numpy {np.__version__}; goals: new <= {GOAL_NEW_MS:g} ms, repeated <= "
          f"{GOAL_REPEATED_MS:g} ms, uploaded <= {GOAL_UPLOADED_MS:g} ms (p50 at 1e4 tables)")
    results = {}
    with tempfile.TemporaryDirectory(prefix="gamut-bench-match-", dir=os.environ.get("GAMUT_BENCH_TMP")) as tmp:
        if args.small and Path(args.small).exists():
            from api.gamut_store import load_gamut
            from gamut.match.gamut import Matcher

            g = load_gamut(args.small)
            m = Matcher(g)
            print(f"\n== real 'small' preset store {args.small}: {sum(f.n_tables for f in g.families)} tables")
            for name, ms in time_queries(m, targets(args.queries, 5), (1, 5)).items():
                print(f"  {name:<16} {percentiles(ms)}", flush=True)
        for n in sizes:
            results[n] = run_size(n, args, Path(tmp))
    if args.lobe_accuracy:
        lobe_accuracy(args.lobe_accuracy)
    if args.accuracy:
        accuracy(args.accuracy)
    print("\n== growth: p50 of a repeated k=5 match and reductions held, per size")
    for r in results.values():
        print(f"  {r['tables']:>8,} tables: repeated k=5 p50 {np.percentile(r['ms']['repeated k=5'], 50):.2f} ms, "
              f"new k=5 p50 {np.percentile(r['ms']['new k=5'], 50):.1f} ms, reductions {r['held_bytes'] / 2**20:.1f} MiB, "
              f"raw tables {r['raw_bytes'] / 2**30:.2f} GiB")


if __name__ == "__main__":
    main()
