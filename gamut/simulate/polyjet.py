"""The effective BRDF of a PolyJet dome lattice, simulated and by the paper's Eq. 1 (DESIGN section 4.2).

:func:`simulate_domes` builds the dome for an NDF, tiles it on the
hexagonal lattice at density ``alpha`` over the base, optionally
stair-steps it at the profile's layer thickness, and simulates the tile
with every shadowing and inter-reflection (:func:`simulate_brdf`). Beside it,
:func:`eq1_table` evaluates Rouiller et al.'s Eq. 1 [Rouiller2013]_,

    f_eff(wi, wo) = (1 - alpha) f_b(wi, wo) + alpha f_micro(wi, wo),

with ``f_micro`` the dome's own microfacet BRDF per unit footprint area,
``f_micro cos theta_o = sum_j A_j (n_j.wi)+ (n_j.wo)+ f_s(n_j; wi, wo) / (A_fp cos theta_i)``
(facets ``j`` of area ``A_j`` and normal ``n_j``; a convex dome has no
self-occlusion besides facets facing away), i.e. with no shadowing of the
base by the domes and no light bounced between them. ``f_micro`` is
evaluated on the dome's actual facets, so the difference between the two
tables isolates what Eq. 1 neglects, not the NDF sampling. Eq. 1 is
integrated deterministically over each bin (``sub x sub`` equal-area
sub-cells, the same rule as :func:`gamut.simulate.reference.analytic_table`;
the delta parts of each facet land in the bin of its mirror direction), so
it carries no Monte Carlo noise. Light that Eq. 1 sends below the horizon
(steep facets) is lost. For clear domes Eq. 1's ``f_s`` is the coat model of
the dome's index over the base's albedo
(:func:`gamut.simulate.materials.coat_equivalent`): what a flat sheet of the
clear material over the base would measure.

The difference. :func:`model_difference` compares a simulated table with
Eq. 1 as the power-weighted relative L1 ``sum_k |f_sim - f_eq1| Omega_perp_k /
sum_k f_sim Omega_perp_k``. Measured on a noisy ``f_sim`` this contains the
noise: ``E|d + e| > |d|`` for a bin difference ``d`` and noise ``e`` (pure
noise alone gives ``sqrt(2 / pi) sum_k sigma_k Omega_perp_k / sum_k f_sim
Omega_perp_k``, :attr:`ModelDifference.noise`), so it falls as paths grow.
The model difference is estimated with the noise removed by bootstrap
bias correction [Efron1993]_ of each bin's ``|x|`` (``x = f_sim - f_eq1``,
``sigma`` its standard error, the noise taken Gaussian). With
``G_s(x) = E|x + s z| = |x| (1 - 2 Phi(-|x| / s)) + 2 s phi(x / s)``, the
first correction is ``h_1 = 2 |x| - G_sigma(x)`` and the second (the
correction applied to ``h_1``) ``h_2 = 4 |x| - 4 G_sigma(x) + G_{sqrt2 sigma}(x)``;
their biases have opposite signs over most of the range, and their mean

``|d| ~ 3 |x| - 2.5 G_sigma(x) + 0.5 G_{sqrt2 sigma}(x)``

is what :func:`model_difference` sums.

Notes
-----
The corrected estimate is not exactly unbiased (no estimator of ``|d|``
from one Gaussian observation is): its bias per bin lies between ``-0.20
sigma`` (``|d|`` near ``sigma``) and ``+0.26 sigma`` (``d = 0``), against
``0 .. +0.80 sigma`` for the plain ``|x|`` (``h_1``: ``-0.09 .. +0.47``,
``h_2``: ``-0.32 .. +0.06``), and its spread is at most ``1.2 sigma``
(both computed by simulation of the Gaussian). :attr:`ModelDifference.bias_bound`
reports ``0.26 sum_k sigma_k Omega_perp_k / sum_k f_sim Omega_perp_k``
beside the statistical standard error. On mirror domes (m = 10, 300 facets)
at alpha = 0.9 over a Lambertian base of albedo 0.5, 32 x 32 bins, the plain
L1 was 0.120 and 0.104 at 1e5 and 1e6 paths (normal incidence), the
corrected one 0.098 and 0.095 (standard errors 0.003 and 0.001).

References
----------
.. [Efron1993] B. Efron, R. J. Tibshirani, "An Introduction to the Bootstrap",
   Chapman & Hall 1993, section 10.6 (bias correction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erfc

from gamut.dome.build import Dome, build_dome
from gamut.ndf import NDF
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.geometry import check_alpha, dome_lattice_tile
from gamut.simulate.gonio import DEFAULT_SPLITS, Progress, simulate_brdf
from gamut.simulate.materials import Material, coat_equivalent
from gamut.simulate.reference import analytic_table
from gamut.simulate.table import BRDFTable, relative_l1

#: the largest bias of the corrected |x| per bin, in units of sigma (at d = 0; module notes)
BIAS_PER_SIGMA = 0.26
#: the largest spread of the corrected |x| per bin, in units of sigma (module notes)
SPREAD_PER_SIGMA = 1.2


@dataclass(frozen=True)
class ModelDifference:
    """Relative L1 between a simulated table and a deterministic reference, per incidence [dimensionless].

    Attributes
    ----------
    raw : (n_wi,) float
        ``sum_k |x_k| Omega_perp_k / sum_k f_sim Omega_perp_k`` as measured (noise included).
    corrected : (n_wi,) float
        The same with the noise removed (bootstrap bias correction per bin; module notes).
    stderr : (n_wi,) float
        Statistical standard error of ``corrected``:
        ``1.2 sqrt(sum_k (sigma_k Omega_perp_k)^2) / sum_k f_sim Omega_perp_k`` (:data:`SPREAD_PER_SIGMA`).
    noise : (n_wi,) float
        The expected relative L1 of pure noise, ``sqrt(2 / pi) sum_k sigma_k Omega_perp_k / sum_k f_sim Omega_perp_k``.
    bias_bound : (n_wi,) float
        Largest remaining bias of ``corrected`` (:data:`BIAS_PER_SIGMA` of the noise's ``sum_k sigma_k Omega_perp_k``).
    """

    raw: FloatArray
    corrected: FloatArray
    stderr: FloatArray
    noise: FloatArray
    bias_bound: FloatArray


def _expected_abs(x: FloatArray, sigma: FloatArray) -> FloatArray:
    """``E|x + sigma z|`` for standard normal ``z`` (``|x|`` where ``sigma = 0``)."""
    a = np.abs(x)
    noisy = sigma > 0.0
    s = np.where(noisy, sigma, 1.0)
    u = np.where(noisy, a / s, 0.0)
    g = a * (1.0 - erfc(u / np.sqrt(2.0))) + 2.0 * s * np.exp(-0.5 * np.minimum(u * u, 1400.0)) / np.sqrt(2.0 * np.pi)
    return np.asarray(np.where(noisy, g, a))


def model_difference(sim: BRDFTable, ref: BRDFTable) -> ModelDifference:
    """Compare ``sim`` (noisy, with ``brdf_stderr``) with ``ref`` on the same bins; see the module notes.

    ``ref``'s own standard errors (0 for a deterministic table) add in quadrature.
    """
    w = sim.grid.projected_solid_angle
    x = sim.brdf - ref.brdf
    sigma = np.hypot(sim.brdf_stderr, np.nan_to_num(ref.brdf_stderr))
    norm = np.sum(sim.brdf * w, axis=1)
    raw = np.sum(np.abs(x) * w, axis=1) / norm
    h = 3.0 * np.abs(x) - 2.5 * _expected_abs(x, sigma) + 0.5 * _expected_abs(x, np.sqrt(2.0) * sigma)
    corrected = np.sum(h * w, axis=1) / norm
    noise_sum = np.sum(sigma * w, axis=1) / norm
    stderr = SPREAD_PER_SIGMA * np.sqrt(np.sum((sigma * w) ** 2, axis=1)) / norm
    return ModelDifference(raw, corrected, stderr, np.sqrt(2.0 / np.pi) * noise_sum, BIAS_PER_SIGMA * noise_sum)


@dataclass(frozen=True)
class DomeBRDF:
    """A simulated dome-lattice table with its Eq. 1 counterpart.

    Attributes
    ----------
    table : BRDFTable
        The simulation of the tiled geometry.
    eq1 : BRDFTable
        The paper's Eq. 1 on the same bins (deterministic; standard errors 0).
    dome : Dome
    eq1_difference : (n_wi,) float [dimensionless]
        ``sum_k |f_sim - f_eq1| Omega_perp_k / sum_k f_sim Omega_perp_k`` per
        incidence (relative L1 weighted by projected solid angle, i.e. by power),
        as measured (the simulation's noise included); NaN when Eq. 1 was not asked for.
    eq1_model : ModelDifference or None
        The same with the noise removed, its standard error and the noise's
        own share (:func:`model_difference`); None when Eq. 1 was not asked for.
    """

    table: BRDFTable
    eq1: BRDFTable
    dome: Dome
    eq1_difference: FloatArray
    eq1_model: ModelDifference | None = None


def _facet_table(dome_material: Material, wi: FloatArray, normals: FloatArray, lit: FloatArray, grid: HemisphereGrid,
                 sub: int, chunk: int = 32) -> FloatArray:
    """``f_micro`` bin-averaged (n_wo,) [1/sr] for one incidence: ``lit_j = A_j (n_j.wi)+ / (A_fp cos theta_i)``."""
    wo = grid.subcell_directions(sub).reshape(-1, 3)
    cos_o = wo[:, 2]
    h = wo + wi
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    cos_d = h @ wi
    on = np.flatnonzero(lit > 0.0)
    fcos = np.zeros(len(wo))
    for j0 in range(0, len(on), chunk):
        j = on[j0:j0 + chunk]
        n = normals[j]
        ci = (n @ wi)[:, None]
        co = n @ wo.T
        ch = n @ h.T
        f = dome_material.eval_cos(np.broadcast_to(ci, co.shape), co, ch, np.broadcast_to(cos_d, co.shape))
        fcos += np.sum(lit[j, None] * np.maximum(co, 0.0) * f, axis=0)
    f_micro = (fcos / cos_o).reshape(grid.size, sub * sub)
    row = grid.bin_average(f_micro, sub)
    # the delta parts: each lit facet's mirror direction
    ci = normals[on] @ wi
    r = 2.0 * ci[:, None] * normals[on] - wi
    k = grid.bin_index(r)
    up = k >= 0
    power = lit[on] * dome_material.delta_reflectance(ci)
    row += np.bincount(k[up], power[up], minlength=grid.size) / grid.projected_solid_angle
    return np.asarray(row)


def eq1_table(dome: Dome, alpha: float, dome_material: Material, base_material: Material, wi_dir: FloatArray, *,
              grid: HemisphereGrid | None = None, sub: int = 4) -> BRDFTable:
    """Rouiller et al. 2013, Eq. 1, for ``dome`` at density ``alpha``, integrated over the bins (see the module notes).

    Parameters
    ----------
    dome : Dome
    alpha : float
        Dome density, in (0, 0.9069].
    dome_material, base_material : Material
        f_s and f_b (a clear ``dome_material`` is replaced by its coat model over ``base_material``).
    wi_dir : (n_wi, 3) float
        Unit incidences.
    grid : HemisphereGrid, optional
    sub : int
        Sub-cells per bin side of the quadrature.
    """
    check_alpha(alpha)
    grid = grid or HemisphereGrid()
    if dome_material.clear:
        dome_material = coat_equivalent(dome_material, base_material)
    keep = dome.areas > 0.0
    normals, areas = dome.normals[keep], dome.areas[keep]
    wi = np.atleast_2d(np.asarray(wi_dir, float))
    base = analytic_table(base_material, wi, grid, sub)
    brdf = np.zeros((len(wi), grid.size))
    for i, w in enumerate(wi):
        lit = areas * np.clip(normals @ w, 0.0, None) / (dome.footprint_area_mm2 * w[2])
        brdf[i] = (1.0 - alpha) * base[i] + alpha * _facet_table(dome_material, w, normals, lit, grid, sub)
    attrs = {"model": "Rouiller2013 Eq. 1", "alpha": float(alpha), "quadrature": f"{sub} x {sub} sub-cells per bin",
             "dome_material": dome_material.to_dict()}
    return BRDFTable(brdf, np.zeros_like(brdf), wi, grid, attrs)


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
        Also evaluate Eq. 1 (deterministic, :func:`eq1_table`) and the difference (:func:`model_difference`).
    dome : Dome, optional
        A dome already built for ``ndf`` (skips building it).
    """
    check_alpha(alpha)
    dome = dome or build_dome(ndf, facets, radius_mm, seed=seed)
    tile = dome_lattice_tile(dome, alpha, dome_material, base_material, layer_mm=layer_mm)
    table = simulate_brdf(tile, wi_dir, paths=paths, seed=seed, grid=grid, progress=progress, splits=splits)
    grid = table.grid
    model = None
    if eq1:
        e = eq1_table(dome, alpha, dome_material, base_material, table.wi_dir, grid=grid)
    else:
        e = BRDFTable(np.full_like(table.brdf, np.nan), np.full_like(table.brdf, np.nan), table.wi_dir, grid, {})
    w = grid.projected_solid_angle
    diff = np.array([relative_l1(e.brdf[i], table.brdf[i], w) for i in range(len(table.wi_dir))])
    if eq1:
        model = model_difference(table, e)
        table = table.with_attrs(
            eq1_relative_l1=diff.tolist(), eq1_albedo=e.albedo().tolist(), eq1_model_l1=model.corrected.tolist(),
            eq1_model_l1_stderr=model.stderr.tolist(), eq1_model_l1_bias_bound=model.bias_bound.tolist(),
            eq1_noise_l1=model.noise.tolist())
    return DomeBRDF(table, e, dome, diff, model)
