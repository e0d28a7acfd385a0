"""DLP greyscale print recipes: the pattern, the calibration, predicted roughness and the print files (DESIGN section 9).

For a sweep family's parameters (the table axes of :data:`gamut.families.FAMILIES`),

================  ============  ======================================================
family            pattern       parameters
================  ============  ======================================================
``dlp_noise``     ``noise``     ``A`` (amplitude), ``B`` [1/mm] (frequency)
``dlp_sinusoid``  ``sinusoid``  ``lambda_u_um``, ``lambda_v_um`` [um] [, ``orientation_deg``]
``dlp_ridges``    ``ridges``    ``pitch_um`` [um], ``inclination_deg`` [deg] [, ``orientation_deg``]
================  ============  ======================================================

angles in degrees (radians to :func:`gamut.dlp.make_pattern`), the recipe
holds the pattern, the printer profile and calibration it is for, and the
predicted areal roughness Sa and Sq [um] of the printed surface over the
sample's footprint, sampled at the pixel centres, levelled by the mean
(:mod:`gamut.dlp.roughness`). Pattern and printed surface are built by the
very function the sweep simulated them with,
:meth:`gamut.families.Family.geometry` (at the sweep's ``size_mm`` and
``supersample = 1`` its height field is the simulated one bit for bit).

Every parameter is a print setting. The printer's own ground noise is not: a
print always carries it, so the prediction always includes the profile's
(``ground_octaves`` of :class:`~gamut.dlp.DLPPrinter`, recorded in the
recipe's ``profile``), and a ``ground`` parameter is refused (DESIGN section 7:
an ideal printer without ground noise is a comparison, never a recipe).
Sa and Sq are statistics of the height distribution, so point samples at the
pitch estimate them without bias even where the finest ground octave (2 um
cells) is not resolved. Files:

* ``layer.png``: the calibration-corrected top layer over the footprint,
  8-bit greyscale at the projector pitch, its physical size in pHYs and in
  ``pitch_um``, ``width_mm``, ``height_mm`` texts (:mod:`gamut.io.png`; pixel
  values round(255 g), g = quantise(clamp(f^-1(I), 0, 1)), :mod:`gamut.dlp.layers`);
* ``stack.zip``: the planar sample's layer stack, ``layers - 1`` full layers
  and the greyscale top, as an SL1 archive (:mod:`gamut.io.layerstack`);
* ``recipe.json``: :meth:`DLPRecipe.to_dict`.

What the printer cannot print is refused with :class:`InvalidParameterError`
naming the recipe's field: ridges taller than a full exposure cures
(``inclination_deg``), sinusoid wavelengths or ridge pitches shorter than two
pixels (below the projector's Nyquist limit the pattern aliases; the
simulation samples the pattern between pixel centres, the printer cannot), a
footprint larger than the projector frame (``size_mm``).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from gamut.dlp import DLPPrinter, LayerStack, Pattern, planar_sample, sa_um, sq_um
from gamut.errors import InvalidParameterError
from gamut.families import FAMILIES, NOT_SETTINGS, PatternFamily, PrintedPatch, get_family, profile_printer
from gamut.io.atomic import atomic_write
from gamut.io.layerstack import write_sl1
from gamut.io.png import write_png

log = logging.getLogger(__name__)

DLP_FAMILIES: dict[str, tuple[str, dict[str, str], tuple[str, ...]]] = {
    name: (f.pattern, {a.name: dict(f.pattern_params)[a.name] for a in f.axes}, tuple(o.name for o in f.options))
    for name, f in FAMILIES.items() if isinstance(f, PatternFamily)
}
"""family -> (pattern, required field -> pattern parameter, optional fields), from :data:`gamut.families.FAMILIES`."""

NOT_PARAMETERS = NOT_SETTINGS
"""Names once taken as parameters that are model switches, refused with the reason (:data:`gamut.families.NOT_SETTINGS`)."""

FILES = ("layer.png", "stack.zip", "recipe.json")
"""The files :meth:`DLPRecipe.write_files` writes."""

_NYQUIST_FIELDS = ("lambda_u_um", "lambda_v_um", "pitch_um")


@dataclass(frozen=True, eq=False)
class DLPRecipe:
    """How to print one DLP greyscale gamut point; build it with :func:`dlp_recipe`.

    Attributes
    ----------
    family : str
    params : dict
        The parameters as given (sweep axis names, angles in degrees).
    pattern : Pattern
        The pattern (angles in radians).
    printer : DLPPrinter
        The profile the grey levels are calibrated for.
    size_mm : (float, float) [mm]
        The footprint, whole pixels: ``pixels x pitch``.
    pixels : (int, int)
        Footprint pixels ``(n_x, n_y)``.
    layers : int
        Layers of the planar sample (the last one greyscale).
    sa_um, sq_um : float [um]
        Predicted Sa and Sq of the printed top surface, the profile's ground noise included.
    height_range_um : (float, float) [um]
        Lowest and highest predicted height above the previous full layer.
    geometry : PrintedPatch
        The pattern printed over the footprint (:meth:`gamut.families.Family.geometry`): what Sa and Sq are of.
    """

    family: str
    params: dict[str, Any]
    pattern: Pattern = field(repr=False)
    printer: DLPPrinter = field(repr=False)
    size_mm: tuple[float, float]
    pixels: tuple[int, int]
    layers: int
    sa_um: float
    sq_um: float
    height_range_um: tuple[float, float]
    geometry: PrintedPatch = field(repr=False)

    @property
    def printer_kind(self) -> str:
        """The printer kind, ``dlp``."""
        return "dlp"

    def pattern_params(self) -> dict[str, float]:
        """Return the pattern's parameters as a user reads them: angles in degrees (``*_deg``), no printer fields."""
        out = {}
        for key, value in self.pattern.params().items():
            if key in ("inclination", "orientation"):
                out[f"{key}_deg"] = math.degrees(value)
            elif key not in ("tau_um", "top"):
                out[key] = value
        return out

    def to_dict(self) -> dict[str, Any]:
        """Return the recipe as plain JSON-ready data."""
        return {
            "printer": self.printer_kind,
            "family": self.family,
            "params": dict(self.params),
            "pattern": {"name": self.pattern.name, **self.pattern_params()},
            "calibration": self.printer.calibration(),
            "profile": self.printer.to_dict(),
            "pitch_um": self.printer.pitch_um,
            "size_mm": list(self.size_mm),
            "pixels": list(self.pixels),
            "layers": self.layers,
            "layer_height_um": self.printer.tau_um,
            "grey_levels": self.printer.grey_levels,
            "predicted": {
                "sa_um": self.sa_um,
                "sq_um": self.sq_um,
                "height_range_um": list(self.height_range_um),
                "ground_noise": "the profile's (ground_octaves)",
                "level": "mean",
                "sampled_at": "pixel centres",
            },
            "files": list(FILES),
        }

    def layer_stack(self) -> LayerStack:
        """Return the planar sample's layer stack (full projector frames, the footprint centred)."""
        return planar_sample(self.pattern, self.printer, self.size_mm, self.layers)

    def write_files(self, folder: str | Path) -> dict[str, Path]:
        """Write ``layer.png``, ``stack.zip`` and ``recipe.json`` into ``folder`` (created if missing); return name -> path."""
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        paths = {name: out / name for name in FILES}
        stack = self.layer_stack()
        (col, row), (nx, ny) = stack.offset_px, stack.footprint_px
        text = {
            "Description": "gamut DLP greyscale top layer: f^-1 of the wanted relative height, quantised",
            "pattern": self.pattern.name,
            "params": json.dumps(self.pattern_params()),
            "grey_levels": str(self.printer.grey_levels),
            "calibration": json.dumps(self.printer.calibration()),
        }
        write_png(paths["layer.png"], stack.top[row : row + ny, col : col + nx], pitch_um=self.printer.pitch_um, text=text)
        write_sl1(
            paths["stack.zip"],
            [stack.frame(i) for i in range(stack.layers)],
            pitch_um=self.printer.pitch_um,
            layer_height_um=self.printer.tau_um,
            job_name="gamut",
            notes={"gamut_pattern": self.pattern.name, **{f"gamut_{k}": v for k, v in self.printer.calibration().items()},
                   "gamut_grey_levels": self.printer.grey_levels},
        )
        with atomic_write(paths["recipe.json"], "w") as fh:
            fh.write(json.dumps(self.to_dict(), indent=2) + "\n")
        return paths


