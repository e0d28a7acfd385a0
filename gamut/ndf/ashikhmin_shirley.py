"""Ashikhmin-Shirley anisotropic Phong NDF (DESIGN section 4).

With e(phi) = n_u cos^2 phi + n_v sin^2 phi, phi the azimuth of h from +x:

p(h) = sqrt((n_u + 1)(n_v + 1)) / (2 pi) (h.n)^e(phi)     ("solid_angle")
D(h) = sqrt((n_u + 2)(n_v + 2)) / (2 pi) (h.n)^e(phi)     ("area")

The first is the density of the paper's half-vector sampler [Ashikhmin2000]_
(their Eq. for p_h); the second makes integral D (h.n) dw = 1.

Sampling [Ashikhmin2000]_: phi = atan(sqrt((n_u+1)/(n_v+1)) tan(pi u1 / 2)),
mirrored into the four quadrants, cos theta = u2^(1/(e(phi) + 1)).

Notes
-----
DESIGN section 4 calls the area normalisation approximate. It is exact:
integral D (h.n) dw = C integral_0^{2 pi} dphi / (e(phi) + 2), and
e + 2 = (n_u + 2) cos^2 phi + (n_v + 2) sin^2 phi, whose reciprocal integrates
to 2 pi / sqrt((n_u + 2)(n_v + 2)). The same identity with +1 shows the
sampler's density is exactly the "solid_angle" form. The tests check both by
quadrature.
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

#: Valid range of each exponent [dimensionless].
N_RANGE = (0.0, 1e6)

# Gauss-Legendre nodes on [0, pi/2] for the cos-theta marginal (the integrand
# is smooth and periodic in phi; 128 nodes give ~1e-12 for exponents to 1e4).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(128)
_PHI_NODES = 0.25 * np.pi * (_GL_X + 1.0)
_PHI_WEIGHTS = 0.25 * np.pi * _GL_W


@dataclass(frozen=True)
class AshikhminShirley:
    """Anisotropic Phong NDF with exponents ``nu`` (along +x) and ``nv`` (along +y).

    Parameters
    ----------
    nu, nv : float [dimensionless]
        Exponents along the tangent u (+x) and bitangent v (+y), >= 0. A large
        exponent means a narrow lobe along that axis. ``nu == nv == m`` is
        Blinn-Phong with exponent m.
    """

    nu: float
    nv: float
    name: str = "ashikhmin-shirley"

    def __post_init__(self) -> None:
        for key in ("nu", "nv"):
            val = getattr(self, key)
            if not np.isfinite(val) or not (N_RANGE[0] <= val <= N_RANGE[1]):
                raise InvalidParameterError(key, f"must be a finite number in [{N_RANGE[0]:g}, {N_RANGE[1]:g}], got {val!r}")

    def params(self) -> dict[str, float]:
        """Return ``{"nu": nu, "nv": nv}``."""
        return {"nu": float(self.nu), "nv": float(self.nv)}

    def exponent(self, h: FloatArray) -> FloatArray:
        """Return e = (n_u h_x^2 + n_v h_y^2) / (1 - h_z^2), the lobe exponent along h's azimuth."""
        s2 = h[..., 0] ** 2 + h[..., 1] ** 2
        safe = np.where(s2 > 1e-300, s2, 1.0)
        return np.where(s2 > 1e-300, (self.nu * h[..., 0] ** 2 + self.nv * h[..., 1] ** 2) / safe, 0.5 * (self.nu + self.nv))

    def _k(self) -> float:
        return float(np.sqrt((self.nu + 1.0) / (self.nv + 1.0)))

    def evaluate(self, h: ArrayLike, normalisation: Normalisation = "area") -> FloatArray:
        """Return D(h) [1/sr] for unit vectors ``h`` (..., 3); 0 where h.n <= 0.

        ``"area"``: sqrt((n_u+2)(n_v+2))/(2 pi) cos^e; ``"solid_angle"``:
        sqrt((n_u+1)(n_v+1))/(2 pi) cos^e.
        """
        check_normalisation(normalisation)
        hv = as_unit_vectors(h)
        shift = 2.0 if normalisation == "area" else 1.0
        c = np.sqrt((self.nu + shift) * (self.nv + shift)) / (2.0 * np.pi)
        mu = np.clip(hv[..., 2], 0.0, 1.0)
        return np.where(hv[..., 2] > 0.0, c * mu ** self.exponent(hv), 0.0)

    def pdf(self, h: ArrayLike) -> FloatArray:
        """Return the per-solid-angle density [1/sr] of :meth:`sample`."""
        return self.evaluate(h, "solid_angle")

    def sample_azimuth(self, u: ArrayLike) -> FloatArray:
        """Map ``u`` in [0, 1) monotonically to phi [rad] in [0, 2 pi) with the sampler's marginal."""
        uu = np.asarray(u, dtype=np.float64)
        q = np.floor(4.0 * uu)
        t = 4.0 * uu - q
        # Within a quadrant the paper's map; odd quadrants run it backwards so
        # that the whole map is monotone (stratification survives).
        t = np.where(np.mod(q, 2.0) == 1.0, 1.0 - t, t)
        base = np.arctan(self._k() * np.tan(0.5 * np.pi * t))
        return np.select(
            [q == 0.0, q == 1.0, q == 2.0],
            [base, np.pi - base, np.pi + base],
            2.0 * np.pi - base,
        )

    def sample(self, u: ArrayLike) -> FloatArray:
        """Map ``u`` (..., 2) in [0, 1) to unit normals (..., 3) with density :meth:`pdf`.

        ``u[..., 1]`` picks the azimuth, ``u[..., 0]`` the polar angle via
        cos theta = (1 - u0)^(1/(e + 1)).
        """
        uu = as_uniform_pairs(u)
        phi = self.sample_azimuth(uu[..., 1])
        e = self.nu * np.cos(phi) ** 2 + self.nv * np.sin(phi) ** 2
        mu = (1.0 - uu[..., 0]) ** (1.0 / (e + 1.0))
        return directions_from_angles(mu, phi)

    def cdf_cos_theta(self, mu: ArrayLike) -> FloatArray:
        """Return P(cos theta <= mu) for mu in [0, 1] (1D Gauss-Legendre over phi)."""
        m = np.clip(np.asarray(mu, dtype=np.float64), 0.0, 1.0)
        phi = _PHI_NODES
        e = self.nu * np.cos(phi) ** 2 + self.nv * np.sin(phi) ** 2
        # marginal of phi on [0, pi/2], normalised there: sqrt((nu+1)(nv+1))/(e+1) * 2/pi
        w = _PHI_WEIGHTS * np.sqrt((self.nu + 1.0) * (self.nv + 1.0)) / (e + 1.0) * (2.0 / np.pi)
        return np.asarray(np.tensordot(m[..., None] ** (e + 1.0), w, axes=([-1], [0])), dtype=np.float64)

    def cdf_phi_folded(self, phi: ArrayLike) -> FloatArray:
        """Return P(phi' <= phi) for the folded azimuth: (2/pi) atan(tan(phi) / k), k = sqrt((n_u+1)/(n_v+1))."""
        p = fold_azimuth(phi)
        with np.errstate(divide="ignore"):
            out = (2.0 / np.pi) * np.arctan2(np.sin(p), self._k() * np.cos(p))
        return np.clip(out, 0.0, 1.0)
