"""Match latency in process: top-10 search over 1e4, 1e5 and 1e6 synthetic gamut entries, exact vs. approximate.

    python benchmarks/match.py [--sizes 1e4,1e5,1e6] [--dims 64] [--prefilter-dims 16] [--queries 200] [--http]

``--http`` then runs the HTTP half of the issue's benchmark,
``benchmarks/http_load.py --seconds 30 --fresh-seconds 30 --rate-seconds 30``
(the real ``gamut serve`` with 1 and 2 workers, loaded for 30 s a phase from
this second process; see that script), and prints its figures too.

Prints, for every size N, the index build time, its memory (the bytes of
its arrays, and the growth of this process's RSS while it is built), the
single-query latency p50 / p99 over the held-out queries (k = 10), the
batched throughput (all queries in one ``search`` call) and recall@10; and
the issue's goals next to the figures, with a plain "met" / "NOT met".

Synthetic gamut entries. ``--bases`` analytic BRDFs with random parameters
(Blinn-Phong, isotropic GGX and Beckmann, anisotropic GGX and
Ashikhmin-Shirley, each with a diffuse part; energy-conserving) are
evaluated with :func:`gamut.match.targets.target_table` on a
``HemisphereGrid(--grid)`` at 3 incidences (0, 30, 60 deg). An entry is a
convex mixture of 3 of them drawn at random (Dirichlet(1, 1, 1) weights,
mixed in BRDF space, as a dome lattice mixes its dome and base lobes by
coverage) times per-bin lognormal Monte Carlo noise (``--noise`` relative),
mapped with ``feature_map(..., metric="log")`` (3 x grid^2 dimensions) and
projected on the ``--dims`` leading principal components (``fit_pca`` on the
first 20,000 entries), stored as float32. The entries of the largest size are
generated once; the smaller sizes are its prefixes. Queries are held-out
entries (fresh mixtures and noise from another random stream, not indexed),
mapped the same way.

Indexes (DESIGN section 8: the PCA of the log-mapped tables in an exact
index, an approximate one for large gamuts, candidates re-ranked by the exact
metric). :class:`gamut.match.gamut.Matcher` searches a family's full features
up to 4,096 tables (``PCA_ABOVE``), the exact index on their PCA-64 above
that, and HNSW on the PCA-64 above 50,000 (``APPROXIMATE_ABOVE``):

* ``exact PCA-D``: the exact top 10 of the D-dimensional features, the
  reference of recall@10 (what the Matcher searches at 1e4 and 1e5 with D = 64);
* ``PCA-p prefilter + re-rank``: the approximate baseline while no HNSW
  library is installed (hnswlib, faiss, pynndescent and annoy are checked):
  the exact top ``--candidates`` x k on the first p PCA coordinates (the
  PCA-p projection, since the components are ordered), re-ranked exactly on
  the D features (float64 distances of the float32 features);
* ``HNSW on PCA-D``: :class:`gamut.match.hnsw.HNSWIndex` (what the Matcher
  searches at 1e6);
* ``exact full-F`` (N <= ``--full-max``): the exact index over the whole
  log-mapped features (what the Matcher searches up to 4,096 tables); its top
  10 are the true top 10 of the log metric, the reference of the "vs metric"
  recall column (the Matcher takes max(8 k, 64) candidates from the PCA index
  and re-ranks them by the exact metric).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import gc
import importlib.util
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil

from gamut.match.hnsw import HNSWIndex, available
from gamut.match.index import ExactIndex, fit_pca
from gamut.match.metrics import feature_map
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget, target_table
from gamut.simulate import HemisphereGrid, incidence_directions
from gamut.simulate.materials import blinn_phong_albedo

K = 10
INCIDENCES_DEG = (0.0, 30.0, 60.0)
CHUNK = 10_000
PCA_SAMPLE = 20_000
ANN_LIBRARIES = ("hnswlib", "faiss", "pynndescent", "annoy")
GOAL_EXACT_1E5_MS = 2.0
GOAL_APPROX_1E6_MS = 5.0
GOAL_RECALL = 0.99

HNSW = available()  # hnswlib installed




def log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_target(rng: np.random.Generator):
    kind = rng.integers(5)
    kd = float(rng.uniform(0.02, 0.8))
    if kind == 0:
        m = log_uniform(rng, 2.0, 5000.0)
        return BlinnPhongTarget(kd, float(rng.uniform(0.05, 1.0)) * (1.0 - kd) / blinn_phong_albedo(m), m)
    ks = float(rng.uniform(0.05, 1.0)) * (1.0 - kd)
    if kind in (1, 2):
        return MicrofacetTarget.isotropic("ggx" if kind == 1 else "beckmann", kd, ks, log_uniform(rng, 0.03, 0.8))
    if kind == 3:
        a = log_uniform(rng, 0.05, 0.8)
        return MicrofacetTarget("ggx", kd, ks, a, min(max(a * log_uniform(rng, 0.25, 4.0), 0.03), 1.0))
    return AshikhminShirleyTarget(kd, ks, log_uniform(rng, 2.0, 3000.0), log_uniform(rng, 2.0, 3000.0))


def base_tables(n: int, wi: np.ndarray, grid: HemisphereGrid, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([target_table(random_target(rng), wi, grid) for _ in range(n)])


def mixed_tables(bases: np.ndarray, n: int, noise: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` convex mixtures of 3 random base tables times lognormal noise, (n, n_wi, n_wo) [1/sr]."""
    pick = rng.integers(len(bases), size=(n, 3))
    w = rng.dirichlet(np.ones(3), size=n)
    t = sum(w[:, j, None, None] * bases[pick[:, j]] for j in range(3))
    return t * np.exp(noise * rng.standard_normal(t.shape) - 0.5 * noise**2)


