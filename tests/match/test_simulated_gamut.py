"""The matcher on a simulated gamut: entries come back as themselves, alpha is solved, indexes agree, limits hold.

:mod:`tests.match.test_gamut` checks the matcher on analytic tables, where Eq. 1 holds exactly. Here the
gamut is a real one: a sweep run through the CLI (``gamut sweep run``, one embedded Dask worker, Mitsuba
path-traced tables, seeded so every run writes the same bytes) and read back with
:func:`api.gamut_store.load_gamut`, as the API serves it. The sweep (:data:`SPEC`, about 10 s on two cores)
covers every family of both printers on a 16 x 16 grid at 0 and 40 degrees of incidence (and azimuths 0 and
90 for the anisotropic families), 40 000 paths per incidence:

* ``polyjet_isotropic[m = 10, 300; alpha = 0.3, 0.6, 0.9069]`` and
  ``polyjet_anisotropic[nu = 5, 50; nv = 50; alpha = 0.3, 0.6, 0.9069]``,
* ``dlp_noise[A = 0.5, 2; B = 16, 32]`` (every table with the printer's ground noise),
  ``dlp_sinusoid[lambda_u, lambda_v = 60, 240 um]``,
  ``dlp_ridges[pitch = 40, 80 um; inclination = 5, 15 deg]``: 24 tables.

What is tested, with both metrics:

1. A target whose bin averages are a stored table (a piecewise-constant :class:`FunctionTarget`; its
   :func:`target_table` is checked to reproduce the table first) comes back top-1 as that family and
   entry, error ~0, no limit; a table mixed ``(1 - s, s)`` between two alpha sweep points comes back at
   ``alpha = a_j + s (a_{j+1} - a_j)``, bracketed by those two points.
2. :class:`ExactIndex` is the brute-force top k on the real features; :class:`HNSWIndex` recalls it (>= 0.99
   at k = 10) for queries perturbed by the tables' own Monte Carlo standard errors, and both return an
   un-noised entry first; the matcher's reduced search ranks the entries as the exact search does.
3. Physics of the simulated entries: directional albedo in (0, 1], bins >= 0, both within the stored
   standard errors; a near-mirror target is explained as too specular and a near-black one as too dark, on
   each printer whose whole gamut it lies beyond (checked from the tables first).
"""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import pytest
import yaml

from api.gamut_store import load_gamut
from gamut.match.density import ALPHA_TOL
from gamut.match.gamut import FamilyTables, Gamut, Matcher
from gamut.match.hnsw import MIN_CANDIDATES, HNSWIndex, available
from gamut.match.index import ExactIndex
from gamut.match.limits import MARGIN
from gamut.match.metrics import distance, feature_map
from gamut.match.quadrature import target_table
from gamut.match.targets import BlinnPhongTarget, FunctionTarget, MicrofacetTarget, Target
from gamut.simulate import HemisphereGrid
from gamut.simulate.materials import blinn_phong_albedo
from tests.workers.conftest import cli_env, run_cli
from workers.spec import FAMILIES

needs_hnsw = pytest.mark.skipif(not available(), reason="hnswlib is not installed (pip install 'gamut[server]')")

