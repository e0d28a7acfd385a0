"""The parametric material of :mod:`gamut.simulate.materials` as a Mitsuba 3 BSDF plugin (``gamut_material``).

It evaluates and samples exactly as the path kernel does
(:func:`gamut.simulate.kernel.eval_material` and
:func:`~gamut.simulate.kernel.sample_material`), so scenes rendered with
Mitsuba's own integrators, e.g. the per-view baseline of
``benchmarks/simulate.py``, see the same materials as the gonioreflectometer.

Usage::

    from gamut.simulate.mitsuba_bsdf import bsdf_dict
    mi.load_dict({"type": "scene", "shape": {..., "bsdf": bsdf_dict(material)}})
"""

from __future__ import annotations

from typing import Any

from gamut.simulate.kernel import dr, eval_material, mi, sample_material
from gamut.simulate.materials import PARAMETERS, Material

PLUGIN = "gamut_material"


class GamutBSDF(mi.BSDF):  # type: ignore[name-defined]
    """Mitsuba BSDF over the parameters of :data:`gamut.simulate.materials.PARAMETERS` (one-sided, front face)."""

    def __init__(self, props: Any) -> None:
        mi.BSDF.__init__(self, props)
        self.values = [float(props.get(k, 0.0)) for k in PARAMETERS]
        self.values[PARAMETERS.index("eta")] = float(props.get("eta", 1.0))
        flags = mi.BSDFFlags.FrontSide
        if self.values[0] > 0.0 or self.values[PARAMETERS.index("eta")] > 1.0:
            flags |= mi.BSDFFlags.DeltaReflection
        if self.values[PARAMETERS.index("clear")] > 0.5:
            flags |= mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.BackSide
        flags |= mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DiffuseReflection
        self.m_flags = flags
        self.m_components = [flags]

    def _params(self) -> list[Any]:
        return [mi.Float(v) for v in self.values]

    def sample(self, ctx: Any, si: Any, sample1: Any, sample2: Any, active: Any = True) -> tuple[Any, Any]:
        """Sample an exit direction; the weight is ``f cos / pdf``."""
        P = self._params()
        wo, weight, delta = sample_material(P, si.wi, sample1, sample2.x, sample2.y)
        _f, pdf = eval_material(P, si.wi, wo)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        eta = self.values[PARAMETERS.index("eta")]
        transmitted = wo.z * si.wi.z < 0.0
        bs.eta = dr.select(transmitted, dr.select(si.wi.z > 0.0, eta, 1.0 / eta), 1.0)
        bs.pdf = dr.select(delta, 1.0, pdf)
        bs.sampled_type = mi.UInt32(dr.select(transmitted, +mi.BSDFFlags.DeltaTransmission,
                                              dr.select(delta, +mi.BSDFFlags.DeltaReflection, +mi.BSDFFlags.GlossyReflection)))
        bs.sampled_component = mi.UInt32(0)
        ok = active & (weight > 0.0)
        return bs, dr.select(ok, mi.Spectrum(weight), mi.Spectrum(0.0))

    def eval(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
        """Non-delta ``f cos theta_o``."""
        f, _ = eval_material(self._params(), si.wi, wo)
        return dr.select(active, mi.Spectrum(f * dr.maximum(wo.z, 0.0)), mi.Spectrum(0.0))

    def pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
        """Density of :meth:`sample` over its non-delta parts [1/sr]."""
        _, pdf = eval_material(self._params(), si.wi, wo)
        return dr.select(active, pdf, 0.0)

    def eval_pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> tuple[Any, Any]:
        """:meth:`eval` and :meth:`pdf` together."""
        f, pdf = eval_material(self._params(), si.wi, wo)
        return dr.select(active, mi.Spectrum(f * dr.maximum(wo.z, 0.0)), mi.Spectrum(0.0)), dr.select(active, pdf, 0.0)

    def to_string(self) -> str:
        """Mitsuba's description of the plugin."""
        return f"GamutBSDF[{dict(zip(PARAMETERS, self.values, strict=True))}]"


mi.register_bsdf(PLUGIN, lambda props: GamutBSDF(props))


def bsdf_dict(material: Material) -> dict[str, Any]:
    """Return a ``mi.load_dict`` entry for ``material``."""
    return {"type": PLUGIN, **dict(zip(PARAMETERS, (float(v) for v in material.parameter_vector()), strict=True))}
