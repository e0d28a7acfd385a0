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

import math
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


#: Most axes of a field (numpy allows 64; the RGL materials use at most 5).
MAX_RANK = 32
#: Bytes of the fixed part of a field's header (u16 name length, u16 rank, u8 dtype code, u64 offset).
_FIELD_HEADER_BYTES = 13


def tensor_file_from_bytes(data: bytes, *, name: str = "") -> dict[str, np.ndarray]:
    """Read every field of a tensor file held in memory.

    Parameters
    ----------
    data : bytes
        The whole file (bytes, bytearray or memoryview).
    name : str
        What to call the file in error messages (its path or an upload's filename).

    Returns
    -------
    dict
        Field name -> array (a copy, native byte order), in file order.

    Raises
    ------
    FormatError
        For a wrong magic or version, an unknown dtype code, a duplicated field
        name, a field table or data that runs past the end of the file
        (truncated), more than 7 bytes after the last field's data, a field
        count that the file's size cannot hold, or a field of more than
        :data:`MAX_RANK` axes or with an axis longer than the file's size in
        bytes (even beside an empty axis). Each message gives the byte counts.

    Notes
    -----
    Extents are multiplied as Python integers, so that a claimed shape of
    2^40 x 2^40 is compared with the file's size, never allocated or wrapped
    around. Every array is backed by the file's bytes, so the arrays hold at
    most ``len(data)`` bytes and reading costs time linear in ``len(data)``.
    """
    label = name or "the tensor file"
    view = memoryview(data).cast("B")
    size = len(view)
    if size < 18:
        raise FormatError(f"{label}: {size} bytes, too short for a tensor-file header (18 bytes); truncated?")
    if bytes(view[:12]) != MAGIC:
        raise FormatError(f"{label}: starts with {bytes(view[:12])!r}, not the tensor-file magic {MAGIC!r}")
    major, minor = view[12], view[13]
    if minor != 0:
        raise FormatError(f"{label}: tensor-file version {major}.{minor}; only minor version 0 is defined")
    (n_fields,) = struct.unpack_from("<I", view, 14)
    if n_fields * _FIELD_HEADER_BYTES > size - 18:
        raise FormatError(f"{label}: the header claims {n_fields} fields, but the {size}-byte file has room for the "
                          f"headers of at most {(size - 18) // _FIELD_HEADER_BYTES}; truncated or not a tensor file")
    pos, end = 18, 0
    out: dict[str, np.ndarray] = {}
    try:
        for k in range(n_fields):
            (name_len,) = struct.unpack_from("<H", view, pos)
            if pos + 2 + name_len > size:
                raise struct.error("name past the end")
            field = bytes(view[pos + 2:pos + 2 + name_len]).decode("utf-8")
            pos += 2 + name_len
            rank, code, offset = struct.unpack_from("<HBQ", view, pos)
            pos += 11
            shape = struct.unpack_from(f"<{rank}Q", view, pos)
            pos += 8 * rank
            if code not in TENSOR_DTYPES:
                raise FormatError(f"{label}: field {k} ({field!r}) has dtype code {code}; known codes are 1 to 11")
            if field in out:
                raise FormatError(f"{label}: field {field!r} appears twice")
            if rank > MAX_RANK or any(n > size for n in shape):
                raise FormatError(f"{label}: field {field!r} has extents {tuple(shape)}; a field has at most "
                                  f"{MAX_RANK} axes, none longer than the file's {size} bytes")
            dtype = TENSOR_DTYPES[code]
            count = math.prod(shape)  # Python integers: no overflow
            nbytes = count * dtype.itemsize
            if offset + nbytes > size:
                raise FormatError(f"{label}: field {field!r} {tuple(shape)} of {dtype.name} needs bytes {offset} to "
                                  f"{offset + nbytes}, but the file has {size}; truncated, or extents that do not "
                                  "match the data")
            arr = np.frombuffer(view, dtype=dtype, count=count, offset=offset).reshape(shape)
            out[field] = arr.astype(dtype.newbyteorder("="), copy=True)
            end = max(end, offset + nbytes)
    except struct.error as exc:
        raise FormatError(f"{label}: the field table ends early (after {len(out)} of {n_fields} fields, "
                          f"{size} bytes); truncated?") from exc
    except UnicodeDecodeError as exc:
        raise FormatError(f"{label}: a field name is not UTF-8 ({exc})") from exc
    end = max(end, pos)
    if size - end >= _ALIGN:
        raise FormatError(f"{label}: {size - end} bytes after the end of the last field (byte {end} of {size}); "
                          "not a tensor file, or damaged")
    return out


def read_tensor_file(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read every field of a tensor file (:func:`tensor_file_from_bytes` of its bytes, naming ``path`` in errors).

    Raises
    ------
    FormatError
        As :func:`tensor_file_from_bytes`.
    OSError
        If the file cannot be read.
    """
    p = Path(path)
    return tensor_file_from_bytes(p.read_bytes(), name=str(p))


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


__all__ = ["MAGIC", "MAX_RANK", "TENSOR_DTYPES", "read_tensor_file", "tensor_file_from_bytes", "write_tensor_file"]
