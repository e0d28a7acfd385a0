r"""One front door for the measured BRDF files a user brings: :func:`read_brdf` (DESIGN section 10).

The format is told by content, never by the file's name:

==========  ==================================================  ==========================================
format      first bytes                                         reader
==========  ==================================================  ==========================================
``"rgl"``   the tensor-file magic ``tensor_file\0``             :func:`gamut.io.rgl.rgl_bsdf_from_bytes`
``"merl"``  int32 little-endian (90, 90, 180)                   :func:`gamut.io.merl.merl_from_bytes`
==========  ==================================================  ==========================================

Whatever is wrong with a file is an :class:`~gamut.errors.InvalidParameterError`
for the parameter ``"file"`` whose message names the file as the caller
called it (``name``), never a temporary path.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.io.brdf_zarr import FormatError
from gamut.io.merl import MERL_SHAPE, MerlBRDF, fill_missing_merl, merl_from_bytes
from gamut.io.rgl import RGLBSDF, rgl_bsdf_from_bytes
from gamut.io.tensor_file import MAGIC as RGL_MAGIC
from gamut.ndf.base import FloatArray

#: The first 12 bytes of every MERL ``.binary`` file: int32 (90, 90, 180), little-endian.
MERL_HEADER = np.asarray(MERL_SHAPE, dtype="<i4").tobytes()
#: Longest :attr:`BRDFFile.name` [characters].
MAX_NAME_CHARS = 200

BRDFFormat = Literal["merl", "rgl"]


@dataclass(frozen=True, eq=False)
class BRDFFile:
    """A measured BRDF read from a file by :func:`read_brdf`.

    Attributes
    ----------
    format : {"merl", "rgl"}
        The format, told by the file's content.
    name : str
        The material's name, at most :data:`MAX_NAME_CHARS` characters: the
        ``description`` field of an RGL file, else the stem of the ``name``
        given to :func:`read_brdf` (of the path, for a path); ``""`` when
        there is neither.
    missing_fraction : float
        Fraction of MERL cells without data in some channel before filling, in
        [0, 1); 0 for an RGL file.
    brdf : MerlBRDF or RGLBSDF
        The material, MERL cells without data filled
        (:func:`gamut.io.merl.fill_missing_merl`).
    """

    format: BRDFFormat
    name: str
    missing_fraction: float
    brdf: MerlBRDF | RGLBSDF

    def luminance(self, wi: ArrayLike, wo: ArrayLike) -> FloatArray:
        """Return the luminance BRDF [1/sr] (Rec. 709 weights) for pairs of directions.

        Parameters
        ----------
        wi, wo : array_like (..., 3)
            Unit vectors in the local frame (DESIGN section 3), ``wi`` toward
            the light, ``wo`` toward the viewer; shapes broadcast against each
            other.

        Returns
        -------
        ndarray, the broadcast shape without its last axis [1/sr]
            Not multiplied by any cosine; 0 where either direction is at or
            below the horizon, and never NaN or infinite (0 where the tables
            give no finite value: a zero-length direction, say).
        """
        a, b = np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64)
        if a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
            raise InvalidParameterError("wi", f"directions need a last axis of length 3, got {a.shape} and {b.shape}")
        shape = np.broadcast_shapes(a.shape, b.shape)[:-1]
        a = np.broadcast_to(a, (*shape, 3)).reshape(-1, 3)
        b = np.broadcast_to(b, (*shape, 3)).reshape(-1, 3)
        with np.errstate(invalid="ignore", divide="ignore"):
            value = self.brdf.luminance(a, b)
        return np.nan_to_num(value, nan=0.0, posinf=0.0, neginf=0.0).reshape(shape)


def brdf_format(data: bytes) -> BRDFFormat | None:
    """Return the format of a file's bytes, told by its first 12 bytes: ``"rgl"``, ``"merl"``, or ``None``."""
    head = bytes(memoryview(data).cast("B")[:12])
    if head == RGL_MAGIC:
        return "rgl"
    if head == MERL_HEADER:
        return "merl"
    return None


def read_brdf(source: bytes | str | os.PathLike[str], *, name: str = "") -> BRDFFile:
    """Read a measured BRDF file, MERL ``.binary`` or RGL ``.bsdf``, the format told by content.

    Parameters
    ----------
    source : bytes, bytearray, memoryview, str or path-like
        The file's bytes, or its path (a ``str`` is a path).
    name : str
        The file's name as the caller knows it (an upload's filename), used in
        error messages and for :attr:`BRDFFile.name`; default: the path's file
        name, or nothing for bytes.

    Returns
    -------
    BRDFFile

    Raises
    ------
    InvalidParameterError
        ``"file"``, naming the file, for bytes that are neither format or that
        its reader refuses: wrong sizes (with the byte counts), extents that
        overflow or disagree with the file's size, empty axes, non-finite or
        out-of-range values (:func:`~gamut.io.merl.merl_from_bytes`,
        :func:`~gamut.io.rgl.rgl_bsdf_from_bytes`).
    OSError
        If a path cannot be read.

    Notes
    -----
    Nothing is written to disk, and the cost is bounded by the file's size
    (which the caller bounds): every array is backed by the file's bytes
    before it is allocated, so beside the bytes themselves reading allocates
    at most 3 times the file's size for MERL (the scaled table, its filled
    copy and boolean masks; 2.25 x measured) and 8 times for RGL (float64
    copies of the float32 fields and the CDFs of the warp), in time linear in
    the file's size (a 35 MB MERL file: about 0.2 s).
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = source
    else:
        path = Path(source)
        name = name or path.name
        data = path.read_bytes()
    shown = name[:MAX_NAME_CHARS]
    fmt = brdf_format(data)
    stem = Path(shown).stem if shown else ""
    try:
        if fmt == "merl":
            merl = merl_from_bytes(data, name=shown)
            missing = merl.missing_fraction
            table = fill_missing_merl(merl.table) if missing > 0 else merl.table
            return BRDFFile("merl", stem, missing, MerlBRDF(table, stem))
        if fmt == "rgl":
            rgl = rgl_bsdf_from_bytes(data, name=shown)
            return BRDFFile("rgl", (rgl.description.strip() or stem)[:MAX_NAME_CHARS], 0.0, rgl)
    except FormatError as exc:
        raise InvalidParameterError("file", str(exc)) from exc
    head = bytes(memoryview(data).cast("B")[:12])
    raise InvalidParameterError("file", f"{shown or 'the file'} is neither an RGL .bsdf (magic 'tensor_file\\0') nor a "
                                        f"MERL .binary (int32 dimensions 90, 90, 180 first); its first bytes are {head!r}")


__all__ = ["MAX_NAME_CHARS", "MERL_HEADER", "BRDFFile", "brdf_format", "read_brdf"]