SPEC = {
    "name": "simulated-gamut",
    "seed": 11,
    "incidence_deg": [0, 40],
    "azimuth_deg": [0, 90],
    "paths": 40000,
    "bins": 16,
    "dome": {"facets": 80},
    "dlp": {"size_mm": [0.4, 0.4]},
    "families": {
        "polyjet_isotropic": {"m": [10, 300], "alpha": [0.3, 0.6, 0.9069], "shard": {"alpha": 3}},
        "polyjet_anisotropic": {"nu": [5, 50], "nv": [50], "alpha": [0.3, 0.6, 0.9069], "shard": {"alpha": 3}},
        "dlp_noise": {"A": [0.5, 2.0], "B": [16, 32], "shard": {"B": 2}},
        "dlp_sinusoid": {"lambda_u_um": [60, 240], "lambda_v_um": [60, 240], "shard": {"lambda_v_um": 2}},
        "dlp_ridges": {"pitch_um": [40, 80], "inclination_deg": [5, 15], "shard": {"inclination_deg": 2}},
    },
}
FAMILY_NAMES = tuple(SPEC["families"])
TABLES = 24
METRICS = ("log", "cuberoot")
#: an entry's target reproduces it in float64 rounding, up to the bins the simulation put below 0 (a target clips them)
REPRODUCTION = 1e-12
#: largest magnitude of a stored bin below 0 [1/sr]: float32 rounding of an unbiased estimate of an empty bin
ROUNDING = 1e-8
#: standard errors of slack for the albedo and bin bounds
SIGMAS = 5.0


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Gamut:
    """The gamut of :data:`SPEC`, swept through the CLI and read back with its standard errors."""
    d = tmp_path_factory.mktemp("simulated_gamut")
    spec = d / "spec.yaml"
    spec.write_text(yaml.safe_dump(SPEC), encoding="utf-8")
    store = d / "gamut.zarr"
    r = run_cli("sweep", "run", str(spec), "--store", str(store), "--db", f"sqlite:///{d / 'catalog.db'}", "--workers", "1",
                env=cli_env())
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert (report["status"], report["tables_computed"], report["failed"]) == ("completed", TABLES, [])
    gamut = load_gamut(str(store), with_stderr=True)
    assert tuple(f.family for f in gamut.families) == FAMILY_NAMES
    summary = gamut.summary()
    assert (summary["tables"], summary["missing"]) == (TABLES, 0)
    assert all(f.stderr is not None for f in gamut.families)
    return gamut


@pytest.fixture(scope="module")
def matcher(simulated: Gamut) -> Callable[..., Matcher]:
    """``matcher(metric, index="auto")``: one Matcher per (metric, index), built once."""
    built: dict[tuple[str, str], Matcher] = {}

    def get(metric: str, index: str = "auto") -> Matcher:
        if (metric, index) not in built:
            built[(metric, index)] = Matcher(simulated, metric, index=index)
        return built[(metric, index)]

    return get


