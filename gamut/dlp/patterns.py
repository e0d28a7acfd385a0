"""Greyscale microstructure patterns: relative heights I in [0, 1] over the layer.

DESIGN section 5 and [Luongo2020]_. A pattern gives the wanted relative
height I(x, y) of the top layer (in layers: the height over the layer
thickness tau); the printer turns it into grey levels (:mod:`gamut.dlp.printer`).

=============  ========================  =============================================
name           class                     parameters
=============  ========================  =============================================
``noise``      :class:`NoisePattern`     ``amplitude`` A >= 0, ``frequency`` B > 0 [1/mm]
``sinusoid``   :class:`SinusoidPattern`  ``lambda_u_um``, ``lambda_v_um`` > 0 [um];
                                         ``orientation`` [rad]
``ridges``     :class:`RidgePattern`     ``pitch_um`` > 0 [um], ``inclination`` in
                                         [0, pi/2) [rad]; ``orientation`` [rad]
=============  ========================  =============================================

* Noise: I = clamp(A/2 noise(B p) + 1/2, 0, 1) with p = (x, y, 0) in
  millimetres (:mod:`gamut.dlp.noise`).
* Sinusoid: I = 1/2 sin(2 pi u / lambda_u) sin(2 pi v / lambda_v) + 1/2 with
  u, v the physical coordinates along the axes (u, v) = (x, y) rotated by the
  orientation.
* Ridges: parallel ridges of pitch P whose two facets are inclined at
  +-theta (Luongo et al. 2017, cited by [Luongo2020]_): a symmetric triangle
  profile across the ridges, of height h = (P / 2) tan theta, grooves at
  w = k P and crests at w = (k + 1/2) P, w = x cos(phi) + y sin(phi) the
  coordinate along the profile direction at the orientation phi (the crests
  run perpendicular to it). The profile is centred in the range the printer
  reaches, [0, f(1)] in layers, so h may be up to tau f(1) (17.8 um with the
  published calibration); a taller ridge is refused, not clipped, since
  clipping would flatten the facets whose slope is the point.

We chose the symmetric triangle over a sawtooth: both facets are printable
slopes (a sawtooth needs a vertical wall, which light bleed in the resin
cannot cure sharply), and its normals are two lobes at +-theta in the plane of
the profile direction and z.

Orientation (DESIGN section 3): angles from +x (the anisotropy axis u) toward
+y, in radians; at orientation 0 the sinusoid's u is x and the ridges' profile
runs along x.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.dlp.noise import noise_plane
from gamut.dlp.printer import DLPPrinter
from gamut.errors import InvalidParameterError

FloatArray = NDArray[np.float64]

_PUBLISHED = DLPPrinter()
DEFAULT_TAU_UM = _PUBLISHED.tau_um
"""Layer thickness [um] of the published profile, the ridges' default."""
DEFAULT_TOP = _PUBLISHED.reachable_fraction
"""Reachable relative height f(1) of the published profile (about 0.9895), the ridges' default."""


def noise_pattern(
    amplitude: float, frequency: float, x_mm: ArrayLike, y_mm: ArrayLike, *, threads: int | None = None
) -> FloatArray:
    """Return the noise pattern clamp(A/2 noise(B p) + 1/2, 0, 1) [layers].

    Parameters
    ----------
    amplitude : float
        A >= 0 (dimensionless).
    frequency : float [1/mm]
        B > 0: noise cells per millimetre.
    x_mm, y_mm : array_like [mm]
        Positions on the surface, broadcast against each other (``x[None, :]``,
        ``y[:, None]`` for a grid); z = 0.
    threads : int, optional
        Worker threads of the noise evaluation.

    Returns
    -------
    ndarray
        I in [0, 1], the broadcast shape.
    """
    _check_noise(amplitude, frequency)
    x, y = np.asarray(x_mm, dtype=np.float64), np.asarray(y_mm, dtype=np.float64)
    n = noise_plane(frequency * x, frequency * y, threads=threads)
    return np.clip(0.5 * amplitude * n + 0.5, 0.0, 1.0)


