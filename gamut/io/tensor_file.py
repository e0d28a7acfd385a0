r"""The tensor-file container of Mitsuba 3 and of the RGL material database (DESIGN section 10).

A tensor file (Mitsuba's ``TensorFile``), little-endian:

* 12-byte magic ``tensor_file\0``, version (u8 major, u8 minor; minor must be 0),
  u32 field count;
* per field: u16 name length, the name (UTF-8), u16 rank, u8 dtype code, u64
  absolute offset of the data, rank x u64 extents;
* the data of each field at its offset, C order (last axis contiguous).

dtype codes (Mitsuba's ``Struct::Type``): 1 uint8, 2 int8, 3 uint16, 4 int16,
5 uint32, 6 int32, 7 uint64, 8 int64, 9 float16, 10 float32, 11 float64
(0 is "invalid").
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from gamut.errors import InvalidParameterError
from gamut.io.atomic import atomic_write
from gamut.io.brdf_zarr import FormatError

MAGIC = b"tensor_file\x00"
#: Tensor-file dtype codes (Mitsuba's ``Struct::Type``) -> little-endian numpy dtypes.
TENSOR_DTYPES: dict[int, np.dtype] = {
    code: np.dtype(name) for code, name in
    enumerate(["<u1", "<i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f2", "<f4", "<f8"], start=1)
}
_CODES = {dt: code for code, dt in TENSOR_DTYPES.items()}
_ALIGN = 8


def read_tensor_file(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read every field of a tensor file.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    dict
        Field name -> array (a copy, native byte order), in file order.

    Raises
    ------
    FormatError
        For a wrong magic or version, an unknown dtype code, a header or data
        that runs past the end of the file (truncated).
    """
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 18:
        raise FormatError(f"{p}: {len(data)} bytes, too short for a tensor-file header (18 bytes); truncated?")
    if data[:12] != MAGIC:
        raise FormatError(f"{p}: starts with {data[:12]!r}, not the tensor-file magic {MAGIC!r}")
    major, minor = data[12], data[13]
    if minor != 0:
        raise FormatError(f"{p}: tensor-file version {major}.{minor}; only minor version 0 is defined")
    (n_fields,) = struct.unpack_from("<I", data, 14)
    pos = 18
    out: dict[str, np.ndarray] = {}
    try:
        for k in range(n_fields):
            (name_len,) = struct.unpack_from("<H", data, pos)
            name = data[pos + 2:pos + 2 + name_len].decode("utf-8")
            pos += 2 + name_len
            rank, code, offset = struct.unpack_from("<HBQ", data, pos)
            pos += 11
            shape = struct.unpack_from(f"<{rank}Q", data, pos)
            pos += 8 * rank
            if code not in TENSOR_DTYPES:
                raise FormatError(f"{p}: field {k} ({name!r}) has dtype code {code}; known codes are 1 to 11")
            dtype = TENSOR_DTYPES[code]
            nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            if offset + nbytes > len(data):
                raise FormatError(f"{p}: field {name!r} {tuple(shape)} needs bytes {offset} to {offset + nbytes}, "
                                  f"but the file has {len(data)}; truncated?")
            arr = np.frombuffer(data, dtype=dtype, count=nbytes // dtype.itemsize, offset=offset).reshape(shape)
            out[name] = arr.astype(dtype.newbyteorder("="), copy=True)
    except struct.error as exc:
        raise FormatError(f"{p}: the field table ends early (after {len(out)} of {n_fields} fields); truncated?") from exc
    except UnicodeDecodeError as exc:
        raise FormatError(f"{p}: a field name is not UTF-8 ({exc})") from exc
    return out


def write_tensor_file(path: str | os.PathLike[str], fields: Mapping[str, ArrayLike]) -> Path:
    """Write arrays as a tensor file (version 1.0, data aligned to 8 bytes), atomically.

    Parameters
    ----------
    path : path-like
        The output file.
    fields : mapping
        Name -> array of one of the dtypes of :data:`TENSOR_DTYPES` (bool is
        written as uint8).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InvalidParameterError
        For an array of another dtype (complex, object, strings).
    """
    arrays = {}
    for name, value in fields.items():
        arr = np.asarray(value)
        if arr.dtype == np.bool_:
            arr = arr.astype(np.uint8)
        dt = arr.dtype.newbyteorder("<") if arr.dtype.itemsize > 1 else arr.dtype
        if dt not in _CODES:
            raise InvalidParameterError("fields", f"{name!r} has dtype {arr.dtype}; a tensor file holds (u)int8-64, "
                                                  "float16, float32 or float64")
        arrays[name] = np.asarray(arr, dtype=dt, order="C")  # (ascontiguousarray would make 0-d arrays 1-d)
    header_len = 18 + sum(2 + len(n.encode("utf-8")) + 11 + 8 * a.ndim for n, a in arrays.items())
    offsets, pos = [], header_len
    for a in arrays.values():
        pos += -pos % _ALIGN
        offsets.append(pos)
        pos += a.nbytes
    head = bytearray(MAGIC + bytes([1, 0]) + struct.pack("<I", len(arrays)))
    for (name, a), off in zip(arrays.items(), offsets, strict=True):
        raw = name.encode("utf-8")
        head += struct.pack("<H", len(raw)) + raw + struct.pack("<HBQ", a.ndim, _CODES[a.dtype], off)
        head += struct.pack(f"<{a.ndim}Q", *a.shape)
    out = Path(path)
    with atomic_write(out) as fh:
        fh.write(bytes(head))
        written = len(head)
        for a, off in zip(arrays.values(), offsets, strict=True):
            fh.write(b"\x00" * (off - written))
            fh.write(a.tobytes())
            written = off + a.nbytes
    return out


__all__ = ["MAGIC", "TENSOR_DTYPES", "read_tensor_file", "write_tensor_file"]
