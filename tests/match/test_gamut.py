"""The matcher over a synthetic gamut of analytic models: entries come back exactly, alpha is solved, filters hold.

The gamut follows the paper's Eq. 1 [Rouiller2013], ``f = (1 - alpha) f_base + alpha f_lobe``,
with a Lambertian base and Blinn-Phong (isotropic) or Ashikhmin-Shirley (anisotropic) lobes, and a
DLP family of Beckmann microfacet surfaces. A Blinn-Phong target with ``kd = (1 - alpha) kd_base``
and ``ks = alpha ks_lobe`` is then exactly an entry (or, between sweep points, exactly an
interpolation), so the matcher must find it with error ~0 and the right parameters.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match.gamut import FamilyTables, Gamut, Matcher, NoCandidatesError
from gamut.match.metrics import distance
from gamut.match.quadrature import target_mask, target_table
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget, TabulatedTarget
from gamut.simulate import HemisphereGrid, incidence_directions

GRID = HemisphereGrid(16)
WI = incidence_directions([0.0, 30.0, 60.0])
WI_ANISO = incidence_directions([0.0, 30.0, 30.0, 60.0, 60.0], [0.0, 0.0, 90.0, 0.0, 90.0])
KD_BASE = 0.05  # a dark matte base (VeroBlack-like)
KS = 0.9  # the dome lobe's weight
M = np.array([10.0, 30.0, 100.0])
ALPHA = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
NU = NV = np.array([30.0, 100.0])
ALPHA_ANISO = ALPHA  # families of one gamut share axis coordinates (DESIGN section 7)
A = np.array([1.0, 3.0])
B = np.array([10.0, 30.0, 50.0, 70.0])
KD_DLP = 0.1  # the diffuse part every print carries (the printer's ground noise is in every table, never an axis)


def beckmann_alpha(a: float, b: float) -> float:
    """The synthetic DLP family's roughness: grows with the noise amplitude A and (slower) its frequency B."""
    return 0.1 * a * (1.0 + b / 100.0)


@functools.lru_cache(maxsize=1)
def lobes() -> dict[str, dict[tuple[float, ...], np.ndarray]]:
    iso = {(m,): target_table(BlinnPhongTarget(0.0, KS, m), WI, GRID) for m in M}
    aniso = {(nu, nv): target_table(AshikhminShirleyTarget(0.0, KS, nu, nv), WI_ANISO, GRID) for nu in NU for nv in NV}
    dlp = {(a, b): target_table(MicrofacetTarget.isotropic("beckmann", 0.0, 0.85, beckmann_alpha(a, b)), WI, GRID)
           for a in A for b in B}
    return {"iso": iso, "aniso": aniso, "dlp": dlp}


def eq1(alpha: float, lobe: np.ndarray, kd: float = KD_BASE) -> np.ndarray:
    return (1.0 - alpha) * kd / np.pi + alpha * lobe


@functools.lru_cache(maxsize=1)
def synthetic_gamut() -> Gamut:
    """polyjet_isotropic[m, alpha], polyjet_anisotropic[nu, nv, alpha] (wi_aniso), dlp_noise[A, B]."""
    lb = lobes()
    iso = np.stack([np.stack([eq1(a, lb["iso"][(m,)]) for a in ALPHA]) for m in M])
    aniso = np.stack([np.stack([np.stack([eq1(a, lb["aniso"][(nu, nv)]) for a in ALPHA_ANISO]) for nv in NV]) for nu in NU])
    dlp = np.stack([np.stack([KD_DLP / np.pi + lb["dlp"][(a, b)] for b in B]) for a in A])
    return Gamut((
        FamilyTables("polyjet_isotropic", "polyjet", "polyjet-black", (("m", M), ("alpha", ALPHA)), iso, WI),
        FamilyTables("polyjet_anisotropic", "polyjet", "polyjet-black", (("nu", NU), ("nv", NV), ("alpha", ALPHA_ANISO)),
                     aniso, WI_ANISO),
        FamilyTables("dlp_noise", "dlp", "dlp", (("A", A), ("B", B)), dlp, WI),
    ), GRID)


