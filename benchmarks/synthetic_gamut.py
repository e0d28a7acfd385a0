"""Synthetic gamuts shaped like the ``default`` preset's, at any size, for the matching benchmarks.

Shape: 64 x 64 bins, the ``default`` preset's incidences (6 at azimuth 0 for the
isotropic families, 16 for the anisotropic ones) and its five families in its
mix (99 : 144 : 35 : 16 : 16 tables of 310); a gamut of ``n`` tables refines
each family's non-alpha axes until the family holds its share of ``n``
(the PolyJet families keep the preset's 9 densities).

Tables, from the analytic models of :mod:`gamut.match.targets`:

* ``polyjet_isotropic[m, alpha]``: Eq. 1 of Rouiller et al. 2013,
  ``(1 - alpha) kd_b / pi + alpha L_m``, ``L_m`` a Blinn-Phong lobe (ks 0.9);
* ``polyjet_anisotropic[nu, nv, alpha]``: the same with an Ashikhmin-Shirley lobe;
* ``dlp_noise[A, B]``: a Beckmann surface of roughness ``0.08 A (1 + B / 64)`` with a diffuse part;
* ``dlp_sinusoid[lambda_u, lambda_v]``: anisotropic Beckmann, roughness ``6 um / lambda`` per axis;
* ``dlp_ridges[pitch, inclination]``: anisotropic GGX, ``tan(inclination)`` across, ``20 um / pitch`` along.

The lobes are integrated (:func:`~gamut.match.quadrature.target_table`) at a
few anchor values per axis (log-spaced) and interpolated geometrically in
between (``L = L_a^(1 - w) L_b^w``, bilinear in the log of the axis value
for two axes): smooth in the parameters, as a sweep's tables are, and cheap
at 1e5 tables. Each table then gets Monte Carlo-like noise: a bin's
relative standard deviation is ``NOISE sqrt(peak / f)`` capped at
:data:`NOISE_CAP` (a counting estimate's, whose variance is proportional to
the bin's value), drawn from a generator seeded by the table's flat index,
so any table can be made again alone (:meth:`SyntheticFamily.table`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gamut.match.gamut import FamilyTables, Gamut
from gamut.match.quadrature import target_table
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget
from gamut.simulate.bins import HemisphereGrid

#: the default preset's tables per family (workers/presets/default.yaml)
MIX = {"polyjet_isotropic": 99, "polyjet_anisotropic": 144, "dlp_noise": 35, "dlp_sinusoid": 16, "dlp_ridges": 16}
ALPHA = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9069])
KD_BASE = 0.03
KS = 0.9
KD_DLP = 0.02
#: relative noise of a bin at the table's peak, and the cap far from it
NOISE = 2e-3
NOISE_CAP = 0.05
#: anchors per axis
ANCHORS = 8


def _incidences() -> tuple[np.ndarray, np.ndarray]:
    from workers.layout import WI, WI_ANISO, incidence_dirs
    from workers.spec import load_preset

    spec = load_preset("default")
    return incidence_dirs(spec, WI), incidence_dirs(spec, WI_ANISO)


def _axis(lo: float, hi: float, n: int) -> np.ndarray:
    return np.geomspace(lo, hi, max(int(n), 2))


@dataclass
class SyntheticFamily:
    """One family: its axes, the anchor lobes and how a table is made from them (module docstring)."""

    name: str
    printer: str
    axes: tuple[tuple[str, np.ndarray], ...]
    wi: np.ndarray
    lobe_axes: tuple[np.ndarray, ...]  # the anchors' values along each lobe axis
    log_lobes: np.ndarray  # (*anchors, n_wi, n_wo) log of the anchor lobes (floored)
    kd: float
    alpha: bool
    seed: int
    #: the lobe axes' values of a setting (its non-alpha axis values); default: the same values
    lobe_of: Callable[[tuple[float, ...]], tuple[float, ...]] = lambda v: v

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.axes)

    @property
    def n_tables(self) -> int:
        return math.prod(self.shape)

    def _lobe(self, values: tuple[float, ...]) -> np.ndarray:
        """Geometric (multi)linear interpolation of the anchor lobes at ``values`` of the lobe axes."""
        weights = []
        for anchors, v in zip(self.lobe_axes, values, strict=True):
            la, x = np.log(anchors), math.log(v)
            j = int(np.clip(np.searchsorted(la, x) - 1, 0, len(la) - 2))
            w = float(np.clip((x - la[j]) / (la[j + 1] - la[j]), 0.0, 1.0))
            weights.append(((j, 1.0 - w), (j + 1, w)))
        out = np.zeros(self.log_lobes.shape[-2:])
        for combo in np.ndindex(*(2,) * len(weights)):
            idx = tuple(weights[a][c][0] for a, c in enumerate(combo))
            wt = math.prod(weights[a][c][1] for a, c in enumerate(combo))
            if wt:
                out += wt * self.log_lobes[idx]
        return np.exp(out)

    def table(self, position: tuple[int, ...]) -> np.ndarray:
        """The table at ``position`` (float32), the same whenever asked."""
        values = [float(v[i]) for (_, v), i in zip(self.axes, position, strict=True)]
        flat = int(np.ravel_multi_index(position, self.shape))
        if self.alpha:
            a = values[-1]
            t = (1.0 - a) * self.kd / np.pi + a * self._lobe(self.lobe_of(tuple(values[:-1])))
        else:
            t = self.kd / np.pi + self._lobe(self.lobe_of(tuple(values)))
        rng = np.random.default_rng([self.seed, flat])
        rel = np.minimum(NOISE * np.sqrt(t.max() / np.maximum(t, 1e-12)), NOISE_CAP)
        return np.asarray(t * (1.0 + rel * rng.standard_normal(t.shape)), np.float32)

    def fill(self, out: np.ndarray) -> None:
        """Write every table into ``out`` (shape (*shape, n_wi, n_wo), e.g. a memory map)."""
        for pos in np.ndindex(*self.shape):
            out[pos] = self.table(pos)


def _anchor_lobes(make, axes: list[np.ndarray], wi: np.ndarray, grid: HemisphereGrid) -> np.ndarray:
    lobes = np.empty((*[len(a) for a in axes], len(wi), grid.size))
    for idx in np.ndindex(*lobes.shape[:-2]):
        lobes[idx] = target_table(make(*[float(a[i]) for a, i in zip(axes, idx, strict=True)]), wi, grid)
    return np.log(np.maximum(lobes, 1e-9))


def synthetic_families(n_tables: int, bins: int = 64, seed: int = 0, anchors: int = ANCHORS) -> list[SyntheticFamily]:
    """The five families of a gamut of about ``n_tables`` tables (module docstring)."""
    grid = HemisphereGrid(bins)
    wi, wa = _incidences()
    scale = n_tables / sum(MIX.values())
    n_alpha = len(ALPHA)
    out = []
    # polyjet_isotropic[m, alpha]
    m = _axis(1.0, 1500.0, round(MIX["polyjet_isotropic"] * scale / n_alpha))
    m_anchor = _axis(1.0, 1500.0, anchors)
    out.append(SyntheticFamily("polyjet_isotropic", "polyjet", (("m", m), ("alpha", ALPHA)), wi, (m_anchor,),
                               _anchor_lobes(lambda e: BlinnPhongTarget(0.0, KS, e), [m_anchor], wi, grid),
                               KD_BASE, True, seed))
    # polyjet_anisotropic[nu, nv, alpha]
    side = round(math.sqrt(MIX["polyjet_anisotropic"] * scale / n_alpha))
    nu = _axis(1.0, 1000.0, side)
    e_anchor = _axis(1.0, 1000.0, max(anchors // 2, 3))
    out.append(SyntheticFamily("polyjet_anisotropic", "polyjet", (("nu", nu), ("nv", nu.copy()), ("alpha", ALPHA)), wa,
                               (e_anchor, e_anchor),
                               _anchor_lobes(lambda a, b: AshikhminShirleyTarget(0.0, KS, a, b), [e_anchor, e_anchor], wa,
                                             grid), KD_BASE, True, seed + 1))
    # dlp_noise[A, B]: one roughness axis drives the lobe
    side_a = max(round(math.sqrt(MIX["dlp_noise"] * scale * 7 / 5)), 2)
    side_b = max(round(MIX["dlp_noise"] * scale / side_a), 2)
    a_ax, b_ax = np.linspace(0.25, 3.0, side_a), np.linspace(16.0, 64.0, side_b)
    r_anchor = _axis(0.02, 0.5, anchors)
    out.append(SyntheticFamily("dlp_noise", "dlp", (("A", a_ax), ("B", b_ax)), wi, (r_anchor,),
                               _anchor_lobes(lambda r: MicrofacetTarget.isotropic("beckmann", 0.0, 0.85, r), [r_anchor], wi,
                                             grid), KD_DLP, False, seed + 2,
                               lambda v: (float(np.clip(0.08 * v[0] * (1.0 + v[1] / 64.0), 0.02, 0.5)),)))
    # dlp_sinusoid[lambda_u, lambda_v] and dlp_ridges[pitch, inclination]: anisotropic microfacets
    side = max(round(math.sqrt(MIX["dlp_sinusoid"] * scale)), 2)
    ra = _axis(0.02, 0.5, max(anchors // 2, 3))
    lam = _axis(50.0, 400.0, side)
    out.append(SyntheticFamily("dlp_sinusoid", "dlp", (("lambda_u_um", lam), ("lambda_v_um", lam.copy())), wa, (ra, ra),
                               _anchor_lobes(lambda u, v: MicrofacetTarget("beckmann", 0.0, 0.85, u, v), [ra, ra], wa, grid),
                               KD_DLP, False, seed + 3, lambda v: tuple(float(np.clip(6.0 / x, 0.02, 0.5)) for x in v)))
    pitch, incl = np.linspace(30.0, 90.0, side), np.linspace(5.0, 20.0, side)
    out.append(SyntheticFamily("dlp_ridges", "dlp", (("pitch_um", pitch), ("inclination_deg", incl)), wa, (ra, ra),
                               _anchor_lobes(lambda u, v: MicrofacetTarget("ggx", 0.0, 0.85, u, v), [ra, ra], wa, grid),
                               KD_DLP, False, seed + 4,
                               lambda v: (float(np.clip(math.tan(math.radians(v[1])), 0.02, 0.5)),
                                          float(np.clip(20.0 / v[0], 0.02, 0.5)))))
    return out


def synthetic_gamut(n_tables: int, bins: int = 64, seed: int = 0, folder: str | Path | None = None) -> Gamut:
    """A :class:`Gamut` of about ``n_tables`` synthetic tables; memory-mapped float32 files in ``folder`` if given."""
    fams = synthetic_families(n_tables, bins, seed)
    grid = HemisphereGrid(bins)
    out = []
    for f in fams:
        shape = (*f.shape, len(f.wi), grid.size)
        if folder is None:
            tables = np.empty(shape, np.float32)
        else:
            tables = np.lib.format.open_memmap(Path(folder) / f"{f.name}.npy", mode="w+", dtype=np.float32, shape=shape)
        f.fill(tables)
        if folder is not None:
            tables.flush()
            tables = np.load(Path(folder) / f"{f.name}.npy", mmap_mode="r")
        profile = "polyjet-black" if f.printer == "polyjet" else "dlp"
        out.append(FamilyTables(f.name, f.printer, profile, f.axes, tables, f.wi))
    return Gamut(tuple(out), grid)
