"""Layer images: what the projector shows, calibration included.

DESIGN sections 5 and 9. The top layer of a sample holds, per projector pixel,
the grey level g = quantise(clamp(f^-1(I), 0, 1)) that cures the pattern's
wanted relative height I at the pixel centre (:meth:`DLPPrinter.exposure`),
written as bytes round(255 g) (an L-level printer's level k as
round(255 k / (L - 1)), so 16 levels are the bytes 0, 17, ..., 255).

Image layout: pixel (row r, column c) is the projector pixel whose centre is
x = origin_x + (c + 1/2) pitch, y = origin_y + (r + 1/2) pitch; row 0 is
written first, so an image viewer shows +y downward. Whether the printer
mirrors the image is its own setting (the archive's config says none).

A planar sample of N layers (:func:`planar_sample`) is N - 1 bulk layers at
full exposure over the sample's footprint and the greyscale top layer, each a
full projector frame with the footprint centred in it (black elsewhere).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gamut.dlp.patterns import Pattern
from gamut.dlp.printer import DLPPrinter, bytes_to_grey, grey_to_bytes
from gamut.dlp.surface import sample_positions
from gamut.errors import InvalidParameterError

log = logging.getLogger(__name__)

ByteImage = NDArray[np.uint8]


@dataclass(frozen=True)
class LayerImage:
    """A greyscale layer image at the projector pitch.

    Attributes
    ----------
    values : ndarray (n_y, n_x) of uint8
        Bytes round(255 g) of the grey levels g.
    pitch_um : float [um]
        Pixel pitch on the build plate.
    origin_mm : (float, float) [mm]
        Corner (x, y) of the region in pattern coordinates.
    grey_levels : int
        The grey depth the values were quantised to.
    """

    values: ByteImage
    pitch_um: float
    origin_mm: tuple[float, float]
    grey_levels: int

    @property
    def size_mm(self) -> tuple[float, float]:
        """Physical size (x, y) of the image [mm]."""
        return (self.values.shape[1] * self.pitch_um / 1000.0, self.values.shape[0] * self.pitch_um / 1000.0)

    def grey(self) -> NDArray[np.float64]:
        """Return the grey levels in [0, 1]."""
        return bytes_to_grey(self.values)


def layer_image(
    pattern: Pattern,
    printer: DLPPrinter | None = None,
    size_mm: tuple[float, float] = (2.0, 2.0),
    *,
    origin_mm: tuple[float, float] = (0.0, 0.0),
    threads: int | None = None,
) -> LayerImage:
    """Return the calibration-corrected greyscale top layer of ``pattern`` over a region.

    Parameters
    ----------
    pattern : Pattern
        The wanted relative heights.
    printer : DLPPrinter, optional
        The profile (calibration, pitch, grey depth); default the published one.
    size_mm : (float, float) [mm]
        Region size (x, y), rounded to whole pixels; at most the projector frame.
    origin_mm : (float, float) [mm]
        Corner of the region in pattern coordinates.
    threads : int, optional
        Worker threads of the noise evaluation.

    Returns
    -------
    LayerImage
        One byte per pixel; cured, pixel (r, c) grows tau f(values / 255) [um].
    """
    printer = printer or DLPPrinter()
    x, y = sample_positions(printer, size_mm, origin_mm=origin_mm)
    grey = printer.exposure(pattern.relative_height(x[None, :], y[:, None], threads=threads))
    return LayerImage(values=grey_to_bytes(grey), pitch_um=printer.pitch_um, origin_mm=origin_mm, grey_levels=printer.grey_levels)


def frame_offset(printer: DLPPrinter, shape: tuple[int, int]) -> tuple[int, int]:
    """Return the (column, row) of the top-left pixel of a centred (n_y, n_x) image in the projector frame."""
    width, height = printer.projector_px
    if shape[0] > height or shape[1] > width:
        raise InvalidParameterError("size_mm", f"{shape[1]} x {shape[0]} pixels do not fit the {width} x {height} frame")
    return ((width - shape[1]) // 2, (height - shape[0]) // 2)


def in_frame(image: ByteImage, printer: DLPPrinter) -> ByteImage:
    """Return a full projector frame (n_y, n_x) = (rows, columns) with ``image`` centred in it, black elsewhere."""
    width, height = printer.projector_px
    col, row = frame_offset(printer, (image.shape[0], image.shape[1]))
    frame = np.zeros((height, width), dtype=np.uint8)
    frame[row : row + image.shape[0], col : col + image.shape[1]] = image
    return frame


@dataclass(frozen=True)
class LayerStack:
    """The layers of a planar sample, bottom first, as full projector frames.

    Attributes
    ----------
    bulk : ndarray (rows, columns) of uint8
        Every layer but the last: full exposure (255) on the footprint.
    top : ndarray (rows, columns) of uint8
        The last layer: the greyscale pattern on the footprint.
    layers : int
        Number of layers, >= 1.
    layer_height_um : float [um]
        Layer thickness tau.
    pitch_um : float [um]
        Pixel pitch.
    offset_px : (int, int)
        (column, row) of the footprint's top-left pixel in the frame.
    footprint_px : (int, int)
        (n_x, n_y) of the footprint.
    """

    bulk: ByteImage
    top: ByteImage
    layers: int
    layer_height_um: float
    pitch_um: float
    offset_px: tuple[int, int]
    footprint_px: tuple[int, int]

    def frame(self, index: int) -> ByteImage:
        """Return the frame of layer ``index`` (0 = bottom); the bulk frame is one shared array."""
        if not 0 <= index < self.layers:
            raise IndexError(f"layer {index} of {self.layers}")
        return self.top if index == self.layers - 1 else self.bulk

    @property
    def height_mm(self) -> float:
        """Nominal height of the stack, layers x tau [mm]."""
        return self.layers * self.layer_height_um / 1000.0


def planar_sample(
    pattern: Pattern,
    printer: DLPPrinter | None = None,
    size_mm: tuple[float, float] = (10.0, 10.0),
    layers: int = 10,
    *,
    origin_mm: tuple[float, float] = (0.0, 0.0),
    threads: int | None = None,
) -> LayerStack:
    """Return the layer stack of a planar sample whose top layer carries ``pattern``.

    Parameters
    ----------
    pattern : Pattern
        The top layer's wanted relative heights.
    printer : DLPPrinter, optional
        The profile; default the published one.
    size_mm : (float, float) [mm]
        Footprint (x, y), centred in the projector frame.
    layers : int
        Number of layers N >= 1: N - 1 full layers, then the pattern.
    origin_mm : (float, float) [mm]
        Corner of the footprint in pattern coordinates.
    threads : int, optional
        Worker threads of the noise evaluation.
    """
    if not (isinstance(layers, int | np.integer) and layers >= 1):
        raise InvalidParameterError("layers", f"must be an integer >= 1, got {layers!r}")
    printer = printer or DLPPrinter()
    image = layer_image(pattern, printer, size_mm, origin_mm=origin_mm, threads=threads)
    top = in_frame(image.values, printer)
    bulk = in_frame(np.full(image.values.shape, 255, dtype=np.uint8), printer)
    col, row = frame_offset(printer, (image.values.shape[0], image.values.shape[1]))
    log.info("planar sample: %d layers, footprint %d x %d px at (%d, %d)", layers, *image.values.shape[::-1], col, row)
    return LayerStack(
        bulk=bulk,
        top=top,
        layers=int(layers),
        layer_height_um=printer.tau_um,
        pitch_um=printer.pitch_um,
        offset_px=(col, row),
        footprint_px=(int(image.values.shape[1]), int(image.values.shape[0])),
    )


__all__ = ["LayerImage", "LayerStack", "frame_offset", "in_frame", "layer_image", "planar_sample"]