@functools.lru_cache(maxsize=4)
def matcher(metric: str = "log") -> Matcher:
    return Matcher(synthetic_gamut(), metric)


def iso_target(m: float, alpha: float) -> BlinnPhongTarget:
    return BlinnPhongTarget((1.0 - alpha) * KD_BASE, alpha * KS, m)


def aniso_target(nu: float, nv: float, alpha: float) -> AshikhminShirleyTarget:
    return AshikhminShirleyTarget((1.0 - alpha) * KD_BASE, alpha * KS, nu, nv)


def dlp_target(a: float, b: float) -> MicrofacetTarget:
    return MicrofacetTarget.isotropic("beckmann", KD_DLP, 0.85, beckmann_alpha(a, b))


ENTRIES = [
    ("polyjet_isotropic", iso_target(30.0, 0.5), {"m": 30.0, "alpha": 0.5}),
    ("polyjet_isotropic", iso_target(100.0, 0.1), {"m": 100.0, "alpha": 0.1}),
    ("polyjet_isotropic", iso_target(10.0, 0.9), {"m": 10.0, "alpha": 0.9}),
    ("polyjet_anisotropic", aniso_target(100.0, 30.0, 0.5), {"nu": 100.0, "nv": 30.0, "alpha": 0.5}),
    ("polyjet_anisotropic", aniso_target(30.0, 100.0, 0.7), {"nu": 30.0, "nv": 100.0, "alpha": 0.7}),
    ("dlp_noise", dlp_target(3.0, 10.0), {"A": 3.0, "B": 10.0}),
    ("dlp_noise", dlp_target(1.0, 50.0), {"A": 1.0, "B": 50.0}),
]


@pytest.mark.parametrize("metric", ["log", "cuberoot"])
@pytest.mark.parametrize(("family", "target", "params"), ENTRIES)
def test_an_entry_comes_back_as_itself(metric, family, target, params):
    (best,) = matcher(metric).match(target)
    assert best.rank == 1 and best.family == family
    assert best.printer == ("dlp" if family.startswith("dlp") else "polyjet")
    assert set(best.params) == set(params)
    for name, value in params.items():
        if name == "alpha":  # solved continuously: the quadrature of the scaled lobe differs from the table's by < 1e-6
            assert best.params[name] == pytest.approx(value, abs=1e-4)
        else:
            assert best.params[name] == value and type(best.params[name]) is type(value)
    assert best.error < 1e-5
    assert best.metric == metric
    assert best.limits == []


@pytest.mark.parametrize("metric", ["log", "cuberoot"])
def test_alpha_between_sweep_points_is_solved(metric):
    """Eq. 1 is linear in alpha, so the interpolation is exact and alpha comes back far inside the spacing of 0.2."""
    (best,) = matcher(metric).match(iso_target(30.0, 0.4321))
    assert best.family == "polyjet_isotropic" and best.params["m"] == 30.0
    assert best.params["alpha"] == pytest.approx(0.4321, abs=1e-4)
    assert best.grid_neighbours == {"alpha": (0.3, 0.5)}
    assert best.error < 1e-5
    np.testing.assert_allclose(best.table, eq1(best.params["alpha"], lobes()["iso"][(30.0,)]), rtol=1e-9)
    (aniso,) = matcher(metric).match(aniso_target(100.0, 100.0, 0.63))
    assert (aniso.family, aniso.params["nu"], aniso.params["nv"]) == ("polyjet_anisotropic", 100.0, 100.0)
    assert aniso.params["alpha"] == pytest.approx(0.63, abs=1e-4)
    assert aniso.grid_neighbours == {"alpha": (0.5, 0.7)}
    np.testing.assert_array_equal(aniso.wi_dir, synthetic_gamut().family("polyjet_anisotropic").wi_dir)


