"""Minkowski solver: uniqueness recovers a known polytope; bad targets are refused."""

import numpy as np
import pytest

from gamut.dome.minkowski import solve_minkowski
from gamut.dome.polytope import polytope
from gamut.errors import InvalidParameterError


def test_recovers_a_known_polytope_up_to_translation_and_scale():
    """Minkowski's theorem: normals and areas fix the polytope up to translation."""
    rng = np.random.default_rng(0)
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    truth = polytope(n, 1.0 + 0.3 * rng.random(400))
    keep = truth.active
    n, areas = n[keep], truth.areas[keep]
    res = solve_minkowski(n, areas)  # from all-equal support numbers
    np.testing.assert_allclose(res.polytope.areas / res.polytope.areas.sum(), areas / areas.sum(), rtol=1e-7)
    # support numbers agree after the best translation t and scale s: h = s (h_true + n . t)
    h_true = truth.offsets[keep]
    a = np.column_stack([h_true, n])
    coef, *_ = np.linalg.lstsq(a, res.polytope.offsets, rcond=None)
    np.testing.assert_allclose(a @ coef, res.polytope.offsets, atol=1e-7 * np.abs(res.polytope.offsets).max())
    # at the optimum sum A_i h_i = 3 with the targets normalised to sum 1
    assert (areas / areas.sum()) @ res.polytope.offsets == pytest.approx(3.0, rel=1e-8)
    assert res.history[-1] < 1e-9


def test_targets_that_do_not_close_are_refused():
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    with pytest.raises(InvalidParameterError, match="do not sum to zero"):
        solve_minkowski(n, np.array([1, 2, 1, 1, 1, 1.0]))
    with pytest.raises(InvalidParameterError):
        solve_minkowski(n, np.array([1, 1, 1, 1, 1, 0.0]))
