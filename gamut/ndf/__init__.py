"""Normal distribution functions: evaluation, sampling and their front door.

=====================  ==========================  ==============================
name                   class                       parameters
=====================  ==========================  ==============================
``blinn-phong``        :class:`BlinnPhong`         ``m``
``ashikhmin-shirley``  :class:`AshikhminShirley`   ``nu``, ``nv``
=====================  ==========================  ==============================

Use :func:`make_ndf` to build one by name (the CLI and the sweeps do).
"""

from __future__ import annotations

from collections.abc import Callable

from gamut.errors import InvalidParameterError
from gamut.ndf.ashikhmin_shirley import AshikhminShirley
from gamut.ndf.base import NDF, Normalisation, fold_azimuth
from gamut.ndf.blinn_phong import BlinnPhong

NDF_MODELS: dict[str, tuple[Callable[..., NDF], tuple[str, ...]]] = {
    "blinn-phong": (BlinnPhong, ("m",)),
    "ashikhmin-shirley": (AshikhminShirley, ("nu", "nv")),
}


def make_ndf(name: str, **params: float) -> NDF:
    """Build the NDF ``name`` from its parameters.

    Raises
    ------
    InvalidParameterError
        For an unknown name, a missing or unexpected parameter, or a value
        outside the model's range.
    """
    try:
        cls, names = NDF_MODELS[name]
    except KeyError:
        raise InvalidParameterError("ndf", f"unknown NDF {name!r}; choose one of {', '.join(NDF_MODELS)}") from None
    missing = [n for n in names if params.get(n) is None]
    if missing:
        raise InvalidParameterError(missing[0], f"required by the {name} NDF")
    extra = [k for k, v in params.items() if k not in names and v is not None]
    if extra:
        raise InvalidParameterError(extra[0], f"not a parameter of the {name} NDF (it takes {', '.join(names)})")
    return cls(**{n: float(params[n]) for n in names})


__all__ = ["NDF", "NDF_MODELS", "AshikhminShirley", "BlinnPhong", "Normalisation", "fold_azimuth", "make_ndf"]