def test_printer_filter():
    polyjet = iso_target(30.0, 0.5)
    assert all(m.printer == "dlp" for m in matcher().match(polyjet, printer="dlp", k=5))
    dlp = dlp_target(3.0, 10.0)
    only = matcher().match(dlp, printer="polyjet", k=5)
    assert len(only) == 5 and all(m.printer == "polyjet" for m in only)
    assert only[0].error > 0.01  # the DLP entry is not reachable by the domes
    assert matcher().match(dlp, printer="any")[0].family == "dlp_noise"
    with pytest.raises(InvalidParameterError, match="printer"):
        matcher().match(dlp, printer="sla")


def distinct_key(m):
    return m.family, tuple(sorted((k, v) for k, v in m.params.items() if k not in m.grid_neighbours))


def test_k_results_are_sorted_distinct_and_their_errors_are_the_metric():
    target = iso_target(30.0, 0.4321)
    results = matcher().match(target, k=12)
    assert [m.rank for m in results] == list(range(1, 13))
    errors = [m.error for m in results]
    assert errors == sorted(errors)
    assert len({distinct_key(m) for m in results}) == 12
    assert {m.family for m in results} == {"polyjet_isotropic", "polyjet_anisotropic", "dlp_noise"}
    # the target's tables as the matcher evaluates it (interpolated from its lobe tables: Blinn-Phong is isotropic)
    prepared = matcher().prepare(target)
    names = [f.family for f in matcher().gamut.families]
    for m in results:  # the error is the exact metric of the predicted table, on the family's incidences
        assert m.table.shape == (len(m.wi_dir), GRID.size)
        y = prepared.families[names.index(m.family)].table  # type: ignore[union-attr]
        assert m.error == pytest.approx(distance(m.table, y, m.wi_dir, GRID), rel=1e-9, abs=1e-12)
        # and that table is the target's integral, to the quadrature's accuracy
        assert distance(y, target_table(target, m.wi_dir, GRID), m.wi_dir, GRID) < 1e-4 * distance(y, 0.0 * y, m.wi_dir, GRID)
        for name, (lo, hi) in m.grid_neighbours.items():
            assert lo <= m.params[name] <= hi
    assert matcher().match(target, k=1)[0].params == results[0].params


def test_fewer_distinct_settings_than_k():
    """3 (m) + 4 (nu, nv) settings once alpha is solved, plus 8 DLP entries: 15 in all, whatever k asks."""
    results = matcher().match(iso_target(10.0, 0.3), k=50)
    assert len(results) == 15
    assert len({distinct_key(m) for m in results}) == 15
    with pytest.raises(InvalidParameterError, match="k"):
        matcher().match(iso_target(10.0, 0.3), k=51)
    with pytest.raises(InvalidParameterError, match="k"):
        matcher().match(iso_target(10.0, 0.3), k=0)


def with_missing(gamut: Gamut) -> Gamut:
    fams = []
    for f in gamut.families:
        t = f.tables.copy()
        if f.family == "polyjet_isotropic":
            t[1, 2] = np.nan  # m = 30, alpha = 0.5
        if f.family == "dlp_noise":
            t[1, 0, 1] = np.nan  # A = 3, B = 10: one incidence missing
            t[0, 0, 1, 7] = np.nan  # A = 1, B = 10: one bin missing: the whole table counts as not computed
        fams.append(dataclasses.replace(f, tables=t))
    return Gamut(tuple(fams), gamut.grid)


