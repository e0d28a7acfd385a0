"""Checks of a recipe's parameters, shared by the PolyJet and DLP recipes: errors name the parameter."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from gamut.errors import InvalidParameterError


def check_params(family: str, params: Mapping[str, Any], required: tuple[str, ...], optional: tuple[str, ...]) -> None:
    """Raise :class:`InvalidParameterError` naming the first missing or unknown parameter of ``family``."""
    takes = ", ".join(required + optional)
    missing = [k for k in required if params.get(k) is None]
    if missing:
        raise InvalidParameterError(missing[0], f"required by the {family} family (it takes {takes})")
    unknown = [k for k in params if k not in required + optional]
    if unknown:
        raise InvalidParameterError(unknown[0], f"not a parameter of the {family} family (it takes {takes})")


def number(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise :class:`InvalidParameterError` naming ``name`` if it is not a real number."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        raise InvalidParameterError(name, f"must be a number, got {value!r}")
    return float(value)
