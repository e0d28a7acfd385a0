"""Blue-noise facet normals by capacity-constrained Voronoi tessellation.

DESIGN section 4: the facet normals of a dome are not i.i.d. draws. We project
the hemisphere orthographically onto the unit disk, (h_x, h_y), where the
normals' density is p(h) / cos theta (p the per-solid-angle density of
:mod:`gamut.ndf`); so drawing normals from p and projecting them gives the
dense point set directly. Sites are then placed by capacity-constrained
Voronoi tessellation (CCVT) [Balzer2009]_: every site owns the same number of
dense points; pairs of neighbouring sites swap points while that lowers the
energy sum |x - s|^2 (Balzer's Algorithm 1: sort both sides' gains, swap while
the sum of the two largest is positive); sites move to the centroids of their
points; repeat until no swap happens.

Symmetry under (x, y) -> (-x, -y) is built in by working on the quotient of
the disk by that map: a site stands for the pair {s, -s}, the distance from a
point x to it is min(|x - s|, |x + s|), and its centroid averages its points
each flipped to the side of s. An odd count adds one site pinned at the origin
(the pole), which is its own mirror image and owns half a pair's capacity. The
final normals are the sites, their mirror images and the pole, so their
horizontal parts sum to zero exactly.

Marginal stratification. CCVT arranges sites almost as a lattice: near the
rim of a sharply bounded density (Blinn-Phong m ~ 1, uniform on the disk) the
sites form rings of nearly equal cos theta, and in an elongated anisotropic
lobe they form rows of nearly equal azimuth. Each ring is a jump in the 1D
distribution of cos theta (or phi), which is what shapes the reflected lobe
(a KS distance of 0.03 to 0.036 at 1000 facets, above the 0.03 a dome must
meet). :func:`stratify_marginals` therefore replaces, rank for rank, the
sites' cos theta and folded azimuth by the exact quantiles
F^-1((k + 1/2) / N) of the NDF's marginals, keeping each site's quadrant and
the mirror pairs intact. The 2D arrangement (which site is next to which) is
unchanged and every site moves by less than about one site spacing; both 1D
marginals become stratified (KS about 1/N). The KS figures before the
correction are kept in :class:`BlueNoiseNormals`.

Notes
-----
Deviations from [Balzer2009]_, none of which changes the fixed point (no swap
lowers the energy, every site at its centroid): the initial assignment chunks
the points along a Hilbert curve instead of at random (far fewer iterations);
swaps are tried only between sites adjacent in the Delaunay triangulation,
batched over disjoint pairs so that each batch is one array operation; and a
pair's two sites move to their new centroids right after its swaps.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from gamut.errors import InvalidParameterError
from gamut.ndf.base import NDF, FloatArray, azimuth, fold_azimuth, ks_distance

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BlueNoiseNormals:
    """Facet normals from CCVT and the figures of its run.

    Attributes
    ----------
    normals : (N, 3) float
        Unit normals, upper hemisphere; rows ``k`` and ``k + N // 2`` are
        mirror images for k < N // 2, the last row is (0, 0, 1) for odd N.
    capacities : (S,) int
        Dense points owned by each of the S sites (equal for pair sites; the
        pole site owns half, standing for half a pair).
    iterations : int
        CCVT sweeps until no swap happened (or the limit).
    swaps : list of int
        Points swapped in each sweep.
    ks_cos_theta_ccvt, ks_phi_ccvt : float
        KS distances of the CCVT sites' cos theta and folded azimuth before
        :func:`stratify_marginals` (NaN where not computed).
    """

    normals: FloatArray
    capacities: np.ndarray
    iterations: int
    swaps: list[int]
    ks_cos_theta_ccvt: float = float("nan")
    ks_phi_ccvt: float = float("nan")


def hilbert_index(x: FloatArray, y: FloatArray, order: int = 16) -> np.ndarray:
    """Return the Hilbert-curve index of points in the unit square [0, 1]^2.

    A vectorised form of the classic rotate-and-reflect construction on a
    2^order x 2^order grid [Hilbert1891]_.
    """
    n = 1 << order
    xi = np.clip((x * n).astype(np.int64), 0, n - 1)
    yi = np.clip((y * n).astype(np.int64), 0, n - 1)
    d = np.zeros_like(xi)
    s = n >> 1
    while s > 0:
        rx = (xi & s) > 0
        ry = (yi & s) > 0
        d += s * s * ((3 * rx) ^ ry)
        # rotate the quadrant so the sub-curve has the canonical orientation
        flip = ~ry & rx
        xi = np.where(flip, s - 1 - xi, xi)
        yi = np.where(flip, s - 1 - yi, yi)
        swap = ~ry
        xi, yi = np.where(swap, yi, xi), np.where(swap, xi, yi)
        s >>= 1
    return d


def _quotient_d2(x: FloatArray, s: FloatArray) -> FloatArray:
    """Squared distance from points x (..., c, 2) to site pairs {s, -s} (..., 2)."""
    dot = np.abs(np.einsum("...cj,...j->...c", x, s))
    return np.einsum("...cj,...cj->...c", x, x) + np.einsum("...j,...j->...", s, s)[..., None] - 2.0 * dot


def _aligned_centroids(x: FloatArray, valid: np.ndarray, s: FloatArray) -> FloatArray:
    """Centroids of each site's points (B, c, 2), each flipped to the side of its site s (B, 2)."""
    sign = np.where(np.einsum("bcj,bj->bc", x, s) < 0.0, -1.0, 1.0) * valid
    return np.asarray(np.einsum("bc,bcj->bj", sign, x) / valid.sum(axis=1, keepdims=True), dtype=np.float64)


