r"""Isotropic analytic targets' tables interpolated in the lobe's shape from integrated nodes (DESIGN section 9).

A new analytic target's table (:func:`gamut.match.quadrature.target_table`) costs an adaptive quadrature over every
incidence and exit bin of the gamut: on the ``default`` preset's 16 incidences of 64 x 64 bins, 5-8 ms for an
isotropic lobe, half of what a new match costs. The tables of an isotropic target (Blinn-Phong, a microfacet
target with ``alpha_u = alpha_v``, Ashikhmin-Shirley with ``nu = nv``) depend on its weights and on one shape
parameter ``p`` (``m``, ``alpha`` or ``nu``) in a way that :class:`LobeTables` exploits:

* linear in the weights. The diffuse part is ``kd / pi`` in every bin; the specular part is ``ks`` times the unit
  lobe's table without Fresnel, and with Schlick's factor ``F = ks + (1 - ks)(1 - c)^5`` (linear in ``ks``) it is
  ``T_0 + 2 ks (T_half - T_0)``, ``T_0`` and ``T_half`` the tables at ``ks = 0`` and ``1/2``;
* smooth in ``ln p``, once the logarithm of each bin's value is taken: a lobe's bin averages fall off
  as ``exp(-theta_h^2 / alpha^2)``-like or power-law tails whose logarithm is smooth in ``ln alpha``, where the values
  themselves are not (their relative change over a decade of ``alpha`` is of order one).

So the unit tables are integrated once per gamut at nodes evenly spaced in ``ln p``, :data:`NODES_PER_DECADE` a
decade over the target's whole valid range, by :func:`~gamut.match.quadrature.target_table` at a tenfold tighter
tolerance than a target's own quadrature (:data:`NODE_TOLERANCE`), and kept as ``ln(T + LOG_FLOOR)`` in float32, only
the values the grid's symmetries do not repeat (:func:`~gamut.match.quadrature.symmetry_layout`); a target's table
is the four-point Lagrange (cubic) interpolation of the four nodes around ``ln p``, exponentiated and expanded.
A node is integrated the first time a target needs it (a cold region costs up to four quadratures, 6-100 ms each)
and kept: on the ``default`` preset's 16 incidences a node holds 21,168 values (83 kB), and the three lobes without
Fresnel factor have 253 nodes in all (121 over the exponents' five decades, 66 over ``alpha``'s), 21 MB once every
one is integrated; every lobe (Ashikhmin-Shirley too) with and without Schlick's factor (two unit tables) over its
whole range, 1,122 nodes, 93 MB: the bound per matcher. An interpolated table costs about 0.2 ms there, against
5-9 ms for its quadrature.

Accuracy. Against tables integrated to a tolerance of 1e-10 of the incident power, the log-metric distance of the
interpolated tables, over ten shapes per lobe drawn across the valid range (``kd = 0.02``), is at most, as a fraction
of the table's own size (the per-target quadrature's in brackets): on 64 x 64 bins at 6 incidences 3.4e-6 (8.0e-6)
for Blinn-Phong, 6.7e-5 (6.8e-5) for GGX and 3.2e-5 (1.1e-4) for Beckmann; on 16 x 16 bins at 3 incidences 2.3e-6
(2.0e-4), 1.9e-5 (1.9e-3) and 5.9e-5 (4.4e-3). The nodes' tighter tolerance more than pays for the interpolation,
though for a broad Beckmann lobe, which the quadrature integrates to a few 1e-6, the interpolation's 3e-5 is the
larger. Tested in ``tests/match/test_lobe_tables.py``.

Anisotropic targets, :class:`~gamut.match.targets.FunctionTarget` and
:class:`~gamut.match.targets.TabulatedTarget` have no such one-parameter form: :meth:`LobeTables.table` returns
``None`` for them and the caller integrates them.
"""

from __future__ import annotations

import math
import threading

import numpy as np
from numpy.typing import ArrayLike

from gamut.match import quadrature
from gamut.match.targets import (
    ALPHA_RANGE,
    MAX_EXPONENT,
    AshikhminShirleyTarget,
    BlinnPhongTarget,
    MicrofacetTarget,
    Target,
)
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

#: nodes per decade of the shape parameter (the interpolation's step in ln p is ln(10) / 24 = 0.096)
NODES_PER_DECADE = 24
#: the nodes' quadrature tolerance, a fraction of the incident power (a target's own: quadrature.POWER_TOLERANCE)
NODE_TOLERANCE = 1e-7
#: the nodes' refinement budget, evaluations per bin beyond the starting orders (quadrature.REFINE_BUDGET at 1e-6)
NODE_REFINE_BUDGET = 4096
#: added to every bin's value before its logarithm is taken [1/sr]: far below any value a metric resolves
LOG_FLOOR = 1e-30
#: the specular weights ``ks`` of the unit tables: ``1/2`` (a valid weight for every lobe, the Blinn-Phong lobe's
#: albedo being up to 1.075) and, with Schlick's factor, 0
UNIT_KS = 0.5


#: the targets with a one-parameter isotropic lobe (when :func:`shape_of` says so)
Lobe = BlinnPhongTarget | AshikhminShirleyTarget | MicrofacetTarget


