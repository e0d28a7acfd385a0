"""Target BRDFs as the match endpoint takes them, and the CLI's compact spelling of them.

``blinn-phong:kd=0.05,ks=0.4,m=200`` -> ``{"model": "blinn-phong", "kd": 0.05, "ks": 0.4, "m": 200.0}``.

========================  ==========================================
model                     parameters
========================  ==========================================
``blinn-phong``           ``kd``, ``ks``, ``m``
``ashikhmin-shirley``     ``kd``, ``ks``, ``nu``, ``nv``
``ggx``, ``beckmann``     ``kd``, ``ks``, ``alpha`` (or ``alpha_u``, ``alpha_v``)
========================  ==========================================

Every model also takes ``fresnel=schlick`` (``ks`` then the reflectance at
normal incidence, rising towards grazing as a plastic's does) or
``fresnel=none`` (the default), e.g. ``ggx:kd=0.02,ks=0.04,alpha=0.1,fresnel=schlick``.

Ranges are checked by the service (422 naming the field); this module only
checks the spelling.
"""

from __future__ import annotations

import math
from typing import Any

from gamut.errors import InvalidParameterError

MODELS: dict[str, tuple[tuple[str, ...], ...]] = {
    "blinn-phong": (("kd", "ks", "m"),),
    "ashikhmin-shirley": (("kd", "ks", "nu", "nv"),),
    "ggx": (("kd", "ks", "alpha"), ("kd", "ks", "alpha_u", "alpha_v")),
    "beckmann": (("kd", "ks", "alpha"), ("kd", "ks", "alpha_u", "alpha_v")),
}

#: the values of every model's optional ``fresnel`` (:mod:`gamut.match.targets`)
FRESNEL = ("none", "schlick")


def parse_target(text: str) -> dict[str, Any]:
    """Parse ``model:name=value,...`` into the match endpoint's target object.

    Raises
    ------
    InvalidParameterError
        Named ``target``, saying what is wrong and what would be valid.
    """
    model, sep, rest = text.strip().partition(":")
    if model not in MODELS:
        raise InvalidParameterError("target", f"unknown model {model!r}; choose from {', '.join(MODELS)} "
                                              "(e.g. blinn-phong:kd=0.05,ks=0.4,m=200)")
    if not sep or not rest.strip():
        raise InvalidParameterError("target", f"give the parameters, e.g. {model}:{'=0.1,'.join(MODELS[model][0])}=0.1")
    params: dict[str, float] = {}
    fresnel: dict[str, str] = {}
    for item in rest.split(","):
        name, eq, value = item.strip().partition("=")
        if not eq:
            raise InvalidParameterError("target", f"{item.strip()!r} is not name=value")
        if name == "fresnel":
            if value not in FRESNEL or fresnel:
                raise InvalidParameterError("target", f"fresnel={value!r}: give fresnel once, one of {', '.join(FRESNEL)}")
            fresnel["fresnel"] = value
            continue
        try:
            x = float(value)
        except ValueError:
            raise InvalidParameterError("target", f"{name}={value!r} is not a number") from None
        if not math.isfinite(x):
            raise InvalidParameterError("target", f"{name} must be finite")
        if name in params:
            raise InvalidParameterError("target", f"{name} is given twice")
        params[name] = x
    if tuple(sorted(params)) not in {tuple(sorted(s)) for s in MODELS[model]}:
        takes = " or ".join(", ".join(s) for s in MODELS[model])
        raise InvalidParameterError("target", f"{model} takes {takes}; got {', '.join(params)}")
    return {"model": model, **params, **fresnel}