def sinusoid_pattern(
    x_um: ArrayLike, y_um: ArrayLike, lambda_u_um: float, lambda_v_um: float, orientation: float = 0.0
) -> FloatArray:
    """Return the sinusoid I = 1/2 sin(2 pi u / lambda_u) sin(2 pi v / lambda_v) + 1/2 [layers].

    Parameters
    ----------
    x_um, y_um : array_like [um]
        Positions, broadcast against each other.
    lambda_u_um, lambda_v_um : float [um]
        Wavelengths along u and v, > 0.
    orientation : float [rad]
        Angle of u from +x toward +y.

    Returns
    -------
    ndarray
        I in [0, 1].
    """
    _check_sinusoid(lambda_u_um, lambda_v_um, orientation)
    u, v = _rotate(x_um, y_um, orientation)
    return 0.5 * np.sin(2.0 * np.pi * u / lambda_u_um) * np.sin(2.0 * np.pi * v / lambda_v_um) + 0.5


def ridge_height_um(pitch_um: float, inclination: float) -> float:
    """Return the height [um] of symmetric ridges of pitch P with facets at inclination theta: (P / 2) tan theta."""
    return 0.5 * pitch_um * math.tan(inclination)


def ridge_pattern(
    x_um: ArrayLike,
    y_um: ArrayLike,
    pitch_um: float,
    inclination: float,
    orientation: float = 0.0,
    *,
    tau_um: float = DEFAULT_TAU_UM,
    top: float = DEFAULT_TOP,
) -> FloatArray:
    """Return parallel symmetric ridges [layers], centred in [0, top].

    Parameters
    ----------
    x_um, y_um : array_like [um]
        Positions, broadcast against each other.
    pitch_um : float [um]
        Ridge period P > 0.
    inclination : float [rad]
        Facet inclination theta in [0, pi/2): the slope of each facet is tan theta.
    orientation : float [rad]
        Direction of the profile (across the ridges) from +x toward +y.
    tau_um : float [um]
        Layer thickness (to turn heights into layers); default the published profile's.
    top : float
        The highest relative height the printer reaches, f(1) [layers];
        default the published profile's.

    Returns
    -------
    ndarray
        I in [(top - h/tau)/2, (top + h/tau)/2], h = (P/2) tan theta.

    Raises
    ------
    InvalidParameterError
        If h / tau exceeds ``top`` (the ridge does not fit the reachable range).
    """
    _check_ridges(pitch_um, inclination, orientation, tau_um, top)
    h = ridge_height_um(pitch_um, inclination) / tau_um
    w, v = _rotate(x_um, y_um, orientation)
    phase = np.mod(w / pitch_um, 1.0)
    triangle = 1.0 - np.abs(2.0 * phase - 1.0)  # 0 in the grooves, 1 on the crests
    return np.broadcast_to(0.5 * (top - h) + h * triangle, np.broadcast_shapes(w.shape, v.shape)).copy()


def _rotate(x_um: ArrayLike, y_um: ArrayLike, angle: float) -> tuple[FloatArray, FloatArray]:
    """Coordinates along the axes rotated by ``angle`` from (x, y): u = x cos + y sin, v = -x sin + y cos."""
    x, y = np.asarray(x_um, dtype=np.float64), np.asarray(y_um, dtype=np.float64)
    c, s = math.cos(angle), math.sin(angle)
    if s == 0.0:  # axis-aligned: keep a grid's axes separate (no broadcast yet)
        return c * x, c * y
    return c * x + s * y, c * y - s * x


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise InvalidParameterError(name, f"must be finite, got {value}")


def _check_noise(amplitude: float, frequency: float) -> None:
    _finite("amplitude", amplitude)
    _finite("frequency", frequency)
    if amplitude < 0.0:
        raise InvalidParameterError("amplitude", f"must be >= 0, got {amplitude:g}")
    if not frequency > 0.0:
        raise InvalidParameterError("frequency", f"must be > 0 (noise cells per mm), got {frequency:g}")


