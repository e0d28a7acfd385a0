"""The DLP printer profile: cure-depth calibration, projector, grey depth, membrane.

DESIGN section 5, after [Luongo2020]_. A projector pixel exposed with grey
level I in (0, 1] cures a height (the growth of the top layer beyond the
previous one)

    tau f(I) = alpha + beta ln(I - gamma)    for I > I_0 = exp(-alpha / beta) + gamma,
    tau f(I) = 0                             for I <= I_0,

and the grey level that grows the relative height H (in layers, H = height
/ tau) is its inverse

    f^-1(H) = exp((tau H - alpha) / beta) + gamma    for H > 0,   f^-1(0) = 0.

With the published fit (alpha = 17.71 um, beta = 10.24 um, gamma = -0.01,
tau = 18 um) the threshold I_0 is about 0.167, f^-1 exceeds 1 from
H = 0.9895 on (a full exposure grows about 17.81 um, not 18), so grey levels
are clamped to [0, 1] and :attr:`DLPPrinter.reachable_height_um` reports what
a full exposure grows. The layer images hold f^-1 of the wanted relative
height, quantised to the printer's grey depth (256 levels by default; some
printers accept only 16).

Relative heights ("in layers") are heights divided by tau, so 1 is a full
layer. Grey levels are fractions of full exposure in [0, 1]; in an 8-bit
image grey level k / (L - 1) of an L-level printer is written as the byte
round(255 k / (L - 1)).

Printed-surface parameters (:mod:`gamut.dlp.surface`): ``ground_scale`` s
scales the published ground noise and ``step_gain`` k is the over-shoot of the
relief at the scale of a projector pixel. The class defaults, ``step_gain =
0`` and ``ground_scale = 1``, are the published model of DESIGN section 5 (and
what a profile written before these parameters existed means); the shipped
``dlp`` profile carries their least-squares fit to the roughness measured by
[Luongo2020]_ (Table 1), so ``DLPPrinter.from_profile(load_profile("dlp").dlp)``
is the calibrated printer (:mod:`gamut.dlp.calibrate`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.errors import InvalidParameterError

FloatArray = NDArray[np.float64]

LENS_PITCH_UM = {"1x": 7.54, "2x": 15.08}
"""Projector pixel pitch [um] on the build plate, by lens [Luongo2020]_."""

GROUND_OCTAVES = ((2.0 / 3.0, 50.0), (1.0 / 9.0, 25.0), (1.0 / 12.0, 2.0))
"""The printer's own roughness, (weight, cell size [um]) per noise octave:
ground(x) = 2/3 noise(x / 50) + 1/9 noise(x / 25) + 1/12 noise(x / 2), x in um [Luongo2020]_."""


def cure_height(grey: ArrayLike, *, alpha_um: float, beta_um: float, gamma: float, tau_um: float) -> FloatArray:
    """Return f(I): the relative height [layers] that grey level I cures.

    Parameters
    ----------
    grey : array_like
        Grey level I, a fraction of full exposure (values above 1 follow the
        same formula, for the round trip with :func:`grey_for_height`).
    alpha_um, beta_um : float [um]
        Calibration constants of tau f(I) = alpha + beta ln(I - gamma).
    gamma : float
        Calibration offset of the exposure (dimensionless).
    tau_um : float [um]
        Layer thickness.

    Returns
    -------
    ndarray
        f(I) >= 0; 0 at and below the threshold exp(-alpha / beta) + gamma.
    """
    i = np.asarray(grey, dtype=np.float64)
    threshold = math.exp(-alpha_um / beta_um) + gamma
    above = i > threshold
    safe = np.where(above, i - gamma, 1.0)
    return np.where(above, (alpha_um + beta_um * np.log(safe)) / tau_um, 0.0)


def grey_for_height(height: ArrayLike, *, alpha_um: float, beta_um: float, gamma: float, tau_um: float) -> FloatArray:
    """Return f^-1(H): the grey level that cures relative height H [layers].

    Parameters
    ----------
    height : array_like
        Relative height H >= 0 (height / tau).
    alpha_um, beta_um, gamma, tau_um
        As in :func:`cure_height`.

    Returns
    -------
    ndarray
        exp((tau H - alpha) / beta) + gamma for H > 0, 0 for H = 0; not
        clamped (it exceeds 1 where H is beyond the reachable height).
    """
    h = np.asarray(height, dtype=np.float64)
    return np.where(h > 0.0, np.exp((tau_um * h - alpha_um) / beta_um) + gamma, 0.0)


def quantise_grey(grey: ArrayLike, levels: int) -> FloatArray:
    """Round grey levels in [0, 1] to the nearest of ``levels`` equally spaced levels k / (levels - 1).

    The error is at most half a step, 1 / (2 (levels - 1)).
    """
    g = np.clip(np.asarray(grey, dtype=np.float64), 0.0, 1.0)
    return np.round(g * (levels - 1)) / (levels - 1)


@dataclass(frozen=True)
class DLPPrinter:
    """A DLP printer profile (``dlp``); the defaults are the published fit of [Luongo2020]_.

    Parameters
    ----------
    alpha_um, beta_um : float [um]
        Cure-depth calibration: tau f(I) = alpha + beta ln(I - gamma). beta > 0.
    gamma : float
        Exposure offset of the calibration.
    tau_um : float [um]
        Layer thickness, > 0.
    lens : str
        ``"1x"`` (pixel pitch 7.54 um) or ``"2x"`` (15.08 um).
    projector_px : (int, int)
        Mirrors of the projector, (along x, along y).
    grey_levels : int
        Grey depth, 2 to 256 (256 = 8 bit; some printers accept only 16).
    membrane : (float, float)
        The clamp [lo, hi] of the printed relative height (the membrane
        flattens peaks), lo < hi.
    ground_octaves : tuple of (weight, cell size [um])
        The printer's own roughness, :data:`GROUND_OCTAVES`.
    ground_scale : float
        s >= 0, the factor on the ground noise (1: the published model; the
        shipped profile's is fitted).
    step_gain : float
        k >= 0, the over-shoot of the relief at pixel scale
        (:func:`gamut.dlp.surface.step_overshoot`; 0: none, the published
        model; the shipped profile's is fitted).
    """

    alpha_um: float = 17.71
    beta_um: float = 10.24
    gamma: float = -0.01
    tau_um: float = 18.0
    lens: str = "1x"
    projector_px: tuple[int, int] = (2560, 1600)
    grey_levels: int = 256
    membrane: tuple[float, float] = (0.0, 1.0)
    ground_octaves: tuple[tuple[float, float], ...] = field(default=GROUND_OCTAVES)
    ground_scale: float = 1.0
    step_gain: float = 0.0
    name: str = "dlp"

    def __post_init__(self) -> None:
        if self.lens not in LENS_PITCH_UM:
            raise InvalidParameterError("lens", f"unknown lens {self.lens!r}; choose one of {', '.join(LENS_PITCH_UM)}")
        for key in ("alpha_um", "beta_um", "gamma", "tau_um", "ground_scale", "step_gain"):
            if not math.isfinite(getattr(self, key)):
                raise InvalidParameterError(key, f"must be finite, got {getattr(self, key)}")
        if not self.beta_um > 0.0:
            raise InvalidParameterError("beta_um", f"must be > 0, got {self.beta_um:g}")
        for key in ("ground_scale", "step_gain"):
            if getattr(self, key) < 0.0:
                raise InvalidParameterError(key, f"must be >= 0, got {getattr(self, key):g}")
        if not self.tau_um > 0.0:
            raise InvalidParameterError("tau_um", f"must be > 0, got {self.tau_um:g}")
        if not (isinstance(self.grey_levels, int) and 2 <= self.grey_levels <= 256):
            raise InvalidParameterError("grey_levels", f"must be an integer from 2 to 256, got {self.grey_levels!r}")
        lo, hi = self.membrane
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InvalidParameterError("membrane", f"must be a clamp lo < hi, got {self.membrane}")
        if len(self.projector_px) != 2 or min(self.projector_px) < 1:
            raise InvalidParameterError("projector_px", f"must be two positive pixel counts, got {self.projector_px}")
        if self.reachable_fraction <= 0.0:
            raise InvalidParameterError("alpha_um", "a full exposure cures nothing with this calibration")

    @property
    def pitch_um(self) -> float:
        """Projector pixel pitch on the build plate [um]."""
        return LENS_PITCH_UM[self.lens]

    @property
    def threshold(self) -> float:
        """The grey level exp(-alpha / beta) + gamma at and below which nothing cures."""
        return math.exp(-self.alpha_um / self.beta_um) + self.gamma

    @property
    def reachable_fraction(self) -> float:
        """f(1): the relative height [layers] a full exposure cures (about 0.9895 for the defaults)."""
        return float(self.cure_height(1.0))

    @property
    def reachable_height_um(self) -> float:
        """The height tau f(1) [um] a full exposure cures (about 17.81 um for the defaults)."""
        return self.tau_um * self.reachable_fraction

    @property
    def projector_mm(self) -> tuple[float, float]:
        """The projected frame on the build plate [mm], (x, y)."""
        return (self.projector_px[0] * self.pitch_um / 1000.0, self.projector_px[1] * self.pitch_um / 1000.0)

    def region_px(self, size_mm: tuple[float, float]) -> tuple[int, int]:
        """Return the pixels (n_x, n_y) of a region of ``size_mm`` (x, y) [mm]: round(size / pitch), at least 1.

        Raises
        ------
        InvalidParameterError
            (``size_mm``) for a size that is not positive and finite, or a
            region larger than the projector's frame.
        """
        if len(size_mm) != 2:
            raise InvalidParameterError("size_mm", f"must be two lengths (x, y) in mm, got {size_mm}")
        for v in size_mm:
            if not (math.isfinite(v) and v > 0.0):
                raise InvalidParameterError("size_mm", f"must be > 0 mm, got {v:g}")
        n = tuple(max(1, round(v * 1000.0 / self.pitch_um)) for v in size_mm)
        if n[0] > self.projector_px[0] or n[1] > self.projector_px[1]:
            fx, fy = self.projector_mm
            raise InvalidParameterError(
                "size_mm",
                f"{size_mm[0]:g} x {size_mm[1]:g} mm is larger than the projector frame, {fx:.4g} x {fy:.4g} mm "
                f"({self.projector_px[0]} x {self.projector_px[1]} pixels of {self.pitch_um:g} um, lens {self.lens})",
            )
        return n[0], n[1]

    def calibration(self) -> dict[str, float]:
        """Return the calibration constants as keywords of :func:`cure_height` and :func:`grey_for_height`."""
        return {"alpha_um": self.alpha_um, "beta_um": self.beta_um, "gamma": self.gamma, "tau_um": self.tau_um}

    def cure_height(self, grey: ArrayLike) -> FloatArray:
        """f(I) [layers] with this profile's calibration; see :func:`cure_height`."""
        return cure_height(grey, **self.calibration())

    def grey_for_height(self, height: ArrayLike) -> FloatArray:
        """f^-1(H) with this profile's calibration; see :func:`grey_for_height`."""
        return grey_for_height(height, **self.calibration())

    def exposure(self, height: ArrayLike) -> FloatArray:
        """Return the grey levels a layer image holds for relative heights H: f^-1(H) clamped to [0, 1], quantised."""
        return quantise_grey(np.clip(self.grey_for_height(height), 0.0, 1.0), self.grey_levels)

    def printed_height(self, height: ArrayLike) -> FloatArray:
        """Return the relative height [layers] actually cured for wanted heights H: f(exposure(H))."""
        return self.cure_height(self.exposure(height))

    def to_dict(self) -> dict[str, object]:
        """Plain-data form of the profile (reports, recipes, archive configs)."""
        return {
            "name": self.name,
            "alpha_um": self.alpha_um,
            "beta_um": self.beta_um,
            "gamma": self.gamma,
            "tau_um": self.tau_um,
            "lens": self.lens,
            "pitch_um": self.pitch_um,
            "projector_px": list(self.projector_px),
            "grey_levels": self.grey_levels,
            "membrane": list(self.membrane),
            "ground_octaves": [list(o) for o in self.ground_octaves],
            "ground_scale": self.ground_scale,
            "step_gain": self.step_gain,
            "threshold": self.threshold,
            "reachable_height_um": self.reachable_height_um,
        }


    @classmethod
    def from_profile(cls, dlp: Mapping[str, Any], *, lens: str = "1x", name: str = "dlp") -> DLPPrinter:
        """Return the printer a profile's ``dlp`` section describes (``gamut/profiles/data/dlp.json``).

        Keys: ``alpha_um``, ``beta_um``, ``gamma``, ``tau_um``, ``projector``
        [px], ``grey_levels``, ``membrane_clamp``, ``ground_octaves``,
        ``ground_scale`` and ``step_gain``; a missing key takes the class
        default, so profiles written before a parameter existed still load
        (and mean the published model).

        Raises
        ------
        InvalidParameterError
            ``profile.dlp.<key>`` for a value of the wrong kind; the field for
            a value out of range.
        """
        kwargs: dict[str, Any] = {"lens": lens, "name": name}
        try:
            for key in ("alpha_um", "beta_um", "gamma", "tau_um", "ground_scale", "step_gain"):
                if key in dlp:
                    kwargs[key] = float(dlp[key])
            if "projector" in dlp:
                kwargs["projector_px"] = (int(dlp["projector"][0]), int(dlp["projector"][1]))
            if "grey_levels" in dlp:
                kwargs["grey_levels"] = int(dlp["grey_levels"])
            if "membrane_clamp" in dlp:
                kwargs["membrane"] = (float(dlp["membrane_clamp"][0]), float(dlp["membrane_clamp"][1]))
            if "ground_octaves" in dlp:
                kwargs["ground_octaves"] = tuple((float(w), float(c)) for w, c in dlp["ground_octaves"])
        except (TypeError, ValueError, IndexError, KeyError) as exc:
            raise InvalidParameterError("profile.dlp", f"not a DLP printer section: {exc}") from exc
        return cls(**kwargs)


def grey_to_bytes(grey: ArrayLike) -> NDArray[np.uint8]:
    """Write grey levels in [0, 1] as 8-bit image values, round(255 g)."""
    return np.round(np.clip(np.asarray(grey, dtype=np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)


def bytes_to_grey(values: ArrayLike) -> FloatArray:
    """Read 8-bit image values as grey levels in [0, 1]."""
    return np.asarray(values, dtype=np.float64) / 255.0


__all__ = [
    "GROUND_OCTAVES",
    "LENS_PITCH_UM",
    "DLPPrinter",
    "bytes_to_grey",
    "cure_height",
    "grey_for_height",
    "grey_to_bytes",
    "quantise_grey",
]
