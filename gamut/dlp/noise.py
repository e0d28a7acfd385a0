"""Sparse convolution noise, closed form, as Luongo et al. 2020 Appendix A define it.

Sparse convolution noise [Lewis1984]_ in the closed form of [Frisvad2007]_,
as [Luongo2020]_ (Appendix A) use it for greyscale microstructure, and as
DESIGN section 5 spells it out:

* LCG: one sequence t_0 = 0, t_{n+1} = (3125 t_n + 49) mod 65536, and
  rnd(t_n) = t_{n+1} / 65536. Its period is the full 65536 (3125 = 1 mod 4,
  49 odd), so t_n = T[n mod 65536] from one table of the period
  (:func:`lcg_sequence`).
* Kernel: cubic(v) = (1 - 4 v.v)^3 for v.v < 1/4, else 0 (radius 1/2).
* For a point p the cells q_i = floor(p - (1/2, 1/2, 1/2)) + (i mod 2,
  floor(i/2) mod 2, floor(i/4) mod 2), i = 0..7, are the only ones whose
  impulses can reach p.
* In cell q, impulse j = 1..N (N = 30) has the sequence **index**
  n = 4 (N (q.a) + j) mod 65536 with a = (1, 1000, 576) (Python's modulo: a
  non-negative integer for negative cells too). The weight is
  w = rnd(t_n) (1 - 2 (j mod 2)) and the offsets are
  xi = (rnd(t_{n+1}), rnd(t_{n+2}), rnd(t_{n+3})); the impulse sits at q + xi.
  Each impulse thus owns four consecutive states of the one sequence.
* noise(p) = 4 / (5 cbrt(N)) sum_i sum_j w_ij cubic(q_i + xi_ij - p).

Coordinates are in noise cells (callers scale: the pattern uses B times
millimetres, the ground noise micrometres over 50, 25 and 2). The function is
C^2 (the kernel and its first two derivatives vanish at radius 1/2) and has
no lattice: nothing in it is tied to the cell grid's axes.

Two evaluations of the same definition:

* :func:`noise_at` for arbitrary points (..., 3): per point, all 8 x 30
  impulses, in double precision.
* :func:`noise_plane` for points on a plane z = const (a flat layer): the
  fast path, used for whole layers.

How the fast path is fast, without changing the function. The index
4 (N s + j) mod 65536 depends on s = q.a only modulo 65536 / gcd(4 N, 65536)
= 8192 (:data:`SEED_PERIOD`), so there are only 8192 distinct cells, and the
impulses of the 8 cells around a point are fixed by the key (q_0 . a) mod 8192
of the first one. On a plane, impulses whose distance from it is at least 1/2
never contribute; of the others, per key and per bucket of the point's
position inside its cell (a 4 x 2 split, so that key and bucket make a 16-bit
row index) only those that can reach some point of the bucket are kept: at
most :attr:`PlaneTable.width` of the 240, about 37 on average. The table
(:func:`plane_table`) is built once per plane (z modulo 1) and precision, in
a few tenths of a second, and cached. Points are then grouped by row with a
16-bit radix sort, and each group's kernel arguments are one small matrix
product (see :func:`noise_plane`). The points are split into slabs evaluated
on a thread pool (numpy releases the GIL in these loops).

Notes
-----
Single precision (the fast path's default) is used only for positions
relative to the cell, after the floor and the cell key have been taken in
double precision; the noise value then differs from the double-precision
transcription of the definition by less than 1e-6 (the tests check this at
random points against a plain Python transcription of Appendix A).

Properties of the definition itself, not of this implementation:

* The index's period: cells q, q + (8192, 0, 0), q + (1000, -1, 0) and
  q + (576, 0, -1) carry the same impulses, so the noise repeats under those
  shifts. At the pattern frequency B = 32 per mm, (1000, -1) cells is a 31 mm
  shift, beyond a layer; the finest ground octave (2 um cells) repeats every
  2 mm along x.
* Isotropy. Because n is an index into the sequence (not a state to draw
  from), neighbouring cells' impulses are not affine images of each other;
  the field's slopes along x and y agree to a few per cent and its power
  spectrum has no lines (tests/dlp/test_noise.py). Its standard deviation is
  about 0.149. An earlier version of this module read n as the LCG state
  itself; that made neighbouring cells affine copies of each other, a field
  2.5 times steeper along y than along x with about 90 % of its variance in
  0.1 % of the frequency bins.
* Not every trace of the generator is gone. Consecutive LCG states are
  correlated (the multiplier 3125 is small against 65536), so an impulse's
  weight and its x offset are too: the field's mean varies with the position
  inside a cell by about 1e-3 (0.6 % of its spread). Sampled at 8 points per
  cell over 64 x 64 cells, 0.14 % of the variance lies within one frequency
  bin of (1, 0) cycles per cell (independent impulses: 0.008 %), and the top
  0.1 % of the bins hold 21 % of the variance (independent impulses: 7 %; at
  the projector's 1x pitch at B = 32, 10 %). This is the published noise, and
  it is kept.
"""

