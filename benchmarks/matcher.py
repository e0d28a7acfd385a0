"""In-process cost of one match: Matcher.match on the API tests' synthetic store, new targets against repeated ones.

    python benchmarks/matcher.py [--queries 200]

The gamut is :mod:`tests.api.gamut_fixture`'s (polyjet_isotropic 3 x 5 and
dlp_noise 2 x 2 x 2 tables, 16 x 16 bins, 3 incidences), read back with
:func:`api.gamut_store.load_gamut` as the service reads it; ``k`` = 5, metric
log, printer any. Targets are the HTTP benchmark's fresh ones
(:func:`benchmarks.http_load.random_target`): a Blinn-Phong polyjet entry at a
random ``m`` and ``alpha``, or a Beckmann dlp entry at a random ``A``, ``B``
and ``ground``.

Prints, per target kind, the p50 and p99 of

* ``target_table``: the target's bin averages (what a new target costs first);
* ``match, new target``: the whole :meth:`Matcher.match` of a target never seen;
* ``match, repeated target``: the same query again (its table comes from the
  matcher's target cache): the search, density solve and limits alone, the
  baseline the first two are measured against in the same run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: the synthetic store of tests/api


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--queries", type=int, default=200, help="queries per target kind")
    args = parser.parse_args()

    from api.gamut_store import load_gamut
    from api.matching import to_target
    from api.schemas import MatchRequest
    from benchmarks.http_load import random_target
    from gamut.match.gamut import Matcher
    from gamut.match.quadrature import target_table
    from tests.api.gamut_fixture import write_store

    with tempfile.TemporaryDirectory(prefix="gamut-bench-matcher-") as tmp:
        gamut = load_gamut(write_store(str(Path(tmp) / "store")))
    matcher = Matcher(gamut, "log")
    wi = gamut.families[0].wi_dir
    rng = np.random.default_rng(7)

    def target(kind: str):  # a library target
        while True:
            t = random_target(rng)
            if (t["model"] == "blinn-phong") == (kind == "polyjet"):
                return to_target(MatchRequest.model_validate({"target": t}).target, lambda _: None)  # type: ignore[arg-type, return-value]

    for _ in range(20):  # warm-up: grid caches, index, reach
        matcher.match(target("polyjet"), k=5)
        matcher.match(target("dlp"), k=5)
    print(f"gamut: {sum(f.n_tables for f in gamut.families)} tables, {gamut.grid.n} x {gamut.grid.n} bins, {len(wi)} "
          f"incidences; k = 5, metric log; {args.queries} queries per kind")
    for kind in ("polyjet", "dlp"):
        times: dict[str, list[float]] = {"target_table": [], "match, new target": [], "match, repeated target": []}
        for _ in range(args.queries):
            t = target(kind)
            t0 = time.perf_counter()
            target_table(t, wi, gamut.grid)
            times["target_table"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            matcher.match(t, k=5)
            times["match, new target"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            matcher.match(t, k=5)
            times["match, repeated target"].append(time.perf_counter() - t0)
        for name, values in times.items():
            ms = 1e3 * np.asarray(values)
            print(f"{kind:<8} {name:<24} p50 {np.percentile(ms, 50):7.3f} ms   p99 {np.percentile(ms, 99):7.3f} ms", flush=True)


if __name__ == "__main__":
    main()
