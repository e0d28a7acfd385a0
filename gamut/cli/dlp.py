"""``gamut dlp``: DLP greyscale microstructure patterns and layer images (DESIGN section 5).

``gamut dlp pattern`` writes the printed-surface height field of a pattern
(``.npy``, um on the pitch grid), its greyscale top-layer image (PNG at the
projector pitch) and a JSON report with Sa and Sq, as the printer of
``--profile`` prints it (default the shipped ``dlp`` profile, whose surface
model is calibrated to [Luongo2020]_ Table 1; a lab's own profile from
``gamut calibrate dlp`` is given by its path). ``gamut dlp stack`` writes
the layer stack of a planar sample as an SL1 archive (:mod:`gamut.io.layerstack`).
Every option is checked before any work; bad input prints
``error: --option: message`` and exits with status 2, writing nothing.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import re
import time
from pathlib import Path
from typing import Annotated, NoReturn

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from gamut.cli.errors import check_writable, fail, option_name
from gamut.cli.options import dlp_profile
from gamut.dlp import PATTERNS, DLPPrinter, layer_image, make_pattern, planar_sample, printed_surface, sa_um, sq_um
from gamut.dlp.patterns import Pattern
from gamut.dlp.printer import LENS_PITCH_UM
from gamut.errors import InvalidParameterError
from gamut.io.atomic import atomic_write
from gamut.io.layerstack import write_sl1
from gamut.io.png import write_png

dlp_app = typer.Typer(help="DLP greyscale microstructure: patterns, height fields, layer images.", no_args_is_help=True)

# library parameter names -> the options that set them
_OPTIONS = {
    "pattern": "--pattern",
    "amplitude": "--A",
    "frequency": "--B",
    "lambda_u_um": "--lambda-u-um",
    "lambda_v_um": "--lambda-v-um",
    "pitch_um": "--pitch-um",
    "inclination": "--inclination-deg",
    "orientation": "--orientation-deg",
    "size_mm": "--size-mm",
    "origin_mm": "--origin-mm",
    "lens": "--lens",
    "grey_levels": "--grey-levels",
    "supersample": "--supersample",
    "layers": "--layers",
    "job_name": "--out",
}

PatternOpt = Annotated[str, typer.Option("--pattern", help=f"Pattern: {', '.join(PATTERNS)}.")]
AmplitudeOpt = Annotated[float | None, typer.Option("--A", help="Noise amplitude A (>= 0).")]
FrequencyOpt = Annotated[float | None, typer.Option("--B", help="Noise frequency B [cells per mm] (> 0).")]
LambdaUOpt = Annotated[float | None, typer.Option("--lambda-u-um", help="Sinusoid wavelength along u [um].")]
LambdaVOpt = Annotated[float | None, typer.Option("--lambda-v-um", help="Sinusoid wavelength along v [um].")]
PitchOpt = Annotated[float | None, typer.Option("--pitch-um", help="Ridge pitch [um].")]
InclinationOpt = Annotated[float | None, typer.Option("--inclination-deg", help="Ridge facet inclination [deg], 0 to 90.")]
OrientationOpt = Annotated[
    float | None, typer.Option("--orientation-deg", help="Sinusoid u axis / ridge profile direction from +x [deg].")
]
LensOpt = Annotated[str, typer.Option("--lens", help=f"Projector lens: {', '.join(LENS_PITCH_UM)}.")]
GreyOpt = Annotated[int, typer.Option("--grey-levels", help="Grey depth: 256 (8 bit) or fewer, e.g. 16.")]
OriginOpt = Annotated[str, typer.Option("--origin-mm", help="Corner XxY of the region in pattern coordinates [mm].")]
ProfileOpt = Annotated[str, typer.Option("--profile", help="The dlp profile that prints: a shipped name or a profile file.")]


def _fail_param(exc: InvalidParameterError) -> NoReturn:
    fail(_OPTIONS.get(exc.name, option_name(exc.name)), exc.message)


def parse_pair_mm(option: str, text: str, *, positive: bool) -> tuple[float, float]:
    """Parse ``WxH`` (or one number for a square) [mm]; exit 2 naming ``option`` on bad input."""
    parts = re.split(r"[xX*]", text.strip())
    try:
        values = [float(p) for p in parts]
    except ValueError:
        fail(option, f"expected WIDTHxHEIGHT in mm such as 2x2, got {text!r}")
    if len(values) == 1:
        values *= 2
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        fail(option, f"expected WIDTHxHEIGHT in mm such as 2x2, got {text!r}")
    if positive and min(values) <= 0.0:
        fail(option, f"both sizes must be > 0 mm, got {text!r}")
    return values[0], values[1]


def _printer(lens: str, grey_levels: int, profile: str = "dlp") -> DLPPrinter:
    """Return the printer of a dlp profile (a shipped name or a file) with ``lens`` and ``grey_levels``."""
    prof = dlp_profile(profile, "--profile", "DLP patterns need a dlp profile")
    try:
        printer = DLPPrinter.from_profile(prof.dlp, lens=lens, name=prof.name)
    except InvalidParameterError as exc:
        if exc.name == "lens":
            _fail_param(exc)
        fail("--profile", f"{profile}: {exc.name}: {exc.message}")
    try:
        return dataclasses.replace(printer, grey_levels=grey_levels)
    except InvalidParameterError as exc:
        _fail_param(exc)


def _pattern(
    name: str,
    printer: DLPPrinter,
    *,
    amplitude: float | None,
    frequency: float | None,
    lambda_u_um: float | None,
    lambda_v_um: float | None,
    pitch_um: float | None,
    inclination_deg: float | None,
    orientation_deg: float | None,
) -> Pattern:
    try:
        return make_pattern(
            name,
            tau_um=printer.tau_um,
            top=printer.reachable_fraction,
            amplitude=amplitude,
            frequency=frequency,
            lambda_u_um=lambda_u_um,
            lambda_v_um=lambda_v_um,
            pitch_um=pitch_um,
            inclination=None if inclination_deg is None else math.radians(inclination_deg),
            orientation=None if orientation_deg is None else math.radians(orientation_deg),
        )
    except InvalidParameterError as exc:
        _fail_param(exc)


def pattern_from_options(
    pattern: str, lens: str, grey_levels: int, size_mm: str, origin_mm: str, *, profile: str = "dlp", **params: float | None,
) -> tuple[DLPPrinter, Pattern, tuple[float, float], tuple[float, float], tuple[int, int]]:
    """Check the printer, pattern and region options: (printer, pattern, size [mm], origin [mm], pixels (x, y)).

    ``params`` are the pattern options by their keyword names (``amplitude``,
    ..., ``inclination_deg``, ``orientation_deg``); ``profile`` is the dlp
    profile whose printer prints (default the shipped ``dlp``, calibrated to
    [Luongo2020]_ Table 1); exits 2 naming the option.
    """
    printer = _printer(lens, grey_levels, profile)
    pat = _pattern(pattern, printer, **params)
    size = parse_pair_mm("--size-mm", size_mm, positive=True)
    origin = parse_pair_mm("--origin-mm", origin_mm, positive=False)
    try:
        pixels = printer.region_px(size)
    except InvalidParameterError as exc:
        _fail_param(exc)
    return printer, pat, size, origin, pixels


def _pattern_report(pattern: Pattern) -> dict[str, float]:
    """Pattern parameters as the user gave them: angles in degrees, printer-derived fields left out."""
    out = {}
    for key, value in pattern.params().items():
        if key in ("inclination", "orientation"):
            out[f"{key}_deg"] = math.degrees(value)
        elif key not in ("tau_um", "top"):
            out[key] = value
    return out


def _check_suffix(option: str, path: Path | None, suffixes: tuple[str, ...]) -> None:
    if path is not None and path.suffix.lower() not in suffixes:
        fail(option, f"{path.name}: use a {' or '.join(suffixes)} file")


def pattern_command(
    pattern: PatternOpt,
    amplitude: AmplitudeOpt = None,
    frequency: FrequencyOpt = None,
    lambda_u_um: LambdaUOpt = None,
    lambda_v_um: LambdaVOpt = None,
    pitch_um: PitchOpt = None,
    inclination_deg: InclinationOpt = None,
    orientation_deg: OrientationOpt = None,
    size_mm: Annotated[str, typer.Option("--size-mm", help="Region WxH [mm], at most the projector frame.")] = "2x2",
    origin_mm: OriginOpt = "0x0",
    lens: LensOpt = "1x",
    grey_levels: GreyOpt = 256,
    profile: ProfileOpt = "dlp",
    supersample: Annotated[int, typer.Option("--supersample", help="Height samples per pixel pitch (>= 1).")] = 1,
    ground: Annotated[bool, typer.Option("--ground/--no-ground", help="Add the printer's ground noise.")] = True,
    out_heights: Annotated[Path | None, typer.Option("--out-heights", help="Height field [um] as .npy.")] = None,
    out_png: Annotated[Path | None, typer.Option("--out-png", help="Greyscale top layer, 8-bit PNG at the pitch.")] = None,
    report: Annotated[Path | None, typer.Option("--report", help="Write the JSON report here.")] = None,
) -> None:
    """Model the printed surface of a pattern: height field, layer image, Sa and Sq."""
    # every check before any work, so that bad input writes nothing
    printer, pat, size, origin, (nx, ny) = pattern_from_options(
        pattern, lens, grey_levels, size_mm, origin_mm, profile=profile, amplitude=amplitude, frequency=frequency,
        lambda_u_um=lambda_u_um, lambda_v_um=lambda_v_um, pitch_um=pitch_um, inclination_deg=inclination_deg,
        orientation_deg=orientation_deg)
    if supersample < 1:
        fail("--supersample", f"must be >= 1, got {supersample}")
    _check_suffix("--out-heights", out_heights, (".npy",))
    _check_suffix("--out-png", out_png, (".png",))
    for option, path in (("--out-heights", out_heights), ("--out-png", out_png), ("--report", report)):
        if path is not None:
            check_writable(option, path)

    t0 = time.perf_counter()
    field = printed_surface(pat, printer, size, origin_mm=origin, supersample=supersample, ground=ground)
    image = layer_image(pat, printer, size, origin_mm=origin) if out_png is not None else None
    seconds = time.perf_counter() - t0
    h = field.heights_um
    rep = {
        "pattern": pat.name,
        "params": _pattern_report(pat),
        "profile": printer.name,
        "step_gain": printer.step_gain,
        "ground_scale": printer.ground_scale,
        "lens": printer.lens,
        "pitch_um": printer.pitch_um,
        "sample_um": field.spacing_um,
        "supersample": supersample,
        "shape": list(h.shape),
        "pixels": [nx, ny],
        "size_mm": [nx * printer.pitch_um / 1000.0, ny * printer.pitch_um / 1000.0],
        "origin_mm": list(origin),
        "grey_levels": printer.grey_levels,
        "ground": ground,
        "periodic": field.periodic,
        "sa_um": sa_um(h),
        "sq_um": sq_um(h),
        "mean_um": float(h.mean()),
        "min_um": float(h.min()),
        "max_um": float(h.max()),
        "reachable_height_um": printer.reachable_height_um,
        "calibration": printer.calibration(),
        "seconds": seconds,
    }
    if out_heights is not None:
        buf = io.BytesIO()
        np.save(buf, h)
        with atomic_write(out_heights) as fh:
            fh.write(buf.getvalue())
    if image is not None and out_png is not None:
        write_png(out_png, image.values, pitch_um=printer.pitch_um, text=_png_text(pat, printer, origin))
    text = json.dumps(rep, indent=2) + "\n"
    if report is not None:
        with atomic_write(report, "w") as fh:
            fh.write(text)
    typer.echo(text, nl=False)


def _png_text(pat: Pattern, printer: DLPPrinter, origin: tuple[float, float]) -> dict[str, str]:
    return {
        "Description": "gamut DLP greyscale top layer: f^-1 of the wanted relative height, quantised",
        "pattern": pat.name,
        "params": json.dumps(_pattern_report(pat)),
        "grey_levels": str(printer.grey_levels),
        "origin_mm": f"{origin[0]!r}x{origin[1]!r}",
        "calibration": json.dumps(printer.calibration()),
    }


def _job_name(path: Path) -> str:
    name = re.sub(r"[^A-Za-z0-9_-]", "_", path.stem)
    return name or "gamut"


def stack_command(
    pattern: PatternOpt,
    out: Annotated[Path, typer.Option("--out", help="The archive: SL1 layout (.sl1 or .zip).")],
    amplitude: AmplitudeOpt = None,
    frequency: FrequencyOpt = None,
    lambda_u_um: LambdaUOpt = None,
    lambda_v_um: LambdaVOpt = None,
    pitch_um: PitchOpt = None,
    inclination_deg: InclinationOpt = None,
    orientation_deg: OrientationOpt = None,
    size_mm: Annotated[str, typer.Option("--size-mm", help="Sample footprint WxH [mm], at most the projector frame.")] = "10x10",
    origin_mm: OriginOpt = "0x0",
    layers: Annotated[int, typer.Option("--layers", help="Layers (>= 1): full layers, then the greyscale top.")] = 10,
    lens: LensOpt = "1x",
    grey_levels: GreyOpt = 256,
    profile: ProfileOpt = "dlp",
    exposure_s: Annotated[float, typer.Option("--exposure-s", help="Layer exposure [s] the calibration was made with.")] = 6.0,
    first_exposure_s: Annotated[float, typer.Option("--first-exposure-s", help="Exposure of the first layers [s].")] = 25.0,
    fade_layers: Annotated[int, typer.Option("--fade-layers", help="First layers at --first-exposure-s.")] = 0,
    report: Annotated[Path | None, typer.Option("--report", help="Write the JSON report here.")] = None,
) -> None:
    """Write the layer stack of a planar sample with the pattern on its top layer."""
    printer, pat, size, origin, (nx, ny) = pattern_from_options(
        pattern, lens, grey_levels, size_mm, origin_mm, profile=profile, amplitude=amplitude, frequency=frequency,
        lambda_u_um=lambda_u_um, lambda_v_um=lambda_v_um, pitch_um=pitch_um, inclination_deg=inclination_deg,
        orientation_deg=orientation_deg)
    if layers < 1:
        fail("--layers", f"must be >= 1, got {layers}")
    for option, value in (("--exposure-s", exposure_s), ("--first-exposure-s", first_exposure_s)):
        if not (math.isfinite(value) and value > 0.0):
            fail(option, f"must be > 0 s, got {value:g}")
    if not 0 <= fade_layers < layers:
        fail("--fade-layers", f"must be from 0 to {layers - 1} (the top layer keeps --exposure-s), got {fade_layers}")
    _check_suffix("--out", out, (".sl1", ".zip"))
    for option, path in (("--out", out), ("--report", report)):
        if path is not None:
            check_writable(option, path)

    t0 = time.perf_counter()
    stack = planar_sample(pat, printer, size, layers, origin_mm=origin)
    frames = [stack.frame(i) for i in range(stack.layers)]
    console = Console(stderr=True)
    with Progress(TextColumn("writing layers"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, disable=not console.is_terminal) as progress:
        task = progress.add_task("layers", total=len(frames))
        write_sl1(
            out,
            frames,
            pitch_um=printer.pitch_um,
            layer_height_um=printer.tau_um,
            job_name=_job_name(out),
            exposure_s=exposure_s,
            first_exposure_s=first_exposure_s,
            fade_layers=fade_layers,
            notes={"gamut_pattern": pat.name, **{f"gamut_{k}": v for k, v in printer.calibration().items()},
                   "gamut_grey_levels": printer.grey_levels},
            progress=lambda done, _total: progress.update(task, completed=done),
        )
    rep = {
        "pattern": pat.name,
        "params": _pattern_report(pat),
        "out": str(out),
        "format": "sl1",
        "layers": stack.layers,
        "layer_height_um": stack.layer_height_um,
        "height_mm": stack.height_mm,
        "lens": printer.lens,
        "pitch_um": printer.pitch_um,
        "frame_px": list(printer.projector_px),
        "footprint_px": [nx, ny],
        "offset_px": list(stack.offset_px),
        "size_mm": [nx * printer.pitch_um / 1000.0, ny * printer.pitch_um / 1000.0],
        "grey_levels": printer.grey_levels,
        "exposure_s": exposure_s,
        "first_exposure_s": first_exposure_s,
        "fade_layers": fade_layers,
        "seconds": time.perf_counter() - t0,
    }
    text = json.dumps(rep, indent=2) + "\n"
    if report is not None:
        with atomic_write(report, "w") as fh:
            fh.write(text)
    typer.echo(text, nl=False)


dlp_app.command("pattern")(pattern_command)
dlp_app.command("stack")(stack_command)
