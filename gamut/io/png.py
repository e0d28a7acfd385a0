"""PNG images: gamut's 8-bit greyscale layer images with their physical pixel size, and label maps people draw.

Layer images are written and read here with stdlib zlib and struct (the
writer and :func:`decode_png`); label maps, which come from users, are read
by Pillow with a pixel limit (:func:`read_label_map`).

The layout follows the PNG specification (W3C / ISO/IEC 15948): the 8-byte
signature, then chunks (4-byte big-endian length, 4-byte type, data, CRC-32 of
type and data):

* ``IHDR``: width, height (u32), bit depth 8, colour type 0 (greyscale),
  compression 0, filter method 0, interlace 0;
* ``pHYs``: pixels per unit along x and y (u32) and the unit, 1 = metre; the
  pitch is written as round(10^6 / pitch_um) pixels per metre, which a viewer
  or a slicer turns back into a physical size;
* ``tEXt``: keyword, NUL, text (Latin-1). Written: ``Software`` = gamut and,
  with a pitch, ``pitch_um``, ``width_mm`` and ``height_mm`` as decimal
  numbers (the exact pitch: pHYs rounds it to whole pixels per metre), plus any
  caller keys;
* ``IDAT``: the zlib stream of the filtered scanlines, each a filter-type byte
  and the row; we write filter 2 ("Up", the difference from the row above,
  which leaves runs of zeros in smooth and blank regions);
* ``IEND``.

The reader accepts what this writer writes and any other non-interlaced
8-bit greyscale PNG: all five filter types (None, Sub and Up vectorised;
Average and Paeth are sequential along a row and decoded pixel by pixel, so
large images using them read slowly), several IDAT chunks, ancillary chunks
it skips. It checks the signature and every CRC, and never inflates more
than the header's image size.

Label maps (:func:`read_label_map`): a PNG whose distinct pixel values are
labels, as image editors save them. The label of a pixel, by PNG mode:

=============================  =====================================================================
mode                           label
=============================  =====================================================================
1-bit greyscale (``1``)        the bit: 0 (black) or 1 (white)
8-bit greyscale (``L``)        the grey value, 0..255 (2- and 4-bit greyscale are read as Pillow
                               scales them to 8 bits)
palette (``P``)                the palette index, 0..255 (two entries of one colour are two labels)
RGB (``RGB``)                  the colour as the number ``0xRRGGBB`` = 65536 R + 256 G + B
RGBA (``RGBA``)                as RGB; every pixel must be opaque (alpha 255)
=============================  =====================================================================

Other modes (16-bit, grey with alpha) and other formats are refused. The
image may have at most :data:`LABEL_MAP_MAX_PIXELS` pixels, checked from the
header before anything is inflated.
"""

from __future__ import annotations

import io
import math
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.errors import GamutError, InvalidParameterError
from gamut.io.atomic import atomic_write

SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: the largest label map read [pixels]: the DLP projector's raster, 2560 x 1600 (gamut/profiles/data/dlp.json), the
#: finest a label map need be (one label per projector pixel of the whole frame)
LABEL_MAP_MAX_PIXELS = 2560 * 1600
#: Pillow modes a label map may have (module table)
LABEL_MAP_MODES = ("1", "L", "P", "RGB", "RGBA")


class PNGFormatError(GamutError, ValueError):
    """A file is not a PNG this reader can decode (it says what it found instead)."""


@dataclass(frozen=True)
class PNGImage:
    """A decoded greyscale PNG.

    Attributes
    ----------
    values : ndarray (rows, columns) of uint8
        Pixel values; row 0 is the first (top) row of the file.
    pitch_um : float or None [um]
        Pixel pitch: the ``pitch_um`` text if present, else from pHYs in metres, else None.
    text : dict
        The tEXt chunks, keyword -> text.
    """

    values: NDArray[np.uint8]
    pitch_um: float | None
    text: dict[str, str] = field(default_factory=dict)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _text_chunk(keyword: str, text: str) -> bytes:
    key = keyword.encode("latin-1")
    if not 1 <= len(key) <= 79 or key != key.strip() or b"  " in key or any(c < 32 or (126 < c < 161) for c in key):
        raise InvalidParameterError("text", f"{keyword!r} is not a PNG keyword (1 to 79 printable Latin-1 characters)")
    return _chunk(b"tEXt", key + b"\x00" + text.encode("latin-1"))


