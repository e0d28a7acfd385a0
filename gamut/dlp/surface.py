"""The printed-surface model: the height field a DLP printer makes of a pattern.

DESIGN section 5, after [Luongo2020]_. For a wanted relative height I(x)
(a :class:`~gamut.dlp.patterns.Pattern`) the printer exposes the grey level
g = quantise(clamp(f^-1(I), 0, 1)) (:meth:`DLPPrinter.exposure`), which cures
f(g), and adds roughness of its own (membrane, cleaning), the ground noise

    ground(x) = 2/3 noise(x / 50) + 1/9 noise(x / 25) + 1/12 noise(x / 2),   x in um,

in the same relative units. The printed surface is

    height(x) = tau clamp(f(g(x)) + ground(x), lo, hi)   [um],

the clamp [lo, hi] (default [0, 1]) standing for the membrane flattening
peaks. Heights are measured from the top of the previous (full) layer.

Sampling. Samples sit at the centres of the projector pixels, spacing the
pitch (7.54 um with the 1x lens), or ``supersample`` times finer (sample
(i + 1/2) pitch / s). Between pixel centres the pattern itself is evaluated,
not a staircase: light spreads in the resin and the cured relief is smooth at
the scale of a pixel, while the ground noise is a property of the surface
anywhere. At ``supersample=1`` the samples are exactly the pixels of the
layer image (:func:`gamut.dlp.layers.layer_image`).

Periodicity. The height field is **not periodic**: the noise has no period
within a layer, and a sinusoid or ridges repeat over the patch only when its
size happens to be a multiple of their period. Consumers treat the patch as
large enough that its edges do not matter: a 2 x 2 mm patch holds 64 x 64 cells
of the B = 32 noise and 40 x 40 cells of the coarsest ground octave.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.dlp.noise import noise_plane
from gamut.dlp.patterns import Pattern
from gamut.dlp.printer import GROUND_OCTAVES, DLPPrinter
from gamut.errors import InvalidParameterError

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


def ground_noise(
    x_um: ArrayLike,
    y_um: ArrayLike,
    octaves: tuple[tuple[float, float], ...] = GROUND_OCTAVES,
    *,
    threads: int | None = None,
) -> FloatArray:
    """Return the printer's ground noise, sum of w noise(x / s) over the octaves (w, s) [layers].

    Parameters
    ----------
    x_um, y_um : array_like [um]
        Positions, broadcast against each other (``x[None, :]``, ``y[:, None]``
        for a grid); z = 0.
    octaves : tuple of (weight, cell size [um])
        Default :data:`~gamut.dlp.printer.GROUND_OCTAVES`, the published model.
    threads : int, optional
        Worker threads of the noise evaluation.

    Returns
    -------
    ndarray
        Ground noise in relative height (grey-level) units, mean about 0.
    """
    x, y = np.asarray(x_um, dtype=np.float64), np.asarray(y_um, dtype=np.float64)
    total = np.zeros(np.broadcast_shapes(x.shape, y.shape))
    for weight, cell_um in octaves:
        total += weight * noise_plane(x / cell_um, y / cell_um, threads=threads)
    return total


@dataclass(frozen=True)
class HeightField:
    """A height field on a regular grid.

    Attributes
    ----------
    heights_um : ndarray (n_y, n_x) [um]
        Heights; row k is y = origin_y + (k + 1/2) spacing, column i is
        x = origin_x + (i + 1/2) spacing.
    spacing_um : float [um]
        Sample spacing (the pixel pitch over the supersampling factor).
    origin_um : (float, float) [um]
        Corner (x, y) of the patch.
    pitch_um : float [um]
        The projector's pixel pitch.
    periodic : bool
        Whether the field wraps around at the patch edges (never, for now).
    """

    heights_um: FloatArray
    spacing_um: float
    origin_um: tuple[float, float]
    pitch_um: float
    periodic: bool = False

    @property
    def shape(self) -> tuple[int, int]:
        """(n_y, n_x)."""
        return (int(self.heights_um.shape[0]), int(self.heights_um.shape[1]))

    @property
    def x_um(self) -> FloatArray:
        """Sample positions along x [um], (n_x,)."""
        return self.origin_um[0] + (np.arange(self.shape[1], dtype=np.float64) + 0.5) * self.spacing_um

    @property
    def y_um(self) -> FloatArray:
        """Sample positions along y [um], (n_y,)."""
        return self.origin_um[1] + (np.arange(self.shape[0], dtype=np.float64) + 0.5) * self.spacing_um

    @property
    def size_mm(self) -> tuple[float, float]:
        """Extent (x, y) of the patch [mm]."""
        return (self.shape[1] * self.spacing_um / 1000.0, self.shape[0] * self.spacing_um / 1000.0)


def sample_positions(
    printer: DLPPrinter, size_mm: tuple[float, float], *, origin_mm: tuple[float, float] = (0.0, 0.0), supersample: int = 1
) -> tuple[FloatArray, FloatArray]:
    """Return the sample positions x (n_x,) and y (n_y,) [um] of a region, at the pitch over ``supersample``.

    Raises
    ------
    InvalidParameterError
        For a region that is empty or larger than the projector
        (``size_mm``), a supersampling factor below 1, or a non-finite origin.
    """
    if not (isinstance(supersample, int | np.integer) and supersample >= 1):
        raise InvalidParameterError("supersample", f"must be an integer >= 1, got {supersample!r}")
    if not all(math.isfinite(v) for v in origin_mm):
        raise InvalidParameterError("origin_mm", f"must be finite, got {origin_mm}")
    nx, ny = printer.region_px(size_mm)
    spacing = printer.pitch_um / supersample
    x = 1000.0 * origin_mm[0] + (np.arange(nx * supersample, dtype=np.float64) + 0.5) * spacing
    y = 1000.0 * origin_mm[1] + (np.arange(ny * supersample, dtype=np.float64) + 0.5) * spacing
    return x, y


def printed_surface(
    pattern: Pattern,
    printer: DLPPrinter | None = None,
    size_mm: tuple[float, float] = (2.0, 2.0),
    *,
    origin_mm: tuple[float, float] = (0.0, 0.0),
    supersample: int = 1,
    ground: bool = True,
    threads: int | None = None,
) -> HeightField:
    """Return the height field [um] the printer makes of ``pattern`` on a planar patch.

    Parameters
    ----------
    pattern : Pattern
        The wanted relative heights (:func:`gamut.dlp.patterns.make_pattern`).
    printer : DLPPrinter, optional
        The profile; default the published one (1x lens, 8 bit).
    size_mm : (float, float) [mm]
        Patch size (x, y), rounded to whole pixels; at most the projector frame.
    origin_mm : (float, float) [mm]
        Corner of the patch in pattern coordinates.
    supersample : int
        Samples per pixel pitch along each axis, >= 1.
    ground : bool
        Add the printer's ground noise (the published model does).
    threads : int, optional
        Worker threads of the noise evaluation.

    Returns
    -------
    HeightField
        Heights tau clamp(f(g) + ground, lo, hi) [um], in [tau lo, tau hi];
        not periodic (see the module notes).
    """
    printer = printer or DLPPrinter()
    x, y = sample_positions(printer, size_mm, origin_mm=origin_mm, supersample=supersample)
    wanted = pattern.relative_height(x[None, :], y[:, None], threads=threads)
    relative = printer.printed_height(wanted)
    if ground:
        relative += ground_noise(x[None, :], y[:, None], printer.ground_octaves, threads=threads)
    lo, hi = printer.membrane
    heights = printer.tau_um * np.clip(relative, lo, hi)
    log.info("printed surface: %s %s, %d x %d samples at %.4g um", pattern.name, pattern.params(), len(x), len(y),
             printer.pitch_um / supersample)
    return HeightField(
        heights_um=heights,
        spacing_um=printer.pitch_um / supersample,
        origin_um=(1000.0 * origin_mm[0], 1000.0 * origin_mm[1]),
        pitch_um=printer.pitch_um,
    )


__all__ = ["HeightField", "ground_noise", "printed_surface", "sample_positions"]