def dlp_recipe(
    family: str,
    params: Mapping[str, Any],
    *,
    printer: DLPPrinter | None = None,
    profile: str | None = None,
    lens: str | None = None,
    size_mm: tuple[float, float] = (10.0, 10.0),
    layers: int = 20,
) -> DLPRecipe:
    """Return the recipe for the DLP gamut point ``params`` of ``family``.

    Parameters
    ----------
    family : str
        A key of :data:`DLP_FAMILIES`.
    params : mapping
        The family's fields (see the module table); angles in degrees.
    printer : DLPPrinter, optional
        The printer; default ``profile``'s with ``lens`` fitted (:func:`profile_printer`).
    profile : str, optional
        A dlp profile (name or path), default ``dlp``: its printer and resin, as a sweep with it simulates them.
    lens : str, optional
        ``1x`` (default) or ``2x``, with ``profile``.
    size_mm : (float, float) [mm]
        Sample footprint (x, y), rounded to whole pixels; at most the projector frame.
    layers : int
        Layers of the planar sample, >= 1 (``layers - 1`` full layers, then the pattern).

    Raises
    ------
    InvalidParameterError
        Naming the recipe's field, for an unknown family, a missing or unknown
        parameter, a value out of range, or a pattern the printer cannot print
        (see the module notes).
    """
    fam = cast(PatternFamily, get_family(family, "dlp"))  # every dlp family prints a pattern
    values = fam.check(params)
    if printer is not None and (profile is not None or lens is not None):
        raise InvalidParameterError("printer", "give a printer, or a profile and a lens, not both")
    source: DLPPrinter | str = printer if printer is not None else (profile or "dlp")
    printer = printer or profile_printer(profile, lens=lens or "1x")
    if not (isinstance(layers, int | np.integer) and layers >= 1):
        raise InvalidParameterError("layers", f"must be an integer >= 1, got {layers!r}")
    pixels = printer.region_px(size_mm)
    for key in _NYQUIST_FIELDS:
        value = values.get(key)
        if value is not None and value < 2.0 * printer.pitch_um:
            raise InvalidParameterError(
                key, f"{value:g} um is shorter than two pixels ({2.0 * printer.pitch_um:g} um at the {printer.lens} lens): "
                     "the projector cannot print it (it would alias); use a longer one or the 1x lens")

    size = (pixels[0] * printer.pitch_um / 1000.0, pixels[1] * printer.pitch_um / 1000.0)
    # the sweep's own function; the printer's ground noise is always there
    geometry = fam.geometry(values, source, lens=None if isinstance(source, DLPPrinter) else lens, size_mm=size)
    heights = geometry.surface.heights_um
    log.info("dlp recipe %s %s: %d x %d px, Sa %.3g um", family, dict(params), *pixels, sa_um(heights))
    return DLPRecipe(
        family=family,
        params=values,
        pattern=geometry.pattern,
        printer=geometry.printer,
        size_mm=size,
        pixels=pixels,
        layers=int(layers),
        sa_um=sa_um(heights),
        sq_um=sq_um(heights),
        height_range_um=(float(heights.min()), float(heights.max())),
        geometry=geometry,
    )


__all__ = ["DLP_FAMILIES", "FILES", "NOT_PARAMETERS", "DLPRecipe", "dlp_recipe", "profile_printer"]
