"""Layer-stack archives for resin printers, in PrusaSlicer's SL1 layout.

Why SL1. A resin printer prints a job of one image per layer plus settings.
The formats in use are either proprietary binary containers with per-vendor
encodings (ChiTuBox ``.ctb`` with its encrypted variants, Anycubic
``.pwmx``, Elegoo ``.goo``...) or open zip archives of PNG layers. PrusaSlicer's
SL1 (``.sl1``, also read as a plain zip) is the open one that the tools of the
field read: PrusaSlicer and the Prusa SL1/SL1S write and print it, and UVtools
opens it and converts it to the vendor formats above for other printers. It
holds exactly what a greyscale job needs, 8-bit greyscale PNG layers at the
display resolution, so the calibrated grey levels reach the printer
untouched. We therefore write SL1 and leave vendor conversion to UVtools.

Layout of the zip (as PrusaSlicer writes it and UVtools reads it):

* ``config.ini``: the job, ``key = value`` lines: ``action = print``,
  ``jobDir`` (the job name, also the layer file prefix), ``expTime`` and
  ``expTimeFirst`` [s], ``expUserProfile = 0`` (the printer's own exposure
  profile is not used), ``layerHeight`` [mm], ``numFade`` (first layers at
  ``expTimeFirst``), ``numFast`` (layer count), ``numSlow = 0``,
  ``printTime`` [s, exposure only], ``usedMaterial`` [ml, an upper bound:
  every lit pixel a full layer], ``materialName``, ``printerModel``,
  ``printerProfile``, ``printProfile``, ``printerVariant``,
  ``prusaSlicerVersion`` (here the writing program), ``fileCreationTimestamp``;
* ``prusaslicer.ini``: the printer settings, ``printer_technology = SLA``,
  ``printer_model``, ``display_width`` and ``display_height`` [mm],
  ``display_pixels_x`` and ``display_pixels_y``, ``display_orientation``
  (landscape when wider than high), ``display_mirror_x = 0`` and
  ``display_mirror_y = 0``, ``layer_height`` and ``initial_layer_height``
  [mm] (PrusaSlicer's importer refuses an archive without any of the
  display keys or these two: "Invalid SL1 file"), ``exposure_time``,
  ``initial_exposure_time``, ``faded_layers``, ``printer_settings_id``,
  ``sla_print_settings_id``, ``sla_material_settings_id``, and
  ``printer_notes`` carrying gamut's own keys (calibration, pitch) as
  ``key=value`` words;
* ``<jobDir>00000.png``, ``<jobDir>00001.png``, ...: the layers, bottom first,
  each a full display frame (8-bit greyscale, :mod:`gamut.io.png`, with the
  pixel pitch in pHYs), stored uncompressed in the zip since PNG is already
  deflated.

The display keys record the true raster: for the profile's projector
2560 x 1600 pixels at 7.54 um (1x lens) or 15.08 um (2x), landscape.
``printerModel`` names that raster (``gamut-dlp-2560x1600``), not a Prusa
printer: a Prusa SL1/SL1S (1440 x 2560 portrait) checks the model and
refuses the job, as it should, since its display differs. PrusaSlicer's
importer (File > Import > Import SLA archive) and UVtools read the archive
whatever the model; UVtools converts it to the vendors' formats.

No thumbnails are written (the format's ``thumbnail/`` folder is optional).
"""

from __future__ import annotations

import datetime
import io
import math
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gamut import __version__
from gamut.errors import GamutError, InvalidParameterError
from gamut.io.atomic import atomic_write
from gamut.io.png import decode_png, encode_png


class LayerStackFormatError(GamutError, ValueError):
    """An archive is not an SL1 layer stack this reader understands."""


@dataclass(frozen=True)
class LayerArchive:
    """A layer stack read back from an SL1 archive.

    Attributes
    ----------
    config : dict
        ``config.ini``, key -> value (strings).
    settings : dict
        ``prusaslicer.ini``, key -> value (strings).
    layers : list of ndarray (rows, columns) of uint8
        The layer images, bottom first.
    pitch_um : float or None [um]
        Pixel pitch of the first layer image.
    """

    config: dict[str, str]
    settings: dict[str, str]
    layers: list[NDArray[np.uint8]]
    pitch_um: float | None


def _ini(values: dict[str, object]) -> str:
    return "".join(f"{k} = {v}\n" for k, v in values.items())


def _parse_ini(text: str) -> dict[str, str]:
    out = {}
    for line in text.splitlines():
        key, sep, value = line.partition("=")
        if sep:
            out[key.strip()] = value.strip()
    return out


def _num(value: float) -> str:
    return f"{value:.6g}"