def test_missing_tables_are_never_returned():
    gamut = with_missing(synthetic_gamut())
    summary = gamut.summary()
    assert (summary["tables"], summary["complete"], summary["missing"]) == (15 + 20 + 8, 15 + 20 + 8 - 3, 3)
    m = Matcher(gamut)
    # alpha = 0.5 is missing at m = 30: the solver interpolates across the gap (exact for Eq. 1)
    (best,) = m.match(iso_target(30.0, 0.5))
    assert best.params["m"] == 30.0 and best.params["alpha"] == pytest.approx(0.5, abs=1e-4)
    assert best.grid_neighbours == {"alpha": (0.3, 0.7)}
    results = m.match(dlp_target(3.0, 10.0), printer="dlp", k=50)
    assert len(results) == 6
    keys = {(r.params["A"], r.params["B"]) for r in results}
    assert (3.0, 10.0) not in keys and (1.0, 10.0) not in keys
    assert all(np.all(np.isfinite(r.table)) for r in results)
    assert results[0].error > 0.0


def test_a_printer_without_computed_tables_has_no_candidates():
    gamut = synthetic_gamut()
    fams = tuple(dataclasses.replace(f, tables=np.full_like(f.tables, np.nan)) if f.printer == "dlp" else f
                 for f in gamut.families)
    m = Matcher(Gamut(fams, GRID))
    with pytest.raises(NoCandidatesError, match="dlp"):
        m.match(dlp_target(1.0, 10.0), printer="dlp")
    assert m.match(dlp_target(1.0, 10.0))[0].printer == "polyjet"


def test_density_and_base_albedo_are_solved_together():
    """Eq. 1 with a Lambertian base of albedo rho is bilinear in (alpha, rho): both come back."""
    rho = np.array([0.05, 0.2, 0.5])
    alpha = np.array([0.2, 0.5, 0.8])
    lobe = lobes()["iso"]
    tables = np.stack([np.stack([np.stack([eq1(a, lobe[(m,)], r) for r in rho]) for a in alpha]) for m in M])
    fam = FamilyTables("polyjet_isotropic", "polyjet", "polyjet-clear", (("m", M), ("alpha", alpha), ("base_albedo", rho)),
                       tables, WI)
    (best,) = Matcher(Gamut((fam,), GRID)).match(BlinnPhongTarget((1.0 - 0.37) * 0.31, 0.37 * KS, 100.0))
    assert best.params["m"] == 100.0
    assert best.params["alpha"] == pytest.approx(0.37, abs=1e-3)
    assert best.params["base_albedo"] == pytest.approx(0.31, abs=1e-3)
    assert best.grid_neighbours == {"alpha": (0.2, 0.5), "base_albedo": (0.2, 0.5)}
    assert best.error < 1e-4


def test_summary_lists_families_axes_and_counts():
    s = synthetic_gamut().summary()
    assert s["bins"] == 16 and s["missing"] == 0
    fams = {f["family"]: f for f in s["families"]}
    assert fams["polyjet_anisotropic"]["n_wi"] == 5 and fams["dlp_noise"]["printer"] == "dlp"
    assert fams["polyjet_isotropic"]["axes"] == [{"name": "m", "size": 3, "min": 10.0, "max": 100.0},
                                                 {"name": "alpha", "size": 5, "min": 0.1, "max": 0.9}]
    assert fams["dlp_noise"]["axes"] == [{"name": "A", "size": 2, "min": 1.0, "max": 3.0},
                                         {"name": "B", "size": 4, "min": 10.0, "max": 70.0}]
    assert synthetic_gamut().printers == ("polyjet", "dlp")


