"""Blinn-Phong normal distribution (DESIGN section 4).

D(h) = (m + 2) / (2 pi) (h.n)^m          ("area": integral D (h.n) dw = 1)
p(h) = (m + 1) / (2 pi) (h.n)^m          ("solid_angle": integral p dw = 1)

Sampling per unit solid angle inverts the marginal of cos theta,
P(cos theta <= mu) = mu^(m + 1), so cos theta = u^(1/(m + 1)) [BlinnPhong1977]_,
[Walter2007]_.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.ndf.base import (
    FloatArray,
    Normalisation,
    as_uniform_pairs,
    as_unit_vectors,
    check_normalisation,
    directions_from_angles,
    fold_azimuth,
)

#: Exponents outside this range are refused: below it the lobe is not a lobe,
#: above it the dome facets (about 1 degree apart at 1000 facets) cannot
#: resolve it anyway.
M_RANGE = (1e-3, 1e6)


@dataclass(frozen=True)
class BlinnPhong:
    """Isotropic Blinn-Phong NDF with exponent ``m``.

    Parameters
    ----------
    m : float [dimensionless]
        Phong exponent, > 0. The papers' printable range is about 1 to 1500.
    """

    m: float
    name: str = "blinn-phong"

    def __post_init__(self) -> None:
        if not np.isfinite(self.m) or not (M_RANGE[0] <= self.m <= M_RANGE[1]):
            raise InvalidParameterError("m", f"must be a finite number in [{M_RANGE[0]:g}, {M_RANGE[1]:g}], got {self.m!r}")

    def params(self) -> dict[str, float]:
        """Return ``{"m": m}``."""
        return {"m": float(self.m)}

    def evaluate(self, h: ArrayLike, normalisation: Normalisation = "area") -> FloatArray:
        """Return D(h) [1/sr] for unit vectors ``h`` (..., 3); 0 where h.n <= 0.

        ``normalisation="area"`` gives (m+2)/(2 pi) cos^m, ``"solid_angle"``
        gives the sampling density (m+1)/(2 pi) cos^m.
        """
        check_normalisation(normalisation)
        hv = as_unit_vectors(h)
        mu = np.clip(hv[..., 2], 0.0, 1.0)
        k = self.m + 2.0 if normalisation == "area" else self.m + 1.0
        return np.where(hv[..., 2] > 0.0, k / (2.0 * np.pi) * mu**self.m, 0.0)

    def exponent(self, h: FloatArray) -> FloatArray:
        """Return m for every direction (the lobe is isotropic)."""
        return np.full(np.shape(h)[:-1], float(self.m))

    def pdf(self, h: ArrayLike) -> FloatArray:
        """Return the per-solid-angle density [1/sr] of :meth:`sample`."""
        return self.evaluate(h, "solid_angle")

    def sample(self, u: ArrayLike) -> FloatArray:
        """Map ``u`` (..., 2) in [0, 1) to unit normals (..., 3) with density :meth:`pdf`.

        cos theta = (1 - u0)^(1/(m+1)) (so that u0 = 0 maps to the pole and
        the map is monotone), phi = 2 pi u1.
        """
        uu = as_uniform_pairs(u)
        mu = (1.0 - uu[..., 0]) ** (1.0 / (self.m + 1.0))
        return directions_from_angles(mu, 2.0 * np.pi * uu[..., 1])

    def cdf_cos_theta(self, mu: ArrayLike) -> FloatArray:
        """Return P(cos theta <= mu) = mu^(m+1) for mu in [0, 1]."""
        return np.clip(np.asarray(mu, dtype=np.float64), 0.0, 1.0) ** (self.m + 1.0)

    def cdf_phi_folded(self, phi: ArrayLike) -> FloatArray:
        """Return the folded-azimuth CDF, uniform on [0, pi/2]."""
        return np.clip(fold_azimuth(phi) / (0.5 * np.pi), 0.0, 1.0)
