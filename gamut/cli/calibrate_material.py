"""``gamut calibrate material``: fit Lambert + Blinn-Phong lobes to a lab's BRDF samples.

SAMPLES is one of

* a MERL ``.binary`` (Matusik et al. 2003) or an RGL ``.bsdf`` (Dupuy and
  Jakob 2018) file, read at the (wi, wo) pairs of
  :func:`gamut.simulate.material_fit.sample_directions` (incidences 5 to 75
  degrees, exit directions dense around the mirror direction); missing MERL
  cells are dropped;
* a CSV file with the header ``theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value``
  (any column order, more columns ignored): angles in degrees in the local
  frame of DESIGN section 3 (``wi`` toward the light, ``wo`` toward the
  viewer), ``value`` the BRDF [1/sr].

Colour files are fitted in one channel: the Rec. 709 luminance by default
(``--channel red|green|blue`` picks one). The material file written with
``--out`` has the shape of a profile's material (``name``, ``kd``, ``lobes``)
plus the fit's ``rms_log_error``, ``samples`` and ``provenance`` (source
file and its sha256, format, channel, sampling, fit metric, date); ``gamut
profile new`` takes it. Bad input exits 2 with ``error: OPTION: message``
before anything is written.
"""

from __future__ import annotations

import csv
import hashlib
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from gamut import __version__
from gamut.cli.errors import check_writable, fail, fail_invalid
from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray

CSV_COLUMNS = ("theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg", "value")
CHANNELS = ("luminance", "red", "green", "blue")
#: largest CSV accepted [bytes]; a goniometer run has some thousands of rows
MAX_CSV_BYTES = 200 * 1024 * 1024


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _direction(theta_deg: FloatArray, phi_deg: FloatArray) -> FloatArray:
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)