def _check_sinusoid(lambda_u_um: float, lambda_v_um: float, orientation: float) -> None:
    for name, value in (("lambda_u_um", lambda_u_um), ("lambda_v_um", lambda_v_um)):
        _finite(name, value)
        if not value > 0.0:
            raise InvalidParameterError(name, f"must be > 0 um, got {value:g}")
    _finite("orientation", orientation)


def _check_ridges(pitch_um: float, inclination: float, orientation: float, tau_um: float, top: float) -> None:
    _finite("pitch_um", pitch_um)
    _finite("inclination", inclination)
    _finite("orientation", orientation)
    if not pitch_um > 0.0:
        raise InvalidParameterError("pitch_um", f"must be > 0 um, got {pitch_um:g}")
    if not 0.0 <= inclination < 0.5 * math.pi:
        raise InvalidParameterError("inclination", f"must be in [0, 90) degrees, got {math.degrees(inclination):g}")
    h_um = ridge_height_um(pitch_um, inclination)
    if h_um > top * tau_um * (1.0 + 1e-12):
        reach = top * tau_um
        max_deg = math.degrees(math.atan(2.0 * reach / pitch_um))
        max_pitch = 2.0 * reach / math.tan(inclination)
        raise InvalidParameterError(
            "inclination",
            f"ridges {h_um:.3g} um high (pitch/2 tan inclination) exceed the reachable {reach:.3g} um; "
            f"use an inclination up to {max_deg:.3g} deg at this pitch, or a pitch up to {max_pitch:.4g} um",
        )


@runtime_checkable
class Pattern(Protocol):
    """A greyscale microstructure pattern: wanted relative heights over the layer."""

    @property
    def name(self) -> str:
        """The pattern's name in :data:`PATTERNS`."""
        ...

    def relative_height(self, x_um: ArrayLike, y_um: ArrayLike, *, threads: int | None = None) -> FloatArray:
        """Return I [layers] in [0, 1] at positions [um] (broadcast against each other)."""
        ...

    def params(self) -> dict[str, float]:
        """Return the pattern's parameters, as its constructor takes them."""
        ...


@dataclass(frozen=True)
class NoisePattern:
    """Sparse convolution noise, I = clamp(A/2 noise(B p) + 1/2, 0, 1); see :func:`noise_pattern`.

    Parameters
    ----------
    amplitude : float
        A >= 0.
    frequency : float [1/mm]
        B > 0.
    """

    amplitude: float
    frequency: float
    name = "noise"

    def __post_init__(self) -> None:
        _check_noise(self.amplitude, self.frequency)

    def relative_height(self, x_um: ArrayLike, y_um: ArrayLike, *, threads: int | None = None) -> FloatArray:
        """Return I [layers] at positions [um]."""
        return noise_pattern(
            self.amplitude, self.frequency, np.asarray(x_um, dtype=np.float64) / 1000.0,
            np.asarray(y_um, dtype=np.float64) / 1000.0, threads=threads,
        )

    def params(self) -> dict[str, float]:
        """``amplitude`` and ``frequency`` [1/mm]."""
        return asdict(self)


@dataclass(frozen=True)
class SinusoidPattern:
    """Product of two sinusoids along u and v; see :func:`sinusoid_pattern`.

    Parameters
    ----------
    lambda_u_um, lambda_v_um : float [um]
        Wavelengths, > 0.
    orientation : float [rad]
        Angle of u from +x.
    """

    lambda_u_um: float
    lambda_v_um: float
    orientation: float = 0.0
    name = "sinusoid"

    def __post_init__(self) -> None:
        _check_sinusoid(self.lambda_u_um, self.lambda_v_um, self.orientation)

    def relative_height(self, x_um: ArrayLike, y_um: ArrayLike, *, threads: int | None = None) -> FloatArray:
        """Return I [layers] at positions [um]."""
        return sinusoid_pattern(x_um, y_um, self.lambda_u_um, self.lambda_v_um, self.orientation)

    def params(self) -> dict[str, float]:
        """``lambda_u_um``, ``lambda_v_um`` [um] and ``orientation`` [rad]."""
        return asdict(self)