def log_features(bases, n, noise, rng, wi, grid):
    """Full log-mapped features of ``n`` new entries, (n, F) float64, in chunks of CHUNK."""
    for start in range(0, n, CHUNK):
        yield feature_map(mixed_tables(bases, min(CHUNK, n - start), noise, rng), wi, grid, metric="log")


def array_bytes(obj) -> int:
    return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray))


class PrefilterIndex:
    """The approximate baseline: exact top ``candidates * k`` on the first p PCA coordinates, re-ranked on all D."""

    exact = False

    def __init__(self, features: np.ndarray, prefilter_dims: int, candidates: int) -> None:
        self.features = features
        self.prefilter = ExactIndex(features[:, :prefilter_dims])
        self.p, self.candidates = prefilter_dims, candidates

    def __len__(self) -> int:
        return len(self.features)

    def nbytes(self) -> int:
        return array_bytes(self.prefilter) + self.features.nbytes

    def search(self, query: np.ndarray, k: int):
        q = np.atleast_2d(np.asarray(query, float))
        cand, _ = self.prefilter.search(q[:, :self.p], self.candidates * k)
        diff = self.features[cand].astype(float) - q[:, None, :]
        d = np.einsum("qcj,qcj->qc", diff, diff)
        order = np.stack([np.lexsort((c, r))[:k] for c, r in zip(cand, d, strict=True)])
        ids = np.take_along_axis(cand, order, axis=1)
        dist = np.sqrt(np.take_along_axis(d, order, axis=1))
        return (ids[0], dist[0]) if np.ndim(query) == 1 else (ids, dist)


def release_free_memory() -> None:
    """Collect garbage and hand the heap's free pages back (glibc ``malloc_trim``), so that RSS growth counts new memory."""
    gc.collect()
    libc = ctypes.util.find_library("c")
    if libc is not None and hasattr(ctypes.CDLL(libc), "malloc_trim"):
        ctypes.CDLL(libc).malloc_trim(0)


def measure(name: str, build, queries: np.ndarray, warmup: int = 5) -> dict:
    release_free_memory()
    proc = psutil.Process()
    rss0 = proc.memory_info().rss
    t0 = time.perf_counter()
    index = build()
    t_build = time.perf_counter() - t0
    rss = proc.memory_info().rss - rss0
    for q in queries[:warmup]:
        index.search(q, K)
    lat = []
    for q in queries:
        t0 = time.perf_counter()
        index.search(q, K)
        lat.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    ids, _ = index.search(queries, K)
    t_batch = time.perf_counter() - t0
    nb = getattr(index, "nbytes", None)
    nbytes = (nb() if callable(nb) else int(nb)) if nb is not None else array_bytes(index)
    del index
    return {"name": name, "build_s": t_build, "bytes": nbytes, "rss": rss, "p50_ms": 1e3 * np.percentile(lat, 50),
            "p99_ms": 1e3 * np.percentile(lat, 99), "batch_qps": len(queries) / t_batch, "ids": ids}