from __future__ import annotations

import functools
import logging
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from gamut.errors import InvalidParameterError

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

N_IMPULSES = 30
"""Impulses per cell, N."""
CELL_AXES = (1, 1000, 576)
"""The vector a of the seed t = 4 (N (q.a) + j)."""
LCG_MULTIPLIER = 3125
LCG_INCREMENT = 49
LCG_MODULUS = 65536
NOISE_SCALE = 4.0 / (5.0 * N_IMPULSES ** (1.0 / 3.0))
"""The factor 4 / (5 cbrt(N)) in front of the impulse sum."""
SEED_PERIOD = LCG_MODULUS // math.gcd(4 * N_IMPULSES, LCG_MODULUS)
"""Sequence indices depend on q.a only modulo this (8192): the number of distinct cells."""

_PAD_D0 = -8.0  # the kernel argument of a padding slot: always clamped to 0
_BLOCK = 4096  # point slots per block of the plane evaluation


@functools.lru_cache(maxsize=1)
def lcg_sequence() -> NDArray[np.int64]:
    """Return one period of the LCG sequence, T[n] = t_n for n = 0..65535, from t_0 = 0.

    t_{n+1} = (3125 t_n + 49) mod 65536 [Luongo2020]_ (Appendix A); the period
    is the full 65536, so t_n = T[n mod 65536] for every n >= 0.
    """
    seq = np.empty(LCG_MODULUS, dtype=np.int64)
    t = 0
    for n in range(LCG_MODULUS):
        seq[n] = t
        t = (LCG_MULTIPLIER * t + LCG_INCREMENT) % LCG_MODULUS
    seq.setflags(write=False)
    return seq


def rnd(index: NDArray[np.int64]) -> FloatArray:
    """Return rnd(t_n) = t_{n+1} / 65536 for sequence indices ``n`` (any shape, any sign), in [0, 1)."""
    return lcg_sequence()[(np.asarray(index, dtype=np.int64) + 1) % LCG_MODULUS] / LCG_MODULUS


