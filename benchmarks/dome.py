"""Benchmark: build-and-balance time and area CV, Minkowski-Newton vs. the paper's iteration.

Run: python benchmarks/dome.py [--repeat 3] [--baseline-iterations 2000]

For 100 and 1000 facets and Blinn-Phong m in {10, 100, 1000} it prints, in
one run on one core (BLAS threads pinned to 1 before numpy loads):
  * sampling seconds (CCVT blue noise, shared by both balancers),
  * Newton: balancing seconds, iterations, final area CV,
  * baseline (corrected paper iteration, from all-equal offsets, the paper's
    start, stopping at 1 % RMS area error or the iteration limit): seconds,
    iterations, final area CV,
  * the ratio baseline seconds / Newton seconds.
Goal (issue 2): 1000 facets balanced to CV <= 1 % in <= 2 s on one core
(sampling + balancing).
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from gamut.dome import build_dome, facet_normals  # noqa: E402
from gamut.dome.baseline import balance_baseline  # noqa: E402
from gamut.ndf import BlinnPhong  # noqa: E402


def cv(areas: np.ndarray) -> float:
    a = areas[areas > 0]
    return float(np.std(a) / np.mean(a)) if len(a) == len(areas) else float("inf")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the Newton timings")
    ap.add_argument("--baseline-iterations", type=int, default=2000)
    args = ap.parse_args()
    build_dome(BlinnPhong(10.0), 100)  # warm imports and caches
    header = (f"{'facets':>6} {'m':>5} | {'sample s':>8} | {'newton s':>8} {'it':>3} {'CV':>8} {'total s':>7} | "
              f"{'baseline s':>10} {'it':>5} {'CV':>8} {'vanished':>8} | {'ratio':>6}")
    print(header)
    print("-" * len(header))
    for facets in (100, 1000):
        for m in (10.0, 100.0, 1000.0):
            ndf = BlinnPhong(m)
            t_sample, t_newton = [], []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                normals = facet_normals(ndf, facets)
                t1 = time.perf_counter()
                dome = build_dome(ndf, facets, 2.0, normals=normals)
                t2 = time.perf_counter()
                t_sample.append(t1 - t0)
                t_newton.append(t2 - t1)
            t0 = time.perf_counter()
            base = balance_baseline(normals, tol=0.01, max_iter=args.baseline_iterations)
            t_base = time.perf_counter() - t0
            areas = base.polytope.areas[:-1]
            ts, tn = min(t_sample), min(t_newton)
            print(f"{facets:>6} {m:>5g} | {ts:>8.3f} | {tn:>8.3f} {dome.iterations:>3} {dome.area_cv:>8.1e} {ts + tn:>7.3f} | "
                  f"{t_base:>10.3f} {base.iterations:>5} {cv(areas):>8.1e} {int(np.sum(areas <= 0)):>8} | {t_base / tn:>6.1f}")
    print("\nnewton s includes meshing and scaling; baseline CV 'inf' means facets vanished (they count as failures).")


if __name__ == "__main__":
    main()