def write_sl1(
    path: str | Path,
    frames: Sequence[NDArray[np.uint8]],
    *,
    pitch_um: float,
    layer_height_um: float,
    job_name: str = "gamut",
    exposure_s: float = 6.0,
    first_exposure_s: float = 25.0,
    fade_layers: int = 0,
    material: str = "gamut resin",
    printer_name: str = "gamut dlp",
    notes: dict[str, object] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """Write a layer stack as an SL1 archive, atomically.

    Parameters
    ----------
    path : str or Path
        The archive (``.sl1`` or ``.zip``; the content is the same).
    frames : sequence of ndarray (rows, columns) of uint8
        The layers, bottom first, all of the display's size. A frame object
        that occurs several times (the bulk layers) is encoded once.
    pitch_um : float [um]
        Display pixel pitch on the build plate.
    layer_height_um : float [um]
        Layer thickness.
    job_name : str
        ``jobDir``, the layer file prefix (letters, digits, ``-``, ``_``).
    exposure_s, first_exposure_s : float [s]
        Layer exposure, and that of the first ``fade_layers`` layers.
    fade_layers : int
        Layers exposed with ``first_exposure_s`` (``numFade``), from 0 to
        the layer count minus 1 (the greyscale top layer keeps the calibrated
        exposure).
    material, printer_name : str
        ``materialName`` and ``printerProfile``.
    notes : dict, optional
        Extra keys written into ``printer_notes``.
    progress : callable, optional
        Called as ``progress(done, total)`` after each layer.
    """
    if not frames:
        raise InvalidParameterError("layers", "a layer stack needs at least one layer")
    if not job_name or not all(ch.isalnum() or ch in "-_" for ch in job_name):
        raise InvalidParameterError("job_name", f"{job_name!r}: use letters, digits, '-' and '_'")
    for name, value in (("pitch_um", pitch_um), ("layer_height_um", layer_height_um), ("exposure_s", exposure_s),
                        ("first_exposure_s", first_exposure_s)):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidParameterError(name, f"must be > 0, got {value}")
    if not 0 <= fade_layers < len(frames):
        raise InvalidParameterError("fade_layers", f"must be from 0 to {len(frames) - 1}, got {fade_layers}")
    rows, cols = frames[0].shape
    if any(f.shape != (rows, cols) or f.dtype != np.uint8 for f in frames):
        raise InvalidParameterError("frames", f"all layers must be uint8 frames of {cols} x {rows} pixels")
    count = len(frames)
    model = f"gamut-dlp-{cols}x{rows}"
    print_profile = f"{_num(layer_height_um / 1000.0)} mm gamut"
    lit = sum(int(np.count_nonzero(f)) for f in frames)
    used_ml = lit * (pitch_um / 1000.0) ** 2 * (layer_height_um / 1000.0) / 1000.0
    config = {
        "action": "print",
        "jobDir": job_name,
        "expTime": _num(exposure_s),
        "expTimeFirst": _num(first_exposure_s),
        "expUserProfile": 0,
        "fileCreationTimestamp": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d at %H:%M:%S UTC"),
        "hollow": 0,
        "layerHeight": _num(layer_height_um / 1000.0),
        "materialName": material,
        "numFade": fade_layers,
        "numFast": count,
        "numSlow": 0,
        "printProfile": print_profile,
        "printTime": _num(fade_layers * first_exposure_s + (count - fade_layers) * exposure_s),
        "printerModel": model,
        "printerProfile": printer_name,
        "printerVariant": "default",
        "prusaSlicerVersion": f"gamut-{__version__}",
        "usedMaterial": _num(used_ml),
    }
    note_words = " ".join(f"{k}={v}" for k, v in {"gamut_pitch_um": _num(pitch_um), **(notes or {})}.items())
    settings = {
        "printer_technology": "SLA",
        "printer_model": model,
        "printer_settings_id": printer_name,
        "sla_print_settings_id": print_profile,
        "sla_material_settings_id": material,
        "display_width": _num(cols * pitch_um / 1000.0),
        "display_height": _num(rows * pitch_um / 1000.0),
        "display_pixels_x": cols,
        "display_pixels_y": rows,
        "display_orientation": "landscape" if cols >= rows else "portrait",
        "display_mirror_x": 0,
        "display_mirror_y": 0,
        "layer_height": _num(layer_height_um / 1000.0),
        "initial_layer_height": _num(layer_height_um / 1000.0),
        "exposure_time": _num(exposure_s),
        "initial_exposure_time": _num(first_exposure_s),
        "faded_layers": fade_layers,
        "printer_notes": note_words,
    }
    encoded: dict[int, bytes] = {}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("config.ini", _ini(config), compress_type=zipfile.ZIP_DEFLATED)
        zf.writestr("prusaslicer.ini", _ini(settings), compress_type=zipfile.ZIP_DEFLATED)
        for i, frame in enumerate(frames):
            png = encoded.get(id(frame))
            if png is None:
                png = encoded[id(frame)] = encode_png(frame, pitch_um=pitch_um)
            zf.writestr(f"{job_name}{i:05d}.png", png, compress_type=zipfile.ZIP_STORED)
            if progress is not None:
                progress(i + 1, count)
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())


def read_sl1(path: str | Path) -> LayerArchive:
    """Read an SL1 archive: its two ini files and its layers in order.

    Raises
    ------
    LayerStackFormatError
        If ``config.ini`` or ``prusaslicer.ini`` is missing, or the layer
        count disagrees with ``numFast + numSlow``.
    """
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        for required in ("config.ini", "prusaslicer.ini"):
            if required not in names:
                raise LayerStackFormatError(f"{path}: {required} is missing; not an SL1 archive")
        config = _parse_ini(zf.read("config.ini").decode("utf-8"))
        settings = _parse_ini(zf.read("prusaslicer.ini").decode("utf-8"))
        layer_names = sorted(n for n in names if n.endswith(".png") and not n.startswith("thumbnail/"))
        expected = int(config.get("numFast", "0")) + int(config.get("numSlow", "0"))
        if len(layer_names) != expected:
            raise LayerStackFormatError(f"{path}: {len(layer_names)} layer images, config.ini says {expected}")
        images = [decode_png(zf.read(n)) for n in layer_names]
    return LayerArchive(
        config=config,
        settings=settings,
        layers=[im.values for im in images],
        pitch_um=images[0].pitch_um if images else None,
    )


__all__ = ["LayerArchive", "LayerStackFormatError", "read_sl1", "write_sl1"]