def shape_of(target: Target) -> tuple[tuple[str, str], float, float, float] | None:
    """Return ``(kind, p, lo, hi)`` of an isotropic analytic target, else ``None``.

    ``kind`` names the lobe (the model and the Fresnel factor); ``p`` is the one parameter its unit table depends on
    (``m``, ``nu = nv`` or ``alpha_u = alpha_v``), valid in ``[lo, hi]``.
    """
    if isinstance(target, BlinnPhongTarget):
        return ("blinn-phong", target.fresnel), float(target.m), 1.0, MAX_EXPONENT
    if isinstance(target, AshikhminShirleyTarget) and target.nu == target.nv:
        return ("ashikhmin-shirley", target.fresnel), float(target.nu), 1.0, MAX_EXPONENT
    if isinstance(target, MicrofacetTarget) and target.alpha_u == target.alpha_v:
        return (target.model, target.fresnel), float(target.alpha_u), *ALPHA_RANGE
    return None


def unit_lobe(target: Lobe, ks: float, p: float) -> Lobe:
    """Return ``target``'s lobe alone (``kd = 0``) with specular weight ``ks`` and shape ``p`` (:func:`shape_of`)."""
    if isinstance(target, BlinnPhongTarget):
        return BlinnPhongTarget(0.0, ks, p, target.fresnel)
    if isinstance(target, AshikhminShirleyTarget):
        return AshikhminShirleyTarget(0.0, ks, p, p, target.fresnel)
    return MicrofacetTarget(target.model, 0.0, ks, p, p, target.fresnel)


def lagrange_weights(s: float) -> FloatArray:
    """Weights (4,) of the cubic through nodes at -1, 0, 1, 2 evaluated at ``s`` (in node steps from node 0)."""
    return np.array([-s * (s - 1.0) * (s - 2.0) / 6.0, (s + 1.0) * (s - 1.0) * (s - 2.0) / 2.0,
                     -(s + 1.0) * s * (s - 2.0) / 2.0, (s + 1.0) * s * (s - 1.0) / 6.0])


class LobeTables:
    """The unit tables of the isotropic lobes on one gamut's incidences and grid, and targets interpolated from them.

    Parameters
    ----------
    wi_dir : (n_wi, 3) float
        The incident directions (toward the light, local frame).
    grid : HemisphereGrid
        The exit bins.

    Thread-safe: nodes are integrated under a lock, each once.
    """

    def __init__(self, wi_dir: ArrayLike, grid: HemisphereGrid) -> None:
        self.wi_dir = np.array(wi_dir, float)
        self.grid = grid
        # the nodes keep only the values an isotropic target's table does not repeat by the grid's symmetries
        self._distinct, self._index = quadrature.symmetry_layout(self.wi_dir, grid, quadrature.ALL_SYMMETRIES)
        self._nodes: dict[tuple[tuple[str, str], float, int], np.ndarray] = {}  # (kind, unit ks, node) -> logs
        self._lock = threading.Lock()

    @property
    def n_nodes(self) -> int:
        """Nodes integrated so far."""
        return len(self._nodes)

    @property
    def nbytes(self) -> int:
        """Memory held by the nodes [bytes]."""
        return sum(v.nbytes for v in list(self._nodes.values()))

    def table(self, target: Target) -> FloatArray | None:
        """Return ``target``'s table (n_wi, n_wo) [1/sr] as :func:`~gamut.match.quadrature.target_table` defines it.

        ``None`` for a target without a one-parameter form (module docstring): integrate it instead.
        """
        shape = shape_of(target)
        if shape is None or not isinstance(target, Lobe):
            return None
        kind, value, lo, hi = shape
        n = math.ceil(round(math.log10(hi / lo) * NODES_PER_DECADE, 9)) + 1
        step = math.log(hi / lo) / (n - 1)
        x = (math.log(value) - math.log(lo)) / step  # in node steps from the first node
        first = min(max(math.floor(x) - 1, 0), n - 4)  # the four nodes around x (one-sided at the ends)
        c = lagrange_weights(x - first - 1)
        parts = (UNIT_KS,) if target.fresnel == "none" else (UNIT_KS, 0.0)
        unit = []
        for ks in parts:
            nodes = [self._node(target, kind, ks, j, lo * math.exp(j * step) if j < n - 1 else hi)
                     for j in range(first, first + 4)]
            logs = c[0] * nodes[0] + c[1] * nodes[1] + c[2] * nodes[2] + c[3] * nodes[3]  # float64 from here
            unit.append(np.exp(logs) - LOG_FLOOR)
        if target.fresnel == "none":
            spec = (target.ks / UNIT_KS) * unit[0]
        else:  # F = ks + (1 - ks) x is linear in ks: T(ks) = T_0 + (ks / UNIT_KS) (T_half - T_0)
            spec = unit[1] + (target.ks / UNIT_KS) * (unit[0] - unit[1])
        return np.asarray(target.kd / np.pi + np.maximum(spec, 0.0)[self._index].reshape(len(self.wi_dir), self.grid.size))

    def _node(self, target: Lobe, kind: tuple[str, str], ks: float, j: int, p: float) -> np.ndarray:
        key = (kind, ks, j)
        found = self._nodes.get(key)
        if found is not None:
            return found
        with self._lock:
            found = self._nodes.get(key)
            if found is None:
                table = quadrature.target_table(unit_lobe(target, ks, p), self.wi_dir, self.grid, power_tolerance=NODE_TOLERANCE,
                                                refine_budget=NODE_REFINE_BUDGET)
                found = np.log(table.ravel()[self._distinct] + LOG_FLOOR).astype(np.float32)
                found.setflags(write=False)
                self._nodes[key] = found
            return found

