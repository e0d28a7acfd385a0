r"""RGL material database files, ``.bsdf`` (Dupuy and Jakob 2018).

The container is a tensor file (:mod:`gamut.io.tensor_file`).

The ``.bsdf`` material (RGB variant) has the fields ``theta_i`` (n_theta) and
``phi_i`` (n_phi) [rad], the incidence grid; ``ndf`` (rows, cols) the
microfacet NDF D(m) and ``sigma`` (rows, cols) the projected area sigma(wi) =
integral of D(m) max(0, wi.m) dm, both on the unit square of
:func:`theta_to_u` / :func:`phi_to_u`; ``vndf`` (n_phi, n_theta, rows, cols)
the visible NDF as a density on the unit square of the half vector;
``luminance`` (n_phi, n_theta, n, n) and ``rgb`` (n_phi, n_theta, 3, n, n) the
measured values on a regular n x n grid of the *warped* square; ``jacobian``
(1,) uint8 and ``description`` (bytes) uint8.

Evaluation (Dupuy and Jakob 2018; as in Mitsuba 3's
``measured`` plugin, ``src/bsdfs/measured.cpp``), for wi, wo above the horizon:

1. Symmetry: with r = round(2 pi / (phi_i[-1] - phi_i[0])) = 2 the material is
   assumed invariant under a half turn, (x, y) -> (-x, -y), and a pair with
   wi.y >= 0 is turned so that wi.y < 0; with r = 4 under both mirrors, and x, y
   are each made negative. A file with at most two phi_i values is isotropic.
2. ``m = normalize(wi + wo)``; u_wi = (theta_to_u(theta_i), phi_to_u(phi_i)),
   u_m = (theta_to_u(theta_m), phi_to_u(phi_m)), phi_m - phi_i in place of phi_m
   for an isotropic file, the second coordinate wrapped into [0, 1); with
   theta_to_u(t) = sqrt(2 t / pi) and phi_to_u(p) = (p + pi) / (2 pi).
3. The VNDF warp is inverted: ``s = vndf.invert(u_m | phi_i, theta_i)`` is the
   pair (conditional CDF along the first coordinate, marginal CDF along the
   second) of the bilinear interpolant of the ``vndf`` slice, normalised;
   between the tabulated (phi_i, theta_i) the data and the CDFs are
   interpolated linearly (Mitsuba's ``Marginal2D<Float, 2, true>``).
4. ``rgb`` is bilinearly interpolated at s (and linearly in phi_i, theta_i):
   R(s). Mitsuba's ``eval`` returns the cosine-weighted BRDF
   f(wi, wo) cos theta_o = R(s) D(m) / (4 sigma(wi)) when ``jacobian`` is set
   (D and sigma bilinear in their tables at u_m and u_wi), else R(s); the
   stored values are f cos theta_o / p(wo), p(wo) = D(m) / (4 sigma(wi)) the
   density of wo when m is drawn from the visible NDF (Heitz and d'Eon 2014),
   which is what makes them smooth.

Notes
-----
:meth:`RGLBSDF.evaluate` returns f [1/sr], i.e. Mitsuba's value divided by
cos theta_o (DESIGN section 3). The paper's rows/columns: the first unit-square
coordinate (columns, fastest axis) is theta, the second (rows) phi. Mitsuba
computes in float32; we compute in float64 from the stored float32 tables.
Only the RGB variant is read: a spectral file (``spectra`` and ``wavelengths``,
no ``rgb``) raises :class:`FormatError`.

References
----------
Dupuy2018 (BIBLIOGRAPHY.bib): J. Dupuy, W. Jakob, "An adaptive parameterization
for efficient material acquisition and rendering", ACM TOG 37(6), 2018.
HeitzDEon2014: E. Heitz, E. d'Eon, "Importance sampling microfacet-based BSDFs
using the distribution of visible normals", EGSR 2014.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.io.brdf_zarr import FormatError
from gamut.io.merl import BRDFCallable, direction_pairs, rgb_luminance
from gamut.io.tensor_file import tensor_file_from_bytes, write_tensor_file
from gamut.ndf.base import FloatArray

# --- the unit-square parameterisation ----------------------------------------------------------------------------

def theta_to_u(theta: ArrayLike) -> FloatArray:
    """Return the unit-square coordinate sqrt(2 theta / pi) of polar angles theta [rad] in [0, pi/2]."""
    return np.sqrt(np.clip(np.asarray(theta, dtype=np.float64), 0.0, None) * (2.0 / np.pi))


def u_to_theta(u: ArrayLike) -> FloatArray:
    """Return the polar angle [rad] u^2 pi / 2 of unit-square coordinates u in [0, 1] (inverse of :func:`theta_to_u`)."""
    return np.square(np.asarray(u, dtype=np.float64)) * (0.5 * np.pi)


def phi_to_u(phi: ArrayLike) -> FloatArray:
    """Return the unit-square coordinate (phi + pi) / (2 pi) of azimuths phi [rad] in [-pi, pi]."""
    return (np.asarray(phi, dtype=np.float64) + np.pi) / (2.0 * np.pi)


def u_to_phi(u: ArrayLike) -> FloatArray:
    """Return the azimuth [rad] (2 u - 1) pi of unit-square coordinates u (inverse of :func:`phi_to_u`)."""
    return (2.0 * np.asarray(u, dtype=np.float64) - 1.0) * np.pi


def _elevation(d: FloatArray) -> FloatArray:
    """Polar angle [rad] of unit vectors (n, 3), as 2 asin(|d - z| / 2) (accurate near the pole)."""
    dist = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (d[:, 2] - 1.0) ** 2)
    return 2.0 * np.arcsin(np.clip(0.5 * dist, 0.0, 1.0))


class _Warp2D:
    """A bilinear density on [0, 1]^2 sampled at (rows, cols) vertices, linear in extra parameters.

    The continuous marginal/conditional warp of Mitsuba 3's ``Marginal2D``
    (``include/mitsuba/core/distr_2d.h``), vectorised: ``data`` has shape
    (*param_sizes, rows, cols); the first unit-square coordinate runs along
    columns. With ``warp`` False only :meth:`eval` (plain interpolation of the
    unnormalised data) is available.
    """

    def __init__(self, data: FloatArray, param_values: Sequence[FloatArray] = (), *, warp: bool = False) -> None:
        self.params = [np.asarray(p, dtype=np.float64) for p in param_values]
        self.size = np.array(data.shape[-2:][::-1])  # (cols, rows) = (x, y)
        if np.any(self.size < 2):
            raise FormatError(f"a 2D table needs at least 2 x 2 vertices, got shape {data.shape}")
        d = np.asarray(data, dtype=np.float64)
        if warp:
            ccdf = np.zeros_like(d)
            ccdf[..., 1:] = np.cumsum(0.5 * (d[..., 1:] + d[..., :-1]), axis=-1)
            rows = ccdf[..., -1]
            mcdf = np.zeros_like(rows)
            mcdf[..., 1:] = np.cumsum(0.5 * (rows[..., 1:] + rows[..., :-1]), axis=-1)
            total = mcdf[..., -1:]
            if not np.all(np.isfinite(total) & (total > 0)):
                raise FormatError("a density slice (vndf) integrates to zero or less; the file is damaged")
            d, ccdf, mcdf = d / total[..., None], ccdf / total[..., None], mcdf / total
            self.ccdf, self.mcdf = ccdf, mcdf
        self.data = d

    def _corners(self, params: Sequence[FloatArray]) -> list[tuple[FloatArray, tuple[np.ndarray, ...]]]:
        corners: list[tuple[FloatArray, tuple[np.ndarray, ...]]] = [(np.ones(len(params[0]) if params else 1), ())]
        for values, x in zip(self.params, params, strict=True):
            n = len(values)
            if n == 1:
                idx = np.zeros(len(x), dtype=np.intp)
                corners = [(w, (*i, idx)) for w, i in corners]
                continue
            idx = np.clip(np.searchsorted(values, x, side="left") - 1, 0, n - 2)
            w1 = np.clip((x - values[idx]) / (values[idx + 1] - values[idx]), 0.0, 1.0)
            corners = [c for w, i in corners for c in ((w * (1.0 - w1), (*i, idx)), (w * w1, (*i, idx + 1)))]
        return corners

    @staticmethod
    def _lookup(table: FloatArray, corners: list[tuple[FloatArray, tuple[np.ndarray, ...]]], *rest: np.ndarray) -> FloatArray:
        """Sum of weight x table[param indices, *rest] over the corners; param arrays (n,) against rest (n,) or (n, k)."""
        extra = (1,) * (max(np.ndim(r) for r in rest) - 1)
        out = np.zeros(np.broadcast(*rest).shape)
        for w, i in corners:
            out = out + w.reshape(w.shape + extra) * table[(*(j.reshape(j.shape + extra) for j in i), *rest)]
        return out

    def _cell(self, pos: FloatArray) -> tuple[np.ndarray, np.ndarray, FloatArray, FloatArray]:
        p = np.clip(pos, 0.0, 1.0) * (self.size - 1)
        cell = np.minimum(p.astype(np.intp), self.size - 2)
        frac = p - cell
        return cell[:, 0], cell[:, 1], frac[:, 0], frac[:, 1]

    def eval(self, pos: FloatArray, params: Sequence[FloatArray] = ()) -> FloatArray:
        """Bilinear interpolation of the data at ``pos`` (n, 2), times (cols-1)(rows-1) for a normalised warp."""
        c = self._corners(params)
        px, py, fx, fy = self._cell(pos)
        v = [self._lookup(self.data, c, py + dy, px + dx) for dy in (0, 1) for dx in (0, 1)]
        out = (1 - fy) * ((1 - fx) * v[0] + fx * v[1]) + fy * ((1 - fx) * v[2] + fx * v[3])
        return out * float(np.prod(self.size - 1)) if hasattr(self, "mcdf") else out

    def invert(self, u: FloatArray, params: Sequence[FloatArray] = ()) -> FloatArray:
        """Map points ``u`` (n, 2) of the square to their (conditional, marginal) CDF values (n, 2)."""
        c = self._corners(params)
        px, py, fx, fy = self._cell(u)
        v00, v10 = self._lookup(self.data, c, py, px), self._lookup(self.data, c, py, px + 1)
        v01, v11 = self._lookup(self.data, c, py + 1, px), self._lookup(self.data, c, py + 1, px + 1)
        c0, c1 = (1 - fy) * v00 + fy * v01, (1 - fy) * v10 + fy * v11
        sx = fx * (c0 + 0.5 * fx * (c1 - c0))
        sx += (1 - fy) * self._lookup(self.ccdf, c, py, px) + fy * self._lookup(self.ccdf, c, py + 1, px)
        last = np.full_like(px, self.size[0] - 1)
        r0, r1 = self._lookup(self.ccdf, c, py, last), self._lookup(self.ccdf, c, py + 1, last)
        row = (1 - fy) * r0 + fy * r1
        sx = np.divide(sx, row, out=np.zeros_like(sx), where=row > 0)
        sy = fy * (r0 + 0.5 * fy * (r1 - r0)) + self._lookup(self.mcdf, c, py)
        return np.stack([sx, sy], axis=-1)

    def sample(self, s: FloatArray, params: Sequence[FloatArray] = ()) -> FloatArray:
        """Map uniform points ``s`` (n, 2) to points of the square distributed as the density (inverse of :meth:`invert`)."""
        c = self._corners(params)
        nx, ny = int(self.size[0]), int(self.size[1])
        eps = np.finfo(np.float64).eps
        sx, sy = np.clip(s[:, 0], eps, 1 - eps), np.clip(s[:, 1], eps, 1 - eps)
        n = len(sx)
        rows = np.arange(ny)[None, :]
        marg = self._lookup(self.mcdf, c, rows)  # (n, ny)
        row = np.clip(np.sum(marg < sy[:, None], axis=1) - 1, 0, ny - 2)
        sy = sy - marg[np.arange(n), row]
        last = np.full(n, nx - 1)
        r0, r1 = self._lookup(self.ccdf, c, row, last), self._lookup(self.ccdf, c, row + 1, last)
        ty = _solve_linear_density(r0, r1, sy)
        sx = sx * ((1 - ty) * r0 + ty * r1)
        cols = np.arange(nx)[None, :]
        cond = (1 - ty)[:, None] * self._lookup(self.ccdf, c, row[:, None], cols) \
            + ty[:, None] * self._lookup(self.ccdf, c, row[:, None] + 1, cols)
        col = np.clip(np.sum(cond < sx[:, None], axis=1) - 1, 0, nx - 2)
        sx = sx - cond[np.arange(n), col]
        v00, v10 = self._lookup(self.data, c, row, col), self._lookup(self.data, c, row, col + 1)
        v01, v11 = self._lookup(self.data, c, row + 1, col), self._lookup(self.data, c, row + 1, col + 1)
        tx = _solve_linear_density((1 - ty) * v00 + ty * v01, (1 - ty) * v10 + ty * v11, sx)
        return np.stack([(col + tx) / (nx - 1), (row + ty) / (ny - 1)], axis=-1)


def _solve_linear_density(a: FloatArray, b: FloatArray, s: FloatArray) -> FloatArray:
    """Solve a t + (b - a) t^2 / 2 = s for t in [0, 1] (inverse CDF of a density linear from a to b on [0, 1]).

    The root is written 2 s / (a + sqrt(a^2 + 2 s (b - a))), exact and stable for b close to a;
    Mitsuba switches to 2 s / (a + b) when |a - b| < 1e-4 (a + b), an approximation we avoid.
    """
    den = a + np.sqrt(np.clip(a * a + 2.0 * s * (b - a), 0.0, None))
    t = np.divide(2.0 * s, den, out=np.zeros_like(s), where=den > 0)
    return np.clip(t, 0.0, 1.0)


# --- the material ------------------------------------------------------------------------------------------------

_REQUIRED = ("theta_i", "phi_i", "ndf", "sigma", "vndf", "luminance", "rgb", "jacobian", "description")


@dataclass(frozen=True, eq=False)
class RGLBSDF:
    """An RGL measured material (RGB variant), evaluated as Dupuy and Jakob 2018 (see the module docstring).

    Attributes
    ----------
    theta_i : ndarray (n_theta,) [rad]
        Incidence polar angles of the tables, increasing.
    phi_i : ndarray (n_phi,) [rad]
        Incidence azimuths, increasing; one or two values: isotropic.
    ndf, sigma : ndarray (rows, cols)
        D(m) [1/sr] and sigma(wi) [1] on the unit square (columns: theta, rows: phi).
    vndf : ndarray (n_phi, n_theta, rows, cols)
        Visible-NDF density of u_m per incidence (any positive scale).
    luminance_table : ndarray (n_phi, n_theta, n, n)
        The ``luminance`` field: luminance of ``rgb``, the density Mitsuba samples with (not used by :meth:`evaluate`).
    rgb : ndarray (n_phi, n_theta, 3, n, n)
        The stored values R on the warped square.
    jacobian : bool
        Whether f cos theta_o = R D(m) / (4 sigma(wi)) (True) or = R (False).
    description : str
        The file's description text.
    """

    theta_i: FloatArray
    phi_i: FloatArray
    ndf: FloatArray
    sigma: FloatArray
    vndf: FloatArray
    luminance_table: FloatArray
    rgb: FloatArray
    jacobian: bool = True
    description: str = ""
    _vndf_warp: _Warp2D = field(init=False, repr=False)
    _ndf_interp: _Warp2D = field(init=False, repr=False)
    _sigma_interp: _Warp2D = field(init=False, repr=False)
    _rgb_interp: tuple[_Warp2D, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        params = (self.phi_i, self.theta_i)
        object.__setattr__(self, "_vndf_warp", _Warp2D(self.vndf, params, warp=True))
        object.__setattr__(self, "_ndf_interp", _Warp2D(self.ndf))
        object.__setattr__(self, "_sigma_interp", _Warp2D(self.sigma))
        object.__setattr__(self, "_rgb_interp", tuple(_Warp2D(self.rgb[:, :, k], params) for k in range(3)))

    @property
    def isotropic(self) -> bool:
        """True for at most two phi_i values (Mitsuba's rule): the tables depend on phi_m - phi_i only."""
        return len(self.phi_i) <= 2

    @property
    def reduction(self) -> int:
        """Azimuthal symmetry order r = round(2 pi / (phi_i[-1] - phi_i[0])): 1 none, 2 half turn, 4 two mirrors."""
        if self.isotropic:
            return 1
        return int(np.rint(2.0 * np.pi / (self.phi_i[-1] - self.phi_i[0])))

    def _coordinates(self, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, list[FloatArray]]:
        """Return (u_wi, u_m, [phi_i, theta_i]) of direction pairs already folded by the symmetry."""
        s = a + b
        m = s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), 1e-300)
        theta_i, phi_i = _elevation(a), np.arctan2(a[:, 1], a[:, 0])
        theta_m, phi_m = _elevation(m), np.arctan2(m[:, 1], m[:, 0])
        u_wi = np.stack([theta_to_u(theta_i), phi_to_u(phi_i)], axis=-1)
        um_y = phi_to_u(phi_m - phi_i if self.isotropic else phi_m)
        u_m = np.stack([theta_to_u(theta_m), um_y - np.floor(um_y)], axis=-1)
        return u_wi, u_m, [phi_i, theta_i]

    def _fold(self, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
        r = self.reduction
        if r < 2:
            return a, b
        sy = a[:, 1]
        sx = a[:, 0] if r == 4 else sy
        a, b = a.copy(), b.copy()
        for v in (a, b):  # make the sign negative where the sign source is >= 0 (Mitsuba's mulsign_neg)
            v[:, 0] = np.where(np.signbit(sx), v[:, 0], -v[:, 0])
            v[:, 1] = np.where(np.signbit(sy), v[:, 1], -v[:, 1])
        return a, b

    def f_cos(self, wi: ArrayLike, wo: ArrayLike) -> FloatArray:
        """Return f(wi, wo) cos theta_o [1/sr], shape (n, 3): what Mitsuba's ``measured`` plugin returns.

        Parameters
        ----------
        wi, wo : array_like (n, 3) or (3,)
            Unit vectors in the local frame (DESIGN section 3), ``wi`` toward
            the light (the table's incidence direction), ``wo`` toward the viewer.

        Returns
        -------
        ndarray (n, 3) [1/sr]
            0 where either direction is at or below the horizon, or not a direction (zero length, NaN).
        """
        a, b = direction_pairs(wi, wo)
        above = (a[:, 2] > 0) & (b[:, 2] > 0)  # False for NaN (a zero-length direction)
        normal = np.array([0.0, 0.0, 1.0])
        a, b = np.where(above[:, None], a, normal), np.where(above[:, None], b, normal)  # table indices stay in range
        a, b = self._fold(a, b)
        u_wi, u_m, params = self._coordinates(a, b)
        s = self._vndf_warp.invert(u_m, params)
        out = np.stack([w.eval(s, params) for w in self._rgb_interp], axis=-1)
        if self.jacobian:
            out *= (self._ndf_interp.eval(u_m) / (4.0 * self._sigma_interp.eval(u_wi)))[:, None]
        return np.where(above[:, None], out, 0.0)

    def evaluate(self, wi: ArrayLike, wo: ArrayLike) -> FloatArray:
        """Return the RGB BRDF f(wi, wo) [1/sr], shape (n, 3), not multiplied by any cosine.

        Parameters
        ----------
        wi, wo : array_like (n, 3) or (3,)
            Unit vectors in the local frame (DESIGN section 3), ``wi`` toward
            the light, ``wo`` toward the viewer.

        Returns
        -------
        ndarray (n, 3) [1/sr]
            :meth:`f_cos` divided by cos theta_o; 0 where either direction is at
            or below the horizon. The tables are indexed by ``wi``, so
            reciprocity holds only as far as the measurement (or the written
            BRDF) is reciprocal.
        """
        a, b = direction_pairs(wi, wo)
        cos_o = np.where(b[:, 2] > 0, b[:, 2], 1.0)
        return self.f_cos(a, b) / cos_o[:, None]

    def luminance(self, wi: ArrayLike, wo: ArrayLike) -> FloatArray:
        """Return the luminance BRDF [1/sr], shape (n,), Rec. 709 weights (:func:`gamut.io.merl.rgb_luminance`)."""
        return rgb_luminance(self.evaluate(wi, wo))


#: Largest magnitude accepted for the stored values R (``rgb``) [1] and the NDF D(m) (``ndf``) [1/sr] of an RGL
#: file (see :func:`rgl_bsdf_from_bytes`).
MAX_RGL_VALUE = 1e5


def rgl_bsdf_from_bytes(data: bytes, *, name: str = "") -> RGLBSDF:
    """Read an RGL ``.bsdf`` material (RGB variant) held in memory.

    Parameters
    ----------
    data : bytes
        The whole tensor file.
    name : str
        What to call the file in error messages (its path or an upload's filename).

    Returns
    -------
    RGLBSDF

    Raises
    ------
    FormatError
        If the bytes are not a tensor file (:func:`~gamut.io.tensor_file.tensor_file_from_bytes`),
        lack a field, or the shapes do not agree as Mitsuba's ``measured``
        plugin requires (checked: ranks, ``vndf``/``luminance``/``rgb`` leading
        axes = (n_phi, n_theta), ``rgb`` (..., 3, n, n) with ``luminance``
        (..., n, n), ``jacobian`` one value); if an axis is empty (at least one
        ``theta_i`` and one ``phi_i``, 2 x 2 vertices for every 2D table);
        if the incidence angles do not increase or lie outside theta_i in
        [0, pi/2], phi_i in [-pi, pi]; or if a value is out of range (below).
        Floating fields of any float dtype are accepted (Mitsuba insists on
        float32).

    Notes
    -----
    Value ranges: every floating field must be finite; ``ndf``, ``sigma`` and
    ``vndf`` are densities and must be >= 0, and ``sigma`` > 0 (it is at
    least cos theta_i for any NDF, Heitz 2014, and positive at grazing
    incidence for any NDF that is not a delta); every ``vndf`` slice must
    integrate to a positive value. ``rgb`` and ``ndf`` are refused above
    :data:`MAX_RGL_VALUE` = 1e5 in magnitude: R = f cos theta_o / p(wo) is an
    albedo-like ratio (its mean under p is the albedo, <= 1), and D(m) =
    1e5 1/sr is the peak of a GGX NDF with alpha = 0.0018, far sharper than
    any measured material of the database; larger values are corrupt data,
    and would only make the matcher slow.
    """
    label = name or "the RGL file"
    t = tensor_file_from_bytes(data, name=label)
    if "rgb" not in t and "spectra" in t:
        raise FormatError(f"{label} is a spectral RGL file (fields 'spectra', 'wavelengths'); this reader takes the RGB "
                          "variant of the material (field 'rgb')")
    missing = [k for k in _REQUIRED if k not in t]
    if missing:
        raise FormatError(f"{label} lacks the field(s) {missing} of an RGL .bsdf material; it has {sorted(t)}")

    def floats(field: str, rank: int) -> FloatArray:
        a = t[field]
        if a.ndim != rank or a.dtype.kind != "f":
            raise FormatError(f"{label}: field {field!r} is {a.dtype} with shape {a.shape}; expected a rank-{rank} "
                              "float array")
        if a.size == 0:
            raise FormatError(f"{label}: field {field!r} has shape {a.shape}: an empty axis; every axis of an RGL "
                              "material needs at least one value")
        with np.errstate(invalid="ignore"):  # a signalling NaN in damaged bytes raises FE_INVALID when widened
            a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise FormatError(f"{label}: field {field!r} holds {int(np.sum(~np.isfinite(a)))} non-finite values "
                              "(NaN or infinity)")
        return a

    theta_i, phi_i = floats("theta_i", 1), floats("phi_i", 1)
    ndf, sigma = floats("ndf", 2), floats("sigma", 2)
    vndf, lum, rgb = floats("vndf", 4), floats("luminance", 4), floats("rgb", 5)
    lead = (len(phi_i), len(theta_i))
    n = rgb.shape[3]
    tol = 1e-5  # the angles are float32
    checks = [
        (vndf.shape[:2] == lead, f"vndf has shape {vndf.shape}, expected (n_phi, n_theta) = {lead} first"),
        (lum.shape == (*lead, n, n), f"luminance has shape {lum.shape}, expected {(*lead, n, n)}"),
        (rgb.shape == (*lead, 3, n, n), f"rgb has shape {rgb.shape}, expected {(*lead, 3, n, n)}"),
        (min(ndf.shape + sigma.shape + vndf.shape[2:]) >= 2 and n >= 2,
         f"the 2D tables need at least 2 x 2 vertices: ndf {ndf.shape}, sigma {sigma.shape}, vndf {vndf.shape}, "
         f"rgb {rgb.shape}"),
        (t["jacobian"].shape == (1,) and t["jacobian"].dtype == np.uint8, "jacobian must be one uint8"),
        (t["description"].ndim == 1 and t["description"].dtype == np.uint8, "description must be a uint8 string"),
        (bool(np.all(np.diff(theta_i) > 0)) and bool(np.all(np.diff(phi_i) > 0)), "theta_i and phi_i must increase"),
        (theta_i[0] >= -tol and theta_i[-1] <= 0.5 * np.pi + tol,
         f"theta_i runs from {theta_i[0]:.6g} to {theta_i[-1]:.6g} rad; incidence polar angles lie in [0, pi/2]"),
        (phi_i[0] >= -np.pi - tol and phi_i[-1] <= np.pi + tol,
         f"phi_i runs from {phi_i[0]:.6g} to {phi_i[-1]:.6g} rad; azimuths lie in [-pi, pi]"),
        (bool(np.all(ndf >= 0)) and bool(np.all(vndf >= 0)), "ndf and vndf are densities and must be >= 0"),
        (bool(np.all(sigma > 0)), f"sigma (the projected area, >= cos theta_i) must be > 0; its minimum is "
                                  f"{np.min(sigma):.6g}"),
        (float(np.max(np.abs(rgb))) <= MAX_RGL_VALUE and float(np.max(ndf)) <= MAX_RGL_VALUE,
         f"rgb reaches {float(np.max(np.abs(rgb))):.6g} and ndf {float(np.max(ndf)):.6g} [1/sr]; values above "
         f"{MAX_RGL_VALUE:g} are not physical (R is albedo-like, <= 1 on average)"),
    ]
    for ok, message in checks:
        if not ok:
            raise FormatError(f"{label}: {message}")
    try:
        return RGLBSDF(theta_i, phi_i, ndf, sigma, vndf, lum, rgb, bool(t["jacobian"][0]),
                       t["description"].tobytes().decode("utf-8", errors="replace"))
    except FormatError as exc:
        raise FormatError(f"{label}: {exc}") from exc


def read_rgl_bsdf(path: str | os.PathLike[str]) -> RGLBSDF:
    """Read an RGL ``.bsdf`` material (RGB variant) from a file: :func:`rgl_bsdf_from_bytes` naming ``path``.

    Raises
    ------
    FormatError
        As :func:`rgl_bsdf_from_bytes`.
    OSError
        If the file cannot be read.
    """
    p = Path(path)
    return rgl_bsdf_from_bytes(p.read_bytes(), name=str(p))


# --- writing ----------------------------------------------------------------------------------------------------

def ggx_ndf(cos_theta: ArrayLike, alpha: float) -> FloatArray:
    """Return the isotropic GGX (Trowbridge-Reitz) NDF D(m) [1/sr], area-normalised (integral D cos dm = 1).

    D = alpha^2 / (pi (cos^2 theta (alpha^2 - 1) + 1)^2) (Walter et al. 2007,
    Eq. 33), 0 for cos theta <= 0; ``alpha`` > 0 the roughness.
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    d = alpha * alpha / (np.pi * (c * c * (alpha * alpha - 1.0) + 1.0) ** 2)
    return np.where(c > 0, d, 0.0)


def ggx_projected_area(cos_theta: ArrayLike, alpha: float) -> FloatArray:
    """Return sigma(w) = integral of D(m) max(0, w.m) dm [1] for GGX: (cos + sqrt(cos^2 + alpha^2 sin^2)) / 2.

    That is cos theta (1 + Lambda) with Smith's Lambda for GGX (Heitz 2014, JCGT 3(2),
    "Understanding the masking-shadowing function in microfacet-based BRDFs").
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    return 0.5 * (c + np.sqrt(c * c + alpha * alpha * (1.0 - c * c)))


