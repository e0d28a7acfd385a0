"""The printed-surface model: the height field a DLP printer makes of a pattern.

DESIGN section 5, after [Luongo2020]_. For a wanted relative height I(x)
(a :class:`~gamut.dlp.patterns.Pattern`) the printer exposes the grey level
g = quantise(clamp(f^-1(I), 0, 1)) (:meth:`DLPPrinter.exposure`), which cures
f(g), and adds roughness of its own (membrane, cleaning), the ground noise

    ground(x) = 2/3 noise(x / 50) + 1/9 noise(x / 25) + 1/12 noise(x / 2),   x in um,

in the same relative units, scaled by the profile's ``ground_scale`` s. The
membrane clamps what cures within the layer gap,

    c(x) = clamp(f(g(x)) + s ground(x), lo, hi)   [layers],

(default [0, 1]) and the printed relief over-shoots at the steps between
projector pixels by the profile's ``step_gain`` k (:func:`step_overshoot`):

    height(x) = tau (c(x) + k (c(x) - (G_p * c)(x)))   [um],

G_p a Gaussian of standard deviation one pixel pitch p. Heights are measured
from the top of the previous (full) layer; with k > 0 they leave [tau lo,
tau hi], the relief reaching beyond one layer.

The class defaults of :class:`DLPPrinter` (k = 0, s = 1) are the published
model; the shipped ``dlp`` profile carries the fitted k and s.

Why the step term (Notes). [Luongo2020]_ Table 1 (2 x 2 mm samples, 1x lens)
measures Sa and Sq that rise with the noise frequency B at a fixed amplitude
A (by 31-44 % from B = 16 to 32/mm) and, at (A, B) = (3, 32), an Sq of
10.1 um, more than the 9 um any relief within one 18 um layer can have. The
model of DESIGN section 5 alone cannot do either: B only rescales x there, so
its Sa and Sq do not depend on B, and it is bounded by one layer. Lateral
blur of the exposure (light bleeding) makes roughness fall with B, the
opposite. What grows with B at a fixed A is the slope of the relief, and
with it the height of the steps between neighbouring projector pixels, each
exposed at its own grey level (the step is about A B p times the noise's
gradient), and the relief's departure from its mean over the neighbouring
pixels (about A B^2 p^2 times its curvature). The data ask for a relief that
over-shoots where it changes on the scale of a pixel: the unsharp-mask form
above, one free parameter k, with the width fixed to the pitch (fitting the
width too drives it to the smallest width at an unbounded gain, the same
one-parameter family). With the ground noise's factor s that is two free
parameters. The physical cause is not separated by these data; candidates
are self-focusing of the exposure in the curing resin (cured resin has the
higher index and draws light into the columns already brighter than their
neighbours) and the membrane's peel pulling at the pixel walls. A relief
gain without the lateral term leaves Sa independent of B, and the membrane
clamp applied after the over-shoot caps Sq at 9 um: both fit worse
(``docs/dlp-calibration.md``). The fit, its residuals and the prediction for
the cell of Table 1 not fitted are in the shipped profile,
``gamut/profiles/data/dlp.json`` and :mod:`gamut.dlp.calibrate`.

The same term acts on every pattern: a sinusoid of wavelength L prints with
its amplitude times 1 + k (1 - exp(-2 pi^2 p^2 / L^2)), 1.91 at L = 50 um and
1.12 at 150 um with the shipped k = 2.51 (1x lens), and the facets of 100 um
ridges steepen. Table 1 measures noise only, so for sinusoids and ridges
this is the model's prediction, not checked against a print.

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
from scipy import ndimage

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


def step_overshoot(relative: ArrayLike, gain: float, sigma_samples: float) -> FloatArray:
    """Return c + k (c - G * c): the relief over-shooting at its pixel-scale steps (module notes).

    Parameters
    ----------
    relative : array_like (n_y, n_x) [layers]
        The clamped relief c on a regular grid.
    gain : float
        k >= 0; 0 returns c unchanged.
    sigma_samples : float
        Standard deviation of the Gaussian G in samples (one pixel pitch: the
        supersampling factor). The patch edges are extended by their nearest
        value (the field is not periodic).

    Returns
    -------
    ndarray
        Same shape; its mean equals c's up to the edge treatment.
    """
    c = np.asarray(relative, dtype=np.float64)
    if gain == 0.0:
        return c.copy()
    return c + gain * (c - ndimage.gaussian_filter(c, sigma_samples, mode="nearest"))


def surface_heights(cured: ArrayLike, ground: ArrayLike | None, printer: DLPPrinter, supersample: int = 1) -> FloatArray:
    """Return the printed heights [um] from the cured relief and the ground noise (module equations).

    Parameters
    ----------
    cured : array_like (n_y, n_x) [layers]
        f(g), what the exposed grey levels cure (:meth:`DLPPrinter.printed_height`).
    ground : array_like (n_y, n_x) or None [layers]
        The published ground noise (:func:`ground_noise`), before the
        profile's ``ground_scale``; None for none.
    printer : DLPPrinter
        Membrane clamp, ``ground_scale``, ``step_gain``, tau.
    supersample : int
        Samples per pixel pitch (the step term's width is one pitch).
    """
    relative = np.asarray(cured, dtype=np.float64)
    if ground is not None:
        relative = relative + printer.ground_scale * np.asarray(ground, dtype=np.float64)
    lo, hi = printer.membrane
    return printer.tau_um * step_overshoot(np.clip(relative, lo, hi), printer.step_gain, float(supersample))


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
        Heights [um] (:func:`surface_heights`); within [tau lo, tau hi] only
        for ``step_gain = 0``; not periodic (see the module notes).
    """
    printer = printer or DLPPrinter()
    x, y = sample_positions(printer, size_mm, origin_mm=origin_mm, supersample=supersample)
    wanted = pattern.relative_height(x[None, :], y[:, None], threads=threads)
    cured = printer.printed_height(wanted)
    noise = ground_noise(x[None, :], y[:, None], printer.ground_octaves, threads=threads) if ground else None
    heights = surface_heights(cured, noise, printer, supersample)
    log.info("printed surface: %s %s, %d x %d samples at %.4g um", pattern.name, pattern.params(), len(x), len(y),
             printer.pitch_um / supersample)
    return HeightField(
        heights_um=heights,
        spacing_um=printer.pitch_um / supersample,
        origin_um=(1000.0 * origin_mm[0], 1000.0 * origin_mm[1]),
        pitch_um=printer.pitch_um,
    )


__all__ = ["HeightField", "ground_noise", "printed_surface", "sample_positions", "step_overshoot", "surface_heights"]
