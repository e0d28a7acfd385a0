"""DLP greyscale microstructure (DESIGN section 5, [Luongo2020]_).

The pipeline, one module each:

* :mod:`~gamut.dlp.noise`: sparse convolution noise, closed form, exactly as
  specified (:func:`noise_at` anywhere, :func:`noise_plane` fast on a layer);
* :mod:`~gamut.dlp.patterns`: noise, sinusoid and ridge patterns, wanted
  relative heights in [0, 1] (:func:`make_pattern` builds one by name);
* :mod:`~gamut.dlp.printer`: the ``dlp`` profile, :class:`DLPPrinter`: cure
  depth f and its inverse, pitch by lens, projector, grey depth, membrane;
* :mod:`~gamut.dlp.surface`: the printed height field [um], ground noise
  included (:func:`printed_surface`);
* :mod:`~gamut.dlp.roughness`: Sa and Sq [um];
* :mod:`~gamut.dlp.layers`: the greyscale top layer and the layer stack of a
  planar sample (files: :mod:`gamut.io.png`, :mod:`gamut.io.layerstack`).
"""

from __future__ import annotations

from gamut.dlp.layers import LayerImage, LayerStack, layer_image, planar_sample
from gamut.dlp.noise import noise_at, noise_plane
from gamut.dlp.patterns import (
    PATTERNS,
    NoisePattern,
    Pattern,
    RidgePattern,
    SinusoidPattern,
    make_pattern,
    noise_pattern,
    ridge_pattern,
    sinusoid_pattern,
)
from gamut.dlp.printer import GROUND_OCTAVES, LENS_PITCH_UM, DLPPrinter, cure_height, grey_for_height, quantise_grey
from gamut.dlp.roughness import sa_um, sq_um
from gamut.dlp.surface import HeightField, ground_noise, printed_surface

__all__ = [
    "GROUND_OCTAVES",
    "LENS_PITCH_UM",
    "PATTERNS",
    "DLPPrinter",
    "HeightField",
    "LayerImage",
    "LayerStack",
    "NoisePattern",
    "Pattern",
    "RidgePattern",
    "SinusoidPattern",
    "cure_height",
    "grey_for_height",
    "ground_noise",
    "layer_image",
    "make_pattern",
    "noise_at",
    "noise_pattern",
    "noise_plane",
    "planar_sample",
    "printed_surface",
    "quantise_grey",
    "ridge_pattern",
    "sa_um",
    "sinusoid_pattern",
    "sq_um",
]
