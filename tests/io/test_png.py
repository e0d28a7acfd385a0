"""8-bit greyscale PNG: the chunks the specification prescribes, round trips, all five row filters, bad files."""

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.extra import numpy as hnp

from gamut.errors import InvalidParameterError
from gamut.io.png import PNGFormatError, decode_png, encode_png, read_png, write_png


def chunks(data):
    """Split a PNG into (type, body) after checking the signature and every CRC independently."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    out, pos = [], 8
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF
        out.append((kind, body))
        pos += 12 + n
    return out


def test_chunks_follow_the_specification():
    img = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    cs = chunks(encode_png(img, pitch_um=7.54, text={"pattern": "noise"}))
    kinds = [k for k, _ in cs]
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and b"IDAT" in kinds
    assert kinds.index(b"pHYs") < kinds.index(b"IDAT")
    assert struct.unpack(">IIBBBBB", cs[0][1]) == (4, 3, 8, 0, 0, 0, 0)  # width, height, 8 bit, greyscale
    phys = dict(cs)[b"pHYs"]
    assert struct.unpack(">IIB", phys) == (round(1e6 / 7.54), round(1e6 / 7.54), 1)  # pixels per metre
    texts = dict(body.split(b"\x00", 1) for k, body in cs if k == b"tEXt")
    assert float(texts[b"pitch_um"]) == 7.54 and texts[b"pattern"] == b"noise" and texts[b"Software"] == b"gamut"
    assert float(texts[b"width_mm"]) == pytest.approx(4 * 7.54e-3) and float(texts[b"height_mm"]) == pytest.approx(3 * 7.54e-3)
    raw = zlib.decompress(b"".join(body for k, body in cs if k == b"IDAT"))
    assert len(raw) == 3 * (4 + 1)  # one filter byte per row


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.uint8, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=40)))
def test_round_trip(img):
    back = decode_png(encode_png(img, pitch_um=15.08))
    assert np.array_equal(back.values, img) and back.pitch_um == 15.08


def encode_with_filter(img, kind):
    """An independent encoder: every row with filter ``kind`` (PNG specification section 9), bpp = 1."""
    rows = []
    prev = np.zeros(img.shape[1], dtype=np.int64)
    for row in img.astype(np.int64):
        left = np.concatenate([[0], row[:-1]])
        upleft = np.concatenate([[0], prev[:-1]])
        if kind == 0:
            f = row
        elif kind == 1:
            f = row - left
        elif kind == 2:
            f = row - prev
        elif kind == 3:
            f = row - (left + prev) // 2
        else:
            p = left + prev - upleft
            pa, pb, pc = np.abs(p - left), np.abs(p - prev), np.abs(p - upleft)
            f = row - np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, upleft))
        rows.append(bytes([kind]) + (f % 256).astype(np.uint8).tobytes())
        prev = row

    def chunk(k, b):
        return struct.pack(">I", len(b)) + k + b + struct.pack(">I", zlib.crc32(k + b) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", img.shape[1], img.shape[0], 8, 0, 0, 0, 0)
    idat = zlib.compress(b"".join(rows))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat[:7]) + chunk(b"IDAT", idat[7:]) + chunk(b"IEND", b"")


@pytest.mark.parametrize("kind", [0, 1, 2, 3, 4])
def test_reads_every_row_filter_and_split_idat(kind):
    img = np.random.default_rng(kind).integers(0, 256, (17, 23), dtype=np.uint8)
    img[5:9] = 250  # runs, where Sub and Up matter
    back = decode_png(encode_with_filter(img, kind))
    assert np.array_equal(back.values, img) and back.pitch_um is None


def test_file_round_trip_and_pitch_from_phys_alone(tmp_path):
    img = np.full((5, 6), 128, dtype=np.uint8)
    path = tmp_path / "layer.png"
    write_png(path, img, pitch_um=7.54)
    assert np.array_equal(read_png(path).values, img)
    # a PNG with pHYs but no text: the pitch comes back from pixels per metre
    data = encode_png(img, pitch_um=7.54)
    kept = [(k, b) for k, b in chunks(data) if k != b"tEXt"]
    stripped = b"\x89PNG\r\n\x1a\n" + b"".join(
        struct.pack(">I", len(b)) + k + b + struct.pack(">I", zlib.crc32(k + b) & 0xFFFFFFFF) for k, b in kept)
    assert decode_png(stripped).pitch_um == pytest.approx(7.54, rel=1e-5)


def test_bad_files_and_images_are_refused():
    good = encode_png(np.zeros((2, 2), dtype=np.uint8))
    with pytest.raises(PNGFormatError, match="signature"):
        decode_png(b"GIF89a" + good[6:])
    corrupt = bytearray(good)
    corrupt[20] ^= 0xFF  # inside IHDR
    with pytest.raises(PNGFormatError, match="CRC"):
        decode_png(bytes(corrupt))
    with pytest.raises(PNGFormatError, match="IEND"):
        decode_png(good[:-12])
    rgb = bytearray(good)
    rgb[8 + 8 + 9] = 2  # colour type 2 (RGB), CRC fixed below
    body = bytes(rgb[16:29])
    rgb[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + body) & 0xFFFFFFFF)
    with pytest.raises(PNGFormatError, match="colour type 2"):
        decode_png(bytes(rgb))
    with pytest.raises(InvalidParameterError):
        encode_png(np.zeros((2, 2, 4), dtype=np.uint8))  # RGBA is not written
    with pytest.raises(InvalidParameterError):
        encode_png(np.full((2, 2), 300))
    with pytest.raises(InvalidParameterError):
        encode_png(np.zeros((2, 2), dtype=np.uint8), text={"bad\nkey": "x"})


def test_rgb_images_are_written_as_colour_type_2():
    """Plots are RGB; the bytes are checked by hand: IHDR colour type 2, rows of 3 bytes a pixel, Up filter."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(5, 7, 3), dtype=np.uint8)
    data = encode_png(img)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    cols, rows, depth, colour = struct.unpack(">IIBB", data[16:26])
    assert (cols, rows, depth, colour) == (7, 5, 8, 2)
    start = data.index(b"IDAT") + 4
    (length,) = struct.unpack(">I", data[start - 8:start - 4])
    raw = np.frombuffer(zlib.decompress(data[start:start + length]), dtype=np.uint8).reshape(5, 1 + 7 * 3)
    assert np.all(raw[:, 0] == 2)  # Up
    rows_out = np.cumsum(raw[:, 1:].astype(np.int64), axis=0) % 256
    assert np.array_equal(rows_out.reshape(5, 7, 3), img)
