"""``gamut calibrate dlp``: a DLP profile fitted to a lab's own prints (DESIGN section 5).

Inputs (CSV with a header row; extra columns are ignored):

``--roughness R.csv``  columns ``A,B,sa_um,sq_um``: measured Sa and Sq [um]
                       of noise samples printed with amplitude A and
                       frequency B [1/mm] (``gamut dlp stack --pattern noise``),
                       2 x 2 mm, levelled by a plane. Fits the printed-surface
                       model's ``step_gain`` and ``ground_scale``.
``--gradient G.csv``   columns ``grey,height_um``: a greyscale gradient print,
                       grey levels as fractions of full exposure in [0, 1] and
                       the grown height [um] of each pad (0 where nothing
                       grew). Fits alpha, beta, gamma of the cure-depth law.

Both may be given: the cure law is fitted first and the surface fit uses it.
The output is a profile of the same shape as the shipped ``dlp`` profile
(``gamut/profiles/data/dlp.json``), the base profile's numbers replaced by
the fitted ones, with each fit's uncertainty and per-row residuals under
``provenance`` (``"dlp"`` for the cure law, ``"dlp.surface"`` for the
surface). Fitting is :mod:`gamut.dlp.calibrate`; this module reads, checks
and writes. Bad input prints ``error: --option: message`` and exits 2,
writing nothing.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as dt
import hashlib
import json
import math
import re
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console

from gamut.cli.errors import check_writable, fail
from gamut.cli.options import dlp_profile
from gamut.dlp.calibrate import SAMPLE_MM, CureLawFit, SurfaceFit, fit_cure_law, fit_surface
from gamut.dlp.printer import DLPPrinter
from gamut.errors import InvalidParameterError
from gamut.io.atomic import atomic_write
from gamut.profiles import Profile, profile_from_dict

ROUGHNESS_COLUMNS = ("A", "B", "sa_um", "sq_um")
GRADIENT_COLUMNS = ("grey", "height_um")
MAX_CSV_BYTES = 8 << 20
MAX_ROWS = 100_000
_NAME_CHARS = re.compile(r"[^A-Za-z0-9._-]")


def read_columns(option: str, path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Read the named numeric columns of a CSV file; exit 2 naming ``option`` on any problem."""
    if not path.is_file():
        fail(option, f"no file {path}")
    if path.stat().st_size > MAX_CSV_BYTES:
        fail(option, f"{path} is larger than {MAX_CSV_BYTES >> 20} MiB")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = [c.strip() for c in (reader.fieldnames or [])]
            missing = [c for c in columns if c not in header]
            if missing:
                fail(option, f"{path.name}: the header lacks {', '.join(missing)}; expected the columns {','.join(columns)}")
            rows = []
            for line, row in enumerate(reader, start=2):
                clean = {(k or "").strip(): v for k, v in row.items()}
                if all((v or "").strip() == "" for v in clean.values() if isinstance(v, str)):
                    continue  # a blank line
                try:
                    values = [float(clean[c]) for c in columns]
                except (TypeError, ValueError):
                    fail(option, f"{path.name} line {line}: {', '.join(columns)} must be numbers, got "
                                 f"{[clean.get(c) for c in columns]}")
                if not all(math.isfinite(v) for v in values):
                    fail(option, f"{path.name} line {line}: values must be finite, got {values}")
                rows.append(values)
                if len(rows) > MAX_ROWS:
                    fail(option, f"{path.name} has more than {MAX_ROWS} rows")
    except UnicodeDecodeError:
        fail(option, f"{path.name} is not UTF-8 text: not a CSV file")
    except csv.Error as exc:
        fail(option, f"{path.name}: not a CSV file ({exc})")
    if not rows:
        fail(option, f"{path.name} has a header but no rows")
    table = np.asarray(rows, dtype=np.float64)
    return {c: table[:, i] for i, c in enumerate(columns)}


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _today() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%d")


def cure_law_provenance(fit: CureLawFit, source: str, sha256: str | None, tau_um: float) -> dict[str, Any]:
    """Return the ``provenance["dlp"]`` entry of a fitted cure law."""
    return {
        "measured": True,
        "source": source,
        **({"sha256": sha256} if sha256 else {}),
        "date": _today(),
        "fit": "tau f(I) = alpha + beta ln(I - gamma), non-linear least squares on the levels that grew (height > 0)",
        "fitted": ["alpha_um", "beta_um", "gamma"],
        "stderr": fit.stderr,
        "ci95": {k: list(v) for k, v in fit.ci95.items()},
        "dof": fit.dof,
        "rms_um": fit.rms_um,
        "threshold": fit.threshold,
        "threshold_stderr": fit.threshold_stderr,
        "highest_zero_level": fit.highest_zero,
        "reachable_height_um": tau_um * float(DLPPrinter(alpha_um=fit.alpha_um, beta_um=fit.beta_um, gamma=fit.gamma,
                                                         tau_um=tau_um).reachable_fraction),
        "residuals": [{"grey": float(g), "height_um": float(h), "residual_um": float(r), "grown": bool(gr)}
                      for g, h, r, gr in zip(fit.grey, fit.height_um, fit.residual_um, fit.grown, strict=True)],
    }


