"""Surface materials of printed microgeometry (DESIGN section 6), in numpy.

One parametric model covers every material the simulator needs; each
constructor switches on the parts it uses:

``f(wi, wo) = R_m delta_mirror + kd / pi + sum_l f_lobe,l + f_coat``

* a perfect mirror of reflectance ``R_m`` (:func:`mirror`);
* Lambert, ``kd / pi`` (:func:`lambert`);
* Lambert plus up to two glossy Blinn-Phong lobes (:func:`blinn_phong`, the
  PolyJet materials f_b and f_s), in one of two forms chosen by
  ``lobe_fresnel``:

  - ``"none"`` (the default, DESIGN section 6): the energy-normalised form
    ``ks (m + 8) / (8 pi) (n.h)^m`` [BlinnPhong1977]_. Its albedo is largest
    at normal incidence, ``a(m)`` of :func:`blinn_phong_albedo` (up to 1.075
    at m = 10, so ``ks a(m) <= 1`` is what conserves energy); at oblique
    incidence a narrow lobe reflects only about ``cos^2 theta_i`` of the
    light (the form has no ``1 / (4 cos theta_i cos theta_o)`` microfacet
    factor), so these glossy materials darken towards grazing angles;
  - ``"schlick"``: the microfacet specular term of [Ashikhmin2000]_ (their
    Eq. 4, isotropic exponent ``m``) with Schlick's Fresnel factor [Schlick1994]_,

    ``f_lobe = (m + 1) / (8 pi) (n.h)^m F_l(wi.h) / ((wi.h) max(cos theta_i, cos theta_o))``,

    ``F_l(c) = ks_l (1 + b (1 - c)^5)``, ``b = (1 - R_m - kd - S) / S``,
    ``S = sum_l ks_l``: each lobe reflects ``ks_l`` at normal incidence (its
    fitted value) and, all lobes together, ``1 - R_m - kd`` at grazing
    incidence, so the glossy reflectance rises towards grazing angles as a
    plastic's does. Its albedo is at most ``max_c F_l(c)`` (the half vector
    is drawn with density ``(m + 1) / (2 pi) (n.h)^m`` and the weight is
    ``F_l cos theta_o / max(cos theta_i, cos theta_o) <= F_l``), so
    ``R_m + kd + S <= 1`` conserves energy at every incidence;
* a smooth dielectric interface of index ``eta`` over a Lambertian body of
  albedo ``rho`` (``rho = 0``: an absorbing body), :func:`dielectric`: a delta
  reflection of Fresnel reflectance ``F(cos theta_i)`` plus the light that
  enters, is scattered by the body, bounces between body and interface and
  leaves,

  ``f_coat = (1 - F(cos theta_i)) (1 - F(cos theta_o)) rho / (pi eta^2 (1 - rho F_int))``,

  ``F_int = 1 - (1 - F_ext) / eta^2`` the interface's internal diffuse
  reflectance and ``F_ext = 2 int_0^1 F(mu) mu d mu`` its external one. This
  is the classic coated-diffuse ("plastic") model [Weidlich2007]_; it is
  reciprocal and conserves energy exactly (its diffuse albedo is
  ``(1 - F_i) rho (1 - F_int) / (1 - rho F_int)``);
* a *clear* dielectric interface (``clear=True``, :func:`clear_dielectric`):
  Fresnel reflection and Snell transmission into a clear body that the
  path-tracing kernel follows (the tile must close the body; see
  :func:`gamut.simulate.geometry.dome_lattice_tile`). As a BRDF it is only its
  delta reflection; the transmitted light is not lost but traced.

Directions follow DESIGN section 3: local frame with the surface normal +z,
``wi`` toward the light, ``wo`` toward the viewer; BRDFs in 1/sr, never
multiplied by cos theta. All these materials are isotropic.

Notes
-----
The ``"schlick"`` lobes deviate from [Ashikhmin2000]_ in two ways: the
Fresnel factor's grazing value is ``1 - R_m - kd`` shared among the lobes in
proportion to ``ks_l`` (Schlick's form with a reflectance at 90 degrees
below 1, so that the uncoupled Lambertian part keeps energy <= 1), instead
of 1 with a Fresnel-coupled diffuse term; and the normal-incidence
reflectance ``F0`` of each lobe is its fitted ``ks_l``, not one derived from
an index of refraction (a fitted ``ks`` of 0.06 would contradict the 0.04 of
an index of 1.5).

References
----------
.. [Weidlich2007] A. Weidlich, A. Wilkie, "Arbitrarily layered micro-facet
   surfaces", GRAPHITE 2007; also Mitsuba's ``plastic`` BSDF.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray

MAX_LOBES = 2
MAX_EXPONENT = 1.0e5
#: layout of :meth:`Material.parameter_vector` (what the ray-tracing kernel reads); ``clear`` and
#: ``lobe_fresnel`` are 0 or 1 (:data:`LOBE_FRESNEL` index)
PARAMETERS = ("mirror", "kd", "ks1", "m1", "ks2", "m2", "eta", "rho", "f_int", "clear", "lobe_fresnel")
#: length of the parameter vector
N_PARAMETERS = len(PARAMETERS)
#: the forms of the glossy lobes (see the module notes)
LOBE_FRESNEL = ("none", "schlick")


def fresnel_dielectric(cos_i: FloatArray, eta: float) -> FloatArray:
    """Unpolarised Fresnel reflectance of a smooth interface, light arriving from outside.

    Parameters
    ----------
    cos_i : array [dimensionless]
        Cosine of the angle of incidence, in [0, 1].
    eta : float
        Relative index of refraction (inside / outside), >= 1.
    """
    c = np.clip(np.asarray(cos_i, float), 0.0, 1.0)
    sin_t2 = (1.0 - c * c) / (eta * eta)
    cos_t = np.sqrt(np.clip(1.0 - sin_t2, 0.0, None))
    rs = (c - eta * cos_t) / (c + eta * cos_t)
    rp = (eta * c - cos_t) / (eta * c + cos_t)
    return np.asarray(0.5 * (rs * rs + rp * rp))


def fresnel_diffuse_external(eta: float) -> float:
    """``F_ext = 2 int_0^1 F(mu) mu d mu``, the interface's reflectance for diffuse light from outside."""
    x, wts = np.polynomial.legendre.leggauss(256)
    mu = 0.5 * (x + 1.0)
    return float(np.sum(wts * 0.5 * 2.0 * fresnel_dielectric(mu, eta) * mu))


