"""A family's reduction: the folded projection of symmetric targets is the projection, at a third of the basis read."""

from __future__ import annotations

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match.metrics import feature_map
from gamut.match.quadrature import ALL_SYMMETRIES, symmetry_layout
from gamut.match.reduced import Reduction, reduce_family
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget
from gamut.simulate import HemisphereGrid, incidence_directions


def random_reduction(dim: int, rank: int, seed: int = 0) -> Reduction:
    """A reduction with an orthonormal random basis and a random (asymmetric) mean: nothing symmetric about it."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((dim, rank)))
    empty = np.empty(0, np.int64)
    return Reduction(empty, rng.standard_normal(dim).astype(np.float32), np.ascontiguousarray(q.T, np.float32),
                     np.empty((0, rank)), np.empty(0), empty, empty, empty)


def test_folding_is_exact_for_features_that_repeat_their_values():
    """``V (S F_c - mu) = V S (F_c - mu_c) - V (mu - S mu_c)`` for any basis and mean: float32 rounding only."""
    grid = HemisphereGrid(16)
    wi = incidence_directions([0.0, 20.0, 20.0, 50.0], [0.0, 0.0, 45.0, 90.0])
    distinct, index = symmetry_layout(wi, grid, ALL_SYMMETRIES)
    red = random_reduction(len(wi) * grid.size, 12)
    folded = red.fold(distinct, index)
    assert folded.basis.shape == (12, len(distinct)) and len(distinct) < len(index) / 2
    rng = np.random.default_rng(1)
    for _ in range(5):
        features = rng.uniform(0.0, 2.0, len(distinct))[index]  # any values, repeated as the layout says
        z, e = red.project(features)
        zf, ef = red.project_folded(features, folded)
        np.testing.assert_allclose(zf, z, rtol=0, atol=2e-5 * np.linalg.norm(z))
        assert ef == pytest.approx(e, rel=1e-4)


def test_the_matcher_projects_isotropic_targets_folded_and_the_rest_in_full():
    from gamut.match.gamut import Matcher
    from tests.match.test_gamut import synthetic_gamut

    gamut = synthetic_gamut()
    matcher = Matcher(gamut)
    reds = matcher.reductions("log")
    for target, folded in [(BlinnPhongTarget(0.03, 0.4, 42.0), True), (MicrofacetTarget.isotropic("ggx", 0.05, 0.5, 0.2), True),
                           (AshikhminShirleyTarget(0.03, 0.4, 30.0, 90.0), False),
                           (MicrofacetTarget("beckmann", 0.05, 0.5, 0.1, 0.3), False)]:
        prepared = matcher.prepare(target)
        for i, fam in enumerate(gamut.families):
            ft, red = prepared.families[i], reds[i]
            assert ft is not None and red is not None
            features = np.asarray(feature_map(ft.table, fam.wi_dir, gamut.grid, "log")).ravel()
            z, e = red.project(features)
            if folded:
                np.testing.assert_allclose(ft.z, z, rtol=0, atol=1e-5 * np.linalg.norm(z))
                assert ft.e == pytest.approx(e, rel=1e-3)
            else:  # an anisotropic table does not repeat its values: the full projection, exactly
                np.testing.assert_array_equal(ft.z, z)
                assert ft.e == e
    assert {i for _, i in matcher._folded} == set(range(len(gamut.families)))


def test_a_layout_of_other_features_is_refused():
    red = random_reduction(64, 4)
    with pytest.raises(InvalidParameterError, match="index"):
        red.fold(np.arange(10), np.zeros(63, np.int64))


def test_a_reduced_familys_tables_project_onto_their_own_coordinates():
    """A reduction of a few tables of symmetric targets keeps them: folded or not, their coordinates come back."""
    grid = HemisphereGrid(16)
    wi = incidence_directions([0.0, 30.0, 60.0])
    from gamut.match.quadrature import target_table

    tables = np.stack([target_table(BlinnPhongTarget(0.02, ks, m), wi, grid) for ks in (0.2, 0.5) for m in (10.0, 40.0, 90.0)])
    red = reduce_family(tables, wi, grid, "log", ("table",), None, np.ones(len(tables), bool))
    folded = red.fold(*symmetry_layout(wi, grid, ALL_SYMMETRIES))
    for p, table in enumerate(tables):
        features = np.asarray(feature_map(table, wi, grid, "log")).ravel()
        z, _ = red.project_folded(features, folded)
        np.testing.assert_allclose(z, red.coords[p], rtol=0, atol=1e-5 * max(np.linalg.norm(red.coords[p]), 1e-3))
