"""Areal roughness figures of a height field, as a microscope reports them.

DESIGN section 5. For heights z_k [um] over an area, after levelling
(subtracting the reference surface z_ref):

* Sa = mean |z - z_ref|, the arithmetical mean height [um];
* Sq = sqrt(mean (z - z_ref)^2), the root mean square height [um].

Both are ISO 25178-2 parameters. The reference is chosen with ``level``:

==========  ===================================================================
``mean``    the mean height (default; a planar print on a levelled stage)
``plane``   the least-squares plane a + b i + c k (microscope software's
            "level" step, removing a tilt of the sample)
==========  ===================================================================

Sq >= Sa always (Cauchy-Schwarz); for Gaussian heights Sa / Sq = sqrt(2 / pi).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gamut.errors import InvalidParameterError

FloatArray = NDArray[np.float64]

LEVELS = ("mean", "plane")


def levelled(heights_um: ArrayLike, level: str = "mean") -> FloatArray:
    """Return the heights [um] minus their reference surface (see the module table).

    Parameters
    ----------
    heights_um : array_like (n_y, n_x) [um]
        A height field on a regular grid (any shape for ``level="mean"``).
    level : str
        ``"mean"`` or ``"plane"``.
    """
    z = np.asarray(heights_um, dtype=np.float64)
    if z.size == 0:
        raise InvalidParameterError("heights_um", "is empty")
    if level == "mean":
        return z - z.mean()
    if level == "plane":
        if z.ndim != 2:
            raise InvalidParameterError("heights_um", f"plane levelling needs a 2-D grid, got shape {z.shape}")
        k, i = np.indices(z.shape, dtype=np.float64)
        basis = np.stack([np.ones(z.size), i.ravel() - i.mean(), k.ravel() - k.mean()], axis=1)
        coef, *_ = np.linalg.lstsq(basis, z.ravel(), rcond=None)
        return z - (basis @ coef).reshape(z.shape)
    raise InvalidParameterError("level", f"unknown levelling {level!r}; choose one of {', '.join(LEVELS)}")


def sa_um(heights_um: ArrayLike, level: str = "mean") -> float:
    """Return Sa [um], the mean absolute height deviation from the reference (see :func:`levelled`)."""
    return float(np.mean(np.abs(levelled(heights_um, level))))


def sq_um(heights_um: ArrayLike, level: str = "mean") -> float:
    """Return Sq [um], the root mean square height deviation from the reference (see :func:`levelled`)."""
    return float(np.sqrt(np.mean(levelled(heights_um, level) ** 2)))


__all__ = ["LEVELS", "levelled", "sa_um", "sq_um"]
