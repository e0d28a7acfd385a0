"""Isotropic targets' tables interpolated from unit lobe tables: the integral they stand for, to better than the quadrature.

References are :func:`~gamut.match.quadrature.target_table` integrated to 1e-10 of the incident power (four orders
tighter than a target's own quadrature) and the Blinn-Phong lobe's albedo at normal incidence,
:func:`~gamut.simulate.materials.blinn_phong_albedo`, a one-dimensional integral of the lobe itself.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from gamut.match import lobe_tables, quadrature
from gamut.match.gamut import Matcher
from gamut.match.lobe_tables import NODES_PER_DECADE, LobeTables, shape_of
from gamut.match.metrics import distance
from gamut.match.quadrature import symmetry_layout, target_table
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, FunctionTarget, MicrofacetTarget
from gamut.simulate import HemisphereGrid, incidence_directions
from gamut.simulate.materials import blinn_phong_albedo

GRID = HemisphereGrid(64)
WI = incidence_directions([0.0, 30.0, 60.0])  # 3 x 64 x 64: the lobe-aware quadrature of real gamuts


def reference(target, wi=WI, grid=GRID):
    return target_table(target, wi, grid, power_tolerance=1e-10, refine_budget=1 << 20)


def size(table, wi=WI, grid=GRID):
    return distance(table, 0.0 * table, wi, grid)


@pytest.fixture(scope="module")
def lobes():
    return LobeTables(WI, GRID)


# shapes between nodes, at the ends of the valid ranges, and where lobes are narrower than a bin
TARGETS = [
    BlinnPhongTarget(0.02, 0.4, 1.0), BlinnPhongTarget(0.02, 0.4, 37.3), BlinnPhongTarget(0.0, 0.9, 2345.6),
    BlinnPhongTarget(0.05, 0.5, 1e5), BlinnPhongTarget(0.02, 0.3, 123.4, "schlick"),
    AshikhminShirleyTarget(0.02, 0.5, 77.7, 77.7), AshikhminShirleyTarget(0.0, 0.04, 555.0, 555.0, "schlick"),
    MicrofacetTarget.isotropic("ggx", 0.02, 0.8, 0.002), MicrofacetTarget.isotropic("ggx", 0.0, 1.0, 0.0317),
    MicrofacetTarget.isotropic("ggx", 0.1, 0.6, 1.0), MicrofacetTarget.isotropic("ggx", 0.02, 0.04, 0.21, "schlick"),
    MicrofacetTarget.isotropic("beckmann", 0.02, 0.8, 0.0123), MicrofacetTarget.isotropic("beckmann", 0.1, 0.85, 0.33),
    MicrofacetTarget.isotropic("beckmann", 0.0, 0.9, 0.0711, "schlick"),
]


@pytest.mark.parametrize("target", TARGETS, ids=repr)
def test_an_interpolated_table_is_the_integral_to_1e_4_and_no_worse_than_the_quadrature(lobes, target):
    """Distance to the 1e-10 reference: within 1e-4 of the table's size (log metric), and within the quadrature's own.

    The quadrature's tolerance is relative to a row's power, so far from a narrow lobe, where a target with
    ``kd = 0`` is a thousandth of its peak, both it and the interpolation may be 20 % off in a bin: the cube-root
    metric, which magnifies such bins, is held to the quadrature's error only.
    """
    ref = reference(target)
    got = lobes.table(target)
    assert got is not None and got.shape == ref.shape
    assert np.all(got >= target.kd / np.pi)  # the lobe is >= 0 in every bin
    assert distance(got, ref, WI, GRID) <= 1e-4 * size(ref)
    for metric in ("log", "cuberoot"):
        err = distance(got, ref, WI, GRID, metric=metric)
        quad = distance(target_table(target, WI, GRID), ref, WI, GRID, metric=metric)
        assert err <= max(1.5 * quad, 3e-5 * distance(ref, 0.0 * ref, WI, GRID, metric=metric)), (metric, err, quad)


@pytest.mark.parametrize("m", [3.3, 47.0, 812.0, 2.2e4])
def test_the_interpolated_blinn_phong_lobe_reflects_its_albedo_at_normal_incidence(lobes, m):
    """The bins' reflected power at normal incidence is ks a(m) (``blinn_phong_albedo``, a 1-D integral), to 2e-4."""
    ks = 0.9 / blinn_phong_albedo(m)
    table = lobes.table(BlinnPhongTarget(0.0, ks, m))
    power = float(table[0] @ GRID.projected_solid_angle)
    assert power == pytest.approx(ks * blinn_phong_albedo(m), rel=2e-4)


