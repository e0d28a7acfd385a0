"""Target BRDFs evaluated on a gamut's grid (DESIGN section 8).

A target is compared with the gamut's tables, so it is evaluated as the same
quantity the store holds: for each incidence ``wi_dir[i]`` and exit bin
``k`` of the :class:`~gamut.simulate.bins.HemisphereGrid`, the
cosine-weighted bin average

``T[i, k] = int_bin_k f(wi_i, wo) cos theta_o d omega / int_bin_k cos theta_o d omega``  [1/sr]

(DESIGN section 6). :func:`gamut.match.quadrature.target_table` is the one front door. The
analytic targets' diffuse part ``kd / pi`` is exact in every bin; their
specular part is integrated by the equal-area midpoint rule over
``k x k`` sub-cells of each bin with one Richardson step, starting at an
order set by the lobe's width (:func:`~gamut.match.quadrature.quadrature_order`) and refining, bin by
bin, those whose estimate still moves by more than 1e-6 of the incident
power, up to 256 x 256 sub-cells (see its Notes). Tested:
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
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erfcx

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.fit import ashikhmin_shirley_brdf, blinn_phong_brdf, where_above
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
    hx, hy, hz = wi[..., 0] + wo[..., 0], wi[..., 1] + wo[..., 1], wi[..., 2] + wo[..., 2]  # no (..., 3) temporaries
    norm = np.sqrt(hx * hx + hy * hy + hz * hz)
    c = np.clip((hx * wi[..., 0] + hy * wi[..., 1] + hz * wi[..., 2]) / np.where(norm > 0.0, norm, 1.0), 0.0, 1.0)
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

    #: even in x and in y: ``f(M wi, M wo) = f(wi, wo)`` for ``M = diag(+-1, +-1, 1)`` (the quadrature uses it)
    mirror_symmetric: ClassVar[bool] = True
    #: the lobe is centred on the mirror direction of ``wi`` (``h = n``): the quadrature starts coarse away from it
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

    @property
    def lobe_widths(self) -> tuple[float, float]:
        """The lobe's width along u (+x) and v (+y) [rad, exit directions]: :attr:`lobe_width` both."""
        return (self.lobe_width, self.lobe_width)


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

    #: even in x and in y: ``f(M wi, M wo) = f(wi, wo)`` for ``M = diag(+-1, +-1, 1)`` (the quadrature uses it)
    mirror_symmetric: ClassVar[bool] = True
    #: the lobe is centred on the mirror direction of ``wi`` (``h = n``): the quadrature starts coarse away from it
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

    @property
    def lobe_widths(self) -> tuple[float, float]:
        """``(2 / sqrt(nu), 2 / sqrt(nv))`` [rad, exit directions]: the lobe's width along u (+x) and v (+y)."""
        return (2.0 / math.sqrt(self.nu), 2.0 / math.sqrt(self.nv))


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
    h = np.asarray(h, float)
    return _ndf(h[..., 0], h[..., 1], h[..., 2], model, alpha_u, alpha_v)


def _ndf(hx: FloatArray, hy: FloatArray, hz: FloatArray, model: MicrofacetModel, alpha_u: float,
         alpha_v: float) -> FloatArray:
    """:func:`microfacet_ndf` of the micro-normals' components (any length)."""
    pos = hz > 0.0
    every = bool(pos.all())  # the quadrature's case (both directions above the surface): no masking passes
    hz2 = hz * hz if every else np.where(pos, hz * hz, 1.0)
    # written for any length of h (|h| cancels from the slopes): a caller may pass wi + wo unnormalised
    x2, y2 = hx * hx, hy * hy
    h2 = x2 + y2
    h2 += hz * hz
    x2 *= 1.0 / alpha_u**2
    y2 *= 1.0 / alpha_v**2
    slope2 = x2
    slope2 += y2
    h2 *= h2
    if model == "ggx":
        slope2 += hz2
        slope2 *= slope2
        d = h2 / ((np.pi * alpha_u * alpha_v) * slope2)
    else:
        d = np.exp(-slope2 / hz2)
        hz2 *= hz2
        d *= h2 / ((np.pi * alpha_u * alpha_v) * hz2)
    return np.asarray(d if every else np.where(pos, d, 0.0))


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

    #: even in x and in y: ``f(M wi, M wo) = f(wi, wo)`` for ``M = diag(+-1, +-1, 1)`` (the quadrature uses it)
    mirror_symmetric: ClassVar[bool] = True
    #: the lobe is centred on the mirror direction of ``wi`` (``h = n``): the quadrature starts coarse away from it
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
        ci = np.where(wi[..., 2] > 0.0, wi[..., 2], 1.0)
        co = np.where(wo[..., 2] > 0.0, wo[..., 2], 1.0)
        # D of the unnormalised half vector, from its components (no (..., 3) temporaries)
        spec = _ndf(wi[..., 0] + wo[..., 0], wi[..., 1] + wo[..., 1], wi[..., 2] + wo[..., 2], self.model, self.alpha_u,
                    self.alpha_v)
        spec *= self.g1(wi) * (self.ks if self.fresnel == "none" else 1.0) / (4.0 * ci)
        spec *= self.g1(wo) / co
        if self.fresnel == "schlick":
            spec *= schlick_fresnel(wi, wo, self.ks)
        return where_above(wi, wo, spec)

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

    @property
    def lobe_widths(self) -> tuple[float, float]:
        """``(2 alpha_u, 2 alpha_v)`` [rad, exit directions]: the lobe's width along u (+x) and v (+y)."""
        return (2.0 * self.alpha_u, 2.0 * self.alpha_v)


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
    Binning (:func:`~gamut.match.quadrature.target_table`). The value of bin ``(i, k)`` is the
    ``cos theta_o``-weighted mean of the matched samples whose ``wo`` falls
    in bin ``k``, ``sum v cos theta_o / sum cos theta_o``: the store's
    cosine-weighted bin average, estimated from samples spread over the bin.
    Empty bins of an incidence that has samples take the value of the nearest
    filled bin of the same incidence (by angle between bin centres), so the
    table is defined everywhere; incidences without a sample read 0. Either
    way their weight in :func:`~gamut.match.quadrature.target_mask` is 0, so a metric given that mask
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
