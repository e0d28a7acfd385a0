"""Distances between tables: the definition, metric axioms, the feature map, monotonicity, masks."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gamut.errors import InvalidParameterError
from gamut.match.metrics import METRICS, distance, distances, feature_map, metric_weights
from gamut.match.quadrature import target_table
from gamut.match.targets import BlinnPhongTarget
from gamut.simulate import HemisphereGrid, incidence_directions

TINY = HemisphereGrid(4)
WI = incidence_directions([0.0, 60.0])
SMALL = HemisphereGrid(32)
WI3 = incidence_directions([0.0, 30.0, 60.0])

table = arrays(np.float64, (2, 16), elements=st.one_of(st.just(0.0), st.floats(1e-6, 1e3)))  # no squares that underflow
metric = st.sampled_from(sorted(METRICS))


@pytest.mark.parametrize("name", sorted(METRICS))
def test_lambert_tables_have_the_closed_form_distance(name):
    """Two Lambertian tables: d^2 = mean over incidences of (g(kd1/pi) - g(kd2/pi))^2 (every bin has the same solid angle)."""
    a, b = np.full((2, 16), 0.2 / np.pi), np.full((2, 16), 0.7 / np.pi)
    cos = WI[:, 2]
    if name == "log":
        expected = np.sqrt(np.mean((np.log(1 + 0.2 / np.pi * cos) - np.log(1 + 0.7 / np.pi * cos)) ** 2))
    else:
        expected = abs(np.cbrt(0.2 / np.pi) - np.cbrt(0.7 / np.pi))
    assert distance(a, b, WI, TINY, name) == pytest.approx(expected, rel=1e-12)


@given(table, table, table, metric)
@settings(max_examples=150, deadline=None)
def test_metric_axioms(a, b, c, name):
    dab = distance(a, b, WI, TINY, name)
    assert distance(a, a, WI, TINY, name) == 0.0
    assert dab == pytest.approx(distance(b, a, WI, TINY, name), rel=1e-12, abs=0)
    assert dab <= distance(a, c, WI, TINY, name) + distance(c, b, WI, TINY, name) + 1e-12
    # distinct tables are at a positive distance wherever their maps differ in floating point: two values one ulp apart
    # can have the same cube root (1e-6 and its next float do), and then the same features
    fa, fb = feature_map(np.stack([a, b]), WI, TINY, name)
    assert (dab > 0.0) == (not np.array_equal(fa, fb))


@given(table, table, metric, arrays(np.bool_, (2, 16)))
@settings(max_examples=100, deadline=None)
def test_distance_is_the_euclidean_distance_of_feature_maps(a, b, name, mask):
    mask[0, 0] = True
    fa, fb = feature_map(np.stack([a, b]), WI, TINY, name, mask)
    assert distance(a, b, WI, TINY, name, mask) == pytest.approx(float(np.linalg.norm(fa - fb)), rel=1e-12, abs=1e-300)


def test_distances_is_distance_vectorised():
    rng = np.random.default_rng(0)
    cands = rng.exponential(0.3, size=(300, 2, 16)).astype(np.float32)  # float32 like the store, beyond one chunk
    target = rng.exponential(0.3, size=(2, 16))
    for name in METRICS:
        d = distances(cands, target, WI, TINY, name)
        np.testing.assert_allclose(d, [distance(c, target, WI, TINY, name) for c in cands], rtol=1e-12)


@pytest.mark.parametrize("name", sorted(METRICS))
def test_a_target_scaled_further_away_is_further(name):
    base = target_table(BlinnPhongTarget(0.1, 0.3, 50.0), WI3, SMALL)
    d = [distance(base * s, base, WI3, SMALL, name) for s in (1.0, 1.2, 1.5, 2.0, 3.0)]
    assert d[0] == 0.0 and np.all(np.diff(d) > 0)
    brighter = [target_table(BlinnPhongTarget(0.1, ks, 50.0), WI3, SMALL) for ks in (0.4, 0.6, 0.8)]
    lobes = [distance(t, base, WI3, SMALL, name) for t in brighter]
    assert np.all(np.diff(lobes) > 0)


def test_mask_hides_bins_and_weights_sum_to_one():
    a, b = np.zeros((2, 16)), np.zeros((2, 16))
    b[1, 5] = 10.0
    mask = np.ones((2, 16), bool)
    mask[1, 5] = False
    assert distance(a, b, WI, TINY, mask=mask) == 0.0
    assert distance(a, b, WI, TINY) > 0.0
    assert metric_weights(WI, TINY, mask).sum() == pytest.approx(1.0)


def test_nan_tables_give_nan():
    a = np.full((2, 16), np.nan)
    assert np.isnan(distances(a[None], np.zeros((2, 16)), WI, TINY))[0]


def test_bad_inputs():
    z = np.zeros((2, 16))
    with pytest.raises(InvalidParameterError, match="metric"):
        distance(z, z, WI, TINY, "l2")
    with pytest.raises(InvalidParameterError, match="tables"):
        distance(z - 1.0, z, WI, TINY)
    with pytest.raises(InvalidParameterError, match="mask"):
        distance(z, z, WI, TINY, mask=np.zeros((2, 16), bool))
    with pytest.raises(InvalidParameterError, match="candidates"):
        distances(z, z, WI, TINY)
    with pytest.raises(InvalidParameterError, match="tables"):
        feature_map(np.zeros((3, 16)), WI, TINY)
