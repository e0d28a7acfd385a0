"""Layer images and the layer stack of a planar sample."""

import numpy as np
import pytest

from gamut.dlp import DLPPrinter, layer_image, make_pattern, planar_sample, printed_surface
from gamut.dlp.layers import frame_offset, in_frame
from gamut.errors import InvalidParameterError

NOISE = make_pattern("noise", amplitude=0.625, frequency=32.0)


@pytest.mark.parametrize("levels", [256, 16])
def test_layer_image_holds_quantised_f_inverse_of_the_wanted_heights(levels):
    printer = DLPPrinter(grey_levels=levels)
    img = layer_image(NOISE, printer, (0.8, 0.5), origin_mm=(0.3, 0.1))
    assert img.values.dtype == np.uint8 and img.values.shape == printer.region_px((0.8, 0.5))[::-1]
    assert img.pitch_um == 7.54 and img.size_mm == pytest.approx((img.values.shape[1] * 7.54e-3, img.values.shape[0] * 7.54e-3))
    x = 300.0 + (np.arange(img.values.shape[1]) + 0.5) * 7.54
    y = 100.0 + (np.arange(img.values.shape[0]) + 0.5) * 7.54
    wanted = NOISE.relative_height(x[None, :], y[:, None])
    ideal = np.clip(printer.grey_for_height(wanted), 0.0, 1.0)
    assert np.max(np.abs(img.grey() - ideal)) <= 0.5 / (levels - 1) + 1e-12  # at most half a grey step off
    assert len(np.unique(img.values)) <= levels
    # curing the image grows the no-ground printed surface, pixel for pixel
    hf = printed_surface(NOISE, printer, (0.8, 0.5), origin_mm=(0.3, 0.1), ground=False)
    assert np.allclose(18.0 * printer.cure_height(img.grey()), hf.heights_um, atol=1e-9)


def test_frames_centre_the_footprint():
    printer = DLPPrinter()
    image = np.full((100, 300), 7, dtype=np.uint8)
    frame = in_frame(image, printer)
    col, row = frame_offset(printer, image.shape)
    assert frame.shape == (1600, 2560) and (col, row) == (1130, 750)
    assert np.count_nonzero(frame) == image.size and np.all(frame[row:row + 100, col:col + 300] == 7)
    with pytest.raises(InvalidParameterError):
        frame_offset(printer, (1601, 10))


def test_planar_sample_is_full_layers_under_the_greyscale_top():
    printer = DLPPrinter(lens="2x")
    stack = planar_sample(NOISE, printer, (3.0, 2.0), layers=4)
    img = layer_image(NOISE, printer, (3.0, 2.0))
    nx, ny = printer.region_px((3.0, 2.0))
    assert stack.layers == 4 and stack.footprint_px == (nx, ny) and stack.height_mm == pytest.approx(0.072)
    col, row = stack.offset_px
    assert [stack.frame(i) is stack.bulk for i in range(4)] == [True, True, True, False]
    assert np.all(stack.bulk[row:row + ny, col:col + nx] == 255) and np.count_nonzero(stack.bulk) == nx * ny
    assert np.array_equal(stack.top[row:row + ny, col:col + nx], img.values)
    assert np.count_nonzero(stack.top[:row]) == 0 and np.count_nonzero(stack.top[:, col + nx:]) == 0
    with pytest.raises(IndexError):
        stack.frame(4)
    with pytest.raises(InvalidParameterError):
        planar_sample(NOISE, printer, (3.0, 2.0), layers=0)
