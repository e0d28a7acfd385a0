"""The BRDF table file, format ``gamut.brdf/1`` (DESIGN section 7): a Zarr v3 group.

Arrays (dimension names in brackets, stored as Zarr v3 ``dimension_names`` so
``xarray.open_zarr`` labels them):

========================  ============  ==========================================
``brdf``                  (wi, wo)      cosine-weighted bin averages [1/sr]
``brdf_stderr``           (wi, wo)      their standard errors [1/sr]
``wi_dir``                (wi, xyz)     incident unit vectors, local frame (DESIGN 3)
``wo_dir``                (wo, xyz)     exit bin centres, unit vectors
``wo_solid_angle``        (wo)          bin solid angles [sr]
``wo_projected_solid_angle`` (wo)       int_bin cos theta d omega [sr]
``theta_i_deg``           (wi)          incidence polar angle [deg] (coordinate)
``phi_i_deg``             (wi)          incidence azimuth [deg] (coordinate)
``brdf_eq1``              (wi, wo)      optional: the paper's Eq. 1 beside a dome simulation
========================  ============  ==========================================

Group attributes: ``format = "gamut.brdf/1"``, ``bins`` (grid side), and
everything the simulation recorded (geometry, materials, paths, seed, code
version, timings). Attributes that are not a string, a number or a flat list
of numbers (nested dicts, bools, None) are stored as JSON text and named in
the attribute ``json_attrs``, so that ``xarray.open_zarr(path).to_netcdf(...)``
works; :func:`read_brdf_table` decodes them. The group is written to a temporary folder beside the
target and renamed into place, with consolidated metadata, so a reader never
sees half a file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from gamut.io.attrs import FormatError, decode_attrs, encode_attrs
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.table import BRDFTable

FORMAT = "gamut.brdf/1"


def consolidate(store: Any) -> None:
    """Consolidate a Zarr v3 group's metadata (a path or a zarr store; what ``xarray.open_zarr`` reads first).

    Zarr warns that consolidated metadata is not yet part of the v3
    specification; xarray and zarr-python both read it, and without it
    ``xarray.open_zarr`` warns instead, so the warning is silenced here only.
    """
    import warnings

    import zarr

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part", category=UserWarning)
        zarr.consolidate_metadata(store)


def write_brdf_table(path: str | os.PathLike[str], table: BRDFTable, extra: dict[str, FloatArray] | None = None) -> Path:
    """Write ``table`` (and ``extra`` (wi, wo) arrays such as ``brdf_eq1``) as a ``gamut.brdf/1`` Zarr group at ``path``."""
    import zarr

    out = Path(path)
    parent = out.parent if str(out.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        wi = table.wi_dir
        theta = np.degrees(np.arccos(np.clip(wi[:, 2], -1.0, 1.0)))
        phi = np.degrees(np.arctan2(wi[:, 1], wi[:, 0]))
        arrays: dict[str, tuple[FloatArray, list[str], dict[str, Any]]] = {
            "brdf": (table.brdf, ["wi", "wo"], {"units": "1/sr", "long_name": "cosine-weighted bin-average BRDF",
                                                "coordinates": "theta_i_deg phi_i_deg"}),
            "brdf_stderr": (table.brdf_stderr, ["wi", "wo"], {"units": "1/sr", "long_name": "standard error of brdf"}),
            "wi_dir": (wi, ["wi", "xyz"], {"units": "1", "long_name": "incident direction (toward the light), local frame"}),
            "wo_dir": (table.wo_dir, ["wo", "xyz"], {"units": "1", "long_name": "exit bin centre, local frame"}),
            "wo_solid_angle": (table.wo_solid_angle, ["wo"], {"units": "sr"}),
            "wo_projected_solid_angle": (table.wo_projected_solid_angle, ["wo"], {"units": "sr"}),
            "theta_i_deg": (theta, ["wi"], {"units": "degree"}),
            "phi_i_deg": (phi, ["wi"], {"units": "degree"}),
        }
        for name, values in (extra or {}).items():
            arrays[name] = (np.asarray(values, float), ["wi", "wo"], {"units": "1/sr"})
        for name, (values, dims, attrs) in arrays.items():
            a = root.create_array(name, shape=values.shape, dtype="float64", dimension_names=dims, chunks=values.shape)
            a[...] = np.asarray(values, dtype=np.float64)
            a.attrs.update(attrs)
        root.attrs.update(encode_attrs({**table.attrs, "format": FORMAT, "bins": table.grid.n}))
        consolidate(str(tmp))
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink()
        else:
            os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def read_brdf_table(path: str | os.PathLike[str]) -> BRDFTable:
    """Read a ``gamut.brdf/1`` table.

    Raises
    ------
    FormatError
        If ``path`` is not a Zarr group of that format.
    """
    import zarr

    try:
        root = zarr.open_group(str(path), mode="r")
    except (FileNotFoundError, ValueError, KeyError) as exc:
        raise FormatError(f"{path} is not a Zarr group ({exc}); expected a {FORMAT} table") from exc
    attrs = decode_attrs(dict(root.attrs))
    if attrs.get("format") != FORMAT:
        raise FormatError(f"{path} has format {attrs.get('format')!r}; expected {FORMAT}")
    bins = attrs.get("bins")
    if not isinstance(bins, int):
        raise FormatError(f"{path}: attribute 'bins' must be an integer, got {bins!r}")
    grid = HemisphereGrid(bins)

    def array(name: str) -> FloatArray:
        try:
            a = root[name]
        except KeyError as exc:
            raise FormatError(f"{path} lacks the array {name!r} of the {FORMAT} format") from exc
        if not isinstance(a, zarr.Array):
            raise FormatError(f"{path}: {name!r} is not an array")
        return np.asarray(a[...])

    brdf, stderr, wi = array("brdf"), array("brdf_stderr"), array("wi_dir")
    if brdf.shape != (len(wi), grid.size):
        raise FormatError(f"{path}: brdf has shape {brdf.shape}, expected ({len(wi)}, {grid.size})")
    return BRDFTable(brdf, stderr, wi, grid, attrs)