def test_family_tables_validate_their_shapes():
    t = np.zeros((3, 5, 3, GRID.size))
    axes = (("m", M), ("alpha", ALPHA))
    with pytest.raises(InvalidParameterError, match="tables"):
        FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t[:, :4], WI)
    with pytest.raises(InvalidParameterError, match="wi_dir"):
        FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t, WI[:, :2])
    with pytest.raises(InvalidParameterError, match="tables"):
        FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t, WI[:2])
    with pytest.raises(InvalidParameterError, match="printer"):
        FamilyTables("polyjet_isotropic", "sla", "p", axes, t, WI)
    with pytest.raises(InvalidParameterError, match="stderr"):
        FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t, WI, stderr=t[0])
    with pytest.raises(InvalidParameterError, match="alpha"):
        FamilyTables("polyjet_isotropic", "polyjet", "p", (("m", M), ("alpha", ALPHA[::-1])), t, WI)
    with pytest.raises(InvalidParameterError, match="tables"):
        FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t + np.inf, WI)
    # a boolean axis is a model switch (an ideal printer's missing ground noise), never a print setting to match
    with pytest.raises(InvalidParameterError, match="model switch"):
        FamilyTables("dlp_noise", "dlp", "dlp", (("A", A), ("ground", np.array([False, True]))),
                     np.zeros((2, 2, 3, GRID.size)), WI)
    # Monte Carlo bins a little below zero (within their noise) are data, not errors
    FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t - 1e-4, WI)
    fam = FamilyTables("polyjet_isotropic", "polyjet", "p", axes, t, WI)
    with pytest.raises(InvalidParameterError, match="families"):
        Gamut((fam,), HemisphereGrid(8))
    with pytest.raises(InvalidParameterError, match="families"):
        Gamut((fam, fam), GRID)


def test_a_tabulated_target_measured_on_half_the_hemisphere():
    """Samples of an entry over wo_y > 0 only: the mask limits the metric to the measured bins, the entry still wins."""
    rng = np.random.default_rng(1)
    wo = rng.normal(size=(30000, 3))
    wo[:, 2] = np.abs(wo[:, 2])
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wo = wo[wo[:, 1] > 0.0]
    wi = WI[rng.integers(0, len(WI), len(wo))]
    entry = iso_target(30.0, 0.5)
    target = TabulatedTarget(wi, wo, entry.brdf(wi, wo), reciprocal=False)
    assert target_mask(target, WI, GRID).mean() == pytest.approx(0.5)
    best, second = matcher().match(target, k=2)
    assert (best.family, best.params["m"]) == ("polyjet_isotropic", 30.0)
    assert best.params["alpha"] == pytest.approx(0.5, abs=0.02)  # point samples, not bin averages: a few per cent
    mask = target_mask(target, WI, GRID)
    assert best.error == pytest.approx(distance(best.table, target_table(target, WI, GRID), WI, GRID, mask=mask), rel=1e-9)
    assert second.error > 5 * best.error


def test_a_prepared_target_matches_as_the_target_and_belongs_to_its_matcher_and_metric():
    target = iso_target(30.0, 0.4321)
    m = matcher()
    prepared = m.prepare(target)
    assert [(r.family, r.params, r.error) for r in m.match(prepared, k=4)] == \
        [(r.family, r.params, r.error) for r in m.match(target, k=4)]
    with pytest.raises(InvalidParameterError, match="target"):
        m.match(prepared, metric="cuberoot")
    with pytest.raises(InvalidParameterError, match="target"):
        Matcher(synthetic_gamut()).match(prepared)
    # another metric at query time: the answers of a matcher built for it
    assert [(r.family, r.params, r.error) for r in m.match(target, k=3, metric="cuberoot")] == \
        [(r.family, r.params, r.error) for r in matcher("cuberoot").match(target, k=3)]
    with pytest.raises(InvalidParameterError, match="index"):
        Matcher(synthetic_gamut(), index="hnsw")


def test_concurrent_queries_answer_as_sequential_ones():
    """The service's thread pool shares one matcher: the same answers whatever the interleaving."""
    from concurrent.futures import ThreadPoolExecutor

    gamut = synthetic_gamut()
    targets = [iso_target(m, a) for m in (12.0, 40.0, 90.0) for a in (0.15, 0.45, 0.8)] + [dlp_target(2.0, 40.0)]
    sequential = [[(r.family, r.params, r.error) for r in Matcher(gamut).match(t, k=3)] for t in targets]
    shared = Matcher(gamut)
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda t: [(r.family, r.params, r.error) for r in shared.match(t, k=3)], targets * 3))
    assert threaded == sequential * 3
