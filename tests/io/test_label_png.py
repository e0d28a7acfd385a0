"""Label maps read with Pillow (gamut.io.png.read_label_map): the label of a pixel per mode, and hostile files.

The maps are drawn with Pillow as an image editor saves them; the decompression bombs are written by the PNG
specification (W3C / ISO/IEC 15948: IHDR, one zlib-compressed IDAT of filtered scanlines, IEND) so that making one
costs the test no memory: a 20000 x 20000 1-bit bomb is 50 MB of scanlines that deflate to about 50 kB.
"""

from __future__ import annotations

import io
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gamut.io.png import LABEL_MAP_MAX_PIXELS, PNGFormatError, decode_png, encode_png, read_label_map

ROOT = Path(__file__).resolve().parents[2]


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def bomb(width: int, height: int, bit_depth: int = 1, filter_type: int = 0) -> bytes:
    """A valid greyscale PNG of ``width`` x ``height`` black pixels, compressed row by row (never held inflated).

    Every row has the filter ``filter_type`` (0 None ... 4 Paeth): of zeros, each decodes to zeros.
    """
    row = bytes([filter_type]) + b"\x00" * ((width * bit_depth + 7) // 8)  # the filter type, then the packed samples
    deflate = zlib.compressobj(9)
    idat = b"".join(deflate.compress(row) for _ in range(height)) + deflate.flush()
    header = struct.pack(">IIBBBBB", width, height, bit_depth, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")


def saved(image: Image.Image, **options) -> bytes:
    out = io.BytesIO()
    image.save(out, "PNG", **options)
    return out.getvalue()


def test_an_8_bit_greyscale_map_reads_as_before():
    values = np.arange(6 * 7, dtype=np.uint8).reshape(6, 7) * 6
    data = encode_png(values)
    got = read_label_map(data)
    assert got.mode == "L" and got.labels.dtype == np.int64
    np.testing.assert_array_equal(got.labels, decode_png(data).values)  # the label of a grey pixel is its value


def test_a_1_bit_map_labels_black_0_and_white_1():
    bits = np.zeros((5, 9), dtype=bool)
    bits[:, 4:] = True
    got = read_label_map(saved(Image.fromarray(bits)))
    assert got.mode == "1"
    np.testing.assert_array_equal(got.labels, bits.astype(np.int64))


def test_a_palette_map_labels_each_pixel_by_its_palette_index():
    index = np.array([[0, 1, 2], [2, 2, 7]], dtype=np.uint8)
    image = Image.fromarray(index, mode="L").convert("P")  # identity palette first, then the colours people chose
    palette = [0] * 768
    palette[0:3], palette[3:6], palette[6:9], palette[21:24] = [255, 0, 0], [0, 255, 0], [255, 0, 0], [0, 0, 255]
    image.putpalette(palette)
    got = read_label_map(saved(image, optimize=False))
    assert got.mode == "P"
    np.testing.assert_array_equal(got.labels, index)  # indices 0 and 2 share a colour and are still two labels


def test_an_rgb_map_labels_each_colour_by_its_hex_number():
    rgb = np.zeros((2, 3, 3), dtype=np.uint8)
    rgb[0, 0] = (255, 0, 0)
    rgb[0, 1] = (0, 128, 255)
    rgb[1, 2] = (1, 2, 3)
    got = read_label_map(saved(Image.fromarray(rgb)))
    assert got.mode == "RGB"
    assert got.labels[0, 0] == 0xFF0000 and got.labels[0, 1] == 0x0080FF and got.labels[1, 2] == 0x010203
    assert got.labels[1, 0] == 0 and len(np.unique(got.labels)) == 4


def test_an_opaque_rgba_map_labels_as_rgb_and_a_translucent_one_is_refused():
    rgba = np.full((2, 2, 4), 255, dtype=np.uint8)
    rgba[0, 0, :3] = (10, 20, 30)
    got = read_label_map(saved(Image.fromarray(rgba)))
    assert got.mode == "RGBA" and got.labels[0, 0] == 0x0A141E and got.labels[1, 1] == 0xFFFFFF
    rgba[1, 1, 3] = 128
    with pytest.raises(PNGFormatError, match="1 pixels of the RGBA label map are not opaque"):
        read_label_map(saved(Image.fromarray(rgba)))


@pytest.mark.parametrize("data, message", [
    (b"not a png", "not a PNG"),
    (saved(Image.new("I;16", (4, 4))), "mode must be"),
    (saved(Image.new("LA", (4, 4))), "mode must be"),
    (encode_png(np.random.default_rng(1).integers(0, 256, (40, 40), dtype=np.uint8))[:-300], "cannot read the PNG"),
])
def test_files_that_are_no_label_map_are_refused(data, message):  # the last: cut in its image data
    with pytest.raises(PNGFormatError, match=message):
        read_label_map(data)


def test_a_gif_is_refused_although_pillow_reads_it():
    out = io.BytesIO()
    Image.new("P", (4, 4)).save(out, "GIF")
    with pytest.raises(PNGFormatError, match="not a PNG"):
        read_label_map(out.getvalue())


def test_the_pixel_limit_is_the_dlp_frame():
    assert LABEL_MAP_MAX_PIXELS == 2560 * 1600
    assert read_label_map(bomb(2560, 1600)).labels.shape == (1600, 2560)
    with pytest.raises(PNGFormatError, match="2561 x 1600 pixels is more than a label map may have"):
        read_label_map(bomb(2561, 1600))


_MEASURE = """
import resource, sys, time
from gamut.io.png import PNGFormatError, read_label_map
data = open(sys.argv[1], "rb").read()
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
start = time.perf_counter()
try:
    read_label_map(data)
    outcome = "read"
except PNGFormatError as exc:
    outcome = str(exc)
seconds = time.perf_counter() - start
grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
print(f"{seconds!r}\\t{grown_kib}\\t{outcome}")
"""


@pytest.mark.parametrize("bit_depth", [1, 8])
def test_a_decompression_bomb_is_refused_at_once_without_inflating(tmp_path, bit_depth):
    data = bomb(20_000, 20_000, bit_depth)  # 50 MB (1 bit) or 400 MB (8 bits) of pixels
    assert len(data) < 500_000
    with pytest.raises(Image.DecompressionBombError, match="400000000 pixels"):  # a real PNG to Pillow, of that size
        Image.open(io.BytesIO(data))
    path = tmp_path / "bomb.png"
    path.write_bytes(data)
    # peak RSS of a fresh process (ru_maxrss, KiB on Linux) before and after the read, beside nothing else
    out = subprocess.run([sys.executable, "-c", _MEASURE, str(path)], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=True).stdout
    seconds, grown_kib, outcome = out.strip().split("\t")
    assert "more pixels than a label map may have" in outcome, outcome
    assert float(seconds) < 1.0
    assert int(grown_kib) < 20 * 1024, f"peak RSS grew by {int(grown_kib) / 1024:.0f} MiB"


def test_the_layer_image_reader_inflates_no_more_than_its_header_says():
    # a 10 x 10 header over 400 MB of zeros: zlib.decompress inflated all of it before
    bombed = bomb(20_000, 20_000, 8)
    header = struct.pack(">IIBBBBB", 10, 10, 8, 0, 0, 0, 0)
    data = bombed[:8] + _chunk(b"IHDR", header) + bombed[8 + 25:]
    start = time.perf_counter()
    with pytest.raises(PNGFormatError, match="image data holds more than 110 bytes, expected 110"):
        decode_png(data)
    assert time.perf_counter() - start < 0.5
