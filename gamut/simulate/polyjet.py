"""The effective BRDF of a PolyJet dome lattice, simulated and by the paper's Eq. 1 (DESIGN section 4.2).

:func:`simulate_domes` builds the dome for an NDF, tiles it on the
hexagonal lattice at density ``alpha`` over the base, optionally
stair-steps it at the profile's layer thickness, and simulates the tile
with every shadowing and inter-reflection (:func:`simulate_brdf`). Beside it,
:func:`eq1_table` evaluates Rouiller et al.'s Eq. 1,

    f_eff(wi, wo) = (1 - alpha) f_b(wi, wo) + alpha f_micro(wi, wo),

with ``f_micro`` the dome's own microfacet BRDF per unit footprint area,
``f_micro cos theta_o = sum_j A_j (n_j.wi)+ (n_j.wo)+ f_s(n_j; wi, wo) / (A_fp cos theta_i)``
(facets ``j`` of area ``A_j`` and normal ``n_j``; a convex dome has no
self-occlusion besides facets facing away), i.e. with no shadowing of the
base by the domes and no light bounced between them. ``f_micro`` is
evaluated on the dome's actual facets, so the difference between the two
tables isolates what Eq. 1 neglects, not the NDF sampling. Eq. 1 is
estimated by Monte Carlo with the simulator's own material sampling
(:func:`gamut.simulate.kernel.sample_on_normals`): a facet is drawn in
proportion to ``A_j (n_j.wi)+``, the base in proportion to ``1 - alpha``.
Light that Eq. 1 sends below the horizon (steep facets) is lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamut.dome.build import Dome, build_dome
from gamut.ndf import NDF
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.geometry import check_alpha, dome_lattice_tile
from gamut.simulate.gonio import DEFAULT_SPLITS, Progress, simulate_brdf, stream_seed, variance
from gamut.simulate.materials import Material
from gamut.simulate.table import BRDFTable, relative_l1


@dataclass(frozen=True)
class DomeBRDF:
    """A simulated dome-lattice table with its Eq. 1 counterpart.

    Attributes
    ----------
    table : BRDFTable
        The simulation of the tiled geometry.
    eq1 : BRDFTable
        The paper's Eq. 1 on the same bins.
    dome : Dome
    eq1_difference : (n_wi,) float [dimensionless]
        ``sum_k |f_sim - f_eq1| Omega_perp_k / sum_k f_sim Omega_perp_k`` per
        incidence (relative L1 weighted by projected solid angle, i.e. by power);
        NaN when Eq. 1 was not asked for.
    """

    table: BRDFTable
    eq1: BRDFTable
    dome: Dome
    eq1_difference: FloatArray


def eq1_table(dome: Dome, alpha: float, dome_material: Material, base_material: Material, wi_dir: FloatArray, *,
              paths: int = 1_000_000, seed: int = 0, grid: HemisphereGrid | None = None) -> BRDFTable:
    """Rouiller et al. 2013, Eq. 1, for ``dome`` at density ``alpha`` (see the module notes)."""
    from gamut.simulate.kernel import sample_on_normals

    check_alpha(alpha)
    grid = grid or HemisphereGrid()
    keep = dome.areas > 0.0
    normals, areas = dome.normals[keep], dome.areas[keep]
    table = np.stack([base_material.parameter_vector(), dome_material.parameter_vector()])
    wi = np.atleast_2d(wi_dir)
    brdf = np.zeros((len(wi), grid.size))
    stderr = np.zeros_like(brdf)
    for i, w in enumerate(wi):
        lit = areas * np.clip(normals @ w, 0.0, None)
        s = lit.sum() / (dome.footprint_area_mm2 * w[2])
        mass = 1.0 - alpha + alpha * s
        rng = np.random.default_rng(stream_seed(seed, 1000 + i))
        on_dome = rng.random(paths) < alpha * s / mass
        facet = np.searchsorted(np.cumsum(lit) / lit.sum(), rng.random(int(on_dome.sum())), side="right")
        nrm = np.tile([0.0, 0.0, 1.0], (paths, 1))
        nrm[on_dome] = normals[np.minimum(facet, len(normals) - 1)]
        wo, weight = sample_on_normals(nrm, on_dome.astype(np.uint32), table, w, stream_seed(seed, 2000 + i), 0)
        weight = weight * mass
        k = grid.bin_index(wo)
        up = (k >= 0) & (weight > 0.0)
        s1 = np.bincount(k[up], weight[up], minlength=grid.size)
        s2 = np.bincount(k[up], weight[up] ** 2, minlength=grid.size)
        p = s1 / paths
        brdf[i] = p / grid.projected_solid_angle
        stderr[i] = np.sqrt(variance(s2 / paths, p) / (paths - 1)) / grid.projected_solid_angle
    return BRDFTable(brdf, stderr, wi, grid, {"model": "Rouiller2013 Eq. 1", "alpha": float(alpha), "paths": paths, "seed": seed})


def simulate_domes(
    ndf: NDF, alpha: float, dome_material: Material, base_material: Material, wi_dir: FloatArray, *,
    facets: int = 1000, radius_mm: float = 2.0, layer_mm: float | None = None, paths: int = 1_000_000, seed: int = 0,
    grid: HemisphereGrid | None = None, eq1: bool = True, progress: Progress | None = None, dome: Dome | None = None,
    splits: int = DEFAULT_SPLITS,
) -> DomeBRDF:
    """Simulate the dome lattice for ``ndf`` at density ``alpha`` (and Eq. 1 beside it).

    Parameters
    ----------
    ndf : NDF
        The domes' target normal distribution.
    alpha : float
        Dome density (covered fraction), in (0, 0.9069].
    dome_material, base_material : Material
        f_s and f_b.
    wi_dir : (n_wi, 3) float
        Incidences (see :func:`~gamut.simulate.gonio.incidence_directions`).
    facets : int
        Facets per dome.
    radius_mm : float [mm]
        Dome footprint radius.
    layer_mm : float, optional [mm]
        Stair-step the domes at this layer thickness (None: smooth facets).
    paths, seed, grid, progress, splits
        As :func:`~gamut.simulate.gonio.simulate_brdf`.
    eq1 : bool
        Also evaluate Eq. 1 (with as many paths).
    dome : Dome, optional
        A dome already built for ``ndf`` (skips building it).
    """
    check_alpha(alpha)
    dome = dome or build_dome(ndf, facets, radius_mm, seed=seed)
    tile = dome_lattice_tile(dome, alpha, dome_material, base_material, layer_mm=layer_mm)
    table = simulate_brdf(tile, wi_dir, paths=paths, seed=seed, grid=grid, progress=progress, splits=splits)
    grid = table.grid
    if eq1:
        e = eq1_table(dome, alpha, dome_material, base_material, table.wi_dir, paths=paths, seed=seed, grid=grid)
    else:
        e = BRDFTable(np.full_like(table.brdf, np.nan), np.full_like(table.brdf, np.nan), table.wi_dir, grid, {})
    w = grid.projected_solid_angle
    diff = np.array([relative_l1(e.brdf[i], table.brdf[i], w) for i in range(len(table.wi_dir))])
    if eq1:
        table = table.with_attrs(eq1_relative_l1=diff.tolist(), eq1_albedo=e.albedo().tolist())
    return DomeBRDF(table, e, dome, diff)