def entry_target(fam: FamilyTables, table: np.ndarray, grid: HemisphereGrid) -> FunctionTarget:
    """The BRDF that is ``table[i, k]`` over exit bin ``k`` at the family's incidence ``i``: its bin averages are ``table``.

    An isotropic family's row is picked by the polar angle of ``wi`` and ``wo`` is turned about the normal by
    ``-phi_i`` (so the target is defined at any incidence, e.g. the anisotropic families' azimuth 90); an
    anisotropic family's row is its incidence nearest ``wi``.
    """
    t = np.asarray(table, float)
    wi_dir = fam.wi_dir
    isotropic = not FAMILIES[fam.family].anisotropic

    def f(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        wi, wo = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
        if isotropic:
            phi = np.arctan2(wi[..., 1], wi[..., 0])
            c, s = np.cos(phi), np.sin(phi)
            wo = np.stack([c * wo[..., 0] + s * wo[..., 1], c * wo[..., 1] - s * wo[..., 0], wo[..., 2]], axis=-1)
            row = np.argmin(np.abs(wi[..., 2, None] - wi_dir[:, 2]), axis=-1)
        else:
            row = np.argmax(wi @ wi_dir.T, axis=-1)
        k = grid.bin_index(wo)
        return np.where(k >= 0, t[row, np.maximum(k, 0)], 0.0)

    return FunctionTarget(f)


def checked_target(fam: FamilyTables, table: np.ndarray, grid: HemisphereGrid) -> FunctionTarget:
    """:func:`entry_target`, after checking that :func:`target_table` gives ``table`` back (negative bins as 0)."""
    target = entry_target(fam, table, grid)
    np.testing.assert_allclose(target_table(target, fam.wi_dir, grid), np.maximum(np.asarray(table, float), 0.0),
                               rtol=REPRODUCTION, atol=REPRODUCTION)
    return target


def positions(fam: FamilyTables) -> list[tuple[int, ...]]:
    return [tuple(int(i) for i in p) for p in np.ndindex(fam.shape)]


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_an_entry_comes_back_as_itself(simulated, matcher, family, metric):
    grid, fam = simulated.grid, simulated.family(family)
    for pos in positions(fam):
        table = np.asarray(fam.tables[pos], float)
        target = checked_target(fam, table, grid)
        own = distance(table, target_table(target, fam.wi_dir, grid), fam.wi_dir, grid, metric)
        results = matcher(metric).match(target, printer="any", k=3)
        best, want = results[0], fam.params(pos)
        where = f"{family}{pos} ({metric})"
        assert (best.rank, best.family, best.printer, best.profile) == (1, family, fam.printer, fam.profile), where
        assert set(best.params) == set(want), where
        for name, value in want.items():
            if name in fam.continuous_axes:  # solved: a sweep point comes back as itself (it wins ties with segments)
                assert best.params[name] == value, (where, name, best.params[name])
                assert best.grid_neighbours[name] == (value, value), (where, best.grid_neighbours)
            else:
                assert best.params[name] == value and type(best.params[name]) is type(value), (where, name)
        # error ~0: no worse than the entry itself (only the clipped sub-zero bins differ), far below any other setting
        assert best.error <= own + 1e-12 and best.error < 1e-4, (where, best.error, own)
        assert len(results) == 3 and results[1].error > 1e-3, (where, [m.error for m in results])
        np.testing.assert_allclose(best.table, table, rtol=1e-5, atol=1e-7, err_msg=where)
        assert best.limits == [], (where, best.limits)  # limits module: a gamut's own table gets no reason


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("family", [f for f in FAMILY_NAMES if "alpha" in SPEC["families"][f]])
@pytest.mark.parametrize("s", [0.3, 0.75])
def test_alpha_between_sweep_points_is_solved(simulated, matcher, family, metric, s):
    """A table mixed (1 - s, s) between alpha_j and alpha_j+1 is the matcher's own interpolation: alpha comes back."""
    grid, fam = simulated.grid, simulated.family(family)
    ax = fam.axis_names.index("alpha")
    alphas = fam.axes[ax][1]
    assert len(alphas) >= 3
    for pos in positions(fam):
        j = pos[ax]
        if j + 1 == len(alphas):
            continue
        upper = tuple(j + 1 if a == ax else p for a, p in enumerate(pos))
        mixed = (1.0 - s) * np.asarray(fam.tables[pos], float) + s * np.asarray(fam.tables[upper], float)
        target = checked_target(fam, mixed, grid)
        (best,) = matcher(metric).match(target, printer="any", k=1)
        where = f"{family}{pos} s={s} ({metric})"
        assert best.family == family, where
        want = fam.params(pos)
        assert {n: v for n, v in best.params.items() if n != "alpha"} == {n: v for n, v in want.items() if n != "alpha"}, where
        expected = alphas[j] + s * (alphas[j + 1] - alphas[j])
        assert abs(best.params["alpha"] - expected) < alphas[j + 1] - alphas[j], where  # within the sweep spacing...
        assert best.params["alpha"] == pytest.approx(expected, abs=ALPHA_TOL), where  # ...and in fact where it was mixed
        assert best.grid_neighbours == {"alpha": (alphas[j], alphas[j + 1])}, where
        assert best.error < 1e-6, (where, best.error)  # the float32 arithmetic of the store's tables: ~3e-8
        np.testing.assert_allclose(best.table, mixed, rtol=1e-5, atol=1e-7, err_msg=where)


# -- 2. indexes over the real features


def complete_features(fam: FamilyTables, grid: HemisphereGrid, metric: str) -> tuple[np.ndarray, ...]:
    """Features, ids (flat positions), tables and standard errors of the family's complete tables, as the Matcher indexes them."""
    ids = np.flatnonzero(fam.complete.ravel()).astype(np.int64)
    tables = fam.tables.reshape(-1, *fam.tables.shape[-2:])[ids].astype(float)
    stderr = fam.stderr.reshape(-1, *fam.tables.shape[-2:])[ids].astype(float)
    return feature_map(tables, fam.wi_dir, grid, metric), ids, tables, stderr


def alpha_continuum(fam: FamilyTables, points: int = 40) -> np.ndarray:
    """Tables interpolated strictly inside every alpha segment of every dome group: settings the printer realises too."""
    ax = fam.axis_names.index("alpha")
    t = np.moveaxis(np.asarray(fam.tables, float), ax, -3).reshape(-1, fam.shape[ax], *fam.tables.shape[-2:])
    s = np.linspace(0.0, 1.0, points + 1)[1:-1, None, None]
    return np.concatenate([(1.0 - s) * group[j] + s * group[j + 1] for group in t for j in range(len(group) - 1)])


def index_set(gamut: Gamut, which: str, metric: str) -> tuple[np.ndarray, ...]:
    """Points (features, ids) and the entries to query (their features, ids, noisy copies' features).

    ``which`` is a family (its complete tables, as the Matcher indexes it), or ``"wi"`` / ``"wi_aniso"``: every
    family simulated at those incidences, pooled, with each dome family's alpha continuum added, so the set holds
    more than the graph's :data:`MIN_CANDIDATES` and HNSW has to navigate.
    """
    grid = gamut.grid
    rng = np.random.default_rng(2018)
    if which in FAMILY_NAMES:
        fams = [gamut.family(which)]
    else:
        fams = [f for f in gamut.families if FAMILIES[f.family].anisotropic == (which == "wi_aniso")]
    wi_dir = fams[0].wi_dir
    assert all(np.array_equal(f.wi_dir, wi_dir) for f in fams)
    parts = [complete_features(f, grid, metric) for f in fams]
    entries = np.concatenate([p[0] for p in parts])
    tables = np.concatenate([p[2] for p in parts])
    stderr = np.concatenate([p[3] for p in parts])
    if which in FAMILY_NAMES:
        points, ids = entries, parts[0][1]
    else:
        extra = [feature_map(alpha_continuum(f), wi_dir, grid, metric) for f in fams if "alpha" in f.axis_names]
        points = np.concatenate([entries, *extra])
        ids = rng.permutation(len(points)).astype(np.int64) * 3 + 11  # ids unrelated to the order of the points
    noisy = np.concatenate([tables + rng.standard_normal(tables.shape) * stderr for _ in range(5)])
    return points, ids, entries, ids[:len(entries)], feature_map(noisy, wi_dir, grid, metric)


@needs_hnsw
@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("which", [*FAMILY_NAMES, "wi", "wi_aniso"])
def test_hnsw_recalls_the_exact_neighbours_of_noisy_entries(simulated, which, metric):
    points, ids, entries, entry_ids, queries = index_set(simulated, which, metric)
    k = min(10, len(points))
    exact, hnsw = ExactIndex(points, ids), HNSWIndex(points, ids)
    if which not in FAMILY_NAMES:  # the pooled sets: the graph is asked for fewer candidates than it holds
        assert len(points) > max(MIN_CANDIDATES, hnsw.oversample * k)
    found, dist = exact.search(queries, k)
    brute = np.stack([np.linalg.norm(points - q, axis=1) for q in queries])
    order = np.lexsort((np.broadcast_to(ids, brute.shape), brute), axis=1)[:, :k]
    np.testing.assert_array_equal(found, ids[order])  # the exact index is the brute-force top k
    np.testing.assert_allclose(dist, np.take_along_axis(brute, order, axis=1), rtol=1e-12, atol=1e-15)
    approx, _ = hnsw.search(queries, k)
    recall = np.mean([len(set(a) & set(b)) / k for a, b in zip(found, approx, strict=True)])
    assert recall >= 0.99, (which, metric, recall)
    for index in (exact, hnsw):  # an un-noised entry finds itself first, at distance 0
        first, d0 = index.search(entries, 1)
        np.testing.assert_array_equal(first[:, 0], entry_ids)
        np.testing.assert_array_equal(d0[:, 0], 0.0)


@pytest.mark.parametrize("metric", METRICS)
def test_the_reduced_search_ranks_entries_as_the_exact_one(simulated, matcher, metric):
    """Every entry of the real sweep: the reduced search returns the exact search's top 3, errors to float32 rounding."""
    grid = simulated.grid
    for fam in simulated.families:
        for pos in positions(fam):
            target = entry_target(fam, np.asarray(fam.tables[pos], float), grid)
            exact = matcher(metric, "exact").match(target, k=3)
            reduced = matcher(metric).match(target, k=3)
            assert [(m.family, m.params.keys()) for m in reduced] == [(m.family, m.params.keys()) for m in exact]
            for r, e in zip(reduced, exact, strict=True):
                for name, v in e.params.items():
                    assert r.params[name] == pytest.approx(v, abs=1e-4), (fam.family, pos, name)
            assert reduced[0].family == fam.family and reduced[0].error < 1e-4
            np.testing.assert_allclose([m.error for m in reduced], [m.error for m in exact], rtol=1e-4, atol=1e-6)


# -- 3. physics of the simulated entries, and what the limits say about targets beyond them


def test_albedo_and_bins_are_physical_within_their_noise(simulated):
    """Energy conservation: every row's albedo ``sum_k f_k Omega_perp_k`` in (0, 1]; bins >= 0; within SIGMAS errors."""
    psa = simulated.grid.projected_solid_angle
    for fam in simulated.families:
        t = fam.tables[fam.complete].astype(float)
        se = fam.stderr[fam.complete].astype(float)
        assert len(t) == fam.n_tables
        albedo = t @ psa
        albedo_se = np.sqrt((se * se) @ (psa * psa))
        assert np.all(albedo_se > 0.0) and np.all(albedo_se < 0.05 * albedo), fam.family  # converged estimates
        assert np.all(albedo > SIGMAS * albedo_se), (fam.family, albedo.min())
        assert np.all(albedo <= 1.0 + SIGMAS * albedo_se), (fam.family, albedo.max())
        assert np.all(t >= -(SIGMAS * se + ROUNDING)), (fam.family, t.min())


def sharpness_and_albedo(tables: np.ndarray, grid: HemisphereGrid) -> tuple[np.ndarray, np.ndarray]:
    """Per row: ``max_k f_k cos theta_k / albedo`` (bin centres) and the albedo, as gamut.match.limits defines them."""
    t = np.maximum(np.asarray(tables, float), 0.0)
    albedo = t @ grid.projected_solid_angle
    return np.max(t * grid.centres[:, 2], axis=-1) / albedo, albedo


def beyond(gamut: Gamut, target: Target, printer: str, statistic: int, above: bool) -> bool:
    """Whether ``target``'s statistic (0: sharpness, 1: albedo) lies beyond every table of every family of ``printer``.

    Beyond by the limits' MARGIN at some incidence of each family, as :func:`gamut.match.limits.explain_limits` requires.
    """
    grid = gamut.grid
    for fam in (f for f in gamut.families if f.printer == printer):
        mine = sharpness_and_albedo(target_table(target, fam.wi_dir, grid), grid)[statistic]
        theirs = sharpness_and_albedo(fam.tables[fam.complete], grid)[statistic]
        out = mine > theirs.max(axis=0) * (1.0 + MARGIN) if above else mine < theirs.min(axis=0) * (1.0 - MARGIN)
        if not out.any():
            return False
    return True


NEAR_MIRRORS = [BlinnPhongTarget(0.0, 1.0 / blinn_phong_albedo(1e5), 1e5), MicrofacetTarget.isotropic("ggx", 0.0, 1.0, 0.002)]


@pytest.mark.parametrize("printer", ["polyjet", "dlp"])
@pytest.mark.parametrize("target", NEAR_MIRRORS, ids=["blinn-phong-1e5", "ggx-0.002"])
def test_a_near_mirror_is_too_specular(simulated, matcher, target, printer):
    assert beyond(simulated, target, printer, 0, above=True)  # sharper than any simulated lobe: the premise
    for metric in METRICS:
        (best,) = matcher(metric).match(target, printer=printer, k=1)
        assert best.printer == printer and best.limits, metric
        assert any(r.startswith("too specular:") and f"the {printer} gamut" in r for r in best.limits), best.limits
        assert not any(r.startswith(("too diffuse:", "too dark:")) for r in best.limits), best.limits


@pytest.mark.parametrize("printer", ["polyjet", "dlp"])
def test_a_near_black_matte_is_too_dark(simulated, matcher, printer):
    target = BlinnPhongTarget(0.001, 0.0, 1.0)
    assert beyond(simulated, target, printer, 1, above=False)  # darker than any simulated table: the premise
    for metric in METRICS:
        (best,) = matcher(metric).match(target, printer=printer, k=1)
        assert best.printer == printer and best.limits, metric
        assert any(r.startswith("too dark:") and f"the {printer} gamut" in r for r in best.limits), best.limits
        assert not any(r.startswith(("too specular:", "too bright:")) for r in best.limits), best.limits
