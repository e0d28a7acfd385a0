"""The virtual gonioreflectometer: simulate the BRDF table of a periodic tile (DESIGN section 6).

:func:`simulate_brdf` is the front door. For each incidence it traces
``paths`` multi-bounce paths in batches (:mod:`gamut.simulate.kernel`), bins
the exit directions on the equal-solid-angle grid (:mod:`gamut.simulate.bins`)
and returns the cosine-weighted bin averages with their standard errors
(:class:`~gamut.simulate.table.BRDFTable`).

Estimator. With ``N`` paths started uniformly over the cell (the incident
power is uniform over the macro-surface), path ``n`` leaving with weight
``W_n`` through bin ``k``, the fraction of power through bin ``k`` is
``P_k = (1/N) sum_n W_n [n in k]`` and the table value is
``f_k = P_k / Omega_perp_k`` (DESIGN section 6); its standard error is
``sqrt((S2_k / N - P_k^2) / (N - 1)) / Omega_perp_k`` with ``S2_k`` the sum
of ``W_n^2`` in the bin.

Splitting (the default, ``splits = K > 1``). Most light leaves a printed
surface right after its first scattering event, and that event's exit
direction is known in distribution: the material at the first hit. Each
path therefore also draws ``K - 1`` more exit samples ``wo_1 .. wo_{K-1}``
at its first hit, from the same density as its own first sample ``wo_0``,
and casts one visibility ray along each (``V_k = 1`` where it reaches the
sky without hitting a face; a direction below the face's local horizon is
occluded). With ``s_k = w_k [bin of wo_k]`` the sample's weight binned, the
path contributes

``Z_n = (1 - V_0) s_exit + (1/K) sum_{k=0}^{K-1} V_k s_k``,

where ``s_exit`` is its real exit, weight into its bin. Unbiasedness: the
path's exit splits into leaving right after the first event and leaving
later, ``s_exit = V_0 s_0 + (1 - V_0) s_exit``, so
``E[s_exit] = E[V_0 s_0] + E[(1 - V_0) s_exit]``; the ``K`` samples share the
distribution of ``(wo_0, w_0)`` and their visibility is the same function
of the direction, so ``E[(1/K) sum_k V_k s_k] = E[V_0 s_0]`` and
``E[Z] = E[s_exit]`` (tested against ``K = 1``). Every term is a weight
times an indicator, so ``Z_n >= 0`` in every bin and every table value is
``>= 0``. The directly escaping light is averaged over ``K`` samples; only
occluded and multiply scattered paths keep the plain estimator's noise. The
price is one any-hit ray per extra sample, except for a direction steeper
than every face of the tile, which clears the height field and needs none
(:func:`gamut.simulate.kernel.escape_slope`). (The estimator before this
one binned the extra samples as if nothing occluded them and subtracted
``s_0``, a control variate without visibility rays that was unbiased too
but left negative values in sparsely hit bins.) On the benchmark's dome
lattice ``K = 16`` cuts the variance 15x at about 4x the CPU time of
``K = 1`` (``benchmarks/simulate.py``; docs/simulation.md). The standard error comes
from the spread of 64 group means (paths ``n = g mod 64``): the ``Z_n`` are
independent across paths, so the group means are too, whatever the
correlation of one path's samples.

Determinism. Path ``n`` of incidence ``i`` draws its random numbers from
PCG32 stream ``n`` seeded by ``(seed, i)``, so a table is a pure function of
(tile, incidences, paths, seed, bounce and segment limits) and does not
depend on the batch size up to floating-point summation order; the sums
are accumulated in float64 with numpy in path order.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gamut import __version__
from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.geometry import Tile
from gamut.simulate.table import BRDFTable

log = logging.getLogger(__name__)

DEFAULT_BATCH = 1 << 20
DEFAULT_SPLITS = 16
MAX_THETA_DEG = 89.0
Progress = Callable[[int, int], None]


def incidence_directions(theta_deg: Sequence[float] | FloatArray,
                         phi_deg: Sequence[float] | FloatArray | float = 0.0) -> FloatArray:
    """Return unit ``wi`` vectors (n, 3) for polar angles ``theta_deg`` in [0, 89] and azimuths ``phi_deg``.

    ``phi = 0`` puts the light in the x-z plane on the +x side.
    """
    t = np.atleast_1d(np.asarray(theta_deg, float))
    if t.size == 0:
        raise InvalidParameterError("theta_i_deg", "needs at least one incidence angle")
    if not np.all(np.isfinite(t)) or np.any(t < 0.0) or np.any(t > MAX_THETA_DEG):
        raise InvalidParameterError("theta_i_deg", f"angles must be in [0, {MAX_THETA_DEG:g}] degrees, got {t.tolist()}")
    p = np.broadcast_to(np.asarray(phi_deg, float), t.shape)
    if not np.all(np.isfinite(p)):
        raise InvalidParameterError("phi_i_deg", "azimuths must be finite")
    tr, pr = np.radians(t), np.radians(p)
    return np.stack([np.sin(tr) * np.cos(pr), np.sin(tr) * np.sin(pr), np.cos(tr)], axis=1)


def stream_seed(seed: int, incidence: int) -> int:
    """64-bit PCG32 initial state for incidence ``incidence`` of run ``seed`` (SplitMix64 of the pair)."""
    x = (int(seed) * 0x9E3779B97F4A7C15 + int(incidence) + 1) & 0xFFFFFFFFFFFFFFFF
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    return x ^ (x >> 31)


def variance(second_moment: FloatArray, mean: FloatArray) -> FloatArray:
    """``E[W^2] - E[W]^2``, 0 where it is lost in rounding (bins whose paths all carry the same weight)."""
    v = second_moment - mean * mean
    return np.where(v > 1e-12 * second_moment, v, 0.0)


GROUPS = 64


def _split_sums(b: Any, out: np.ndarray, groups: int, nb: int) -> FloatArray:
    """Per-(group, bin) sums of the splitting estimator's per-path contributions (see the module notes)."""
    total: FloatArray = np.bincount(b.key[out], b.value[out], minlength=groups * nb).astype(np.float64)
    for key, value in zip(b.split_key, b.split_value, strict=True):
        total += np.bincount(key, value, minlength=groups * nb)
    return total