def test_at_a_node_the_table_is_the_nodes_quadrature_scaled_by_the_weights():
    lobes = LobeTables(WI, GRID)
    m = 10.0 ** (37 / NODES_PER_DECADE)  # a node: 37 steps above m = 1
    got = lobes.table(BlinnPhongTarget(0.03, 0.2, m))
    unit = target_table(BlinnPhongTarget(0.0, lobe_tables.UNIT_KS, m), WI, GRID,
                        power_tolerance=lobe_tables.NODE_TOLERANCE, refine_budget=lobe_tables.NODE_REFINE_BUDGET)
    np.testing.assert_allclose(got, 0.03 / np.pi + (0.2 / lobe_tables.UNIT_KS) * unit, rtol=2e-6, atol=1e-300)
    assert lobes.n_nodes == 4  # the interpolation's four, nothing else


@pytest.mark.parametrize("target", [
    AshikhminShirleyTarget(0.02, 0.5, 10.0, 100.0), MicrofacetTarget("ggx", 0.02, 0.5, 0.1, 0.2),
    FunctionTarget(lambda wi, wo: np.full(np.broadcast_shapes(wi.shape, wo.shape)[:-1], 0.1)),
], ids=["ashikhmin-shirley nu != nv", "anisotropic ggx", "function"])
def test_targets_without_a_one_parameter_lobe_are_integrated(target):
    assert shape_of(target) is None and LobeTables(WI, GRID).table(target) is None
    from tests.match.test_gamut import synthetic_gamut

    matcher = Matcher(synthetic_gamut())
    prepared = matcher.prepare(target)
    fam = matcher.gamut.families[0]
    np.testing.assert_array_equal(prepared.families[0].table, target_table(target, fam.wi_dir, matcher.gamut.grid))


def test_each_node_is_integrated_once_by_concurrent_queries(monkeypatch):
    calls = []
    real = quadrature.target_table

    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(quadrature, "target_table", counted)
    lobes = LobeTables(incidence_directions([0.0, 40.0]), HemisphereGrid(16))
    target = MicrofacetTarget.isotropic("ggx", 0.02, 0.3, 0.0456, "schlick")
    out: list[np.ndarray] = []
    threads = [threading.Thread(target=lambda: out.append(lobes.table(target))) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 8 == lobes.n_nodes  # four nodes for each of Schlick's two unit tables
    assert all(np.array_equal(o, out[0]) for o in out)


def test_the_symmetry_layout_round_trips_a_table_and_stores_each_value_once():
    """Every value of an isotropic target's table is a copy of one integrated value; those are a third of the table."""
    from workers.layout import WI_ANISO, incidence_dirs
    from workers.spec import load_preset

    wi = incidence_dirs(load_preset("default"), WI_ANISO)  # 16 incidences: azimuths 0, 45 and 90 degrees
    grid = HemisphereGrid(32)
    distinct, index = symmetry_layout(wi, grid, tuple(range(8)))
    table = target_table(MicrofacetTarget.isotropic("ggx", 0.02, 0.5, 0.2), wi, grid).ravel()
    np.testing.assert_array_equal(table[distinct][index], table)
    assert len(np.unique(distinct)) == len(distinct) < len(table) / 3
    # mirrors in x and y only: an anisotropic lobe's table round-trips on its own layout, not on the isotropic one
    aniso = target_table(MicrofacetTarget("ggx", 0.02, 0.5, 0.1, 0.3), wi, grid).ravel()
    d2, i2 = symmetry_layout(wi, grid, quadrature.MIRRORS)
    np.testing.assert_array_equal(aniso[d2][i2], aniso)
    assert not np.array_equal(aniso[distinct][index], aniso)


def test_the_matcher_answers_isotropic_targets_as_with_the_quadrature():
    """Interpolated or integrated target tables: the same best entry, its error within 1 %."""
    from tests.match.test_gamut import dlp_target, iso_target, synthetic_gamut

    gamut = synthetic_gamut()
    fast, integrated = Matcher(gamut), Matcher(gamut, lobe_tables=False)
    assert integrated.lobe_tables is None
    for target in [iso_target(17.0, 0.37), iso_target(55.0, 0.81), dlp_target(2.2, 44.0), dlp_target(1.3, 12.0),
                   MicrofacetTarget.isotropic("ggx", 0.05, 0.5, 0.15)]:
        (a,), (b,) = fast.match(target), integrated.match(target)
        assert (a.family, {k: v for k, v in a.params.items() if k != "alpha"}) == (
            b.family, {k: v for k, v in b.params.items() if k != "alpha"})
        assert a.params.get("alpha", 0.0) == pytest.approx(b.params.get("alpha", 0.0), abs=1e-3)
        assert a.error == pytest.approx(b.error, rel=1e-2, abs=1e-5)
    assert math.isfinite(fast.lobe_tables.nbytes) and fast.lobe_tables.n_nodes > 0  # type: ignore[union-attr]