def recall(ids: np.ndarray, reference: np.ndarray) -> float:
    return float(np.mean([len(np.intersect1d(a, b)) / K for a, b in zip(ids, reference, strict=True)]))


def parse_sizes(text: str) -> list[int]:
    return sorted({int(float(s)) for s in text.split(",") if s.strip()})


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=parse_sizes, default=parse_sizes("1e4,1e5,1e6"), help="gamut entries, e.g. 1e4,1e5")
    parser.add_argument("--dims", type=int, default=64, help="PCA components the index searches")
    parser.add_argument("--prefilter-dims", type=int, default=16, help="PCA components of the approximate prefilter")
    parser.add_argument("--candidates", type=int, default=10, help="prefilter candidates per wanted neighbour")
    parser.add_argument("--queries", type=int, default=200)
    parser.add_argument("--bases", type=int, default=240, help="analytic base tables")
    parser.add_argument("--grid", type=int, default=16, help="HemisphereGrid cells per side")
    parser.add_argument("--noise", type=float, default=0.03, help="relative per-bin noise of an entry")
    parser.add_argument("--full-max", type=float, default=1e5, help="largest N also indexed on the full log features")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--http", action="store_true", help="then run benchmarks/http_load.py with 30 s phases")
    args = parser.parse_args()
    if not 1 <= args.prefilter_dims < args.dims:
        parser.error(f"--prefilter-dims must be in [1, --dims), got {args.prefilter_dims} with --dims {args.dims}")
    sizes, n_max = args.sizes, max(args.sizes)

    have = [lib for lib in ANN_LIBRARIES if importlib.util.find_spec(lib) is not None]
    print(f"numpy {np.__version__}, {os.cpu_count()} CPU cores; approximate-NN libraries importable: "
          f"{', '.join(have) if have else 'none'} (checked {', '.join(ANN_LIBRARIES)})")
    grid, wi = HemisphereGrid(args.grid), incidence_directions(list(INCIDENCES_DEG))
    t0 = time.perf_counter()
    bases = base_tables(args.bases, wi, grid, args.seed)
    t_bases = time.perf_counter() - t0
    n_feat = len(wi) * grid.size
    print(f"{args.bases} analytic base tables on HemisphereGrid({args.grid}) x {len(wi)} incidences: {t_bases:.1f} s")

    rng = np.random.default_rng(args.seed + 1)
    full_keep = int(min(args.full_max, n_max))
    t0 = time.perf_counter()
    chunks = log_features(bases, n_max, args.noise, rng, wi, grid)
    first = np.concatenate([next(chunks) for _ in range(math.ceil(min(max(PCA_SAMPLE, full_keep), n_max) / CHUNK))])
    pca = fit_pca(first[:PCA_SAMPLE], args.dims, seed=args.seed)
    t_pca = time.perf_counter() - t0
    entries = np.empty((n_max, args.dims), np.float32)
    entries[:len(first)] = pca.transform(first)
    start = len(first)
    full = first[:full_keep].astype(np.float32)  # the full log features of the sizes <= --full-max
    del first
    for f in chunks:
        entries[start:start + len(f)] = pca.transform(f)
        start += len(f)
    t_gen = time.perf_counter() - t0
    q_tables = mixed_tables(bases, args.queries, args.noise, np.random.default_rng(args.seed + 2))
    q_full = feature_map(q_tables, wi, grid, metric="log")
    lat = []
    for t in q_tables:
        t0 = time.perf_counter()
        pca.transform(feature_map(t, wi, grid, metric="log"))
        lat.append(time.perf_counter() - t0)
    queries = pca.transform(q_full)
    ev = pca.explained_variance_ratio
    print(f"{n_max:,} entries: mixtures of 3 bases (Dirichlet weights) x lognormal noise {args.noise:g}, log features "
          f"F = {n_feat}, PCA fit on {min(PCA_SAMPLE, n_max):,} ({t_pca:.1f} s with their generation), all entries "
          f"{t_gen:.1f} s")
    print(f"explained variance: PCA-{args.dims} {100 * ev.sum():.3f} %, PCA-{args.prefilter_dims} "
          f"{100 * ev[:args.prefilter_dims].sum():.3f} %; {args.queries} held-out queries, k = {K}")
    print(f"query features (feature_map + PCA transform of one table): p50 {1e3 * np.percentile(lat, 50):.3f} ms, "
          f"p99 {1e3 * np.percentile(lat, 99):.3f} ms (not in the latencies below)")
    approx_label = (f"PCA-{args.prefilter_dims} prefilter + exact re-rank"
                    + ("" if have else " (no HNSW library installed)"))
    full_label = f"exact full-{n_feat} (Matcher up to 4,096 tables)"
    hnsw_label = f"HNSW on PCA-{args.dims} (hnswlib, M=16) + exact re-rank"
    width = max(len(approx_label), len(full_label), len(hnsw_label))
    print()
    print(f"{'N':>9} | {'index':<{width}} | {'build s':>7} | {'index MB':>8} | {'RSS +MB':>7} | {'p50 ms':>7} | "
          f"{'p99 ms':>7} | {'batch q/s':>9} | {'recall@10':>9} | {'vs metric':>9}")
    results: dict[int, dict[str, dict]] = {}
    for n in sizes:
        feats = entries[:n]
        named = {"exact": measure(f"exact PCA-{args.dims}", lambda f=feats: ExactIndex(f), queries),
                 "approx": measure(approx_label, lambda f=feats: PrefilterIndex(f, args.prefilter_dims, args.candidates),
                                   queries)}
        if HNSW:
            named["hnsw"] = measure(hnsw_label, lambda f=feats: HNSWIndex(f, threads=os.cpu_count() or 1), queries)
        if n <= full_keep:
            named["full"] = measure(full_label, lambda n=n: ExactIndex(full[:n]), q_full)
        reference = named["exact"]["ids"]
        truth = named["full"]["ids"] if "full" in named else None
        results[n] = {}
        for key, r in named.items():
            r["recall"] = recall(r["ids"], reference)
            r["recall_metric"] = recall(r["ids"], truth) if truth is not None else float("nan")
            results[n][key] = r
            vs_metric = f"{r['recall_metric']:9.4f}" if truth is not None else f"{'-':>9}"
            print(f"{n:>9,} | {r['name']:<{width}} | {r['build_s']:7.3f} | {r['bytes'] / 2**20:8.1f} | {r['rss'] / 2**20:7.1f} | "
                  f"{r['p50_ms']:7.3f} | {r['p99_ms']:7.3f} | {r['batch_qps']:9.1f} | {r['recall']:9.4f} | {vs_metric}",
                  flush=True)
    print()
    print("recall@10: mean share of the exact PCA-D top 10 found; vs metric: of the exact top 10 on the full log features")
    print("index MB: the index's arrays (ExactIndex keeps float64 and float32 copies; the prefilter counts the float32 "
          "D features it re-ranks on, shared with the exact index's input); RSS +MB: process growth during the build "
          "(new memory only)")
    print()
    print("goals:")
    if 100_000 in results:
        e = results[100_000]["exact"]
        print(f"  exact p50 at 1e5 <= {GOAL_EXACT_1E5_MS:g} ms: {e['p50_ms']:.3f} ms (exact PCA-{args.dims}) -> "
              f"{verdict(e['p50_ms'] <= GOAL_EXACT_1E5_MS)}")
    else:
        print("  exact p50 at 1e5: not measured (add 1e5 to --sizes)")
    if 1_000_000 in results:
        for key in [k for k in ("exact", "approx", "hnsw") if k in results[1_000_000]]:
            r = results[1_000_000][key]
            ok = r["p50_ms"] <= GOAL_APPROX_1E6_MS and r["recall"] >= GOAL_RECALL
            print(f"  p50 at 1e6 <= {GOAL_APPROX_1E6_MS:g} ms with recall@10 >= {GOAL_RECALL:g}: {r['name']}: "
                  f"{r['p50_ms']:.3f} ms, recall {r['recall']:.4f} -> {verdict(ok)}")
    else:
        print("  p50 at 1e6 with recall@10: not measured (add 1e6 to --sizes)")
    if args.http:
        http_load()


def http_load() -> None:
    """Run ``benchmarks/http_load.py`` with the issue's 30 s load per phase (its output goes to this one's)."""
    print("\nHTTP (benchmarks/http_load.py, 30 s a phase):", flush=True)
    script = Path(__file__).with_name("http_load.py")
    cmd = [sys.executable, str(script), "--seconds", "30", "--fresh-seconds", "30", "--rate-seconds", "30"]
    subprocess.run(cmd, check=True)  # noqa: S603 (this repository's own script)


if __name__ == "__main__":
    main()
