"""Target BRDFs evaluated on a gamut's grid (DESIGN section 8).

A target is compared with the gamut's tables, so it is evaluated as the same
quantity the store holds: for each incidence ``wi_dir[i]`` and exit bin
``k`` of the :class:`~gamut.simulate.bins.HemisphereGrid`, the
cosine-weighted bin average

``T[i, k] = int_bin_k f(wi_i, wo) cos theta_o d omega / int_bin_k cos theta_o d omega``  [1/sr]

(DESIGN section 6). :func:`target_table` is the one front door. The
analytic targets' diffuse part ``kd / pi`` is exact in every bin; their
specular part is integrated by the equal-area midpoint rule over
``k x k`` sub-cells of each bin with one Richardson step, starting at an
order set by the lobe's width (:func:`quadrature_order`) and refining, bin by
bin, those whose estimate still moves by more than 1e-6 of the incident
power, up to 256 x 256 sub-cells (see :func:`target_table`'s Notes). Tested:
albedo <= 1 + 2e-4 at the extremes of the valid parameters up to 80 degrees
of incidence, and a Beckmann lobe of ``alpha = 0.01`` integrating to 1
within 2e-4. Beyond about 85 degrees the lobes of the
sharpest targets (``alpha < 0.01``, exponents above 1e4) are squeezed to a
fraction of a sub-cell across the plane of incidence and their bin averages
lose accuracy (a few per cent).

Targets (every one has the diffuse part ``kd / pi``; directions follow
DESIGN section 3, ``wi`` toward the light, ``wo`` toward the viewer, local
frame with the normal +z and the anisotropy axis u = +x):

:class:`BlinnPhongTarget`
    ``ks (m + 8) / (8 pi) (n.h)^m`` [BlinnPhong1977]_; valid when ``kd + ks a(m) <= 1``.
:class:`AshikhminShirleyTarget`
    the Ashikhmin-Shirley lobe without Fresnel [Ashikhmin2000]_; ``kd + ks <= 1``.
:class:`MicrofacetTarget`
    ``ks D G / (4 cos theta_i cos theta_o)`` with a GGX or Beckmann ``D`` and
    separable Smith ``G`` [Walter2007]_; ``kd + ks <= 1``.
:class:`TabulatedTarget`
    scattered samples ``(wi, wo, value)``, binned; values >= 0.
:class:`FunctionTarget`
    any callable ``f(wi, wo)``, e.g. a measured BRDF's evaluator.

Fresnel. Every analytic target takes ``fresnel="none"`` (the default: ``ks``
is a constant reflectance, as in :mod:`gamut.simulate.fit`'s models) or
``fresnel="schlick"``: the lobe is multiplied by Schlick's approximation
``F(c) = ks + (1 - ks)(1 - c)^5``, ``c = h.wi`` [Schlick1994]_, in place of
``ks``, so that ``ks`` is the reflectance at normal incidence and the lobe
brightens towards grazing angles as a dielectric's does (a plastic or resin:
``ks`` about 0.04 for a refractive index of 1.5). For the Ashikhmin-Shirley
target this is the paper's own model [Ashikhmin2000]_ Eq. 4 (``Rs = ks``).
The diffuse part stays ``kd / pi``: it is exact in every bin and the BRDF
reciprocal (``h.wi = h.wo``). Deviation: the energy condition below is checked
at normal incidence (``F = ks``); towards grazing ``F`` rises to 1 and a bright
diffuse target can exceed an albedo of 1 there (GGX ``kd = 0.9, ks = 0.1,
alpha = 0.1``: about 1.2 at 80 degrees), since a physical dielectric's
diffuse part would lose the ``1 - F`` it reflects. The dark plastics and
resins the printers make stay far below (``kd = 0.02, ks = 0.04``: 0.26 at
80 degrees for GGX ``alpha = 0.1``).

The validity conditions are energy conservation (albedo <= 1 at every
incidence). ``a(m)`` is :func:`gamut.simulate.materials.blinn_phong_albedo`, the
largest albedo of the Blinn-Phong lobe (1.075 at m = 10). The Blinn-Phong and
Ashikhmin-Shirley targets evaluate the very functions of
:mod:`gamut.simulate.fit`, so a fitted model and a target with the same
parameters give the same numbers.

References
----------
.. [Schlick1994] C. Schlick, "An inexpensive BRDF model for physically-based
   rendering", Computer Graphics Forum 13(3), 233-246, 1994 (Eq. 15).
.. [Heitz2014] E. Heitz, "Understanding the masking-shadowing function in
   microfacet-based BRDFs", Journal of Computer Graphics Techniques 3(2),
   2014: the anisotropic GGX and Beckmann distributions and their Smith
   ``Lambda`` through the projected roughness.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from scipy.special import erfcx

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid, square_to_directions
from gamut.simulate.fit import ashikhmin_shirley_brdf, blinn_phong_brdf
from gamut.simulate.materials import blinn_phong_albedo

BoolArray = NDArray[np.bool_]
MicrofacetModel = Literal["ggx", "beckmann"]
#: the Fresnel factor of an analytic target's lobe: ``"none"`` (``ks`` a constant reflectance) or ``"schlick"``
FresnelModel = Literal["none", "schlick"]
FRESNEL_MODELS = ("none", "schlick")

#: exponents of the Phong-type targets, as in :mod:`gamut.simulate.materials`
MAX_EXPONENT = 1.0e5
#: microfacet roughness range: below 0.002 the lobe is narrower than a 64 x 64 bin can be integrated over
ALPHA_RANGE = (0.002, 1.0)
#: sub-cells per bin side for the analytic targets' quadrature
SUB_RANGE = (2, 8)
#: sub-cells per lobe width (1 sigma) at the starting order
SAMPLES_PER_WIDTH = 1.0
#: the lobe-aware start (below) only for tables of at least this many (incidence, bin) pairs: on fewer its grouping
#: costs more than the evaluations it saves (16 x 16 bins at 3 incidences: 2.7 ms a table with it, 1.6 ms without)
LOBE_AWARE_MIN_BINS = 8192
#: a lobe centred on the mirror direction starts at the lobe's order only in the bins within this many lobe lengths
#: (plus a bin's reach) of it; the other bins start at one sub-cell (:func:`target_table`, Notes)
NEAR_WIDTHS = 6.0
#: a bin is refined while its error estimate (:func:`target_table`, Notes) exceeds this fraction of the incident power
POWER_TOLERANCE = 1e-6
#: the reflected power [fraction of the incident] below which the tolerance stops following it (an absolute 1e-9)
POWER_FLOOR = 1e-3
#: the finest quadrature order, sub-cells per bin side
MAX_ORDER = 256
#: evaluations per bin, on average over a table, that the refinement may spend beyond the starting orders: a
#: function that never settles (a measured BRDF's nearest-cell lookup is discontinuous inside a bin) stops there
REFINE_BUDGET = 256
#: directions evaluated at once while refining (bounds the working memory)
REFINE_POINTS = 1 << 21


def _check_fraction(name: str, value: float) -> None:
    if not (isinstance(value, int | float | np.floating | np.integer) and math.isfinite(value) and 0.0 <= value <= 1.0):
        raise InvalidParameterError(name, f"must be a number in [0, 1], got {value!r}")


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, int | float | np.floating | np.integer) and math.isfinite(value) and lo <= value <= hi):
        raise InvalidParameterError(name, f"must be in [{lo:g}, {hi:g}], got {value!r}")


def _check_energy(kd: float, ks_albedo: float, what: str) -> None:
    if kd + ks_albedo > 1.0 + 1e-12:
        raise InvalidParameterError("ks", f"kd + {what} = {kd + ks_albedo:.6g} exceeds 1 (the target would create energy); "
                                          "lower kd or ks")


def _above(wi: FloatArray, wo: FloatArray) -> BoolArray:
    return np.asarray((wi[..., 2] > 0.0) & (wo[..., 2] > 0.0))


def _check_fresnel(value: str) -> None:
    if value not in FRESNEL_MODELS:
        raise InvalidParameterError("fresnel", f"must be one of {', '.join(map(repr, FRESNEL_MODELS))}, got {value!r}")


def schlick_fresnel(wi: FloatArray, wo: FloatArray, f0: float) -> FloatArray:
    """Schlick's Fresnel factor ``F = f0 + (1 - f0)(1 - h.wi)^5`` [dimensionless] at the half vector of ``wi``, ``wo``.

    [Schlick1994]_ Eq. 15; ``f0`` is the reflectance at normal incidence. Symmetric in ``wi`` and ``wo``
    (``h.wi = h.wo``); ``f0`` where ``wi + wo`` vanishes (the two directions opposite).
    """
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    h = wi + wo
    norm = np.sqrt(np.sum(h * h, axis=-1))
    c = np.clip(np.sum(h * wi, axis=-1) / np.where(norm > 0.0, norm, 1.0), 0.0, 1.0)
    return np.asarray(np.where(norm > 0.0, f0 + (1.0 - f0) * (1.0 - c) ** 5, f0))


def _diffuse(wi: FloatArray, wo: FloatArray, kd: float) -> FloatArray:
    return np.asarray(np.where(_above(np.asarray(wi, float), np.asarray(wo, float)), kd / np.pi, 0.0))


@runtime_checkable
class AnalyticTarget(Protocol):
    """A target that can be evaluated at any pair of directions."""

    @property
    def kd(self) -> float:
        """Diffuse albedo [dimensionless]: the part ``kd / pi`` that every bin holds exactly."""
        ...

    def specular(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``f(wi, wo) - kd / pi`` [1/sr] for local unit vectors (..., 3); 0 where either is below the surface."""
        ...

    def brdf(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``f(wi, wo)`` [1/sr] for local unit vectors (..., 3); 0 where either is below the surface."""
        ...

    @property
    def lobe_width(self) -> float:
        """Angular width (about one standard deviation) of the narrowest lobe in exit directions [rad]."""
        ...


@dataclass(frozen=True)
class BlinnPhongTarget:
    """Lambert plus the energy-normalised Blinn-Phong lobe [BlinnPhong1977]_ (DESIGN section 6).

    ``f = kd / pi + ks (m + 8) / (8 pi) (n.h)^m``, ``h`` the half vector; the
    lobe's albedo is largest at normal incidence, ``a(m)`` of
    :func:`~gamut.simulate.materials.blinn_phong_albedo`. With
    ``fresnel="schlick"``, ``ks`` is replaced by ``F(h.wi)`` (:func:`schlick_fresnel`).

    Parameters
    ----------
    kd : float [dimensionless]
        Diffuse albedo, in [0, 1].
    ks : float [dimensionless]
        Specular weight, ``kd + ks a(m) <= 1``.
    m : float [dimensionless]
        Exponent, in [1, 1e5].
    fresnel : {"none", "schlick"}
        The lobe's Fresnel factor (module notes); the energy condition is checked at normal incidence.
    """

    #: even in x and in y: ``f(M wi, M wo) = f(wi, wo)`` for ``M = diag(+-1, +-1, 1)`` (:func:`target_table` uses it)
    mirror_symmetric: ClassVar[bool] = True
    #: the lobe is centred on the mirror direction of ``wi`` (``h = n``): :func:`target_table` starts coarse away from it
    lobe_at_mirror: ClassVar[bool] = True

    kd: float
    ks: float
    m: float
    fresnel: FresnelModel = "none"

    def __post_init__(self) -> None:
        _check_fraction("kd", self.kd)
        _check_fraction("ks", self.ks)
        _check_range("m", self.m, 1.0, MAX_EXPONENT)
        _check_fresnel(self.fresnel)
        _check_energy(self.kd, self.ks * blinn_phong_albedo(self.m), "ks a(m)")

    def specular(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return the lobe ``ks (m + 8) / (8 pi) (n.h)^m`` [1/sr] (:func:`gamut.simulate.fit.blinn_phong_brdf`, ``kd = 0``)."""
        if self.fresnel == "schlick":
            return np.asarray(blinn_phong_brdf(wi, wo, 0.0, 1.0, self.m) * schlick_fresnel(wi, wo, self.ks))
        return blinn_phong_brdf(wi, wo, 0.0, self.ks, self.m)

    def brdf(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``f(wi, wo)`` [1/sr] (:func:`gamut.simulate.fit.blinn_phong_brdf`)."""
        if self.fresnel == "schlick":
            return np.asarray(_diffuse(wi, wo, self.kd) + self.specular(wi, wo))
        return blinn_phong_brdf(wi, wo, self.kd, self.ks, self.m)

    @property
    def rotation_invariant(self) -> bool:
        """Whether ``f`` is unchanged by rotating ``wi`` and ``wo`` together about the normal: always."""
        return True

    @property
    def lobe_width(self) -> float:
        """``2 / sqrt(m)`` [rad]: ``(n.h)^m ~ exp(-m theta_h^2 / 2)`` and ``theta_o`` moves twice as fast as ``theta_h``."""
        return 2.0 / math.sqrt(self.m)


@dataclass(frozen=True)
class AshikhminShirleyTarget:
    """Lambert plus the Ashikhmin-Shirley anisotropic Phong lobe without Fresnel [Ashikhmin2000]_.

    ``f = kd / pi + ks sqrt((nu + 1)(nv + 1)) / (8 pi) (n.h)^e / ((h.wi) max(cos theta_i, cos theta_o))``,
    ``e = (nu h_x^2 + nv h_y^2) / (1 - (n.h)^2)``, u = +x. Deviations from the
    paper, shared with :func:`gamut.simulate.fit.ashikhmin_shirley_brdf`
    which this evaluates: ``ks`` replaces Schlick's Fresnel factor (unless
    ``fresnel="schlick"``, the paper's lobe with ``Rs = ks``), and the
    diffuse part is Lambertian. The lobe's albedo is at most 1 (the paper's
    normalisation; checked by quadrature in the tests), so
    ``kd + ks <= 1`` conserves energy.

    Parameters
    ----------
    kd, ks : float [dimensionless]
        Diffuse albedo and specular weight, each in [0, 1], ``kd + ks <= 1``.
    nu, nv : float [dimensionless]
        Exponents along u (+x) and v (+y), in [1, 1e5].
    fresnel : {"none", "schlick"}
        The lobe's Fresnel factor (module notes); the energy condition is checked at normal incidence.
    """

    #: even in x and in y: ``f(M wi, M wo) = f(wi, wo)`` for ``M = diag(+-1, +-1, 1)`` (:func:`target_table` uses it)
    mirror_symmetric: ClassVar[bool] = True
    #: the lobe is centred on the mirror direction of ``wi`` (``h = n``): :func:`target_table` starts coarse away from it
    lobe_at_mirror: ClassVar[bool] = True

    kd: float
    ks: float
    nu: float
    nv: float
    fresnel: FresnelModel = "none"

    def __post_init__(self) -> None:
        _check_fraction("kd", self.kd)
        _check_fraction("ks", self.ks)
        _check_range("nu", self.nu, 1.0, MAX_EXPONENT)
        _check_range("nv", self.nv, 1.0, MAX_EXPONENT)
        _check_fresnel(self.fresnel)
        _check_energy(self.kd, self.ks, "ks")

    def specular(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return the lobe [1/sr] (:func:`gamut.simulate.fit.ashikhmin_shirley_brdf`, ``kd = 0``)."""
        if self.fresnel == "schlick":
            lobe = ashikhmin_shirley_brdf(wi, wo, 0.0, 1.0, self.nu, self.nv)
            return np.asarray(lobe * schlick_fresnel(wi, wo, self.ks))
        return ashikhmin_shirley_brdf(wi, wo, 0.0, self.ks, self.nu, self.nv)

    def brdf(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``f(wi, wo)`` [1/sr] (:func:`gamut.simulate.fit.ashikhmin_shirley_brdf`)."""
        if self.fresnel == "schlick":
            return np.asarray(_diffuse(wi, wo, self.kd) + self.specular(wi, wo))
        return ashikhmin_shirley_brdf(wi, wo, self.kd, self.ks, self.nu, self.nv)

    @property
    def rotation_invariant(self) -> bool:
        """Whether ``f`` is unchanged by rotating ``wi`` and ``wo`` together about the normal: ``nu == nv``."""
        return bool(self.nu == self.nv)

    @property
    def lobe_width(self) -> float:
        """``2 / sqrt(max(nu, nv))`` [rad], the lobe's narrow direction."""
        return 2.0 / math.sqrt(max(self.nu, self.nv))

    @property
    def lobe_length(self) -> float:
        """``2 / sqrt(min(nu, nv))`` [rad], the lobe's wide direction."""
        return 2.0 / math.sqrt(min(self.nu, self.nv))


def microfacet_ndf(h: FloatArray, model: MicrofacetModel, alpha_u: float, alpha_v: float) -> FloatArray:
    """Evaluate the anisotropic GGX or Beckmann NDF ``D(h)`` [1/sr], area-normalised (``int D (h.n) d omega = 1``).

    GGX ([Walter2007]_ Eq. 33, anisotropic form of [Heitz2014]_):
    ``D = 1 / (pi a_u a_v (h_x^2 / a_u^2 + h_y^2 / a_v^2 + h_z^2)^2)``.
    Beckmann ([Walter2007]_ Eq. 25): ``D = exp(-(h_x^2 / a_u^2 + h_y^2 / a_v^2) / h_z^2) / (pi a_u a_v h_z^4)``.
    Both give ``D(n) = 1 / (pi a_u a_v)``; 0 for ``h_z <= 0``. For unit ``h``; a longer one is evaluated as
    its direction, by multiplying each by ``|h|^4`` (the slopes ``h_x / h_z`` do not depend on the length).

    Parameters
    ----------
    h : (..., 3) float
        Micro-normals in the local frame, of any length (``wi + wo`` will do).
    model : {"ggx", "beckmann"}
    alpha_u, alpha_v : float [dimensionless]
        Roughness along u (+x) and v (+y).
    """
    hz = np.asarray(h[..., 2])
    pos = hz > 0.0
    hz2 = np.where(pos, hz * hz, 1.0)
    # written for any length of h (|h| cancels from the slopes): a caller may pass wi + wo unnormalised
    h2 = h[..., 0] ** 2 + h[..., 1] ** 2 + hz * hz
    slope2 = h[..., 0] ** 2 / alpha_u**2 + h[..., 1] ** 2 / alpha_v**2
    if model == "ggx":
        d = h2 * h2 / (np.pi * alpha_u * alpha_v * (slope2 + hz2) ** 2)
    else:
        d = np.exp(-slope2 / hz2) * (h2 * h2) / (np.pi * alpha_u * alpha_v * hz2 * hz2)
    return np.asarray(np.where(pos, d, 0.0))


def smith_lambda(w: FloatArray, model: MicrofacetModel, alpha_u: float, alpha_v: float) -> FloatArray:
    """Smith's ``Lambda(w)`` [dimensionless] of the GGX or Beckmann NDF, so that ``G1 = 1 / (1 + Lambda)``.

    With the projected roughness ``a_w^2 = (w_x^2 a_u^2 + w_y^2 a_v^2) / (w_x^2 + w_y^2)`` and
    ``s = a_w tan theta`` ([Heitz2014]_):
    GGX ``Lambda = (sqrt(1 + s^2) - 1) / 2`` (equivalent to [Walter2007]_ Eq. 34);
    Beckmann ``Lambda = (erf(c) - 1) / 2 + exp(-c^2) / (2 c sqrt(pi))``, ``c = 1 / s``
    (the exact form behind [Walter2007]_ Eqs. 26 to 27, not the rational approximation).

    Parameters
    ----------
    w : (..., 3) float
        Unit directions above the surface (``w_z > 0``).
    model : {"ggx", "beckmann"}
    alpha_u, alpha_v : float [dimensionless]
    """
    wz = np.maximum(np.asarray(w[..., 2]), 1e-300)
    s2 = ((w[..., 0] * alpha_u) ** 2 + (w[..., 1] * alpha_v) ** 2) / (wz * wz)
    if model == "ggx":
        return np.asarray(0.5 * (np.sqrt(1.0 + s2) - 1.0))
    # below s = 0.05 (c > 20) Lambda < 1e-175: clamp so that c^2 cannot overflow; erf(c) - 1 = -exp(-c^2) erfcx(c)
    # keeps the difference of the two terms accurate where both are tiny
    c = 1.0 / np.sqrt(np.maximum(s2, 0.0025))
    return np.asarray(0.5 * np.exp(-c * c) * (1.0 / (c * np.sqrt(np.pi)) - erfcx(c)))


@dataclass(frozen=True)
class MicrofacetTarget:
    """Lambert plus a Cook-Torrance microfacet lobe in the form of Walter et al. [Walter2007]_ Eq. 20.

    ``f = kd / pi + F D(h) G(wi, wo) / (4 cos theta_i cos theta_o)`` (``F = ks`` or Schlick's), ``D`` of
    :func:`microfacet_ndf`, ``G = G1(wi) G1(wo)``, ``G1 = 1 / (1 + Lambda)``
    (:func:`smith_lambda`): the separable Smith form, as Mitsuba's
    ``roughconductor`` uses. Reciprocal by construction.

    Parameters
    ----------
    model : {"ggx", "beckmann"}
    kd, ks : float [dimensionless]
        Diffuse albedo and specular weight, each in [0, 1], ``kd + ks <= 1``.
    alpha_u, alpha_v : float [dimensionless]
        Roughness along u (+x) and v (+y), in [0.002, 1]; equal values give the isotropic model.
    fresnel : {"none", "schlick"}
        ``"none"``: ``ks`` is a constant Fresnel reflectance; ``"schlick"``: ``F(h.wi)`` of
        :func:`schlick_fresnel` with ``F(1) = ks``, Walter et al.'s ``F`` in the Schlick form.

    Notes
    -----
    Fresnel: by default ``ks`` stands for a constant Fresnel reflectance ``F``, as in
    :mod:`gamut.simulate.fit`'s models, so that ``kd`` and ``ks`` mean the
    same in every target; ``fresnel="schlick"`` makes ``F(h.wi)`` rise
    towards grazing angles. With ``F`` constant the single-scattering lobe's
    albedo is at most ``ks`` (``int D G1(wo) max(0, wo.h) dh = cos theta_o``
    bounds it), which is why ``kd + ks <= 1`` conserves energy.
    """

    #: even in x and in y: ``f(M wi, M wo) = f(wi, wo)`` for ``M = diag(+-1, +-1, 1)`` (:func:`target_table` uses it)
    mirror_symmetric: ClassVar[bool] = True
    #: the lobe is centred on the mirror direction of ``wi`` (``h = n``): :func:`target_table` starts coarse away from it
    lobe_at_mirror: ClassVar[bool] = True

    model: MicrofacetModel
    kd: float
    ks: float
    alpha_u: float
    alpha_v: float
    fresnel: FresnelModel = "none"

    def __post_init__(self) -> None:
        if self.model not in ("ggx", "beckmann"):
            raise InvalidParameterError("model", f"must be 'ggx' or 'beckmann', got {self.model!r}")
        _check_fraction("kd", self.kd)
        _check_fraction("ks", self.ks)
        _check_range("alpha_u", self.alpha_u, *ALPHA_RANGE)
        _check_range("alpha_v", self.alpha_v, *ALPHA_RANGE)
        _check_fresnel(self.fresnel)
        _check_energy(self.kd, self.ks, "ks")

    @classmethod
    def isotropic(cls, model: MicrofacetModel, kd: float, ks: float, alpha: float,
                  fresnel: FresnelModel = "none") -> MicrofacetTarget:
        """Return the isotropic target (``alpha_u = alpha_v = alpha``)."""
        return cls(model, kd, ks, alpha, alpha, fresnel)

    def ndf(self, h: FloatArray) -> FloatArray:
        """``D(h)`` [1/sr] for micro-normals of any length (:func:`microfacet_ndf`)."""
        return microfacet_ndf(h, self.model, self.alpha_u, self.alpha_v)

    def g1(self, w: FloatArray) -> FloatArray:
        """Smith masking ``G1(w) = 1 / (1 + Lambda(w))`` [dimensionless]."""
        return np.asarray(1.0 / (1.0 + smith_lambda(w, self.model, self.alpha_u, self.alpha_v)))

    def specular(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return the lobe ``ks D G / (4 cos theta_i cos theta_o)`` [1/sr] for local unit vectors (..., 3)."""
        wi, wo = np.asarray(wi, float), np.asarray(wo, float)  # broadcasting: one incidence is evaluated once
        ok = _above(wi, wo)
        ci = np.where(wi[..., 2] > 0.0, wi[..., 2], 1.0)
        co = np.where(wo[..., 2] > 0.0, wo[..., 2], 1.0)
        spec = self.ndf(wi + wo) * (self.g1(wi) / (4.0 * ci)) * (self.g1(wo) / co)  # D of the unnormalised half vector
        f = schlick_fresnel(wi, wo, self.ks) if self.fresnel == "schlick" else self.ks
        return np.asarray(np.where(ok, f * spec, 0.0))

    def brdf(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``f(wi, wo)`` [1/sr] for local unit vectors (..., 3)."""
        wi, wo = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
        return np.asarray(np.where(_above(wi, wo), self.kd / np.pi, 0.0) + self.specular(wi, wo))

    @property
    def rotation_invariant(self) -> bool:
        """Whether ``f`` is unchanged by rotating ``wi`` and ``wo`` together about the normal: ``alpha_u == alpha_v``."""
        return bool(self.alpha_u == self.alpha_v)

    @property
    def lobe_width(self) -> float:
        """``2 min(alpha_u, alpha_v)`` [rad]: the slope spread is ``alpha``, the exit direction's twice that."""
        return 2.0 * min(self.alpha_u, self.alpha_v)

    @property
    def lobe_length(self) -> float:
        """``2 max(alpha_u, alpha_v)`` [rad], the lobe's wide direction."""
        return 2.0 * max(self.alpha_u, self.alpha_v)


@dataclass(frozen=True, eq=False)
class FunctionTarget:
    """Any BRDF given as a function, e.g. the evaluator of a measured file (MERL, RGL) from :mod:`gamut.io`.

    Parameters
    ----------
    function : callable
        ``function(wi, wo) -> f`` [1/sr] for local unit vectors (..., 3), broadcasting.
    lobe_width : float [rad]
        About one standard deviation of its narrowest lobe in exit directions;
        sets the quadrature (default 0.1: smooth).
    """

    function: Callable[[FloatArray, FloatArray], FloatArray]
    lobe_width: float = 0.1

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise InvalidParameterError("function", "must be callable as function(wi, wo)")
        _check_range("lobe_width", self.lobe_width, 1e-4, 10.0)

    @property
    def kd(self) -> float:
        """No separate diffuse part: the whole function is integrated."""
        return 0.0

    def specular(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``function(wi, wo)`` [1/sr] (the whole BRDF), 0 where either direction is below the surface."""
        wi, wo = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
        return np.asarray(np.where(_above(wi, wo), np.asarray(self.function(wi, wo), float), 0.0))

    def brdf(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Return ``function(wi, wo)`` [1/sr], 0 where either direction is below the surface."""
        return self.specular(wi, wo)


def _unit(name: str, v: ArrayLike) -> FloatArray:
    a = np.asarray(v, float)
    if a.ndim != 2 or a.shape[1] != 3 or not np.all(np.isfinite(a)):
        raise InvalidParameterError(name, f"must be finite directions of shape (n, 3), got shape {a.shape}")
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    if np.any(norm == 0.0):
        raise InvalidParameterError(name, "holds a zero vector")
    a = a / norm
    if np.any(a[:, 2] <= 0.0):
        raise InvalidParameterError(name, "every direction must be above the surface (z > 0)")
    return np.asarray(a)


@dataclass(frozen=True, eq=False)
class TabulatedTarget:
    """A BRDF known at scattered samples ``value[n] = f(wi[n], wo[n])``, binned onto the grid.

    Parameters
    ----------
    wi, wo : (n, 3) float
        Incident and exit directions (local frame, above the surface; normalised here).
    value : (n,) float [1/sr]
        BRDF values, finite and >= 0.
    wi_tolerance_deg : float [deg]
        A sample belongs to the grid incidence ``wi_dir[i]`` when its ``wi``
        is within this angle of it (with ``isotropic``, when its polar angle
        is). In (0, 30], default 2.
    reciprocal : bool
        Also use every sample as ``f(wo, wi)`` (Helmholtz reciprocity), which
        fills incidences that were only measured as exit directions. Default True.
    isotropic : bool
        The BRDF is invariant under rotations about the normal: match
        incidences by polar angle only and rotate each sample's ``wo`` by the
        difference in azimuth. Default False.

    Notes
    -----
    Binning (:func:`target_table`). The value of bin ``(i, k)`` is the
    ``cos theta_o``-weighted mean of the matched samples whose ``wo`` falls
    in bin ``k``, ``sum v cos theta_o / sum cos theta_o``: the store's
    cosine-weighted bin average, estimated from samples spread over the bin.
    Empty bins of an incidence that has samples take the value of the nearest
    filled bin of the same incidence (by angle between bin centres), so the
    table is defined everywhere; incidences without a sample read 0. Either
    way their weight in :func:`target_mask` is 0, so a metric given that mask
    compares only measured bins.
    """

    wi: FloatArray
    wo: FloatArray
    value: FloatArray
    wi_tolerance_deg: float = 2.0
    reciprocal: bool = True
    isotropic: bool = False

    def __post_init__(self) -> None:
        wi, wo = _unit("wi", self.wi), _unit("wo", self.wo)
        v = np.asarray(self.value, float)
        if wi.shape != wo.shape or v.shape != (len(wi),):
            raise InvalidParameterError("value", f"need wi (n, 3), wo (n, 3), value (n,), got {wi.shape}, {wo.shape}, {v.shape}")
        if len(v) == 0:
            raise InvalidParameterError("value", "needs at least one sample")
        if not np.all(np.isfinite(v)) or np.any(v < 0.0):
            raise InvalidParameterError("value", "values must be finite and >= 0 [1/sr]")
        _check_range("wi_tolerance_deg", self.wi_tolerance_deg, 1e-9, 30.0)
        object.__setattr__(self, "wi", wi)
        object.__setattr__(self, "wo", wo)
        object.__setattr__(self, "value", v)

    def _samples(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        if not self.reciprocal:
            return self.wi, self.wo, self.value
        return (np.concatenate([self.wi, self.wo]), np.concatenate([self.wo, self.wi]),
                np.concatenate([self.value, self.value]))

    def binned(self, wi_dir: FloatArray, grid: HemisphereGrid) -> tuple[FloatArray, FloatArray]:
        """Return the sums ``sum v cos theta_o`` and ``sum cos theta_o`` per (incidence, bin), each (n_wi, n_wo)."""
        swi, swo, sv = self._samples()
        tol = math.radians(self.wi_tolerance_deg)
        num = np.zeros((len(wi_dir), grid.size))
        den = np.zeros((len(wi_dir), grid.size))
        for i, w in enumerate(wi_dir):
            if self.isotropic:
                theta_g = math.acos(min(max(float(w[2]), -1.0), 1.0))
                keep = np.abs(np.arccos(np.clip(swi[:, 2], -1.0, 1.0)) - theta_g) <= tol
                dphi = math.atan2(float(w[1]), float(w[0])) - np.arctan2(swi[keep, 1], swi[keep, 0])
                c, s = np.cos(dphi), np.sin(dphi)
                x, y = swo[keep, 0], swo[keep, 1]
                wo_i = np.stack([c * x - s * y, s * x + c * y, swo[keep, 2]], axis=1)
            else:
                keep = swi @ w >= math.cos(tol)
                wo_i = swo[keep]
            k = grid.bin_index(wo_i)
            cos_o = wo_i[:, 2]
            np.add.at(num[i], k, sv[keep] * cos_o)
            np.add.at(den[i], k, cos_o)
        return num, den


Target = BlinnPhongTarget | AshikhminShirleyTarget | MicrofacetTarget | FunctionTarget | TabulatedTarget


def _check_directions(wi_dir: ArrayLike) -> FloatArray:
    w = np.atleast_2d(np.asarray(wi_dir, float))
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)) or np.any(w[:, 2] <= 0.0):
        raise InvalidParameterError("wi_dir", f"must be unit vectors above the surface, shape (n_wi, 3), got {w.shape}")
    return np.asarray(w / np.linalg.norm(w, axis=1, keepdims=True))


def quadrature_order(target: AnalyticTarget, grid: HemisphereGrid, cos_theta_i: float = 1.0) -> int:
    """Return the starting sub-cells per bin side for ``target`` at incidence ``cos_theta_i``, in [2, 8].

    ``SAMPLES_PER_WIDTH`` sub-cells per lobe width, the width taken as
    ``lobe_width max(cos theta_i, 0.1)``: towards grazing incidence a lobe is
    squeezed across the plane of incidence by about ``cos theta_i``.
    """
    return int(min(max(math.ceil(_lobe_cells(target, grid, cos_theta_i)), SUB_RANGE[0]), SUB_RANGE[1]))


def _lobe_cells(target: AnalyticTarget, grid: HemisphereGrid, cos_theta_i: float) -> float:
    """Sub-cells per bin side that put ``SAMPLES_PER_WIDTH`` on the lobe's width at incidence ``cos_theta_i`` (unrounded)."""
    return SAMPLES_PER_WIDTH * math.sqrt(grid.solid_angle) / (target.lobe_width * max(cos_theta_i, 0.1))


def target_table(target: Target, wi_dir: ArrayLike, grid: HemisphereGrid, *, sub: int | None = None) -> FloatArray:
    """Evaluate ``target`` as the cosine-weighted bin averages a gamut stores, (n_wi, n_wo) [1/sr].

    Parameters
    ----------
    target : Target
        An analytic target, a :class:`FunctionTarget` or a :class:`TabulatedTarget`.
    wi_dir : (n_wi, 3) float
        The gamut's incident directions (toward the light), local frame.
    grid : HemisphereGrid
        The gamut's exit bins.
    sub : int, optional
        Coarser quadrature order, sub-cells per bin side, in [1, 32], for
        analytic targets (default: :func:`quadrature_order`); ignored for
        tabulated ones.

    Returns
    -------
    (n_wi, n_wo) float [1/sr]
        ``int_bin f cos theta_o d omega / int_bin cos theta_o d omega``; for a
        :class:`TabulatedTarget` its binned samples (see its Notes; pair with
        :func:`target_mask`).

    Notes
    -----
    Analytic targets: the diffuse part ``kd / pi`` is every bin's exact
    average; the specular part is integrated with the equal-area midpoint
    rule of :meth:`HemisphereGrid.bin_average` at ``sub`` and ``2 sub``
    sub-cells per side and one Richardson step, ``(4 T_2sub - T_sub) / 3``
    (the rule's error is ``c h^2``; the concentric map's kinks along the
    square's diagonals make it large for a lobe at the pole), clipped at 0.
    Bins whose extrapolated value is further than ``POWER_TOLERANCE``
    (1e-6) of the row's specular power (of ``POWER_FLOOR``, 1e-3 of the
    incident power, where that is less) from the finer plain one (``|T_2sub - T_sub| / 3``) are
    refined, doubling the order, until successive Richardson values agree to
    that tolerance, up to ``MAX_ORDER`` (256), while the refinement has spent
    fewer than ``REFINE_BUDGET`` (256) evaluations per bin of the table on
    average (a function that never settles, such as a measured BRDF's
    nearest-cell lookup, stops there with its last Richardson values; the
    analytic targets settle well within it). A Beckmann lobe of ``alpha = 0.01`` at normal incidence then integrates to
    its albedo within 1e-4, where the plain rule at 6 x 6 sub-cells is 1 % off.

    Lobe-aware start. The analytic targets' lobes are centred on the mirror
    direction of ``wi`` (``lobe_at_mirror``). On a table of at least
    ``LOBE_AWARE_MIN_BINS`` (8192) incidence-bin pairs, every bin starts at
    one sub-cell a side (orders 1 and 2) except the outermost ring (the
    horizon, where ``cos theta_o`` falls to 0 across a bin: 2 and 4) and,
    where the lobe is narrower than a bin, the bins within ``NEAR_WIDTHS``
    (6) standard deviations of the lobe's wide direction (``lobe_length``;
    an anisotropic lobe is narrow across, long along) plus a bin's reach of
    the mirror direction, which start
    at :func:`quadrature_order`; the error estimate then refines the rest as
    above. Most bins of a 64 x 64 table then cost 5 evaluations instead of
    20 or more, with the same error in metric units against a reference
    integrated to 1e-9. Smaller tables, :class:`FunctionTarget` and an
    explicit ``sub`` start every bin at the order.

    Symmetry. The grid is unchanged by the eight symmetries of its square
    (:data:`SQUARE_SYMMETRIES`: rotations by multiples of 90 degrees about
    the normal, mirrors in x, y and the diagonals). Every analytic target
    here is even in x and in y (``mirror_symmetric``), and an isotropic one
    (``rotation_invariant``: Blinn-Phong, Ashikhmin-Shirley with ``nu = nv``, a
    microfacet target with ``alpha_u = alpha_v``) is unchanged by all eight
    (:func:`symmetry_group`). An incidence that one of the target's
    symmetries maps onto an incidence already integrated is that row with
    its bins permuted (:func:`bin_permutation`): for an isotropic target the
    ``phi = 90`` degree row of the ``phi = 0`` one. An incidence that some
    of them leave in place (its stabiliser) is integrated on one bin of each
    orbit and copied to the rest (:func:`symmetry_domain`): half the bins for
    ``wi_y = 0`` (mirror in y) or, isotropic, ``phi = 45`` degrees (the
    diagonal mirror), an eighth at the pole. The same table as integrating
    every bin, to rounding; at the ``default`` preset's 16 incidences (phi 0,
    45 and 90 degrees) an isotropic target costs about 5 rows' integrations
    instead of 10.
    """
    w = _check_directions(wi_dir)
    if isinstance(target, TabulatedTarget):
        num, den = target.binned(w, grid)
        filled = den > 0.0
        if not filled.any():
            raise InvalidParameterError("wi_tolerance_deg", f"no sample lies within {target.wi_tolerance_deg:g} deg of any "
                                        "incidence of the grid; widen wi_tolerance_deg, or set isotropic=True for an "
                                        "isotropic BRDF")
        out = np.zeros_like(num)
        out[filled] = num[filled] / den[filled]
        centres = grid.centres
        for i in np.flatnonzero(filled.any(axis=1) & ~filled.all(axis=1)):
            have = np.flatnonzero(filled[i])
            _, nearest = cKDTree(centres[have]).query(centres[~filled[i]])
            out[i, ~filled[i]] = out[i, have[nearest]]
        return out
    if sub is not None and not (isinstance(sub, int) and 1 <= sub <= 32):
        raise InvalidParameterError("sub", f"must be an integer in [1, 32], got {sub!r}")
    # a lobe on the mirror direction: one sub-cell to start with, the lobe's order near the lobe (Notes)
    lobe_aware = (sub is None and bool(getattr(target, "lobe_at_mirror", False))
                  and len(w) * grid.size >= LOBE_AWARE_MIN_BINS)
    orders = np.array([quadrature_order(target, grid, float(v[2])) if sub is None else sub for v in w])
    if lobe_aware:  # a lobe at least a bin wide is sampled by one sub-cell per bin: no bin needs a higher start
        narrow = [_lobe_cells(target, grid, float(v[2])) > 1.0 for v in w]
        orders = np.where(narrow, orders, 1)
    group = symmetry_group(target)
    rows = np.empty((len(w), grid.size))
    copy_of: dict[int, tuple[int, int]] = {}  # incidence -> (the incidence it is an image of, the element mapping it)
    keys: dict[int, tuple[int, tuple[int, ...]]] = {}  # integrated incidences -> (starting order, their stabiliser)
    # maps[e, j, i]: element group[e] takes incidence j onto incidence i
    images = np.einsum("gab,jb->gja", np.stack([SQUARE_SYMMETRIES[g] for g in group]), w)
    maps = np.max(np.abs(images[:, :, None, :] - w[None, None, :, :]), axis=-1) <= SYMMETRY_ATOL
    for row in range(len(w)):
        image = next(((j, group[e]) for j in keys for e in range(len(group)) if maps[e, j, row]), None)
        if image is not None:
            copy_of[row] = image
        else:
            stabiliser = tuple(g for e, g in enumerate(group) if maps[e, row, row])
            keys[row] = (1 if lobe_aware else int(orders[row]), stabiliser)
    for key in sorted(set(keys.values())):  # incidences with the same starting order and stabiliser: together
        chosen = np.array([r for r, kk in keys.items() if kk == key])
        k, stabiliser = key
        near = orders[chosen] if lobe_aware else None
        if len(stabiliser) > 1:
            fundamental, expand = symmetry_domain(grid.n, stabiliser)
            copies = np.bincount(expand, minlength=len(fundamental))  # bins each fundamental one stands for
            rows[chosen] = _specular_rows(target, w[chosen], grid, k, fundamental, near, copies)[:, expand]
        else:
            rows[chosen] = _specular_rows(target, w[chosen], grid, k, None, near)
    for row, (j, g) in copy_of.items():  # f(g wi, wo) = f(wi, g^-1 wo): bin b of this row is bin P_g^-1(b) of row j
        rows[row] = rows[j][bin_permutation(grid.n, INVERSE[g])]
    return np.asarray(target.kd / np.pi + rows)


#: the symmetries of the square ``[-1, 1]^2`` (the dihedral group of order 8) acting on directions' (x, y): the
#: identity, rotations by 90, 180, 270 degrees about the normal, mirrors in x and in y, and in the two diagonals. The
#: concentric map commutes with each, so each maps the grid's bins (and their sub-cells) onto bins.
SQUARE_SYMMETRIES = tuple(np.array([[a, b, 0.0], [c, d, 0.0], [0.0, 0.0, 1.0]]) for a, b, c, d in (
    (1, 0, 0, 1), (0, -1, 1, 0), (-1, 0, 0, -1), (0, 1, -1, 0), (-1, 0, 0, 1), (1, 0, 0, -1), (0, 1, 1, 0), (0, -1, -1, 0)))
#: each element's inverse (its position in SQUARE_SYMMETRIES)
INVERSE = (0, 3, 2, 1, 4, 5, 6, 7)
#: the mirrors in x and y (and the rotation by 180 degrees they compose to): what an analytic target even in x and y keeps
MIRRORS = (0, 2, 4, 5)
#: how far apart two incidences may be [unit-vector components] and still be taken as images of each other
SYMMETRY_ATOL = 1e-12


def symmetry_group(target: Target) -> tuple[int, ...]:
    """Return the elements of :data:`SQUARE_SYMMETRIES` that leave ``target`` unchanged (``f(g wi, g wo) = f(wi, wo)``).

    All eight for an isotropic target (``rotation_invariant``), the mirrors for one even in x and in y
    (``mirror_symmetric``), else the identity alone.
    """
    if not getattr(target, "mirror_symmetric", False):
        return (0,)
    return tuple(range(8)) if getattr(target, "rotation_invariant", False) else MIRRORS


@lru_cache(maxsize=64)
def bin_permutation(n: int, g: int) -> NDArray[np.int64]:
    """``P_g`` (n^2,): the bin that element ``g`` of :data:`SQUARE_SYMMETRIES` maps each bin of an ``n x n`` grid to."""
    grid = HemisphereGrid(n)
    out = np.asarray(grid.bin_index(grid.centres @ SQUARE_SYMMETRIES[g].T), np.int64)
    if np.any(np.sort(out) != np.arange(n * n)):  # pragma: no cover - the concentric map commutes with the square's symmetries
        raise AssertionError("a symmetry of the square does not permute the grid's bins")
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def symmetry_domain(n: int, elements: tuple[int, ...]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return the bins of an ``n x n`` grid that a group of :data:`SQUARE_SYMMETRIES` elements leaves distinct.

    Returns ``(fundamental, expand)``: one bin of each orbit (its lowest index), increasing, and for every bin of the
    grid the position in ``fundamental`` of its orbit's bin. A row unchanged by the group (an incidence it fixes, for
    a target it leaves unchanged) is its values on ``fundamental``, indexed by ``expand``.
    """
    full = np.min(np.stack([bin_permutation(n, g) for g in elements]), axis=0)  # every bin's representative
    fundamental = np.unique(full)
    expand = np.searchsorted(fundamental, full)
    fundamental.setflags(write=False)
    expand.setflags(write=False)
    return fundamental, expand


def mirror_domain(n: int, mirror_x: bool, mirror_y: bool) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return the bins of an ``n x n`` grid that mirrors in x (``a -> -a``) and / or y (``b -> -b``) leave distinct.

    :func:`symmetry_domain` of the group they generate: ``(fundamental, expand)``, the bins ``row * n + col`` with
    ``col < ceil(n / 2)`` (mirror in x) and ``row < ceil(n / 2)`` (mirror in y), and for every bin the position in
    ``fundamental`` of the bin it is the mirror image of.
    """
    elements = (0,) + ((4,) if mirror_x else ()) + ((5,) if mirror_y else ()) + ((2,) if mirror_x and mirror_y else ())
    return symmetry_domain(n, tuple(sorted(elements)))


@lru_cache(maxsize=16)
def bin_reach(n: int) -> float:
    """Largest angle between a bin's centre and one of its corners on an ``n x n`` grid [rad]."""
    t = np.linspace(-1.0, 1.0, n + 1)
    a, b = np.meshgrid(t, t)
    corners = square_to_directions(a, b)  # (n + 1, n + 1, 3), row index along b
    centres = HemisphereGrid(n).centres.reshape(n, n, 3)
    worst = 0.0
    for dr in (0, 1):
        for dc in (0, 1):
            c = corners[dr:dr + n, dc:dc + n]
            worst = max(worst, float(np.max(np.arccos(np.clip(np.sum(c * centres, axis=-1), -1.0, 1.0)))))
    return worst


def _specular_rows(target: AnalyticTarget, wis: FloatArray, grid: HemisphereGrid, sub: int,
                   only: NDArray[np.int64] | None = None, near_orders: NDArray[np.int64] | None = None,
                   copies: NDArray[np.int64] | None = None) -> FloatArray:
    """Bin averages of ``target.specular(wi, .)`` for each of ``wis`` (m, 3), (m, n_wo) [1/sr] (:func:`target_table`).

    ``sub``: the starting order of every bin. ``only``: the bins to integrate (default all), giving (m, len(only));
    ``copies``: how many bins of the row each of them stands for (mirror images), for the row's power.
    ``near_orders`` (m,): the starting order of the bins within ``NEAR_WIDTHS`` lobe lengths plus :func:`bin_reach`
    of each incidence's mirror direction, where it exceeds ``sub``, and the outermost ring of bins starts at 2 or
    more (None: every bin starts at ``sub``).

    The first two orders cover every bin of several incidences at once (what depends on ``wo`` alone, e.g. a
    microfacet lobe's ``G1(wo)``, is then evaluated once for all of them); the bins near the lobe and each
    refinement take the listed bins of all incidences at once, grouped by order.
    """

    def average(wi: FloatArray, bins: NDArray[np.int64] | None, k: int) -> FloatArray:
        d = grid.subcell_directions(k) if bins is None else grid.subcell_directions_of(bins, k)
        f = target.specular(wi, d)  # wi (..., 1, 1, 3) or (3,) broadcasts against the exit directions
        w = grid.projected_solid_angle if bins is None else grid.projected_solid_angle[bins]
        return np.asarray(np.sum(f * d[..., 2], axis=-1) * (grid.solid_angle / (k * k)) / w)

    bins_all = np.arange(grid.size) if only is None else np.asarray(only, np.int64)

    def whole_grid(k: int) -> FloatArray:
        step = max(1, REFINE_POINTS // (len(bins_all) * k * k))
        return np.concatenate([average(wis[i:i + step, None, None, :], only, k) for i in range(0, len(wis), step)])

    def entries(rows: NDArray[np.int64], cols: NDArray[np.int64], k: int) -> FloatArray:
        """Bin averages at order ``k`` of the (incidence, bin) pairs ``(rows, cols)`` (cols: positions in bins_all)."""
        batch = max(1, REFINE_POINTS // (k * k))
        bins = bins_all[cols]
        parts = [average(wis[rows[i:i + batch], None, :], bins[i:i + batch], k) for i in range(0, len(cols), batch)]
        return np.concatenate(parts) if parts else np.empty(0)

    coarse_all, fine_all = whole_grid(sub), whole_grid(2 * sub)
    out = (4.0 * fine_all - coarse_all) / 3.0
    order = np.full(out.shape, 2 * sub)  # the finer order behind each value
    if near_orders is not None:
        mirror = wis * np.array([-1.0, -1.0, 1.0])
        # an elongated lobe is narrow across and long along: the region runs out to its length
        reach = NEAR_WIDTHS * float(getattr(target, "lobe_length", target.lobe_width)) + bin_reach(grid.n)
        near = mirror @ grid.centres[bins_all].T >= math.cos(min(reach, math.pi))  # (m, len(bins_all))
        # the outermost ring of bins (the horizon, where cos theta_o falls to 0 across a bin) starts at 2 or more
        row, col = np.divmod(bins_all, grid.n)
        ring = (np.minimum(row, col) == 0) | (np.maximum(row, col) == grid.n - 1)
        start = np.where(near, np.asarray(near_orders)[:, None], sub)
        start[:, ring] = np.maximum(start[:, ring], 2)
        for kn in sorted({int(o) for o in np.unique(start) if o > sub}):
            rows, cols = np.nonzero(start == kn)
            coarse, fine = entries(rows, cols, kn), entries(rows, cols, 2 * kn)
            out[rows, cols], fine_all[rows, cols], order[rows, cols] = (4.0 * fine - coarse) / 3.0, fine, 2 * kn
    psa = grid.projected_solid_angle[bins_all]
    # the first error estimate (two orders only) is the extrapolated value's distance from the finer plain one,
    # |R - T_2k| = |T_2k - T_k| / 3: the extrapolation is at least as good as the finer rule it improves on;
    # after that, successive Richardson values. The flagged bins of every incidence are refined together.
    # the tolerance is relative to the row's specular power (down to POWER_FLOOR): the same decisions for a lobe and
    # for the lobe scaled by any weight (the table of alpha * lobe is alpha times the lobe's, which the sweep's
    # tables, linear in alpha, need for an entry to match itself), and a non-physical scale (values of 1e30) does
    # not flag every bin down to the finest order
    power = np.abs(out) @ (psa if copies is None else psa * copies)
    tol = POWER_TOLERANCE * np.maximum(POWER_FLOOR, power)[:, None]
    rows, cols = np.nonzero(np.abs(out - fine_all) * psa > tol)  # cols: positions in bins_all
    coarse, previous, k = fine_all[rows, cols], out[rows, cols], order[rows, cols]
    budget = REFINE_BUDGET * out.size  # evaluations the refinement may spend, whatever the function
    while len(cols):
        keep = 2 * k <= MAX_ORDER
        rows, cols, coarse, previous, k = rows[keep], cols[keep], coarse[keep], previous[keep], 2 * k[keep]
        cost = int(np.sum(k * k))
        if not len(cols) or cost > budget:
            break
        budget -= cost
        fine = np.empty(len(cols))
        for kk in np.unique(k):
            at = k == kk
            fine[at] = entries(rows[at], cols[at], int(kk))
        extrapolated = (4.0 * fine - coarse) / 3.0
        out[rows, cols] = extrapolated
        flagged = np.abs(extrapolated - previous) * psa[cols] > tol[rows, 0]
        rows, cols, coarse, previous, k = rows[flagged], cols[flagged], fine[flagged], extrapolated[flagged], k[flagged]
    return np.asarray(np.maximum(out, 0.0))


def target_mask(target: Target, wi_dir: ArrayLike, grid: HemisphereGrid) -> BoolArray:
    """Bins where ``target`` is known, (n_wi, n_wo) bool: everywhere for analytic targets, the filled bins for tabulated ones."""
    w = _check_directions(wi_dir)
    if isinstance(target, TabulatedTarget):
        return np.asarray(target.binned(w, grid)[1] > 0.0)
    return np.ones((len(w), grid.size), bool)