def check_paths(paths: int) -> int:
    """Validate a path count (integer >= 1000)."""
    if not (isinstance(paths, int | np.integer) and paths >= 1000):
        raise InvalidParameterError("paths", f"must be an integer >= 1000, got {paths!r}")
    return int(paths)


def simulate_brdf(
    tile: Tile,
    wi_dir: FloatArray,
    *,
    paths: int = 1_000_000,
    seed: int = 0,
    grid: HemisphereGrid | None = None,
    batch: int = DEFAULT_BATCH,
    max_bounces: int = 100,
    max_segments: int = 4096,
    splits: int = DEFAULT_SPLITS,
    progress: Progress | None = None,
) -> BRDFTable:
    """Simulate the BRDF table of ``tile`` for the incidences ``wi_dir``.

    Parameters
    ----------
    tile : Tile
        The periodic microgeometry and its materials.
    wi_dir : (n_wi, 3) float
        Unit incident directions (toward the light), ``z > 0``; see :func:`incidence_directions`.
    paths : int
        Paths per incidence, >= 1000.
    seed : int
        Seed of the random streams, >= 0.
    grid : HemisphereGrid, optional
        Exit bins (default 64 x 64).
    batch : int
        Paths per kernel launch (memory: about 100 bytes a path).
    max_bounces, max_segments : int
        Per-path limits; the weight of paths stopped by them is reported as
        ``truncated`` in the attributes (not silently dropped).
    splits : int
        ``K``, 1 to 64 (default 16): with ``K > 1`` each path's first
        scattering event is sampled ``K`` times, ``K - 1`` visibility rays
        are cast, and the estimator of the module notes ("Splitting") is
        used; 1 gives the plain binning estimator.
    progress : callable(done, total), optional
        Called after each batch with paths done and total over all incidences.

    Returns
    -------
    BRDFTable
        With attributes ``paths``, ``seed``, ``segments`` (the visibility
        rays' ``visibility_segments`` included), ``estimator``, ``seconds``,
        ``segments_per_second``, ``truncated`` (per incidence, fraction of the
        incident power), ``albedo_stderr``, ``code_version`` and the tile's
        description.
    """
    from gamut.simulate.kernel import SceneKernel

    paths = check_paths(paths)
    if not (isinstance(splits, int | np.integer) and 1 <= splits <= 64):
        raise InvalidParameterError("splits", f"must be an integer in [1, 64], got {splits!r}")
    if not (isinstance(max_bounces, int | np.integer) and max_bounces >= 1):
        raise InvalidParameterError("max_bounces", f"must be an integer >= 1, got {max_bounces!r}")
    if not (isinstance(seed, int | np.integer) and 0 <= seed < 2**63):
        raise InvalidParameterError("seed", f"must be an integer in [0, 2^63), got {seed!r}")
    wi = np.atleast_2d(np.asarray(wi_dir, float))
    if wi.shape[1] != 3 or np.any(wi[:, 2] <= 0.0) or not np.allclose(np.linalg.norm(wi, axis=1), 1.0, atol=1e-6):
        raise InvalidParameterError("wi_dir", "incidences must be unit vectors (n, 3) above the surface (z > 0)")
    grid = grid or HemisphereGrid()
    t0 = time.perf_counter()
    kernel = SceneKernel(tile)
    t_load = time.perf_counter() - t0
    nb = grid.size
    brdf = np.zeros((len(wi), nb))
    stderr = np.zeros((len(wi), nb))
    truncated = np.zeros(len(wi))
    albedo_se = np.zeros(len(wi))
    segments = 0
    visibility_segments = 0
    t_trace = 0.0
    done = 0
    groups = min(GROUPS, paths // 100)
    for i, w in enumerate(wi):
        s1 = np.zeros(nb)
        s2 = np.zeros(nb)
        by_group = np.zeros(groups * nb)
        a1 = a2 = lost = 0.0
        state = stream_seed(int(seed), i)
        for offset in range(0, paths, batch):
            n = min(batch, paths - offset)
            tb = time.perf_counter()
            b = kernel.trace(w, n, state, offset, paths, bins=grid.n, max_bounces=max_bounces, max_segments=max_segments,
                             splits=splits, groups=groups)
            t_trace += time.perf_counter() - tb
            segments += b.segments
            visibility_segments += b.visibility_segments
            out = b.escaped & (b.weight > 0.0)
            per_path = np.where(out, b.value, 0.0)
            if splits == 1:
                k = b.bin[out]
                wt = b.weight[out]
                s1 += np.bincount(k, wt, minlength=nb)
                s2 += np.bincount(k, wt * wt, minlength=nb)
            else:
                by_group += _split_sums(b, out, groups, nb)
                for value in b.split_value:
                    per_path += value
            a1 += float(per_path.sum())
            a2 += float((per_path**2).sum())
            lost += float(b.weight[~b.escaped].sum())
            done += n
            if progress is not None:
                progress(done, paths * len(wi))
        omega = grid.projected_solid_angle
        if splits == 1:
            p = s1 / paths
            brdf[i] = p / omega
            stderr[i] = np.sqrt(variance(s2 / paths, p) / (paths - 1)) / omega
        else:  # standard error from the spread of the group means (paths n = g mod groups)
            sizes = np.array([len(range(g, paths, groups)) for g in range(groups)], float)
            means = by_group.reshape(groups, nb) / sizes[:, None]
            p = by_group.reshape(groups, nb).sum(axis=0) / paths
            spread = np.sum(sizes[:, None] * (means - p) ** 2, axis=0) / (paths * (groups - 1))
            brdf[i] = p / omega
            stderr[i] = np.sqrt(np.where(spread > 1e-24 * p * p, spread, 0.0)) / omega
        mean = a1 / paths
        albedo_se[i] = np.sqrt(float(variance(np.asarray(a2 / paths), np.asarray(mean))) / (paths - 1))
        truncated[i] = lost / paths
    seconds = time.perf_counter() - t0
    log.info("simulated %d x %d paths on %d faces: %.3g segments/s", len(wi), paths, tile.n_faces, segments / max(t_trace, 1e-9))
    attrs = {
        "geometry": tile.description,
        "materials": [m.to_dict() for m in tile.materials],
        "paths": paths,
        "seed": int(seed),
        "max_bounces": max_bounces,
        "max_segments": max_segments,
        "segments": segments,
        "visibility_segments": visibility_segments,
        "estimator": "plain binning" if splits == 1 else "first-event splitting with visibility rays",
        "splits": splits,
        "seconds": seconds,
        "seconds_tracing": t_trace,
        "seconds_loading": t_load,
        "segments_per_second": segments / max(t_trace, 1e-9),
        "truncated": truncated.tolist(),
        "albedo_stderr": albedo_se.tolist(),
        "code_version": __version__,
        "faces": tile.n_faces,
        "bin_average": "cosine-weighted (power through the bin / projected solid angle)",
    }
    return BRDFTable(brdf, stderr, wi, grid, attrs)
