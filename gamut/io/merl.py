"""MERL BRDF database files, ``.binary`` (Matusik et al. 2003), read and written (DESIGN section 10).

Layout (little-endian): three int32 dimensions ``(90, 90, 180)`` = (theta_h,
theta_d, phi_d), then ``90 * 90 * 180 * 3`` float64 values, channel-planar (all
red, then green, then blue). Within a channel the value of cell
``(i_theta_h, i_theta_d, i_phi_d)`` sits at ``i_phi_d + 180 * (i_theta_d + 90 *
i_theta_h)``. The stored numbers are scaled: the BRDF [1/sr] is the stored value
times 1/1500 (red), 1.15/1500 (green) and 1.66/1500 (blue). Negative values mark
missing data (the original reader prints "Below horizon" for them: the
configurations the gonioreflectometer could not reach).

The angles are Rusinkiewicz's half/difference angles: the half vector
``h = normalize(wi + wo)`` has polar angle theta_h; ``wi`` expressed in the
frame where ``h`` is the pole (rotate by -phi_h about the normal, then by
-theta_h about the binormal) has polar angle theta_d and azimuth phi_d. The
indices are (nearest cell, clamped into range)::

    i_theta_h = floor(sqrt(theta_h / (pi/2)) * 90)      (non-linear in theta_h)
    i_theta_d = floor(theta_d / (pi/2) * 90)
    i_phi_d   = floor(phi_d / pi * 180), after adding pi to a negative phi_d

Adding pi folds phi_d into [0, pi]: that is reciprocity (swapping ``wi`` and
``wo`` turns phi_d into phi_d + pi). We compute the folded phi_d from the
direction of ``wi - wo`` in the half frame and theta_d as
``atan2(|wi - wo|, |wi + wo|)``; both are exactly symmetric in ``wi`` and ``wo``
in floating point, so :meth:`MerlBRDF.evaluate` is exactly reciprocal. There is
no interpolation between cells (as in the original reader).

Directions follow DESIGN section 3: unit vectors in the local frame, +z the
macro-surface normal, ``wi`` toward the light, ``wo`` toward the viewer.

The data set's licence forbids redistribution; the tests write their own files
from analytic BRDFs with :func:`write_merl`.

References
----------
Matusik2003 (BIBLIOGRAPHY.bib): W. Matusik, H. Pfister, M. Brand, L. McMillan,
"A data-driven reflectance model", ACM TOG 22(3), 2003, and its reference
reader ``BRDFRead.cpp``. Rusinkiewicz1998: "A new change of variables for
efficient BRDF representation", EGWR 1998.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.io.atomic import atomic_write
from gamut.io.brdf_zarr import FormatError
from gamut.ndf.base import FloatArray, as_unit_vectors

#: Table dimensions (theta_h, theta_d, phi_d) of every MERL file.
MERL_SHAPE = (90, 90, 180)
#: Number of cells per channel.
MERL_CELLS = 90 * 90 * 180
#: BRDF [1/sr] per stored unit, red, green, blue (Matusik et al. 2003, ``BRDFRead.cpp``).
MERL_SCALE = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
#: Relative luminance of linear RGB: the Rec. ITU-R BT.709 / sRGB primaries, D65 white.
RGB_LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])

_HEADER_BYTES = 12
_VALUE_BYTES = 8 * 3 * MERL_CELLS

BRDFCallable = Callable[[FloatArray, FloatArray], ArrayLike]


def rgb_luminance(rgb: ArrayLike) -> FloatArray:
    """Return the relative luminance Y = 0.2126 R + 0.7152 G + 0.0722 B of linear RGB values (..., 3).

    The weights are those of Rec. ITU-R BT.709 (sRGB primaries, D65 white);
    the unit is that of ``rgb`` (a BRDF in 1/sr gives a luminance BRDF in 1/sr).
    """
    return np.asarray(rgb, dtype=np.float64) @ RGB_LUMINANCE_WEIGHTS


def direction_pairs(wi: ArrayLike, wo: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Return ``wi`` and ``wo`` as renormalised float64 (n, 3) arrays of equal shape (broadcast against each other)."""
    a = np.atleast_2d(as_unit_vectors(wi)).reshape(-1, 3)
    b = np.atleast_2d(as_unit_vectors(wo)).reshape(-1, 3)
    if a.shape != b.shape:
        a, b = np.broadcast_arrays(a, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return a, b


def half_difference_angles(wi: ArrayLike, wo: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return Rusinkiewicz's (theta_h, theta_d, phi_d) [rad] of direction pairs, phi_d folded into [0, pi].

    Parameters
    ----------
    wi, wo : array_like (n, 3) or (3,)
        Unit vectors in the local frame (DESIGN section 3), ``wi`` toward the light.

    Returns
    -------
    theta_h : ndarray (n,) [rad]
        Polar angle of the half vector, in [0, pi].
    theta_d : ndarray (n,) [rad]
        Half the angle between ``wi`` and ``wo``, in [0, pi/2].
    phi_d : ndarray (n,) [rad]
        Azimuth of ``wi`` about the half vector, folded by reciprocity into [0, pi].
        Symmetric in ``wi`` and ``wo`` bit for bit.
    """
    a, b = direction_pairs(wi, wo)
    s, t = a + b, a - b
    h = s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), 1e-300)
    theta_h = np.arccos(np.clip(h[:, 2], -1.0, 1.0))
    phi_h = np.arctan2(h[:, 1], h[:, 0])
    theta_d = np.arctan2(np.linalg.norm(t, axis=-1), np.linalg.norm(s, axis=-1))
    # t = wi - wo is perpendicular to h; rotate it by -phi_h about z and by -theta_h about y.
    cp, sp, ct, st = np.cos(phi_h), np.sin(phi_h), np.cos(theta_h), np.sin(theta_h)
    x1 = t[:, 0] * cp + t[:, 1] * sp
    y1 = -t[:, 0] * sp + t[:, 1] * cp
    x2 = x1 * ct - t[:, 2] * st + 0.0  # + 0.0 turns -0.0 into +0.0, so that t and -t fold alike
    y1 = y1 + 0.0
    flip = (y1 < 0) | ((y1 == 0) & (x2 < 0))
    x2, y1 = np.where(flip, -x2, x2), np.where(flip, -y1, y1)
    phi_d = np.arctan2(y1, x2)
    return theta_h, theta_d, phi_d


def merl_indices(theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the MERL cell indices (i_theta_h, i_theta_d, i_phi_d) of half/difference angles [rad].

    Implements the index formulas of the module docstring, clamped into
    [0, 89], [0, 89], [0, 179]; a negative ``phi_d`` has pi added first.
    """
    th = np.asarray(theta_h, dtype=np.float64)
    td = np.asarray(theta_d, dtype=np.float64)
    pd = np.asarray(phi_d, dtype=np.float64)
    pd = np.where(pd < 0, pd + np.pi, pd)
    with np.errstate(invalid="ignore"):
        ih = np.floor(np.sqrt(np.clip(th, 0.0, None) / (0.5 * np.pi)) * MERL_SHAPE[0])
    idd = np.floor(td / (0.5 * np.pi) * MERL_SHAPE[1])
    ip = np.floor(pd / np.pi * MERL_SHAPE[2])
    return (np.clip(np.nan_to_num(ih), 0, MERL_SHAPE[0] - 1).astype(np.intp),
            np.clip(np.nan_to_num(idd), 0, MERL_SHAPE[1] - 1).astype(np.intp),
            np.clip(np.nan_to_num(ip), 0, MERL_SHAPE[2] - 1).astype(np.intp))


def merl_cell_directions() -> tuple[FloatArray, FloatArray]:
    """Return the direction pairs at the centres of all MERL cells, shape (90, 90, 180, 3) each.

    The inverse of the index mapping: the centre of cell (i, j, k) has
    theta_h = ((i + 1/2)/90)^2 pi/2, theta_d = (j + 1/2)/90 pi/2,
    phi_d = (k + 1/2)/180 pi, and phi_h = 0 (the table is isotropic). ``wi`` is
    the difference vector rotated back by theta_h about the binormal, ``wo`` its
    mirror image about ``h``. Some centres lie below the horizon (z <= 0).
    """
    i, j, k = (np.arange(n) + 0.5 for n in MERL_SHAPE)
    theta_h = (i / MERL_SHAPE[0]) ** 2 * (0.5 * np.pi)
    theta_d = j / MERL_SHAPE[1] * (0.5 * np.pi)
    phi_d = k / MERL_SHAPE[2] * np.pi
    th, td, pd = np.meshgrid(theta_h, theta_d, phi_d, indexing="ij")
    dx, dy, dz = np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)
    ct, st = np.cos(th), np.sin(th)
    wi = np.stack([dx * ct + dz * st, dy, -dx * st + dz * ct], axis=-1)
    h = np.stack([st, np.zeros_like(st), ct], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


@dataclass(frozen=True, eq=False)
class MerlBRDF:
    """A MERL BRDF table.

    Attributes
    ----------
    table : ndarray (3, 90, 90, 180) of float64 [1/sr]
        RGB BRDF per cell (channel, i_theta_h, i_theta_d, i_phi_d), the channel
        scale factors applied; NaN where the file marks missing data.
    name : str
        The file's stem (the material's name in the MERL database).
    """

    table: FloatArray
    name: str = ""

    def __post_init__(self) -> None:
        if self.table.shape != (3, *MERL_SHAPE):
            raise InvalidParameterError("table", f"must have shape (3, 90, 90, 180), got {self.table.shape}")

    @property
    def missing_fraction(self) -> float:
        """Fraction of cells without data in any channel."""
        return float(np.mean(np.any(np.isnan(self.table), axis=0)))

    def evaluate(self, wi: ArrayLike, wo: ArrayLike) -> FloatArray:
        """Return the RGB BRDF [1/sr] of the nearest cell for each direction pair, shape (n, 3).

        Parameters
        ----------
        wi, wo : array_like (n, 3) or (3,)
            Unit vectors in the local frame (DESIGN section 3), ``wi`` toward
            the light, ``wo`` toward the viewer (renormalised here).

        Returns
        -------
        ndarray (n, 3) [1/sr]
            The cell value, not multiplied by any cosine; 0 where either
            direction is at or below the horizon (z <= 0); NaN where the nearest
            cell has no data. Exactly reciprocal: ``evaluate(wi, wo) ==
            evaluate(wo, wi)``.
        """
        a, b = direction_pairs(wi, wo)
        ih, idd, ip = merl_indices(*half_difference_angles(a, b))
        out = self.table[:, ih, idd, ip].T
        above = (a[:, 2] > 0) & (b[:, 2] > 0)
        return np.where(above[:, None], out, 0.0)

    def luminance(self, wi: ArrayLike, wo: ArrayLike) -> FloatArray:
        """Return the luminance BRDF [1/sr], shape (n,), with the weights of :func:`rgb_luminance` (Rec. 709)."""
        return rgb_luminance(self.evaluate(wi, wo))


#: Largest BRDF value [1/sr] accepted in a MERL file (see :func:`merl_from_bytes`).
MAX_MERL_BRDF = 1e5


def merl_from_bytes(data: bytes, *, name: str = "") -> MerlBRDF:
    """Read a MERL ``.binary`` BRDF file held in memory.

    Parameters
    ----------
    data : bytes
        The whole file: 12 + 3 x 90 x 90 x 180 x 8 = 34,992,012 bytes.
    name : str
        What to call the file in error messages (its path or an upload's
        filename); :attr:`MerlBRDF.name` is its stem.

    Returns
    -------
    MerlBRDF
        The table [1/sr] with the channel scale factors applied and NaN where the
        file holds a negative (missing) value.

    Raises
    ------
    FormatError
        If the dimensions header is not (90, 90, 180); if the file is shorter or
        longer than the header and 3 x 90 x 90 x 180 float64 values (the
        message gives both byte counts); if a value is NaN or infinite, or a
        BRDF value exceeds :data:`MAX_MERL_BRDF`; or if no cell holds data.

    Notes
    -----
    The bound of 1e5 1/sr: a measured value f is limited by the instrument's
    angular resolution, f cos theta_o <= albedo / Omega for a lobe no
    narrower than the solid angle Omega the instrument resolves; 1e5 1/sr
    needs Omega = 1e-5 sr, a cone of 0.1 degrees half-angle, finer than the
    MERL gonioreflectometer (and 0.1 degree is the width of the narrowest
    theta_h cells only near theta_h = 0). Values above it are corrupt data
    (a file of 1e30 values, say) and would only make matching slow.

    Reading makes one float64 copy of the values (35 MB) and a few boolean
    masks; it takes time linear in the file's size and nothing is allocated
    before the size is checked.
    """
    label = name or "the MERL file"
    view = memoryview(data).cast("B")
    if len(view) < _HEADER_BYTES:
        raise FormatError(f"{label}: {len(view)} bytes, too short for the 12-byte MERL dimensions header; truncated file?")
    dims = tuple(int(d) for d in np.frombuffer(view, dtype="<i4", count=3))
    if dims != MERL_SHAPE:
        raise FormatError(f"{label}: dimensions header is {dims}; a MERL BRDF has (90, 90, 180) = (theta_h, theta_d, "
                          "phi_d). Not a MERL .binary file, or written with another byte order?")
    got = len(view) - _HEADER_BYTES
    if got < _VALUE_BYTES:
        raise FormatError(f"{label}: truncated: {got} bytes of values after the header, expected {_VALUE_BYTES} "
                          f"(3 x {MERL_CELLS} float64); download the file again")
    if got > _VALUE_BYTES:
        raise FormatError(f"{label}: {got - _VALUE_BYTES} unexpected bytes after the 3 x {MERL_CELLS} float64 values "
                          f"({len(view)} bytes, expected {_HEADER_BYTES + _VALUE_BYTES}); not a MERL .binary file")
    raw = np.frombuffer(view, dtype="<f8", count=3 * MERL_CELLS, offset=_HEADER_BYTES).reshape(3, *MERL_SHAPE)
    bad = int(np.count_nonzero(~np.isfinite(raw)))
    if bad:
        raise FormatError(f"{label}: {bad} values are NaN or infinite; a MERL file holds finite values "
                          "(negative ones mark missing cells)")
    table = raw * MERL_SCALE[:, None, None, None]
    peak = float(table.max())
    if peak > MAX_MERL_BRDF:
        raise FormatError(f"{label}: a BRDF value of {peak:.6g} 1/sr, above the {MAX_MERL_BRDF:g} 1/sr that a "
                          "measured material can reach; the file is damaged or not a MERL BRDF")
    table[raw < 0] = np.nan
    if peak < 0:
        raise FormatError(f"{label}: every cell is marked missing (negative); the file holds no measurement")
    return MerlBRDF(table, Path(name).stem if name else "")


def read_merl(path: str | os.PathLike[str]) -> MerlBRDF:
    """Read a MERL ``.binary`` BRDF file: :func:`merl_from_bytes` of its bytes, naming ``path``.

    Returns
    -------
    MerlBRDF
        Named by the file's stem.

    Raises
    ------
    FormatError
        As :func:`merl_from_bytes`.
    OSError
        If the file cannot be read.
    """
    p = Path(path)
    return merl_from_bytes(p.read_bytes(), name=str(p))


def fill_missing_merl(table: ArrayLike) -> FloatArray:
    """Return a MERL table (3, 90, 90, 180) with its NaN (missing) cells filled.

    A missing cell takes the value of the nearest measured cell at smaller
    theta_d with the same theta_h and phi_d, per channel (the same half
    vector, a less grazing difference angle), and 0 where there is no such
    cell. The missing cells are mostly configurations the gonioreflectometer
    could not reach, at large theta_d. Measured cells are unchanged.
    """
    t = np.asarray(table, dtype=np.float64)
    if t.shape != (3, *MERL_SHAPE):
        raise InvalidParameterError("table", f"must have shape (3, 90, 90, 180), got {t.shape}")
    idx = np.where(np.isnan(t), np.uint8(0), np.arange(MERL_SHAPE[1], dtype=np.uint8)[None, None, :, None])
    np.maximum.accumulate(idx, axis=2, out=idx)  # the last measured theta_d index at or below each cell
    filled = np.take_along_axis(t, idx, axis=2)
    filled[np.isnan(filled)] = 0.0  # nothing measured at smaller theta_d (or the first cell itself missing)
    return filled


def write_merl(path: str | os.PathLike[str], f: BRDFCallable | MerlBRDF) -> Path:
    """Write a MERL ``.binary`` file from a BRDF evaluated at the cell centres.

    Parameters
    ----------
    path : path-like
        The output file (written atomically).
    f : callable or MerlBRDF
        ``f(wi, wo) -> (n, 3)`` RGB BRDF [1/sr] for unit vectors (n, 3) in the
        local frame (DESIGN section 3), called once with all cells whose centre
        (:func:`merl_cell_directions`) has both directions above the horizon;
        or a :class:`MerlBRDF`, written as is.

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    Cells whose centre has a direction at or below the horizon, and cells where
    ``f`` returns NaN, are written as -1 (missing), as in the measured files.
    Stored values are the BRDF divided by the channel scale factors.
    """
    if isinstance(f, MerlBRDF):
        table = f.table
    else:
        wi, wo = merl_cell_directions()
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        table = np.full((3, *MERL_SHAPE), np.nan)
        values = np.asarray(f(wi[above], wo[above]), dtype=np.float64)
        if values.shape != (int(above.sum()), 3):
            raise InvalidParameterError("f", f"must return an (n, 3) RGB array for n direction pairs, got shape {values.shape}")
        table[:, above] = values.T
    raw = np.where(np.isnan(table), -1.0, table / MERL_SCALE[:, None, None, None])
    out = Path(path)
    with atomic_write(out) as fh:
        fh.write(np.asarray(MERL_SHAPE, dtype="<i4").tobytes())
        fh.write(np.ascontiguousarray(raw, dtype="<f8").tobytes())
    return out


__all__ = [
    "MAX_MERL_BRDF", "MERL_SCALE", "MERL_SHAPE", "RGB_LUMINANCE_WEIGHTS", "MerlBRDF", "direction_pairs",
    "fill_missing_merl", "half_difference_angles", "merl_cell_directions", "merl_from_bytes", "merl_indices",
    "read_merl", "rgb_luminance", "write_merl",
]