def encode_png(values: ArrayLike, *, pitch_um: float | None = None, text: dict[str, str] | None = None, level: int = 6) -> bytes:
    """Return the bytes of an 8-bit greyscale (or RGB) PNG of ``values``.

    Parameters
    ----------
    values : array_like (rows, columns) or (rows, columns, 3) of uint8
        Pixel values 0..255; a third axis of 3 makes an RGB image (plots; layer images are greyscale).
    pitch_um : float, optional [um]
        Pixel pitch, written to pHYs and to the ``pitch_um``, ``width_mm``
        and ``height_mm`` texts.
    text : dict, optional
        More tEXt chunks, keyword -> text.
    level : int
        zlib compression level, 0 to 9.
    """
    img = np.asarray(values)
    rgb = img.ndim == 3 and img.shape[2] == 3
    if not (img.ndim == 2 or rgb) or img.shape[0] < 1 or img.shape[1] < 1:
        raise InvalidParameterError("values", f"must be a non-empty 2-D (or RGB) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        if not np.issubdtype(img.dtype, np.integer) or img.min() < 0 or img.max() > 255:
            raise InvalidParameterError("values", f"must be 8-bit values 0..255, got {img.dtype}")
        img = img.astype(np.uint8)
    rows, cols = img.shape[:2]
    out = [SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", cols, rows, 8, 2 if rgb else 0, 0, 0, 0))]
    img = img.reshape(rows, -1)  # RGB rows as bytes: the Up filter below works on bytes alike
    texts = {"Software": "gamut"}
    if pitch_um is not None:
        if not (math.isfinite(pitch_um) and pitch_um > 0.0):
            raise InvalidParameterError("pitch_um", f"must be > 0, got {pitch_um}")
        ppm = round(1e6 / pitch_um)
        out.append(_chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)))
        texts["pitch_um"] = repr(float(pitch_um))
        texts["width_mm"] = repr(cols * pitch_um / 1000.0)
        texts["height_mm"] = repr(rows * pitch_um / 1000.0)
    texts.update(text or {})
    out.extend(_text_chunk(k, v) for k, v in texts.items())
    filtered = np.empty((rows, img.shape[1] + 1), dtype=np.uint8)
    filtered[:, 0] = 2  # Up
    filtered[0, 1:] = img[0]
    np.subtract(img[1:], img[:-1], out=filtered[1:, 1:])  # modulo 256
    out.append(_chunk(b"IDAT", zlib.compress(filtered.tobytes(), level)))
    out.append(_chunk(b"IEND", b""))
    return b"".join(out)


def write_png(path: str | Path, values: ArrayLike, *, pitch_um: float | None = None, text: dict[str, str] | None = None,
              level: int = 6) -> None:
    """Write an 8-bit greyscale PNG atomically; see :func:`encode_png`."""
    data = encode_png(values, pitch_um=pitch_um, text=text, level=level)
    with atomic_write(path) as fh:
        fh.write(data)


def _unfilter(raw: NDArray[np.uint8], rows: int, cols: int) -> NDArray[np.uint8]:
    """Undo the per-row filters of 8-bit greyscale scanlines (one byte per pixel)."""
    lines = raw.reshape(rows, cols + 1)
    kinds, data = lines[:, 0], lines[:, 1:]
    img = np.empty((rows, cols), dtype=np.uint8)
    prior = np.zeros(cols, dtype=np.uint8)
    for r in range(rows):
        kind, x = int(kinds[r]), data[r]
        if kind == 0:
            img[r] = x
        elif kind == 1:  # Sub: a[i] = x[i] + a[i-1]
            img[r] = np.cumsum(x, dtype=np.uint8)
        elif kind == 2:  # Up: a[i] = x[i] + b[i]
            np.add(x, prior, out=img[r])
        elif kind in (3, 4):  # Average, Paeth: sequential along the row
            img[r] = _unfilter_sequential(kind, x, prior)
        else:
            raise PNGFormatError(f"row {r} has filter type {kind}; PNG defines 0 to 4")
        prior = img[r]
    return img


