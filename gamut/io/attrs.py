"""Attributes that netCDF can hold: nested values stored as JSON text, listed in ``json_attrs``.

Used by the BRDF tables (:mod:`gamut.io.brdf_zarr`) and the gamut store
(:mod:`workers.store`), so that ``xarray.open_zarr(path).to_netcdf(...)``
works on either. Imports only the standard library, so reading a store's
attributes costs no numerics import.
"""

from __future__ import annotations

import json
from typing import Any

from gamut.errors import GamutError

__all__ = ["JSON_ATTRS", "FormatError", "decode_attrs", "encode_attrs"]


class FormatError(GamutError, ValueError):
    """A file is not a valid gamut file (a ``gamut.brdf/1`` table, a gamut store's attributes, a BRDF file)."""


def _json_safe(x: Any) -> Any:
    return json.loads(json.dumps(x, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


JSON_ATTRS = "json_attrs"
"""The root attribute listing the attributes stored as JSON text (space-separated names)."""


def _flat_value(value: Any) -> bool:
    """Whether ``value`` is a netCDF attribute as it is: a string, a (non-bool) number or a list of numbers."""
    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    return isinstance(value, str) or number(value) or (isinstance(value, list) and bool(value) and all(map(number, value)))


def encode_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    """Flatten attributes for netCDF: nested values (dicts, bools, None, mixed lists) become JSON text.

    netCDF attributes hold only strings, numbers and flat numeric arrays, so
    ``xarray.open_zarr(path).to_netcdf(...)`` fails on nested dicts. The names
    of the JSON-encoded attributes are listed in ``json_attrs``;
    :func:`decode_attrs` reverses the encoding.
    """
    safe = _json_safe(attrs)
    out: dict[str, Any] = {}
    encoded = []
    for key, value in safe.items():
        if _flat_value(value):
            out[key] = value
        else:
            out[key] = json.dumps(value, sort_keys=True)
            encoded.append(key)
    out[JSON_ATTRS] = " ".join(encoded)
    return out


def decode_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`encode_attrs` (attributes written before the encoding pass through unchanged)."""
    out = dict(attrs)
    names = out.pop(JSON_ATTRS, None)
    if isinstance(names, str):
        for key in names.split():
            if isinstance(out.get(key), str):
                try:
                    out[key] = json.loads(out[key])
                except ValueError as exc:
                    raise FormatError(f"attribute {key!r} is listed in {JSON_ATTRS} but is not JSON ({exc})") from exc
    return out