@dataclass(frozen=True)
class RidgePattern:
    """Parallel symmetric ridges; see :func:`ridge_pattern`.

    Parameters
    ----------
    pitch_um : float [um]
        Period P > 0.
    inclination : float [rad]
        Facet inclination in [0, pi/2).
    orientation : float [rad]
        Direction of the profile from +x.
    tau_um : float [um]
        Layer thickness of the printer it is for (default: the published profile's).
    top : float
        The printer's reachable relative height f(1) [layers] (default: the published profile's).
    """

    pitch_um: float
    inclination: float
    orientation: float = 0.0
    tau_um: float = DEFAULT_TAU_UM
    top: float = DEFAULT_TOP
    name = "ridges"

    def __post_init__(self) -> None:
        _check_ridges(self.pitch_um, self.inclination, self.orientation, self.tau_um, self.top)

    @property
    def height_um(self) -> float:
        """Ridge height (P / 2) tan theta [um]."""
        return ridge_height_um(self.pitch_um, self.inclination)

    def relative_height(self, x_um: ArrayLike, y_um: ArrayLike, *, threads: int | None = None) -> FloatArray:
        """Return I [layers] at positions [um]."""
        return ridge_pattern(x_um, y_um, self.pitch_um, self.inclination, self.orientation, tau_um=self.tau_um, top=self.top)

    def params(self) -> dict[str, float]:
        """``pitch_um``, ``inclination``, ``orientation`` [rad], ``tau_um`` and ``top``."""
        return asdict(self)


PATTERNS: dict[str, tuple[Callable[..., Pattern], tuple[str, ...], tuple[str, ...]]] = {
    "noise": (NoisePattern, ("amplitude", "frequency"), ()),
    "sinusoid": (SinusoidPattern, ("lambda_u_um", "lambda_v_um"), ("orientation",)),
    "ridges": (RidgePattern, ("pitch_um", "inclination"), ("orientation",)),
}
"""name -> (class, required parameters, optional parameters)."""


def make_pattern(name: str, *, tau_um: float = DEFAULT_TAU_UM, top: float = DEFAULT_TOP, **params: float | None) -> Pattern:
    """Build the pattern ``name`` from its parameters (``None`` means not given).

    Parameters
    ----------
    name : str
        A key of :data:`PATTERNS`.
    tau_um, top : float
        The printer's layer thickness [um] and reachable relative height f(1),
        used by the ridges (pass ``DLPPrinter.tau_um`` and
        ``DLPPrinter.reachable_fraction``; default the published profile's).
    **params
        The pattern's parameters.

    Raises
    ------
    InvalidParameterError
        For an unknown name, a missing or unexpected parameter, or a value out of range.
    """
    try:
        cls, required, optional = PATTERNS[name]
    except KeyError:
        raise InvalidParameterError("pattern", f"unknown pattern {name!r}; choose one of {', '.join(PATTERNS)}") from None
    missing = [k for k in required if params.get(k) is None]
    if missing:
        raise InvalidParameterError(missing[0], f"required by the {name} pattern")
    extra = [k for k, v in params.items() if v is not None and k not in required + optional]
    if extra:
        takes = ", ".join(required + optional)
        raise InvalidParameterError(extra[0], f"not a parameter of the {name} pattern (it takes {takes})")
    kwargs = {k: float(v) for k, v in params.items() if v is not None}
    if name == "ridges":
        kwargs.update(tau_um=tau_um, top=top)
    return cls(**kwargs)


__all__ = [
    "PATTERNS",
    "NoisePattern",
    "Pattern",
    "RidgePattern",
    "SinusoidPattern",
    "make_pattern",
    "noise_pattern",
    "ridge_height_um",
    "ridge_pattern",
    "sinusoid_pattern",
]
