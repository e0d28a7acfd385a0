"""Benchmark: DLP noise layers and height fields (issue: DLP greyscale microstructure).

Run: python benchmarks/dlp.py [--repeat 3] [--threads N]

Prints, best of ``--repeat`` runs (BLAS threads pinned to 1 before numpy loads;
the noise's own worker threads default to every CPU this process may use):

* the one-off build of the plane table of the noise fast path (once per process),
* a full 2560 x 1600 layer at the 1x lens (19.3 x 12.1 mm): the pattern noise
  alone, the three ground-noise octaves, and the printed-surface height field
  with ground noise (pattern + ground + calibration + clamp + the pixel-scale
  over-shoot of the shipped, calibrated ``dlp`` profile), which is the goal
  (<= 2 s on 2 cores);
* the same height field on one thread;
* a 10 x 10 mm height field (1326 x 1326 pixels) with ground noise;
* a 2 x 2 mm height field, the size of a roughness sample of Luongo et al. 2020
  Table 1 (what ``gamut calibrate dlp --roughness`` evaluates per sample and
  iteration);
* the full-frame greyscale layer image (pattern only, quantised).
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from gamut.dlp import DLPPrinter, ground_noise, layer_image, make_pattern, printed_surface  # noqa: E402
from gamut.dlp.noise import default_threads, noise_plane, plane_table  # noqa: E402
from gamut.profiles import load_profile  # noqa: E402


def best(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="best of N")
    ap.add_argument("--threads", type=int, default=None, help="noise worker threads (default: all CPUs)")
    args = ap.parse_args()
    threads = args.threads or default_threads()
    printer = DLPPrinter.from_profile(load_profile("dlp").dlp)  # the calibrated surface model
    pattern = make_pattern("noise", amplitude=0.625, frequency=32.0)
    full = (printer.projector_px[0] * printer.pitch_um / 1000.0, printer.projector_px[1] * printer.pitch_um / 1000.0)
    x = (np.arange(printer.projector_px[0]) + 0.5) * printer.pitch_um
    y = (np.arange(printer.projector_px[1]) + 0.5) * printer.pitch_um

    t0 = time.perf_counter()
    plane_table(0.5, "float32")
    t_table = time.perf_counter() - t0
    cases: list[tuple[str, Callable[[], object]]] = [
        ("full layer: pattern noise (B = 32/mm)", lambda: noise_plane(32e-3 * x[None, :], 32e-3 * y[:, None], threads=threads)),
        ("full layer: ground noise (3 octaves)", lambda: ground_noise(x[None, :], y[:, None], threads=threads)),
        ("full layer: height field with ground", lambda: printed_surface(pattern, printer, full, threads=threads)),
        ("full layer: height field, 1 thread", lambda: printed_surface(pattern, printer, full, threads=1)),
        ("10 x 10 mm height field with ground", lambda: printed_surface(pattern, printer, (10.0, 10.0), threads=threads)),
        ("2 x 2 mm height field (a Table 1 sample)", lambda: printed_surface(pattern, printer, (2.0, 2.0), threads=threads)),
        ("full layer: greyscale layer image", lambda: layer_image(pattern, printer, full, threads=threads)),
    ]
    rows = [("plane table (once per process)", t_table)] + [(name, best(fn, args.repeat)) for name, fn in cases]
    print(f"noise worker threads: {threads}; CPUs: {os.cpu_count()}; best of {args.repeat}")
    width = max(len(r[0]) for r in rows)
    for name, seconds in rows:
        print(f"{name:<{width}}  {seconds:7.3f} s")
    print("goal: full layer height field with ground <= 2 s on 2 cores")


if __name__ == "__main__":
    main()