def _neighbour_pairs(sites: FloatArray, has_pole: bool) -> np.ndarray:
    """Site pairs (E, 2) adjacent in the Delaunay triangulation of the sites and their mirrors."""
    k = len(sites) - int(has_pole)
    pts = np.concatenate([sites[:k], -sites[:k]] + ([np.zeros((1, 2))] if has_pole else []))
    label = np.concatenate([np.arange(k), np.arange(k)] + ([np.array([k])] if has_pole else []))
    tri = Delaunay(pts).simplices
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    e = label[e]
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def _matching_rounds(edges: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Split edges into rounds in which no site appears twice (greedy colouring, random order)."""
    order = rng.permutation(len(edges))
    rounds: list[list[int]] = []
    used: list[set[int]] = []
    for idx in order:
        a, b = int(edges[idx, 0]), int(edges[idx, 1])
        for r, u in enumerate(used):
            if a not in u and b not in u:
                rounds[r].append(int(idx))
                u.update((a, b))
                break
        else:
            rounds.append([int(idx)])
            used.append({a, b})
    return [edges[np.array(r)] for r in rounds]


def ccvt_sites(
    points: FloatArray,
    n_sites: int,
    *,
    rng: np.random.Generator,
    max_iterations: int = 200,
) -> BlueNoiseNormals:
    """Place ``n_sites`` symmetric sites on dense disk points by CCVT.

    Parameters
    ----------
    points : (M, 2) float
        Dense points in the unit disk drawn from the target density, with
        M = (n_sites // 2) * c + (c // 2 if n_sites is odd) for an even c >= 2
        (c points per site).
    n_sites : int
        Number of normals wanted, >= 2.
    rng : numpy.random.Generator
        Randomness for the order in which pairs are visited.
    max_iterations : int
        Sweep limit; Balzer's algorithm stops earlier when no swap happens.
    """
    k = n_sites // 2
    has_pole = bool(n_sites % 2)
    m = len(points)
    c = (2 * m) // (2 * k + int(has_pole))
    if k < 1 or c < 2 or c % 2 or k * c + (c // 2) * int(has_pole) != m:
        raise InvalidParameterError("points", f"{m} points cannot be split evenly among {n_sites} sites")
    # representatives in the upper half plane (the quotient's fundamental domain)
    flip = (points[:, 1] < 0.0) | ((points[:, 1] == 0.0) & (points[:, 0] < 0.0))
    pts = np.where(flip[:, None], -points, points)
    pad = m  # index of a dummy point for the pole's unused slots
    pts_padded = np.concatenate([pts, np.zeros((1, 2))])
    rows = k + int(has_pole)
    own = np.full((rows, c), pad, dtype=np.int64)
    rest = np.arange(m)
    if has_pole:
        near = np.argsort(np.einsum("ij,ij->i", pts, pts), kind="stable")[: c // 2]
        own[k, : c // 2] = near
        rest = np.setdiff1d(rest, near)
    hil = hilbert_index(0.5 * (pts[rest, 0] + 1.0), pts[rest, 1])
    own[:k] = rest[np.argsort(hil, kind="stable")].reshape(k, c)
    valid = own != pad
    sites = np.zeros((rows, 2))
    sites[:k] = pts[own[:k]].mean(axis=1)
    movable = np.ones(rows, dtype=bool)
    if has_pole:
        movable[k] = False  # the pole stays at the origin
    sites[:k] = _aligned_centroids(pts_padded[own[:k]], valid[:k], sites[:k])

    swaps_per_sweep: list[int] = []
    it = 0
    for it in range(1, max_iterations + 1):
        swapped = 0
        edges = _neighbour_pairs(sites, has_pole)
        for batch in _matching_rounds(edges, rng):
            a, b = batch[:, 0], batch[:, 1]
            xa, xb = pts_padded[own[a]], pts_padded[own[b]]
            ga = _quotient_d2(xa, sites[a]) - _quotient_d2(xa, sites[b])  # gain of moving a's points to b
            gb = _quotient_d2(xb, sites[b]) - _quotient_d2(xb, sites[a])
            ga = np.where(valid[a], ga, -np.inf)
            gb = np.where(valid[b], gb, -np.inf)
            oa = np.argsort(-ga, axis=1)
            ob = np.argsort(-gb, axis=1)
            total = np.take_along_axis(ga, oa, 1) + np.take_along_axis(gb, ob, 1)
            bi, ci = np.nonzero(total > 0.0)
            if len(bi) == 0:
                continue
            swapped += len(bi)
            ra, ca = a[bi], oa[bi, ci]
            rb, cb = b[bi], ob[bi, ci]
            tmp = own[ra, ca].copy()
            own[ra, ca] = own[rb, cb]
            own[rb, cb] = tmp
            touched = np.unique(np.concatenate([a[np.unique(bi)], b[np.unique(bi)]]))
            touched = touched[movable[touched]]
            sites[touched] = _aligned_centroids(pts_padded[own[touched]], valid[touched], sites[touched])
        swaps_per_sweep.append(swapped)
        log.debug("ccvt sweep %d: %d swaps", it, swapped)
        if swapped == 0:
            break
    capacities = valid.sum(axis=1)
    half = sites[:k]
    xy = np.concatenate([half, -half] + ([np.zeros((1, 2))] if has_pole else []))
    z = np.sqrt(np.clip(1.0 - np.einsum("ij,ij->i", xy, xy), 0.0, None))
    normals = np.concatenate([xy, z[:, None]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return BlueNoiseNormals(normals, capacities, it, swaps_per_sweep)


def blue_noise_normals(
    ndf: NDF,
    n: int,
    *,
    seed: int = 0,
    points_per_site: int = 32,
    max_iterations: int = 200,
    stratify: bool = True,
) -> BlueNoiseNormals:
    """Draw ``n`` symmetric blue-noise facet normals following ``ndf``'s per-solid-angle density.

    Parameters
    ----------
    ndf : NDF
        The target distribution (its :meth:`~gamut.ndf.base.NDF.sample` gives the dense points).
    n : int
        Number of normals, >= 2.
    seed : int
        Seed of the dense points and the visiting order; the result is a pure
        function of (ndf, n, seed, points_per_site, max_iterations).
    points_per_site : int
        Dense points per site, even, >= 2 (Balzer et al. use more; 32 keeps
        the quantisation of site positions well below the site spacing).
    max_iterations : int
        CCVT sweep limit.
    stratify : bool
        Apply :func:`stratify_marginals` (module docstring).
    """
    if n < 2:
        raise InvalidParameterError("n", f"need at least 2 normals, got {n}")
    if points_per_site < 2 or points_per_site % 2:
        raise InvalidParameterError("points_per_site", f"must be even and >= 2, got {points_per_site}")
    rng = np.random.default_rng(seed)
    m = (n // 2) * points_per_site + (points_per_site // 2) * (n % 2)
    dense = ndf.sample(rng.random((m, 2)))[:, :2]
    res = ccvt_sites(dense, n, rng=rng, max_iterations=max_iterations)
    ks_c, ks_p = marginal_ks(res.normals, ndf)
    normals = stratify_marginals(res.normals, ndf) if stratify else res.normals
    return BlueNoiseNormals(normals, res.capacities, res.iterations, res.swaps, ks_c, ks_p)


def marginal_ks(normals: FloatArray, ndf: NDF) -> tuple[float, float]:
    """Return the KS distances of the normals' cos theta and folded azimuth from ``ndf``'s marginals."""
    tilted = normals[:, 2] < 1.0 - 1e-15
    return ks_distance(normals[:, 2], ndf.cdf_cos_theta), ks_distance(fold_azimuth(azimuth(normals[tilted])), ndf.cdf_phi_folded)


def _invert_cdf(cdf: Callable[[FloatArray], FloatArray], levels: FloatArray, lo: float, hi: float) -> FloatArray:
    """Invert a monotone CDF on [lo, hi] by vectorised bisection (60 halvings: full double precision)."""
    a = np.full(levels.shape, lo)
    b = np.full(levels.shape, hi)
    for _ in range(60):
        mid = 0.5 * (a + b)
        below = cdf(mid) < levels
        a = np.where(below, mid, a)
        b = np.where(below, b, mid)
    return 0.5 * (a + b)


def stratify_marginals(normals: FloatArray, ndf: NDF) -> FloatArray:
    """Replace cos theta and the folded azimuth by the NDF's exact quantiles, rank for rank.

    ``normals`` must have the layout :func:`ccvt_sites` returns: k sites,
    their k mirror images, and for an odd count the pole last. Only the
    first k are ranked (a pair shares its cos theta and folded azimuth, so
    pair j in rank order takes the mean (2j + 1) / N of its two levels); the
    mirror images are rebuilt exactly, and the pole stays where it is.
    Quadrants are kept.
    """
    nrm = np.asarray(normals, dtype=np.float64)
    total = len(nrm)
    k = total // 2
    half = nrm[:k]
    levels = np.empty(k)
    levels[np.argsort(half[:, 2], kind="stable")] = (2.0 * np.arange(k) + 1.0) / total
    mu_new = _invert_cdf(ndf.cdf_cos_theta, levels, 0.0, 1.0)
    phi = azimuth(half)
    folded = fold_azimuth(phi)
    levels = np.empty(k)
    levels[np.argsort(folded, kind="stable")] = (2.0 * np.arange(k) + 1.0) / (2 * k)
    f_new = _invert_cdf(ndf.cdf_phi_folded, levels, 0.0, 0.5 * np.pi)
    half_turns = np.floor(phi / np.pi) * np.pi
    in_first = np.mod(phi, np.pi) <= 0.5 * np.pi
    phi_new = np.where(in_first, half_turns + f_new, half_turns + np.pi - f_new)
    sin = np.sqrt(np.clip(1.0 - mu_new**2, 0.0, None))
    new_half = np.stack([sin * np.cos(phi_new), sin * np.sin(phi_new), mu_new], axis=1)
    return np.concatenate([new_half, new_half * np.array([-1.0, -1.0, 1.0]), nrm[2 * k :]])


def iid_normals(ndf: NDF, n: int, *, seed: int = 0) -> FloatArray:
    """Draw ``n`` i.i.d. normals from ``ndf``, symmetrised the same way (for comparison)."""
    rng = np.random.default_rng(seed)
    half = ndf.sample(rng.random((n // 2, 2)))
    parts = [half, half * np.array([-1.0, -1.0, 1.0])]
    if n % 2:
        parts.append(np.array([[0.0, 0.0, 1.0]]))
    return np.concatenate(parts)
