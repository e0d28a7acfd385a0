"""What every normal distribution function (NDF) in gamut provides.

Conventions (DESIGN section 3): unit vectors ``h`` are given in the local
frame, macro-surface normal +z, anisotropy axis u along +x; ``theta`` is the
polar angle from +z and ``phi`` the azimuth from +x, both in radians.

Two normalisations of the same lobe are in use and every function says which
it returns:

* ``"area"``: the microfacet NDF D(h) [1/sr], normalised so that the projected
  microsurface area equals the macro area, integral of D(h) (h.n) dw = 1.
* ``"solid_angle"``: the probability density p(h) [1/sr] of a facet normal per
  unit solid angle, integral of p(h) dw = 1. Dome facets have equal areas, so
  their normals must follow this density (DESIGN section 4).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.errors import InvalidParameterError

Normalisation = Literal["area", "solid_angle"]
FloatArray = NDArray[np.float64]


@runtime_checkable
class NDF(Protocol):
    """A normal distribution function over the upper hemisphere."""

    @property
    def name(self) -> str:
        """The model's name in :data:`gamut.ndf.NDF_MODELS`."""
        ...

    def evaluate(self, h: ArrayLike, normalisation: Normalisation = "area") -> FloatArray:
        """Return D(h) [1/sr] under the named normalisation; 0 below the horizon."""
        ...

    def pdf(self, h: ArrayLike) -> FloatArray:
        """Return the density per unit solid angle [1/sr] of :meth:`sample`."""
        ...

    def sample(self, u: ArrayLike) -> FloatArray:
        """Map uniform numbers ``u`` (..., 2) in [0, 1) to normals (..., 3) with density :meth:`pdf`."""
        ...

    def exponent(self, h: FloatArray) -> FloatArray:
        """Return the lobe exponent e along h's azimuth: P(cos theta <= mu | phi) = mu^(e + 1)."""
        ...

    def cdf_cos_theta(self, mu: ArrayLike) -> FloatArray:
        """Return P(cos theta <= mu) for normals drawn from :meth:`pdf`."""
        ...

    def cdf_phi_folded(self, phi: ArrayLike) -> FloatArray:
        """Return P(phi' <= phi), phi' the azimuth folded into [0, pi/2] (see :func:`fold_azimuth`)."""
        ...

    def params(self) -> dict[str, float]:
        """Return the model's parameters by name (for reports and recipes)."""
        ...


def ks_distance(
    values: ArrayLike, cdf: Callable[[FloatArray], FloatArray], weights: ArrayLike | None = None
) -> float:
    """Return the Kolmogorov-Smirnov distance sup |F_n(x) - F(x)| of a (weighted) sample from a CDF.

    With ``weights`` the empirical CDF steps by each value's weight share
    (area-weighted facet distributions); without, by 1/n.
    """
    v = np.asarray(values, dtype=np.float64)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=np.float64)
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[order] / np.sum(w)
    upper = np.cumsum(w)
    f = cdf(v)
    return float(max(np.max(np.abs(upper - f)), np.max(np.abs(f - (upper - w)))))


def as_unit_vectors(h: ArrayLike) -> FloatArray:
    """Return ``h`` as a float64 array whose last axis has length 3.

    Raises
    ------
    ValueError
        If the last axis is not of length 3.
    """
    arr = np.asarray(h, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"expected direction vectors with a last axis of length 3, got shape {arr.shape}")
    return arr


def azimuth(h: FloatArray) -> FloatArray:
    """Return the azimuth phi [rad] in [0, 2 pi) of directions ``h`` (..., 3)."""
    return np.mod(np.arctan2(h[..., 1], h[..., 0]), 2.0 * np.pi)


def fold_azimuth(phi: ArrayLike) -> FloatArray:
    """Fold azimuths [rad] into [0, pi/2] using the mirror symmetries of the NDFs.

    Both NDF models are symmetric under phi -> -phi and phi -> pi - phi, so the
    folded azimuth keeps all the information about anisotropy.
    """
    p = np.mod(np.asarray(phi, dtype=np.float64), np.pi)
    return np.where(p > 0.5 * np.pi, np.pi - p, p)


def directions_from_angles(cos_theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """Return unit vectors (..., 3) from cos theta and azimuth phi [rad]."""
    mu = np.asarray(cos_theta, dtype=np.float64)
    ph = np.asarray(phi, dtype=np.float64)
    s = np.sqrt(np.clip(1.0 - mu * mu, 0.0, None))
    return np.stack([s * np.cos(ph), s * np.sin(ph), mu], axis=-1)


def check_normalisation(normalisation: str) -> None:
    """Raise :class:`InvalidParameterError` unless ``normalisation`` is known."""
    if normalisation not in ("area", "solid_angle"):
        raise InvalidParameterError("normalisation", f"must be 'area' or 'solid_angle', got {normalisation!r}")


def as_uniform_pairs(u: ArrayLike) -> FloatArray:
    """Return ``u`` as float64 (..., 2) clipped into [0, 1)."""
    arr = np.asarray(u, dtype=np.float64)
    if arr.shape[-1:] != (2,):
        raise ValueError(f"expected uniform numbers with a last axis of length 2, got shape {arr.shape}")
    return np.clip(arr, 0.0, np.nextafter(1.0, 0.0))