def cell_impulses(s: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Return the impulses of the cells whose key is ``s`` = q.a.

    Impulse j of the cell has the sequence index n = 4 (N s + j) mod 65536,
    weight rnd(t_n) (1 - 2 (j mod 2)) and offsets rnd(t_{n+1..n+3})
    [Luongo2020]_ (Appendix A).

    Parameters
    ----------
    s : array_like of int
        q.a = q_x + 1000 q_y + 576 q_z for each cell, any shape, any sign.

    Returns
    -------
    w : ndarray (..., N)
        Weights, in (-1, 1); odd j negative.
    xi : ndarray (..., N, 3)
        Offsets in [0, 1) of the impulses from the cell's corner q.
    """
    s64 = np.asarray(s, dtype=np.int64)
    j = np.arange(1, N_IMPULSES + 1, dtype=np.int64)
    index = (4 * (N_IMPULSES * s64[..., None] + j)) % LCG_MODULUS
    w = rnd(index) * (1 - 2 * (j % 2))
    xi = np.stack([rnd(index + 1), rnd(index + 2), rnd(index + 3)], axis=-1)
    return w, xi


@functools.lru_cache(maxsize=1)
def _impulse_table() -> tuple[FloatArray, FloatArray]:
    """Impulses of all :data:`SEED_PERIOD` distinct cells, (8192, N) and (8192, N, 3)."""
    return cell_impulses(np.arange(SEED_PERIOD))


def _cell_key(qx: NDArray[np.int64], qy: NDArray[np.int64], qz: NDArray[np.int64] | int) -> NDArray[np.int64]:
    """Return (q.a) mod 8192 (non-negative: 8192 is a power of two, so & is the modulo)."""
    ax, ay, az = CELL_AXES
    return (ax * qx + ay * qy + az * qz) & (SEED_PERIOD - 1)


def noise_at(points: ArrayLike) -> FloatArray:
    """Evaluate sparse convolution noise at arbitrary points, in double precision.

    Parameters
    ----------
    points : array_like (..., 3)
        Positions in noise cells.

    Returns
    -------
    ndarray (...)
        noise(p), mean about 0, in about [-1, 1].

    See Also
    --------
    noise_plane : the fast path for points on a plane z = const.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise InvalidParameterError("points", f"must have shape (..., 3), got {p.shape}")
    flat = p.reshape(-1, 3)
    w_all, xi_all = _impulse_table()
    out = np.zeros(len(flat))
    for start in range(0, len(flat), 8192):
        pts = flat[start : start + 8192]
        q0 = np.floor(pts - 0.5).astype(np.int64)
        acc = np.zeros(len(pts))
        for i in range(8):
            off = np.array([i % 2, (i // 2) % 2, (i // 4) % 2])
            q = q0 + off
            key = _cell_key(q[:, 0], q[:, 1], q[:, 2])
            v = (q[:, None, :] - pts[:, None, :]) + xi_all[key]  # (n, N, 3): q + xi - p
            k = 1.0 - 4.0 * np.einsum("njk,njk->nj", v, v)
            np.maximum(k, 0.0, out=k)
            acc += np.einsum("nj,nj,nj,nj->n", w_all[key], k, k, k)
        out[start : start + len(pts)] = acc
    return (NOISE_SCALE * out).reshape(p.shape[:-1])


@dataclass(frozen=True)
class PlaneTable:
    """The impulses that can reach each bucket of a cell, for one plane z = const.

    Row ``key * 8 + by * 4 + bx`` holds, for the points whose first cell q_0
    has that key and whose position f = p - 1/2 - q_0 inside it lies in bucket
    (bx, by) of a 4 x 2 split, the impulses of the 8 surrounding cells that can
    reach one of them. They are written in a frame centred on the 2 x 2 block
    of cells and scaled by 2, u = 2 f - 1, so that the kernel's argument is
    linear in (1, u_x, u_y, -|u|^2)::

        1 - 4 |q + xi - p|^2 = d0 + ax u_x + ay u_y - |u|^2

    ``linear[row]`` is the (4, width) matrix (d0, ax, ay, 1) and
    ``weights[row]`` the impulses' w; unused slots have d0 = -8 and w = 0.
    """

    linear: NDArray[np.floating]  # (rows, 4, width)
    weights: NDArray[np.floating]  # (rows, width)
    width: int


_SPLIT = (4, 2)  # buckets along x and y: 8192 * 8 = 65536 rows, a 16-bit row index


@functools.lru_cache(maxsize=4)
def plane_table(z_frac: float, dtype: str = "float32") -> PlaneTable:
    """Build (once, cached) the :class:`PlaneTable` of the planes z = z_frac + 1/2 + integer.

    Parameters
    ----------
    z_frac : float
        z - 1/2 - floor(z - 1/2), in [0, 1).
    dtype : str
        ``"float32"`` or ``"float64"``, the precision of the kernel evaluation.
    """
    w_all, xi_all = _impulse_table()
    keys = np.arange(SEED_PERIOD)
    parts: dict[str, list[FloatArray]] = {"x": [], "y": [], "c": [], "w": []}
    for i in range(8):
        a, b, layer = i % 2, (i // 2) % 2, (i // 4) % 2
        key = _cell_key(keys + a, np.full_like(keys, b), layer)
        xi = xi_all[key]
        dz = layer + xi[..., 2] - (z_frac + 0.5)
        parts["x"].append(2.0 * (a + xi[..., 0]) - 2.0)
        parts["y"].append(2.0 * (b + xi[..., 1]) - 2.0)
        parts["c"].append(1.0 - 4.0 * dz * dz)
        parts["w"].append(w_all[key])
    c_all = np.concatenate(parts["c"], axis=1)  # (8192, 240)
    owner, cand = np.nonzero(c_all > 0.0)  # impulses within 1/2 of the plane, grouped by key
    x, y, c, w = (np.concatenate(parts[k], axis=1)[owner, cand] for k in ("x", "y", "c", "w"))
    sx, sy = _SPLIT
    n_rows = SEED_PERIOD * sx * sy
    # squared distance of each impulse from each bucket's strip, along x and along y
    gap_x = [np.maximum(0.0, np.maximum((-1.0 + 2.0 * bx / sx) - x, x - (-1.0 + 2.0 * (bx + 1) / sx))) ** 2 for bx in range(sx)]
    gap_y = [np.maximum(0.0, np.maximum((-1.0 + 2.0 * by / sy) - y, y - (-1.0 + 2.0 * (by + 1) / sy))) ** 2 for by in range(sy)]
    picks = []
    for by in range(sy):
        for bx in range(sx):
            idx = np.nonzero(gap_x[bx] + gap_y[by] < c)[0]  # can reach some point of the bucket
            k = owner[idx]
            count = np.bincount(k, minlength=SEED_PERIOD)
            slot = np.arange(len(idx)) - (np.cumsum(count) - count)[k]
            picks.append((k * (sx * sy) + by * sx + bx, slot, idx))
    width = int(max(p[1].max() for p in picks)) + 1
    linear = np.empty((n_rows, 4, width), dtype=dtype)
    weights = np.zeros((n_rows, width), dtype=dtype)
    linear[:, 0, :] = _PAD_D0
    linear[:, 1:3, :] = 0.0
    linear[:, 3, :] = 1.0
    columns = np.stack([c - x * x - y * y, 2.0 * x, 2.0 * y, np.ones_like(x)], axis=1)  # (d0, ax, ay, 1) per impulse
    for row, slot, idx in picks:
        linear[row, :, slot] = columns[idx]
        weights[row, slot] = w[idx]
    log.debug("plane table z_frac=%g: %d rows of %d impulses (%s)", z_frac, len(linear), width, dtype)
    return PlaneTable(linear=linear, weights=weights, width=width)


def default_threads() -> int:
    """Threads for block-parallel evaluation: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def noise_plane(
    x: ArrayLike,
    y: ArrayLike,
    z: float = 0.0,
    *,
    dtype: DTypeLike = np.float32,
    threads: int | None = None,
) -> FloatArray:
    """Evaluate sparse convolution noise on the plane z = const, fast.

    Parameters
    ----------
    x, y : array_like
        Positions in noise cells, broadcast against each other (pass
        ``x[None, :]`` and ``y[:, None]`` for a grid: the per-axis work is then
        done once per column and once per row).
    z : float
        The plane, in noise cells (0 for a flat top layer).
    dtype : numpy dtype
        float32 (default; within 1e-6 of the double-precision definition) or
        float64.
    threads : int, optional
        Worker threads; default all CPUs this process may use. The points are
        split into that many slabs along the first axis.

    Returns
    -------
    ndarray
        noise(x, y, z), float64, the broadcast shape of x and y.

    Notes
    -----
    Within a slab, points are grouped by table row (a 16-bit radix sort) and
    each group is cut into chunks of ``m`` points; a chunk's kernel arguments
    are then one small matrix product, (m, 4) @ (4, width), and its noise
    values another, so no per-point copy of the table is made.
    """
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    shape = np.broadcast_shapes(xa.shape, ya.shape)
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya)) and math.isfinite(z)):
        raise InvalidParameterError("points", "noise positions must be finite")
    qz0 = math.floor(z - 0.5)
    table = plane_table(float(z - 0.5 - qz0), np.dtype(dtype).name)
    out = np.empty(shape)
    if out.size == 0:
        return out
    xa, ya = xa.reshape((1,) * (len(shape) - xa.ndim) + xa.shape), ya.reshape((1,) * (len(shape) - ya.ndim) + ya.shape)
    if not shape:  # a single point
        out[()] = _plane_slab(xa, ya, qz0, table)[()]
        return out
    slabs = min(threads or default_threads(), shape[0])
    edges = np.linspace(0, shape[0], slabs + 1).round().astype(int)

    def slab(i: int) -> None:
        lo, hi = edges[i], edges[i + 1]
        xs = xa[lo:hi] if xa.shape[0] > 1 else xa
        ys = ya[lo:hi] if ya.shape[0] > 1 else ya
        out[lo:hi] = _plane_slab(xs, ys, qz0, table).reshape((hi - lo, *shape[1:]))

    if slabs == 1:
        slab(0)
    else:
        with ThreadPoolExecutor(max_workers=slabs) as pool:
            list(pool.map(slab, range(slabs)))
    return out


def _plane_slab(xa: FloatArray, ya: FloatArray, qz0: int, table: PlaneTable) -> FloatArray:
    """Noise at the broadcast of ``xa`` and ``ya`` (positions in cells) on the plane with cell layer ``qz0``."""
    dtype = table.linear.dtype
    shape = np.broadcast_shapes(xa.shape, ya.shape)
    n = math.prod(shape)
    sx, sy = _SPLIT
    rows = SEED_PERIOD * sx * sy
    # per-axis work on the un-broadcast inputs
    qx, qy = np.floor(xa - 0.5), np.floor(ya - 0.5)
    ux, uy = 2.0 * (xa - 0.5 - qx) - 1.0, 2.0 * (ya - 0.5 - qy) - 1.0  # u = 2 f - 1 in [-1, 1)
    ax, ay, az = CELL_AXES
    row_x = (ax * qx.astype(np.int64)) * (sx * sy) + np.minimum(((ux + 1.0) * (sx / 2)).astype(np.int64), sx - 1)
    row_y = (ay * qy.astype(np.int64) + az * qz0) * (sx * sy) + np.minimum(((uy + 1.0) * (sy / 2)).astype(np.int64), sy - 1) * sx
    # row = (key mod 8192) * 8 + bucket: the low 16 bits of key * 8 + bucket
    row = np.broadcast_to(row_x + row_y, shape).astype(np.uint16).ravel()
    perm = np.argsort(row, kind="stable")  # radix sort: points grouped by row
    row_sorted = row[perm]
    counts = np.bincount(row_sorted, minlength=rows)
    m = int(np.clip(2 ** round(math.log2(max(n / rows / 4.0, 1.0))), 1, 16))
    chunks_per_row = -(-counts // m)
    n_chunks = int(chunks_per_row.sum())
    chunk_row = np.repeat(np.arange(rows), chunks_per_row)
    first_slot = (np.cumsum(chunks_per_row) - chunks_per_row) * m - (np.cumsum(counts) - counts)
    slot = first_slot[row_sorted] + np.arange(n)  # where each sorted point sits in its chunk
    # per slot (1, u_x, u_y, -|u|^2), the left factor of the kernel argument; empty slots stay 0
    lin = np.zeros((n_chunks * m, 4), dtype=dtype)
    ux_sorted = np.broadcast_to(ux, shape).ravel()[perm]
    uy_sorted = np.broadcast_to(uy, shape).ravel()[perm]
    lin[slot, 0] = 1.0
    lin[slot, 1] = ux_sorted
    lin[slot, 2] = uy_sorted
    lin[slot, 3] = -(ux_sorted * ux_sorted + uy_sorted * uy_sorted)
    lin3 = lin.reshape(n_chunks, m, 4)
    values = np.empty(n_chunks * m, dtype=dtype)
    block = max(1, _BLOCK // m)
    d_buf = np.empty((block, m, table.width), dtype=dtype)
    for a in range(0, n_chunks, block):
        b = min(block, n_chunks - a)
        r = chunk_row[a : a + b]
        d = np.matmul(lin3[a : a + b], np.take(table.linear, r, axis=0, mode="clip"), out=d_buf[:b])
        np.maximum(d, 0.0, out=d)
        e = d * d
        e *= d
        w = np.take(table.weights, r, axis=0, mode="clip")
        values[a * m : (a + b) * m] = np.matmul(e, w[:, :, None]).reshape(-1)
    out = np.empty(n)
    out[perm] = values[slot]
    out *= NOISE_SCALE
    return out.reshape(shape)


__all__ = [
    "CELL_AXES",
    "NOISE_SCALE",
    "N_IMPULSES",
    "SEED_PERIOD",
    "PlaneTable",
    "cell_impulses",
    "lcg_sequence",
    "noise_at",
    "noise_plane",
    "plane_table",
    "rnd",
]