def _unfilter_sequential(kind: int, x: NDArray[np.uint8], prior: NDArray[np.uint8]) -> NDArray[np.uint8]:
    out = np.empty(len(x), dtype=np.uint8)
    left = 0
    up_left = 0
    xs, bs = x.tolist(), prior.tolist()
    for i, (xv, up) in enumerate(zip(xs, bs, strict=True)):
        if kind == 3:
            value = (xv + (left + up) // 2) & 0xFF
        else:
            p = left + up - up_left
            pa, pb, pc = abs(p - left), abs(p - up), abs(p - up_left)
            pred = left if pa <= pb and pa <= pc else (up if pb <= pc else up_left)
            value = (xv + pred) & 0xFF
        out[i] = value
        left, up_left = value, up
    return out


def decode_png(data: bytes) -> PNGImage:
    """Decode an 8-bit greyscale, non-interlaced PNG (see the module notes).

    Raises
    ------
    PNGFormatError
        For a bad signature or CRC, a truncated file, or an image type other
        than 8-bit greyscale (convert it first, e.g. ``convert in.png -depth 8 -colorspace Gray out.png``).
    """
    if data[:8] != SIGNATURE:
        raise PNGFormatError("not a PNG file (bad signature)")
    pos, header, idat, text, ppm_unit = 8, None, [], {}, None
    while True:
        if pos + 8 > len(data):
            raise PNGFormatError("truncated PNG: no IEND chunk")
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if len(body) != length or pos + 12 + length > len(data):
            raise PNGFormatError(f"truncated PNG chunk {kind!r}")
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        if zlib.crc32(kind + body) & 0xFFFFFFFF != crc:
            raise PNGFormatError(f"CRC mismatch in chunk {kind!r}")
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"tEXt":
            key, _, value = body.partition(b"\x00")
            text[key.decode("latin-1")] = value.decode("latin-1")
        elif kind == b"pHYs":
            ppm_unit = struct.unpack(">IIB", body)
        elif kind == b"IEND":
            break
    if header is None:
        raise PNGFormatError("no IHDR chunk")
    cols, rows, depth, colour, _compression, _filter, interlace = header
    if depth != 8 or colour != 0 or interlace != 0:
        raise PNGFormatError(f"only 8-bit greyscale non-interlaced PNGs are read; this one has bit depth {depth}, "
                             f"colour type {colour}, interlace {interlace}")
    expected = rows * (cols + 1)
    inflate = zlib.decompressobj()
    try:
        raw_bytes = inflate.decompress(b"".join(idat), expected + 1)  # never more than the header's size (and a byte)
    except zlib.error as exc:
        raise PNGFormatError(f"image data is not a zlib stream ({exc})") from exc
    raw = np.frombuffer(raw_bytes, dtype=np.uint8)
    if raw.size != expected:
        held = f"more than {expected}" if raw.size > expected else str(raw.size)
        raise PNGFormatError(f"image data holds {held} bytes, expected {expected}")
    values = _unfilter(raw, rows, cols)
    pitch: float | None = None
    if "pitch_um" in text:
        pitch = float(text["pitch_um"])
    elif ppm_unit is not None and ppm_unit[2] == 1 and ppm_unit[0] > 0:
        pitch = 1e6 / ppm_unit[0]
    return PNGImage(values=values, pitch_um=pitch, text=text)


def read_png(path: str | Path) -> PNGImage:
    """Read an 8-bit greyscale PNG; see :func:`decode_png`."""
    return decode_png(Path(path).read_bytes())


@dataclass(frozen=True)
class LabelMap:
    """A label map read by :func:`read_label_map`.

    Attributes
    ----------
    labels : ndarray (rows, columns) of int64
        The label of each pixel (module table); row 0 is the first (top) row of the file.
    mode : {"1", "L", "P", "RGB", "RGBA"}
        The file's mode, which says how pixels map to labels.
    """

    labels: NDArray[np.int64]
    mode: str


def read_label_map(source: bytes | str | Path | BinaryIO, *, max_pixels: int = LABEL_MAP_MAX_PIXELS) -> LabelMap:
    """Read a label map PNG with Pillow (module table: the label of a pixel by mode).

    Parameters
    ----------
    source : bytes, path or binary file
        The PNG (a file is read from its start).
    max_pixels : int
        The most pixels (width x height) accepted, >= 1; checked from the header before the image is inflated.

    Raises
    ------
    PNGFormatError
        For anything but a PNG, a damaged or truncated one, one of more than ``max_pixels`` pixels (Pillow's
        decompression bomb guard included), a mode outside :data:`LABEL_MAP_MODES`, or an RGBA map with a pixel that
        is not opaque.
    """
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError as exc:  # pragma: no cover - Pillow comes with the server extra
        raise ImportError("reading label maps needs Pillow: pip install 'gamut[server]' (or pillow)") from exc

    if isinstance(source, bytes | bytearray | memoryview):
        source = io.BytesIO(bytes(source))
    elif not isinstance(source, str | Path):
        source.seek(0)
    decode_errors = (OSError, SyntaxError, ValueError, EOFError, struct.error, zlib.error)
    try:
        with Image.open(source, formats=["PNG"]) as im:
            width, height = im.size
            if width * height > max_pixels:
                raise PNGFormatError(f"{width} x {height} pixels is more than a label map may have ({max_pixels} pixels, "
                                     "e.g. 2560 x 1600, the DLP projector's frame); give a smaller map")
            if im.mode not in LABEL_MAP_MODES:
                raise PNGFormatError(f"a label map's mode must be 1-bit or 8-bit greyscale, palette, RGB or RGBA; this one "
                                     f"is {im.mode!r} (convert it, e.g. to a palette image)")
            im.load()
            values = np.asarray(im)
            mode = im.mode
    except UnidentifiedImageError as exc:
        raise PNGFormatError("not a PNG file") from exc
    except PNGFormatError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:  # Pillow's own limit, at open
        raise PNGFormatError(f"the image has more pixels than a label map may have ({max_pixels}); Pillow: {exc}") from exc
    except decode_errors as exc:  # Pillow's decoders: a damaged or truncated file
        raise PNGFormatError(f"cannot read the PNG ({type(exc).__name__}: {exc})") from exc
    if mode in ("RGB", "RGBA"):
        if mode == "RGBA" and not np.all(values[..., 3] == 255):
            raise PNGFormatError(f"{int(np.count_nonzero(values[..., 3] != 255))} pixels of the RGBA label map are not "
                                 "opaque; a label is a colour: flatten the map onto an opaque background")
        rgb = values[..., :3].astype(np.int64)
        labels = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    else:
        labels = values.astype(np.int64)
    return LabelMap(labels=labels, mode=mode)


__all__ = ["LABEL_MAP_MAX_PIXELS", "LABEL_MAP_MODES", "LabelMap", "PNGFormatError", "PNGImage", "decode_png", "encode_png",
           "read_label_map", "read_png", "write_png"]