def _directions(theta: FloatArray, phi: FloatArray) -> FloatArray:
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def write_rgl_bsdf(
    path: str | os.PathLike[str],
    f: BRDFCallable,
    *,
    alpha: float = 0.5,
    theta_i: ArrayLike | None = None,
    n_phi_i: int = 1,
    resolution: int = 32,
    vndf_resolution: int = 64,
    description: str = "written by gamut",
) -> Path:
    """Write an RGL ``.bsdf`` material (RGB variant, ``jacobian`` = 1) for a BRDF given as a function.

    The parameterisation is a GGX microfacet distribution of roughness
    ``alpha`` (:func:`ggx_ndf` as the ``ndf`` field, :func:`ggx_projected_area`
    as ``sigma``, its visible NDF D_wi(m) = max(0, wi.m) D(m) / sigma(wi) times
    the Jacobian 2 pi^2 u_theta sin theta_m of the unit square as ``vndf``).
    For each incidence the n x n vertices s of the warped square are mapped
    through the VNDF warp to a half vector m, wo = 2 (wi.m) m - wi, and the
    stored value is R = f(wi, wo) cos theta_o 4 sigma(wi) / D(m) (0 below the
    horizon), with D and sigma interpolated from the written tables exactly as
    :meth:`RGLBSDF.f_cos` does, so a read-back file reproduces f at the vertices.

    Parameters
    ----------
    path : path-like
        The output file (written atomically).
    f : callable
        ``f(wi, wo) -> (n, 3)`` RGB BRDF [1/sr] for unit vectors (n, 3) in the
        local frame (DESIGN section 3).
    alpha : float
        GGX roughness of the parameterisation, > 0; best near the lobe's width.
    theta_i : array_like, optional [rad]
        Increasing incidence polar angles in [0, pi/2); default 0 to 85 degrees
        in 5-degree steps.
    n_phi_i : int
        1: isotropic (phi_i = [0], tables in phi_m - phi_i); >= 3: that many
        azimuths from -pi to pi (anisotropic, no symmetry reduction).
    resolution : int
        n of the n x n ``rgb`` / ``luminance`` grids, >= 2.
    vndf_resolution : int
        Side of the ``ndf``, ``sigma`` and ``vndf`` grids, >= 2.
    description : str
        Stored as the ``description`` field.

    Returns
    -------
    Path
        ``path``.
    """
    if not alpha > 0:
        raise InvalidParameterError("alpha", f"must be > 0, got {alpha}")
    if n_phi_i == 2 or n_phi_i < 1:
        raise InvalidParameterError("n_phi_i", f"must be 1 (isotropic) or >= 3, got {n_phi_i}")
    if resolution < 2 or vndf_resolution < 2:
        raise InvalidParameterError("resolution", "the grids need at least 2 x 2 vertices")
    f32 = np.float32
    th = np.radians(np.arange(0.0, 86.0, 5.0)) if theta_i is None else np.asarray(theta_i, dtype=np.float64)
    if th.ndim != 1 or np.any(np.diff(th) <= 0) or th[0] < 0 or th[-1] >= 0.5 * np.pi:
        raise InvalidParameterError("theta_i", "must be increasing angles [rad] in [0, pi/2)")
    th = th.astype(f32).astype(np.float64)
    ph = (np.zeros(1) if n_phi_i == 1 else np.linspace(-np.pi, np.pi, n_phi_i)).astype(f32).astype(np.float64)

    g = np.linspace(0.0, 1.0, vndf_resolution)
    ux, uy = np.meshgrid(g, g)  # rows: phi coordinate, columns: theta coordinate
    ndf = ggx_ndf(np.cos(u_to_theta(ux)), alpha).astype(f32)
    sigma = ggx_projected_area(np.cos(u_to_theta(ux)), alpha).astype(f32)
    theta_m = u_to_theta(ux)
    vndf = np.empty((len(ph), len(th), vndf_resolution, vndf_resolution), dtype=f32)
    for p, phi in enumerate(ph):
        for k, theta in enumerate(th):
            wi = _directions(np.array(theta), np.array(phi))
            m = _directions(theta_m, u_to_phi(uy) + (phi if n_phi_i == 1 else 0.0))
            visible = np.maximum(m @ wi, 0.0) * ggx_ndf(m[..., 2], alpha) / ggx_projected_area(wi[2], alpha)
            vndf[p, k] = visible * 2.0 * np.pi**2 * ux * np.sin(theta_m)

    empty_rgb = np.zeros((len(ph), len(th), 3, resolution, resolution), dtype=f32)
    reader = RGLBSDF(th, ph, ndf.astype(np.float64), sigma.astype(np.float64), vndf.astype(np.float64),
                     empty_rgb[:, :, 0].astype(np.float64), empty_rgb.astype(np.float64), True, description)
    sg = np.linspace(0.0, 1.0, resolution)
    sx, sy = np.meshgrid(sg, sg)
    s = np.stack([sx.ravel(), sy.ravel()], axis=-1)
    rgb = np.empty_like(empty_rgb)
    for p, phi in enumerate(ph):
        for k, theta in enumerate(th):
            params = [np.full(len(s), phi), np.full(len(s), theta)]
            u_m = reader._vndf_warp.sample(s, params)
            m = _directions(u_to_theta(u_m[:, 0]), u_to_phi(u_m[:, 1]) + (phi if n_phi_i == 1 else 0.0))
            wi = np.broadcast_to(_directions(np.array(theta), np.array(phi)), m.shape)
            wo = 2.0 * np.sum(m * wi, axis=-1, keepdims=True) * m - wi
            wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
            up = wo[:, 2] > 0
            value = np.zeros((len(s), 3))
            if np.any(up):
                fv = np.asarray(f(np.ascontiguousarray(wi[up]), wo[up]), dtype=np.float64)
                if fv.shape != (int(up.sum()), 3) or not np.all(np.isfinite(fv)):
                    raise InvalidParameterError("f", f"must return finite (n, 3) RGB values, got shape {fv.shape}")
                u_wi, u_m2, _ = reader._coordinates(np.ascontiguousarray(wi[up]), wo[up])
                pdf = reader._ndf_interp.eval(u_m2) / (4.0 * reader._sigma_interp.eval(u_wi))
                value[up] = fv * (wo[up, 2] / pdf)[:, None]
            rgb[p, k] = value.T.reshape(3, resolution, resolution)
    luminance = np.clip(rgb_luminance(np.moveaxis(rgb, 2, -1)), 0.0, None).astype(f32)
    return write_tensor_file(path, {
        "description": np.frombuffer(description.encode("utf-8"), dtype=np.uint8),
        "jacobian": np.array([1], dtype=np.uint8),
        "theta_i": th.astype(f32), "phi_i": ph.astype(f32),
        "ndf": ndf, "sigma": sigma, "vndf": vndf, "luminance": luminance, "rgb": rgb,
    })


__all__ = [
    "MAX_RGL_VALUE", "RGLBSDF", "ggx_ndf", "ggx_projected_area", "phi_to_u", "read_rgl_bsdf", "rgl_bsdf_from_bytes",
    "theta_to_u", "u_to_phi", "u_to_theta", "write_rgl_bsdf",
]