def read_csv_samples(path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Read a CSV of BRDF samples (module notes); return ``wi``, ``wo`` (n, 3) and ``value`` (n,) [1/sr].

    Raises
    ------
    InvalidParameterError
        ``SAMPLES`` for a missing column, a non-number, an angle out of range
        (theta in [0, 90), naming the row) or a negative value.
    """
    if path.stat().st_size > MAX_CSV_BYTES:
        raise InvalidParameterError("SAMPLES", f"{path} is larger than {MAX_CSV_BYTES // 2**20} MiB")
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in CSV_COLUMNS if c not in header]
        if missing:
            raise InvalidParameterError("SAMPLES", f"{path.name}: the header lacks {', '.join(missing)}; a samples CSV has "
                                                   f"the columns {','.join(CSV_COLUMNS)}")
        rows = []
        for i, row in enumerate(reader, start=2):
            clean = {k.strip(): v for k, v in row.items() if k is not None}
            try:
                rows.append([float(clean[c]) for c in CSV_COLUMNS])
            except (TypeError, ValueError):
                raise InvalidParameterError("SAMPLES", f"{path.name} line {i}: every column must be a number, got "
                                                       f"{[clean.get(c) for c in CSV_COLUMNS]}") from None
    if not rows:
        raise InvalidParameterError("SAMPLES", f"{path.name} has a header but no samples")
    a = np.asarray(rows, float)
    for j, c in ((0, "theta_i_deg"), (2, "theta_o_deg")):
        bad = np.flatnonzero(~(np.isfinite(a[:, j]) & (a[:, j] >= 0) & (a[:, j] < 90)))
        if len(bad):
            raise InvalidParameterError("SAMPLES", f"{path.name} line {bad[0] + 2}: {c} must be in [0, 90) degrees, "
                                                   f"got {a[bad[0], j]:g}")
    bad = np.flatnonzero(~(np.isfinite(a[:, 4]) & (a[:, 4] >= 0)))
    if len(bad):
        raise InvalidParameterError("SAMPLES", f"{path.name} line {bad[0] + 2}: value must be a finite BRDF >= 0 [1/sr], "
                                               f"got {a[bad[0], 4]:g}")
    return _direction(a[:, 0], a[:, 1]), _direction(a[:, 2], a[:, 3]), a[:, 4]


def read_samples(path: Path, channel: str = "luminance") -> tuple[FloatArray, FloatArray, FloatArray, dict[str, Any]]:
    """Read SAMPLES (a ``.binary``, ``.bsdf`` or ``.csv`` file); return ``wi``, ``wo``, ``value`` and how they were read.

    Raises
    ------
    InvalidParameterError
        ``SAMPLES`` for an unknown suffix or a file its reader refuses.
    """
    from gamut.io.brdf_zarr import FormatError

    suffix = path.suffix.lower()
    if suffix == ".csv":
        wi, wo, v = read_csv_samples(path)
        return wi, wo, v, {"format": "csv", "sampling": "the file's own samples"}
    if suffix not in (".binary", ".bsdf"):
        raise InvalidParameterError("SAMPLES", f"{path.name}: expected a MERL .binary, an RGL .bsdf or a .csv file")
    from gamut.simulate.material_fit import sample_directions

    try:
        if suffix == ".binary":
            from gamut.io.merl import read_merl

            brdf: Any = read_merl(path)
            fmt = "merl"
        else:
            from gamut.io.rgl import read_rgl_bsdf

            brdf = read_rgl_bsdf(path)
            fmt = "rgl"
    except (FormatError, OSError) as exc:
        raise InvalidParameterError("SAMPLES", str(exc)) from exc
    wi, wo = sample_directions()
    if channel == "luminance":
        v = brdf.luminance(wi, wo)
    else:
        v = brdf.evaluate(wi, wo)[:, CHANNELS.index(channel) - 1]
    how = {"format": fmt, "sampling": "theta_i 5, 15, ..., 75 deg at phi_i 0; half vectors on 32 theta_h (quadratic) x "
                                      "16 phi_h; wo above 2 deg elevation",
           "missing": int(np.sum(~np.isfinite(v)))}
    return wi, wo, v, how


def calibrate_material_command(
    samples: Annotated[Path, typer.Argument(help="A MERL .binary, an RGL .bsdf or a CSV "
                                                 "(theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,value [1/sr]).")],
    out: Annotated[Path, typer.Option("--out", help="The material file to write (.json).")],
    lobes: Annotated[int, typer.Option("--lobes", help="Blinn-Phong lobes to fit: 1 or 2.")] = 2,
    name: Annotated[str | None, typer.Option("--name", help="Material name (default: the samples file's stem).")] = None,
    channel: Annotated[str, typer.Option("--channel", help="luminance (Rec. 709), red, green or blue.")] = "luminance",
) -> None:
    """Fit Lambert + Blinn-Phong lobes to measured BRDF samples and write the material (JSON)."""
    from gamut.simulate.material_fit import LOG_METRIC, fit_material

    if lobes not in (1, 2):
        fail("--lobes", f"must be 1 or 2, got {lobes}")
    if channel not in CHANNELS:
        fail("--channel", f"unknown channel {channel!r}; choose one of {', '.join(CHANNELS)}")
    if out.suffix.lower() != ".json":
        fail("--out", f"a material file ends in .json, got {out.name!r}")
    check_writable("--out", out)
    if name is not None and not name.strip():
        fail("--name", "must not be empty")
    if not samples.is_file():
        fail("SAMPLES", f"{samples} is not a file")
    try:
        wi, wo, value, how = read_samples(samples, channel)
        fit = fit_material(wi, wo, value, lobes)
    except InvalidParameterError as exc:
        if exc.name in ("SAMPLES", "samples"):
            fail("SAMPLES", exc.message)
        fail_invalid(exc)
    if how["format"] == "csv":
        how["channel"] = "as measured"
    else:
        how["channel"] = channel
    material = {
        "name": name or samples.stem,
        "kd": fit.kd,
        "lobes": [[ks, m] for ks, m in fit.lobes],
        "rms_log_error": fit.rms_log_error,
        "samples": fit.samples,
        "note": f"measured: fitted to {samples.name} by gamut calibrate material",
        "provenance": {
            "measured": True,
            "source": samples.name,
            "sha256": file_sha256(samples),
            **how,
            "model": f"lambert + {lobes} blinn-phong lobe{'s' if lobes > 1 else ''}, (m + 8) / (8 pi) normalisation",
            "fit_metric": LOG_METRIC,
            "albedo_normal_incidence": fit.albedo,
            "date": datetime.now(UTC).replace(microsecond=0).isoformat(),
            "code_version": __version__,
        },
    }
    from gamut.io.atomic import atomic_write

    with atomic_write(out) as fh:
        fh.write((json.dumps(material, indent=2) + "\n").encode())
    typer.echo(json.dumps({k: material[k] for k in ("name", "kd", "lobes", "rms_log_error", "samples")}, indent=2))
