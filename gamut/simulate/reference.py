"""References the simulator must agree with (DESIGN section 6).

* :func:`analytic_table`: the bin-averaged table of a :class:`Material` on a
  flat surface, by quadrature over equal-area sub-cells of each bin (plus its
  delta part in the mirror bin);
* :func:`mitsuba_bsdf_table`: the same for any Mitsuba BSDF (e.g.
  ``roughconductor`` with a Beckmann distribution), evaluated with Mitsuba's
  own ``BSDF.eval``;
* :func:`random_cosine_heightfield`: a periodic surface with Gaussian slope
  statistics of a chosen Beckmann roughness, as a sum of random cosines
  (a Gaussian random process, as in [Heitz2014]_), the
  microgeometry whose mirror BRDF is the Beckmann microfacet BRDF.

References
----------
.. [Heitz2014] E. Heitz, "Understanding the masking-shadowing function in
   microfacet-based BRDFs", JCGT 3(2), 2014: a Gaussian height process (here
   a sum of random-phase cosines) has Beckmann slopes, and Smith masking is
   exact for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.materials import Material


def analytic_table(material: Material, wi_dir: FloatArray, grid: HemisphereGrid, sub: int = 4) -> FloatArray:
    """Bin-averaged BRDF (n_wi, n_wo) [1/sr] of ``material`` on a flat surface (``sub x sub`` points per bin)."""
    wo = grid.subcell_directions(sub)
    rows = []
    for w in np.atleast_2d(wi_dir):
        row = grid.bin_average(material.eval(np.broadcast_to(w, wo.shape), wo), sub)
        k = int(grid.bin_index(np.array([-w[0], -w[1], w[2]])))
        row[k] += float(material.delta_reflectance(np.asarray(w[2]))) / grid.projected_solid_angle[k]
        rows.append(row)
    return np.stack(rows)


def mitsuba_bsdf_table(bsdf: dict[str, Any], wi_dir: FloatArray, grid: HemisphereGrid, sub: int = 4) -> FloatArray:
    """Bin-averaged BRDF (n_wi, n_wo) [1/sr] of a Mitsuba BSDF given as a ``load_dict`` dictionary.

    ``BSDF.eval`` returns ``f cos theta_o``; the first colour channel is used.
    Delta BSDFs evaluate to zero and are not supported.
    """
    from gamut.simulate.backend import load_mitsuba

    mi = load_mitsuba()
    b = mi.load_dict(bsdf)
    wo = grid.subcell_directions(sub).reshape(-1, 3)
    rows = []
    for w in np.atleast_2d(wi_dir):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(float(w[0]), float(w[1]), float(w[2]))
        si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
        ctx = mi.BSDFContext()
        v = b.eval(ctx, si, mi.Vector3f(*[mi.Float(np.ascontiguousarray(wo[:, k], dtype=np.float32)) for k in range(3)]))
        fcos = np.asarray(v[0], dtype=float).reshape(grid.size, sub * sub)
        rows.append(fcos.sum(axis=1) * (grid.solid_angle / (sub * sub)) / grid.projected_solid_angle)
    return np.stack(rows)


def random_cosine_heightfield(alpha: float, n: int = 512, k_min: float = 12.0, k_max: float = 32.0, seed: int = 0) -> FloatArray:
    """Return a periodic ``n x n`` height field (pitch 1) whose facet slopes are Gaussian with Beckmann roughness ``alpha``.

    ``h(x) = sum_k cos(2 pi k . x / n + phi_k)`` over every integer frequency
    vector ``k`` (one of each pair ``+-k``) with ``k_min <= |k| <= k_max``
    cycles per tile, with independent uniform phases: a sum of random-phase
    cosines, periodic on the tile, whose second moments are exactly isotropic
    (the set of frequencies is symmetric under 90-degree rotations). Many
    wavelengths fit in the tile, so its slope histogram is close to the
    Gaussian of the ensemble. The field is scaled so that the mean square
    slope of the triangulated surface (two triangles a grid square, as
    :func:`~gamut.simulate.geometry.heightfield_tile` builds it) is exactly
    ``alpha^2 / 2`` per axis, the Beckmann slope variance.

    Parameters
    ----------
    alpha : float
        Beckmann roughness, in (0, 1].
    n : int
        Grid samples per side; ``n / k_max`` samples a shortest wavelength (>= 12 advised).
    k_min, k_max : float [cycles per tile]
    seed : int
    """
    if not (0.0 < alpha <= 1.0):
        raise InvalidParameterError("alpha", f"must be in (0, 1], got {alpha!r}")
    if not (1.0 <= k_min < k_max <= n / 4):
        raise InvalidParameterError("k_max", f"need 1 <= k_min < k_max <= n / 4, got {k_min}, {k_max}, n={n}")
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(n, 1.0 / n)
    kx, ky = np.meshgrid(f, f)  # rows are y
    r = np.hypot(kx, ky)
    half = (kx > 0) | ((kx == 0) & (ky > 0))
    modes = half & (r >= k_min) & (r <= k_max)
    spec = np.zeros((n, n), complex)
    spec[modes] = np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, int(modes.sum())))
    h = np.real(np.fft.ifft2(spec)) * n * n
    # slopes of the two triangles per square (see heightfield_tile): lower (q, q+1, q+w+1), upper (q, q+w+1, q+w)
    hx1 = np.roll(h, -1, axis=1) - h
    hy1 = np.roll(np.roll(h, -1, axis=0), -1, axis=1) - np.roll(h, -1, axis=1)
    hy2 = np.roll(h, -1, axis=0) - h
    hx2 = np.roll(np.roll(h, -1, axis=0), -1, axis=1) - np.roll(h, -1, axis=0)
    ms = (np.mean(hx1**2) + np.mean(hy1**2) + np.mean(hx2**2) + np.mean(hy2**2)) / 4.0
    return np.asarray(h * (alpha / np.sqrt(2.0 * ms)))
