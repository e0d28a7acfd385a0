"""Equal-solid-angle bins on the upper hemisphere (DESIGN section 6).

A direction ``w = (x, y, z)``, ``z > 0``, in the local frame of DESIGN
section 3 is mapped to the unit disk by Lambert's azimuthal equal-area
projection (radius ``sqrt(1 - cos theta)``, azimuth kept), which is
``(x, y) / sqrt(1 + z)``, and the disk to the square ``[-1, 1]^2`` by the
inverse of Shirley and Chiu's concentric map [Shirley1997]_. Both maps
preserve area, so each of the ``n x n`` square cells covers the same solid
angle, ``2 pi / n^2`` sr.

On the square the concentric radius is ``max(|a|, |b|)``, so
``cos theta = 1 - max(a, b)^2`` and ``d omega = (pi / 2) da db``: the
projected solid angle of a cell, ``int cos theta d omega``, is an integral of
a piecewise quadratic that :func:`HemisphereGrid.projected_solid_angle`
evaluates with a midpoint rule fine enough for 1e-7 relative accuracy (the
total is ``pi``; tested).

Bin index ``k = row * n + col``, ``col`` along ``a`` (towards +x at the
``phi = 0`` edge), ``row`` along ``b``.

References
----------
.. [Shirley1997] P. Shirley, K. Chiu, "A low distortion map between disk and
   square", Journal of Graphics Tools 2(3), 1997.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray

QUARTER_PI = np.pi / 4.0
#: most directions of one sub-cell order kept for the whole grid (a 64 x 64 grid up to 16 x 16 sub-cells a bin)
CACHED_SUBCELLS = 1 << 20


def disk_to_square(px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Inverse concentric map: unit-disk points to ``[-1, 1]^2``."""
    r = np.hypot(px, py)
    phi = np.arctan2(py, px)
    phi = np.where(phi < -QUARTER_PI, phi + 2.0 * np.pi, phi)  # phi in [-pi/4, 7pi/4)
    a = np.empty_like(r)
    b = np.empty_like(r)
    s1 = phi < QUARTER_PI
    s2 = ~s1 & (phi < 3.0 * QUARTER_PI)
    s3 = ~s1 & ~s2 & (phi < 5.0 * QUARTER_PI)
    s4 = ~(s1 | s2 | s3)
    a[s1], b[s1] = r[s1], r[s1] * phi[s1] / QUARTER_PI
    b[s2], a[s2] = r[s2], r[s2] * (np.pi / 2.0 - phi[s2]) / QUARTER_PI
    a[s3], b[s3] = -r[s3], -r[s3] * (phi[s3] - np.pi) / QUARTER_PI
    b[s4], a[s4] = -r[s4], -r[s4] * (1.5 * np.pi - phi[s4]) / QUARTER_PI
    return a, b


