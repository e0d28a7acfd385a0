"""The BRDF table: bin-averaged BRDF values over incidences x exit bins (DESIGN sections 6 and 7).

``brdf[i, k]`` is the cosine-weighted average of the BRDF over exit bin
``k`` for incidence ``wi_dir[i]``: the fraction of the incident power that
leaves through the bin divided by the bin's projected solid angle,
``int_bin f cos theta_o d omega / int_bin cos theta_o d omega`` [1/sr]
(DESIGN section 6). ``brdf_stderr`` is its Monte Carlo standard error.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid


@dataclass(frozen=True)
class BRDFTable:
    """A simulated (or reference) BRDF table.

    Attributes
    ----------
    brdf : (n_wi, n_wo) float [1/sr]
        Cosine-weighted bin averages.
    brdf_stderr : (n_wi, n_wo) float [1/sr]
        Standard error of each value (0 for analytic references).
    wi_dir : (n_wi, 3) float
        Incident directions (toward the light), local frame of DESIGN section 3.
    grid : HemisphereGrid
        The exit bins; ``wo_dir`` are their centres.
    attrs : dict
        Geometry, materials, paths, seed, code version, timings.
    """

    brdf: FloatArray
    brdf_stderr: FloatArray
    wi_dir: FloatArray
    grid: HemisphereGrid
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def wo_dir(self) -> FloatArray:
        """Exit bin centres (n_wo, 3)."""
        return self.grid.centres

    @property
    def wo_solid_angle(self) -> FloatArray:
        """Solid angle of each exit bin (n_wo,) [sr]."""
        return np.full(self.grid.size, self.grid.solid_angle)

    @property
    def wo_projected_solid_angle(self) -> FloatArray:
        """Projected solid angle of each exit bin (n_wo,) [sr]."""
        return self.grid.projected_solid_angle

    def albedo(self) -> FloatArray:
        """Directional albedo per incidence, ``sum_k brdf_k Omega_perp_k`` (n_wi,) [dimensionless]."""
        return np.asarray(self.brdf @ self.grid.projected_solid_angle)

    def albedo_stderr(self) -> FloatArray:
        """Return standard error of :meth:`albedo` (from the recorded path statistics where present)."""
        if "albedo_stderr" in self.attrs:
            return np.asarray(self.attrs["albedo_stderr"], float)
        return np.asarray(np.sqrt((self.brdf_stderr**2) @ self.grid.projected_solid_angle**2))

    def f_cos(self) -> FloatArray:
        """``brdf * cos theta_o`` at the bin centres [1/sr]."""
        return self.brdf * self.wo_dir[:, 2]

    def with_attrs(self, **attrs: Any) -> BRDFTable:
        """Return a copy with more attributes."""
        return replace(self, attrs={**self.attrs, **attrs})


def lobe_mask(reference: FloatArray, wo_dir: FloatArray, cos_min: float = 0.5, peak_fraction: float = 0.05) -> np.ndarray:
    """Bins of the lobe of ``reference`` (n_wo,): ``cos theta_o > cos_min`` and ``f cos`` above ``peak_fraction`` of its peak."""
    fc = reference * wo_dir[:, 2]
    return (wo_dir[:, 2] > cos_min) & (fc > peak_fraction * fc.max())


def relative_l1(values: FloatArray, reference: FloatArray, weights: FloatArray, mask: np.ndarray | None = None) -> float:
    """``sum w |f - f_ref| / sum w f_ref`` over ``mask`` (solid-angle-weighted relative L1) [dimensionless]."""
    m = np.ones(len(reference), bool) if mask is None else mask
    return float(np.sum(weights[m] * np.abs(values[m] - reference[m])) / np.sum(weights[m] * reference[m]))


def lobe_difference(table: FloatArray, reference: FloatArray, grid: HemisphereGrid, cos_min: float = 0.5,
                    peak_fraction: float = 0.05) -> float:
    """Relative L1 difference of one incidence's row over the reference's lobe (:func:`lobe_mask`), solid-angle weighted."""
    mask = lobe_mask(reference, grid.centres, cos_min, peak_fraction)
    return relative_l1(table, reference, np.full(grid.size, grid.solid_angle), mask)


def lobe_widths(brdf_row: FloatArray, grid: HemisphereGrid, cos_min: float = 0.0) -> tuple[float, float]:
    """Spread of one incidence's reflected power along u (x) and v (y) [direction cosines].

    The power-weighted standard deviations of the exit directions' x and y
    components over the bins with ``cos theta_o > cos_min`` (bin centres, so
    the floor is about a bin width, 0.03 at 64 x 64): the lobe's widths along
    the anisotropy axes of DESIGN section 3.
    """
    w = grid.centres
    keep = w[:, 2] > cos_min
    p = (brdf_row * grid.projected_solid_angle)[keep]
    w = w[keep]
    total = p.sum()
    if total <= 0.0:
        return 0.0, 0.0
    mean = p @ w[:, :2] / total
    var = p @ (w[:, :2] - mean) ** 2 / total
    return float(np.sqrt(var[0])), float(np.sqrt(var[1]))