def blinn_phong_albedo(m: float) -> float:
    """Albedo of the lobe ``(m + 8) / (8 pi) (n.h)^m`` at normal incidence [dimensionless].

    With ``wi = n`` the half vector is at ``theta_o / 2``, and
    ``a(m) = (m + 8) / 4 int_0^{pi/2} cos^m(t/2) cos t sin t dt``
    ``= (m + 8) [2 (1 - 2^-(m+4)/2) / (m + 4) - (1 - 2^-(m+2)/2) / (m + 2)]``:
    1.024 at m = 1, 1.075 at m = 10 (the maximum), 1.0 in the limit of large
    m. It is the largest over incidences (tested), so ``ks a(m) <= 1`` bounds
    the lobe's albedo everywhere.
    """
    first = 2.0 * (1.0 - 2.0 ** (-(m + 4.0) / 2.0)) / (m + 4.0)
    second = (1.0 - 2.0 ** (-(m + 2.0) / 2.0)) / (m + 2.0)
    return float((m + 8.0) * (first - second))


@dataclass(frozen=True)
class Material:
    """A material of the parametric model above.

    Attributes
    ----------
    name : str
    mirror : float [dimensionless]
        Reflectance of the perfect-mirror part, in [0, 1].
    kd : float [dimensionless]
        Lambertian albedo, in [0, 1].
    lobes : tuple of (ks, m)
        Blinn-Phong lobes (at most two), ``ks >= 0``, ``0 <= m <= 1e5``.
    eta : float
        Index of the smooth dielectric coat; 1 means no coat.
    rho : float [dimensionless]
        Albedo of the Lambertian body under the coat (0: absorbing).
    clear : bool
        The interface (``eta > 1``, ``rho = 0``) transmits into a clear body
        that the kernel traces (refraction, total internal reflection),
        instead of an absorbing one.
    lobe_fresnel : str
        Form of the glossy lobes: ``"none"`` (Blinn-Phong as DESIGN section 6)
        or ``"schlick"`` (microfacet lobes with a Fresnel factor); see the module notes.
    note : str
        Where the numbers come from ("illustrative, not measured" unless fitted).
    """

    name: str
    mirror: float = 0.0
    kd: float = 0.0
    lobes: tuple[tuple[float, float], ...] = ()
    eta: float = 1.0
    rho: float = 0.0
    clear: bool = False
    lobe_fresnel: str = "none"
    note: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for key in ("mirror", "kd", "rho"):
            v = getattr(self, key)
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise InvalidParameterError(key, f"must be in [0, 1], got {v!r}")
        if len(self.lobes) > MAX_LOBES:
            raise InvalidParameterError("lobes", f"at most {MAX_LOBES} Blinn-Phong lobes, got {len(self.lobes)}")
        for ks, m in self.lobes:
            if not (np.isfinite(ks) and ks >= 0.0):
                raise InvalidParameterError("ks", f"must be >= 0, got {ks!r}")
            if not (np.isfinite(m) and 0.0 <= m <= MAX_EXPONENT):
                raise InvalidParameterError("m", f"must be in [0, {MAX_EXPONENT:g}], got {m!r}")
        if not (np.isfinite(self.eta) and 1.0 <= self.eta <= 4.0):
            raise InvalidParameterError("eta", f"must be in [1, 4], got {self.eta!r}")
        if self.eta == 1.0 and self.rho > 0.0:
            raise InvalidParameterError("rho", "a body albedo needs a dielectric coat (eta > 1); use kd for a bare Lambertian")
        if self.eta > 1.0 and (self.kd > 0.0 or self.lobes or self.mirror > 0.0):
            raise InvalidParameterError("eta", "a coated material has no other parts (kd, lobes, mirror must be 0)")
        if not isinstance(self.clear, bool | np.bool_):
            raise InvalidParameterError("clear", f"must be true or false, got {self.clear!r}")
        if self.clear and (self.eta == 1.0 or self.rho > 0.0):
            raise InvalidParameterError("clear", "a clear body needs an interface (eta > 1) and no coat albedo (rho = 0)")
        if self.lobe_fresnel not in LOBE_FRESNEL:
            raise InvalidParameterError("lobe_fresnel", f"must be one of {', '.join(LOBE_FRESNEL)}, got {self.lobe_fresnel!r}")
        if self.lobe_fresnel == "schlick":
            total = self.mirror + self.kd + sum(ks for ks, _ in self.lobes)
            if total > 1.0 + 1e-9:
                raise InvalidParameterError(
                    "ks", f"mirror + kd + sum(ks) must be <= 1 for energy conservation, got {total:.4g}")
        else:
            total = self.mirror + self.kd + sum(ks * blinn_phong_albedo(m) for ks, m in self.lobes)
            if total > 1.0 + 1e-9:
                raise InvalidParameterError(
                    "ks", f"mirror + kd + sum(ks a(m)) must be <= 1 for energy conservation, got {total:.4g} "
                          "(a(m): a Blinn-Phong lobe's albedo at normal incidence, up to 1.075 at m = 10)")

    # -- the parts ------------------------------------------------------------------------------------
    @property
    def f_int(self) -> float:
        """Internal diffuse reflectance of the coat, ``1 - (1 - F_ext) / eta^2`` (0 without a coat)."""
        if self.eta == 1.0:
            return 0.0
        return 1.0 - (1.0 - fresnel_diffuse_external(self.eta)) / self.eta**2

    def parameter_vector(self) -> FloatArray:
        """Return the parameters in :data:`PARAMETERS` order, as the ray-tracing kernel reads them."""
        lobes = list(self.lobes) + [(0.0, 0.0)] * (MAX_LOBES - len(self.lobes))
        return np.array(
            [self.mirror, self.kd, lobes[0][0], lobes[0][1], lobes[1][0], lobes[1][1], self.eta, self.rho, self.f_int,
             float(self.clear), float(LOBE_FRESNEL.index(self.lobe_fresnel))],
            dtype=float,
        )

    def lobe_reflectance(self, ks: float, cos_d: FloatArray) -> FloatArray:
        """``F_l(c) = ks_l + (ks_l / S) (1 - R_m - kd - S) (1 - c)^5`` of a ``"schlick"`` lobe at ``c = wi.h``.

        Written without ``b = (1 - R_m - kd - S) / S``, which overflows for tiny ``S``.
        """
        c = np.clip(np.asarray(cos_d, float), 0.0, 1.0)
        s = sum(k for k, _ in self.lobes)
        if self.lobe_fresnel == "none" or s <= 0.0:
            return np.full_like(c, ks)
        budget = max(1.0 - self.mirror - self.kd - s, 0.0)
        return np.asarray(ks + (ks / s) * budget * (1.0 - c) ** 5)

    def delta_reflectance(self, cos_i: FloatArray) -> FloatArray:
        """Reflectance of the delta (mirror-direction) part at incidence ``cos_i`` [dimensionless]."""
        c = np.asarray(cos_i, float)
        r = np.full_like(c, self.mirror)
        if self.eta > 1.0:
            r = r + fresnel_dielectric(c, self.eta)
        return r

    def eval_cos(self, cos_i: FloatArray, cos_o: FloatArray, cos_h: FloatArray,
                 cos_d: FloatArray | None = None) -> FloatArray:
        """Non-delta BRDF [1/sr] from ``n.wi``, ``n.wo``, ``n.h`` and ``wi.h`` (0 where either direction is below).

        ``cos_d = wi.h`` is needed by the ``"schlick"`` lobes only.
        """
        ci = np.asarray(cos_i, float)
        co = np.asarray(cos_o, float)
        ch = np.clip(np.asarray(cos_h, float), 0.0, 1.0)
        f = np.full(np.broadcast(ci, co, ch).shape, self.kd / np.pi)
        if self.lobe_fresnel == "schlick" and self.lobes:
            if cos_d is None:
                raise InvalidParameterError("cos_d", "the schlick lobes need wi.h")
            cd = np.clip(np.asarray(cos_d, float), 1e-12, 1.0)
            scale = 1.0 / (cd * np.maximum(np.maximum(ci, co), 1e-12))
            for ks, m in self.lobes:
                f = f + self.lobe_reflectance(ks, cd) * (m + 1.0) / (8.0 * np.pi) * ch**m * scale
        else:
            for ks, m in self.lobes:
                f = f + ks * (m + 8.0) / (8.0 * np.pi) * ch**m
        if self.eta > 1.0 and self.rho > 0.0:
            fi = fresnel_dielectric(ci, self.eta)
            fo = fresnel_dielectric(co, self.eta)
            f = f + (1.0 - fi) * (1.0 - fo) * self.rho / (np.pi * self.eta**2 * (1.0 - self.rho * self.f_int))
        return np.where((ci > 0.0) & (co > 0.0), f, 0.0)

    def eval(self, wi: FloatArray, wo: FloatArray) -> FloatArray:
        """Non-delta BRDF [1/sr] for local unit vectors ``wi``, ``wo`` (..., 3), normal +z."""
        wi = np.asarray(wi, float)
        wo = np.asarray(wo, float)
        h = wi + wo
        h = h / np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-300)
        return self.eval_cos(wi[..., 2], wo[..., 2], h[..., 2], np.sum(wi * h, axis=-1))

    def albedo(self, cos_i: float, samples: int = 200_000, seed: int = 0) -> float:
        """Directional albedo ``int f cos d wo`` + delta part at incidence ``cos_i`` (quadrature check).

        Uses a stratified cosine-weighted quadrature of ``samples`` points (enough
        for Blinn-Phong exponents up to about 1e4).
        """
        n = int(np.sqrt(samples))
        g = (np.arange(n) + 0.5) / n
        u, v = np.meshgrid(g, g)
        r = np.sqrt(u.ravel())
        phi = 2.0 * np.pi * v.ravel()
        wo = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - r * r)], axis=-1)
        s = np.sqrt(1.0 - cos_i**2)
        wi = np.broadcast_to(np.array([s, 0.0, cos_i]), wo.shape)
        # cosine-weighted: int f cos d w = pi E[f]
        return float(np.pi * np.mean(self.eval(wi, wo)) + self.delta_reflectance(np.asarray(cos_i))[()])

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (profiles, file attributes); ``clear`` and ``lobe_fresnel`` only where not the default."""
        d = asdict(self)
        d["lobes"] = [list(lobe) for lobe in self.lobes]
        if not self.clear:
            del d["clear"]
        if self.lobe_fresnel == "none":
            del d["lobe_fresnel"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Material:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d["lobes"] = tuple((float(ks), float(m)) for ks, m in d.get("lobes", ()))
        return cls(**d)


def mirror(reflectance: float = 1.0, name: str = "mirror") -> Material:
    """Return a perfect mirror of the given reflectance."""
    return Material(name, mirror=reflectance, note="ideal")


def lambert(albedo: float, name: str = "lambert") -> Material:
    """Return a Lambertian reflector, ``f = albedo / pi``."""
    return Material(name, kd=albedo, note="ideal")


def blinn_phong(kd: float, lobes: list[tuple[float, float]] | tuple[tuple[float, float], ...], name: str = "blinn-phong",
                note: str = "", lobe_fresnel: str = "none") -> Material:
    """Lambert plus up to two Blinn-Phong lobes ``[(ks, m), ...]`` (``lobe_fresnel``: see the module notes)."""
    return Material(name, kd=kd, lobes=tuple((float(a), float(b)) for a, b in lobes), note=note, lobe_fresnel=lobe_fresnel)


def dielectric(eta: float = 1.5, body_albedo: float = 0.0, name: str = "dielectric", note: str = "") -> Material:
    """Return a smooth dielectric interface over a Lambertian (``body_albedo > 0``) or absorbing body."""
    return Material(name, eta=eta, rho=body_albedo, note=note)


def clear_dielectric(eta: float = 1.5, name: str = "clear", note: str = "") -> Material:
    """Return a smooth dielectric interface over a clear body that the kernel traces (refraction, TIR)."""
    return Material(name, eta=eta, clear=True, note=note)


def coat_equivalent(clear: Material, base: Material) -> Material:
    """Return the coat model of ``clear``'s index over ``base``'s albedo (what the coat approximation assumes).

    Exact for a flat slab of any thickness over a Lambertian base (tested
    against the traced slab); for domes it takes the light that enters a
    facet to reach the base right under it.
    """
    if not clear.clear:
        raise InvalidParameterError("clear", f"material {clear.name!r} is not a clear dielectric")
    if base.mirror > 0.0 or base.lobes or base.eta > 1.0:
        raise InvalidParameterError("base", "the coat model needs a Lambertian base")
    return Material(f"{clear.name}-coat", eta=clear.eta, rho=base.kd, note=f"coat approximation of {clear.name} over {base.name}")


MATERIALS = {"mirror": mirror, "lambert": lambert, "dielectric": dielectric}