def square_to_disk(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Shirley and Chiu's concentric map: ``[-1, 1]^2`` to the unit disk."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    horiz = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r = np.where(horiz, a, b)
        phi = np.where(horiz, QUARTER_PI * b / a, np.pi / 2.0 - QUARTER_PI * a / b)
    phi = np.where(r == 0.0, 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def directions_to_square(w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Upper-hemisphere unit vectors (..., 3) to square coordinates (a, b) in ``[-1, 1]^2``."""
    w = np.asarray(w, float)
    z = np.clip(w[..., 2], 0.0, 1.0)
    s = 1.0 / np.sqrt(1.0 + z)
    return disk_to_square(w[..., 0] * s, w[..., 1] * s)


def square_to_directions(a: FloatArray, b: FloatArray) -> FloatArray:
    """Square coordinates to upper-hemisphere unit vectors (..., 3)."""
    px, py = square_to_disk(a, b)
    r2 = px * px + py * py
    z = 1.0 - r2
    s = np.sqrt(np.clip(1.0 + z, 0.0, None))
    return np.stack([px * s, py * s, z], axis=-1)


@dataclass(frozen=True)
class HemisphereGrid:
    """The ``n x n`` equal-solid-angle hemisphere grid.

    Parameters
    ----------
    n : int
        Cells per side, 4 to 1024 (default 64: 4096 bins of 1.53e-3 sr).
    """

    n: int = 64
    _cache: dict[str, FloatArray] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int | np.integer) and 4 <= int(self.n) <= 1024):
            raise InvalidParameterError("bins", f"must be an integer in [4, 1024], got {self.n!r}")

    @property
    def size(self) -> int:
        """Number of bins, ``n^2``."""
        return self.n * self.n

    @property
    def solid_angle(self) -> float:
        """Solid angle of every bin, ``2 pi / n^2`` [sr]."""
        return 2.0 * np.pi / self.size

    def bin_index(self, w: FloatArray) -> np.ndarray:
        """Bin of each direction (..., 3); -1 where ``z <= 0`` (below the horizon)."""
        w = np.asarray(w, float)
        a, b = directions_to_square(w)
        col = np.clip(np.floor((a + 1.0) * 0.5 * self.n), 0, self.n - 1).astype(np.int64)
        row = np.clip(np.floor((b + 1.0) * 0.5 * self.n), 0, self.n - 1).astype(np.int64)
        k = row * self.n + col
        return np.where(w[..., 2] > 0.0, k, -1)

    def subcell_directions(self, k: int = 1) -> FloatArray:
        """Directions at the centres of ``k x k`` equal-area sub-cells of every bin, shape (n^2, k^2, 3).

        Each sub-cell covers ``solid_angle / k^2``; ``k = 1`` gives the bin centres.
        """
        return np.moveaxis(self._components(k), 0, -1)

    def _components(self, k: int) -> FloatArray:
        """Return the cached directions of :meth:`subcell_directions` as (3, n^2, k^2), each component contiguous.

        Component-wise arithmetic of BRDF evaluations is faster on them than on interleaved (x, y, z) triples.
        """
        key = f"sub{k}"
        if key not in self._cache:
            self._cache[key] = np.ascontiguousarray(np.moveaxis(self._subcells(np.arange(self.size), k), -1, 0))
        return self._cache[key]

    def subcell_directions_of(self, bins: np.ndarray, k: int) -> FloatArray:
        """Directions at the centres of ``k x k`` equal-area sub-cells of the listed bins only, (len(bins), k^2, 3).

        Sub-cell ``r k + c`` is row ``r``, column ``c`` of the bin's square cell (what :meth:`subcell_directions` holds).
        Taken from :meth:`subcell_directions`' cache where the whole grid at ``k`` has at most
        :data:`CACHED_SUBCELLS` directions (24 MiB).
        """
        if self.size * k * k <= CACHED_SUBCELLS:
            return np.moveaxis(self._components(k)[:, np.asarray(bins, np.int64)], 0, -1)
        return self._subcells(bins, k)

    def _subcells(self, bins: np.ndarray, k: int) -> FloatArray:
        row, col = np.divmod(np.asarray(bins, np.int64), self.n)
        t = (np.arange(k) + 0.5) / k
        a = -1.0 + (col[:, None, None] + t[None, None, :]) * (2.0 / self.n)
        b = -1.0 + (row[:, None, None] + t[None, :, None]) * (2.0 / self.n)
        a, b = np.broadcast_arrays(a, b)
        return square_to_directions(a.reshape(len(row), k * k), b.reshape(len(row), k * k))

    @cached_property
    def centres(self) -> FloatArray:
        """Unit direction of each bin's centre (n^2, 3)."""
        return self.subcell_directions(1)[:, 0, :].copy()

    @cached_property
    def projected_solid_angle(self) -> FloatArray:
        """``int_bin cos theta d omega`` of each bin (n^2,) [sr]; they sum to pi."""
        def midpoint(k: int) -> FloatArray:
            t = (np.arange(self.n * k) + 0.5) / (self.n * k) * 2.0 - 1.0
            a, b = np.meshgrid(t, t)
            cos = 1.0 - np.maximum(a * a, b * b)
            cell = (2.0 / (self.n * k)) ** 2 * (np.pi / 2.0)
            return (cos.reshape(self.n, k, self.n, k).sum(axis=(1, 3)) * cell).reshape(self.size)

        # the midpoint rule's error is c h^2 on each smooth piece: one Richardson step removes it
        return (4.0 * midpoint(32) - midpoint(16)) / 3.0

    def bin_average(self, f_of_wo: FloatArray, k: int) -> FloatArray:
        """Cosine-weighted bin averages from values at :meth:`subcell_directions` (..., n^2, k^2) [1/sr].

        ``sum_j f_j cos_j / sum_j cos_j`` over the bin's k x k equal-area sub-cells: the midpoint rule for the
        numerator and the denominator alike, so a constant is returned exactly (dividing the rule's numerator
        by the exact projected solid angle instead was off by up to 3 % at k = 4 in the grid's corner bins).
        """
        w = self.subcell_directions(k)
        cos = w[..., 2]
        return np.asarray(np.sum(f_of_wo * cos, axis=-1) / np.sum(cos, axis=-1))
