"""Option parsing shared by several commands (NDF choice, angle lists); failures exit 2 naming the option."""

from __future__ import annotations

import numpy as np

from gamut.cli.errors import fail, fail_invalid
from gamut.errors import InvalidParameterError
from gamut.ndf import NDF, NDF_MODELS, make_ndf
from gamut.profiles import Profile, load_profile


def dlp_profile(name: str, option: str, purpose: str) -> Profile:
    """Return the dlp profile ``name`` (a shipped name or a file); exit 2 naming ``option`` otherwise.

    ``purpose`` finishes the refusal of a profile for another printer ("DLP patterns need a dlp profile").
    """
    try:
        profile = load_profile(name)
    except InvalidParameterError as exc:
        fail(option, exc.message)
    if profile.printer != "dlp":
        fail(option, f"{name} is a {profile.printer} profile; {purpose}")
    return profile


def ndf_from_options(ndf: str, m: float | None, nu: float | None, nv: float | None) -> NDF:
    """Return the NDF named by ``--ndf`` with ``--m`` (Blinn-Phong) or ``--nu``/``--nv`` (Ashikhmin-Shirley)."""
    if ndf not in NDF_MODELS:
        fail("--ndf", f"unknown NDF {ndf!r}; choose one of {', '.join(NDF_MODELS)}")
    params: dict[str, float]
    if ndf == "blinn-phong":
        if m is None:
            fail("--m", "required with --ndf blinn-phong")
        if not m > 0.0:
            fail("--m", f"must be > 0, got {m:g}")
        for name, val in (("--nu", nu), ("--nv", nv)):
            if val is not None:
                fail(name, "only applies to --ndf ashikhmin-shirley")
        params = {"m": m}
    else:
        for name, val in (("--nu", nu), ("--nv", nv)):
            if val is None:
                fail(name, "required with --ndf ashikhmin-shirley")
            if not val >= 0.0:
                fail(name, f"must be >= 0, got {val:g}")
        if m is not None:
            fail("--m", "only applies to --ndf blinn-phong")
        params = {"nu": float(nu), "nv": float(nv)}  # type: ignore[arg-type]
    try:
        return make_ndf(ndf, **params)
    except InvalidParameterError as exc:
        fail_invalid(exc)


def float_list(option: str, text: str) -> list[float]:
    """Parse a comma-separated list of numbers (``0,30,60``)."""
    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        fail(option, f"must be a comma-separated list of numbers, got {text!r}")
    if not values:
        fail(option, "needs at least one value")
    if not all(np.isfinite(values)):
        fail(option, f"values must be finite, got {text!r}")
    return values