def surface_provenance(fit: SurfaceFit, source: str, sha256: str | None, *,
                       predictions: list[dict[str, float]] | None = None) -> dict[str, Any]:
    """Return the ``provenance["dlp.surface"]`` entry of a fitted surface model."""
    out: dict[str, Any] = {
        "measured": False,
        "source": source,
        **({"sha256": sha256} if sha256 else {}),
        "date": _today(),
        "data": "Sa, Sq [um] of noise samples (A, B), "
                f"{SAMPLE_MM[0]:g} x {SAMPLE_MM[1]:g} mm, plane-levelled: measured",
        "fitted": ["step_gain", "ground_scale"],
        "fixed": "the cure law, pitch, membrane clamp [0, 1] and ground-noise octaves of the base profile; "
                 "step width one pixel pitch",
        "fit": "least squares on the relative residuals (model / measured - 1) of Sa and Sq of every sample; "
               "model: gamut.dlp.surface on the sample's patch at the 1x pitch",
        "estimate": {"step_gain": fit.step_gain, "ground_scale": fit.ground_scale},
        "stderr": fit.stderr,
        "ci95": {k: list(v) for k, v in fit.ci95.items()},
        "dof": fit.dof,
        "rms_relative": fit.rms_relative,
        "residuals": fit.rows(),
    }
    if predictions:
        out["predictions"] = predictions
    return out


def _base_printer(profile: Profile) -> DLPPrinter:
    try:
        return DLPPrinter.from_profile(profile.dlp, name=profile.name)
    except InvalidParameterError as exc:
        fail("--base-profile", f"{exc.name}: {exc.message}")


def calibrate_dlp_command(
    out: Annotated[Path, typer.Option("--out", help="Write the calibrated profile here (.json).")],
    roughness: Annotated[Path | None, typer.Option(
        "--roughness", help="CSV with columns A,B,sa_um,sq_um: measured roughness of printed noise samples.")] = None,
    gradient: Annotated[Path | None, typer.Option(
        "--gradient", help="CSV with columns grey,height_um: a greyscale gradient print (grey in [0, 1]).")] = None,
    base_profile: Annotated[str, typer.Option(
        "--base-profile", help="The profile to start from: a shipped name or a profile file.")] = "dlp",
    name: Annotated[str | None, typer.Option("--name", help="Name of the new profile (default: the --out file's stem).")] = None,
) -> None:
    """Fit a DLP profile to measurements: the cure-depth law, the printed-surface roughness, or both."""
    # every check before any work, so that bad input writes nothing
    if roughness is None and gradient is None:
        fail("--roughness", "give --roughness R.csv and/or --gradient G.csv (nothing to calibrate)")
    if out.suffix.lower() != ".json":
        fail("--out", f"{out.name}: a profile is a .json file")
    check_writable("--out", out)
    profile_name = name if name is not None else _NAME_CHARS.sub("_", out.stem) or "dlp-calibrated"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}", profile_name):
        fail("--name", f"must be 1-128 letters, digits, '.', '-' or '_', starting with a letter or digit, got {profile_name!r}")
    profile = dlp_profile(base_profile, "--base-profile", "a DLP calibration needs a dlp profile")
    printer = _base_printer(profile)
    rough = read_columns("--roughness", roughness, ROUGHNESS_COLUMNS) if roughness is not None else None
    grad = read_columns("--gradient", gradient, GRADIENT_COLUMNS) if gradient is not None else None

    data = profile.to_dict()
    dlp = dict(data.get("dlp", {}))
    provenance = dict(data.get("provenance", {}))
    console = Console(stderr=True)
    summary: dict[str, Any] = {"out": str(out), "name": profile_name, "base_profile": profile.reference}
    if grad is not None and gradient is not None:
        try:
            law = fit_cure_law(grad["grey"], grad["height_um"])
        except InvalidParameterError as exc:
            fail("--gradient", f"{gradient.name}: {exc.message}")
        try:
            printer = dataclasses.replace(printer, alpha_um=law.alpha_um, beta_um=law.beta_um, gamma=law.gamma)
        except InvalidParameterError as exc:
            fail("--gradient", f"{gradient.name}: the fitted law is not a usable printer: {exc.message}")
        dlp.update(alpha_um=law.alpha_um, beta_um=law.beta_um, gamma=law.gamma)
        provenance["dlp"] = cure_law_provenance(law, gradient.name, file_sha256(gradient), printer.tau_um)
        summary["cure_law"] = {"alpha_um": law.alpha_um, "beta_um": law.beta_um, "gamma": law.gamma,
                               "stderr": law.stderr, "ci95": law.ci95, "rms_um": law.rms_um, "threshold": law.threshold}
    if rough is not None and roughness is not None:
        with console.status(f"fitting the surface model to {len(rough['A'])} samples (a few seconds per iteration)",
                            spinner="dots") if console.is_terminal else contextlib.nullcontext():
            try:
                fit = fit_surface(rough["A"], rough["B"], rough["sa_um"], rough["sq_um"], printer)
            except InvalidParameterError as exc:
                fail("--roughness", f"{roughness.name}: {exc.name}: {exc.message}")
        dlp.update(step_gain=fit.step_gain, ground_scale=fit.ground_scale)
        provenance["dlp.surface"] = surface_provenance(fit, roughness.name, file_sha256(roughness))
        summary["surface"] = {"step_gain": fit.step_gain, "ground_scale": fit.ground_scale, "stderr": fit.stderr,
                              "ci95": fit.ci95, "rms_relative": fit.rms_relative, "residuals": fit.rows()}
    description = str(data.get("description", ""))
    mark = "Calibrated with gamut calibrate dlp."
    data.update(name=profile_name, dlp=dlp, provenance=provenance,
                description=description if mark in description else f"{description} {mark}".strip(),
                source=f"gamut calibrate dlp from {profile.reference}")
    try:
        profile_from_dict(data, str(out))
        DLPPrinter.from_profile(dlp)
    except InvalidParameterError as exc:  # pragma: no cover - the fits keep every value in range
        fail("--out", f"the calibrated profile would not load: {exc.name}: {exc.message}")
    with atomic_write(out, "w") as fh:
        fh.write(json.dumps(data, indent=2) + "\n")
    typer.echo(json.dumps(summary, indent=2))
