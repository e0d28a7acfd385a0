"""The smooth dome whose Gauss map follows an NDF: the Minkowski solver's start.

For a convex surface, the area whose normals fall in a solid angle dw is
dw / K (K the Gauss curvature). Equal-area facets with normals of density
p(h) per solid angle approximate the smooth surface with 1/K = p(h). For a
surface of revolution, with theta the normal's polar angle, r(theta) the
distance from the axis and z(theta) the height of the point with that normal,
the principal radii are R1 = dr/dtheta / cos(theta) and R2 = r / sin(theta),
so R1 R2 = p gives

    r^2(theta) = 2 integral_0^theta p sin cos dtheta',
    dz/dtheta  = -(dr/dtheta) tan(theta) = -p sin^2(theta) / r,

and the support number of the facet with normal n is h = r sin(theta) +
z cos(theta). For Blinn-Phong, p = (m+1)/(2 pi) cos^m and
r^2 = (m+1) / (pi (m+2)) (1 - cos^(m+2) theta) in closed form; z needs a 1D
quadrature.

Ashikhmin-Shirley lobes are, for large exponents, the Blinn-Phong lobe of
exponent m0 = sqrt((n_u+1)(n_v+1)) - 1 stretched in slope space by
sqrt((n_u+1)/(m0+1)) along x and sqrt((n_v+1)/(m0+1)) along y. Stretching a
body by L = diag(s_x, s_y, 1) maps its support function to
h_LK(u) = h_K(L^T u), which gives the anisotropic start. It is only a start:
the Minkowski solver makes the areas exact; a good start takes it from about
100 Newton iterations (all-equal offsets) to about 7 at 1000 facets.
"""

from __future__ import annotations

import numpy as np

from gamut.ndf import NDF
from gamut.ndf.base import FloatArray

_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


def _profile(theta: FloatArray, m: float) -> tuple[FloatArray, FloatArray]:
    """Return r(theta) and z(theta) of the Blinn-Phong dome of revolution (z(0) = 0)."""
    t = 0.5 * theta[:, None] * (_GL_X + 1.0)
    w = 0.5 * theta[:, None] * _GL_W
    c = (m + 1.0) / (np.pi * (m + 2.0))
    p = (m + 1.0) / (2.0 * np.pi) * np.cos(t) ** m
    r_t = np.sqrt(np.clip(c * (1.0 - np.cos(t) ** (m + 2.0)), 1e-300, None))
    z = -(w * p * np.sin(t) ** 2 / r_t).sum(axis=1)
    r = np.sqrt(np.clip(c * (1.0 - np.cos(theta) ** (m + 2.0)), 0.0, None))
    return r, z


def affine_blinn_phong(ndf: NDF) -> tuple[float, float, float]:
    """Return (m0, s_x, s_y): the Blinn-Phong exponent and slope-space stretch approximating ``ndf``."""
    params = ndf.params()
    if "m" in params:
        return params["m"], 1.0, 1.0
    nu, nv = params["nu"], params["nv"]
    m1 = float(np.sqrt((nu + 1.0) * (nv + 1.0)))
    return m1 - 1.0, float(np.sqrt((nu + 1.0) / m1)), float(np.sqrt((nv + 1.0) / m1))


def smooth_dome_offsets(normals: FloatArray, ndf: NDF) -> tuple[FloatArray, float]:
    """Return support numbers of the smooth dome for facet normals (N, 3), and the base's.

    The origin is put halfway up the dome's axis, so that it lies strictly
    inside the polytope these offsets define.

    Returns
    -------
    offsets : (N,) float [arbitrary length unit]
    base_offset : float
        Support number of the base face, normal (0, 0, -1).
    """
    m0, sx, sy = affine_blinn_phong(ndf)
    lt = normals * np.array([sx, sy, 1.0])
    scale = np.linalg.norm(lt, axis=1)
    u = lt / scale[:, None]
    theta = np.arccos(np.clip(u[:, 2], -1.0, 1.0))
    r, z = _profile(theta, m0)
    h = scale * (r * np.sin(theta) + z * np.cos(theta))
    _, zb = _profile(np.array([0.5 * np.pi]), m0)
    depth = -float(zb[0])
    # move the origin from the apex to (0, 0, -depth / 2)
    return h + 0.5 * depth * normals[:, 2], 0.5 * depth
