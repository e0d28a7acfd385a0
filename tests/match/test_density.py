"""Continuous density: interpolated targets recover their alpha, Eq. 1 mixtures exactly, bounds hold."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.errors import InvalidParameterError
from gamut.match.density import interpolate_tables, solve_densities, solve_density, solve_density_albedo
from gamut.match.metrics import distance, distances
from gamut.match.quadrature import target_table
from gamut.match.targets import BlinnPhongTarget
from gamut.simulate import HemisphereGrid, incidence_directions

GRID = HemisphereGrid(16)
WI = incidence_directions([0.0, 45.0])
ALPHAS = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
F_BASE = target_table(BlinnPhongTarget(0.05, 0.0, 1.0), WI, GRID)  # a dark matte base
F_MICRO = target_table(BlinnPhongTarget(0.0, 0.9, 30.0), WI, GRID)  # a glossy dome lobe


def eq1(alpha):
    return (1 - alpha) * F_BASE + alpha * F_MICRO


def nonlinear_sweep():
    """Tables that do not follow Eq. 1: the lobe sharpens and brightens non-linearly with alpha."""
    return np.stack([target_table(BlinnPhongTarget(0.05 * (1 - a), 0.9 * a**1.5, 10.0 + 60 * a * a), WI, GRID) for a in ALPHAS])


SWEEP = nonlinear_sweep()


@pytest.mark.parametrize("metric", ["log", "cuberoot"])
def test_eq1_mixture_is_recovered_exactly(metric):
    fit = solve_density(ALPHAS, np.stack([eq1(a) for a in ALPHAS]), eq1(0.4321), WI, GRID, metric)
    assert fit.alpha == pytest.approx(0.4321, abs=1e-7)
    assert fit.error < 1e-7
    assert fit.segment == 1 and fit.at_bound is None
    np.testing.assert_allclose(fit.table, eq1(0.4321), rtol=1e-6)


@given(st.floats(0.1, 0.9), st.sampled_from(["log", "cuberoot"]))
@settings(max_examples=30, deadline=None)
def test_interpolated_target_recovers_its_alpha(alpha, metric):
    target = interpolate_tables(ALPHAS, SWEEP, alpha)
    fit = solve_density(ALPHAS, SWEEP, target, WI, GRID, metric)
    assert abs(fit.alpha - alpha) <= 1e-3 * 0.2
    assert ALPHAS[0] <= fit.alpha <= ALPHAS[-1]


@pytest.mark.parametrize("j", range(len(ALPHAS)))
def test_sweep_point_is_recovered_exactly(j):
    fit = solve_density(ALPHAS, SWEEP, SWEEP[j], WI, GRID)
    assert fit.alpha == ALPHAS[j]
    assert fit.error == 0.0
    assert fit.at_bound == ("lower" if j == 0 else "upper" if j == len(ALPHAS) - 1 else None)


@given(st.floats(0.0, 3.0), st.floats(0.0, 3.0))
@settings(max_examples=30, deadline=None)
def test_alpha_stays_within_the_sweep(scale_base, scale_micro):
    fit = solve_density(ALPHAS, SWEEP, scale_base * F_BASE + scale_micro * F_MICRO, WI, GRID)
    assert ALPHAS[0] <= fit.alpha <= ALPHAS[-1]


def test_targets_beyond_the_sweep_stop_at_the_bounds():
    assert solve_density(ALPHAS, SWEEP, 3.0 * SWEEP[-1], WI, GRID).at_bound == "upper"
    assert solve_density(ALPHAS, SWEEP, 0.2 * SWEEP[0], WI, GRID).at_bound == "lower"


def brute_force(tables, target, metric, per_segment=4000):
    """The least distance over a dense lattice of every segment (and its alpha), by the metric's own distances."""
    s = np.linspace(0.0, 1.0, per_segment + 1)
    best = (np.inf, None)
    for j in range(len(ALPHAS) - 1):
        trial = (1 - s)[:, None, None] * tables[j] + s[:, None, None] * tables[j + 1]
        d = distances(trial, target, WI, GRID, metric)
        i = int(np.argmin(d))
        if d[i] < best[0]:
            best = (float(d[i]), float(ALPHAS[j] + s[i] * (ALPHAS[j + 1] - ALPHAS[j])))
    return best


@given(st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(5.0, 200.0), st.sampled_from(["log", "cuberoot"]))
@settings(max_examples=25, deadline=None)
def test_no_alpha_is_closer_than_the_solved_one(scale_base, scale_micro, m, metric):
    """Against a 4000-point search of every segment: the solved distance is never worse, and it is the table's own."""
    target = scale_base * F_BASE + target_table(BlinnPhongTarget(0.0, 0.9 * scale_micro / 2.0, m), WI, GRID)
    fit = solve_density(ALPHAS, SWEEP, target, WI, GRID, metric)
    brute, _ = brute_force(SWEEP, target, metric)
    assert fit.error <= brute + 1e-12
    assert fit.error == pytest.approx(distance(fit.table, target, WI, GRID, metric), rel=1e-9, abs=1e-15)
    np.testing.assert_allclose(fit.table, interpolate_tables(ALPHAS, SWEEP, fit.alpha), rtol=1e-9, atol=1e-15)


def test_candidates_solved_together_are_solved_as_alone():
    """solve_densities over several candidates gives each the fit solve_density gives it alone."""
    sweeps = np.stack([SWEEP, 0.5 * SWEEP + 0.5 * F_BASE, np.stack([eq1(a) for a in ALPHAS])])
    target = eq1(0.37)
    for metric in ("log", "cuberoot"):
        together = solve_densities(ALPHAS, sweeps, target, WI, GRID, metric)
        for sweep, fit in zip(sweeps, together, strict=True):
            alone = solve_density(ALPHAS, sweep, target, WI, GRID, metric)
            # the same segment and bound; alpha to rounding: the batched sums add in another order (a last-bit
            # difference, seen after an equal table's values were summed in another order)
            assert (fit.segment, fit.at_bound) == (alone.segment, alone.at_bound)
            assert fit.alpha == pytest.approx(alone.alpha, rel=1e-12, abs=1e-15)
            assert fit.error == pytest.approx(alone.error, rel=1e-12, abs=1e-15)
    assert together[2].alpha == pytest.approx(0.37, abs=1e-7)


def test_density_and_base_albedo_are_recovered_together():
    """Eq. 1 with a Lambertian base of albedo rho: bilinear in (alpha, rho), so exact."""
    rhos = np.array([0.1, 0.4, 0.7])
    lam = np.full_like(F_BASE, 1.0 / np.pi)

    def table(alpha, rho):
        return (1 - alpha) * rho * lam + alpha * F_MICRO

    tables = np.stack([np.stack([table(a, r) for r in rhos]) for a in ALPHAS])
    fit = solve_density_albedo(ALPHAS, rhos, tables, table(0.62, 0.23), WI, GRID)
    assert fit.alpha == pytest.approx(0.62, abs=1e-4)
    assert fit.base_albedo == pytest.approx(0.23, abs=1e-4)
    assert fit.error < 1e-5
    corner = solve_density_albedo(ALPHAS, rhos, tables, table(0.9, 0.7), WI, GRID)
    assert (corner.alpha, corner.base_albedo, corner.error) == (0.9, 0.7, 0.0)
    assert corner.at_bound == ("alpha_max", "base_albedo_max")


def test_interpolation_is_linear_between_sweep_points():
    np.testing.assert_allclose(interpolate_tables(ALPHAS, SWEEP, 0.35), 0.75 * SWEEP[1] + 0.25 * SWEEP[2], rtol=1e-12)
    np.testing.assert_array_equal(interpolate_tables(ALPHAS, SWEEP, 0.9), SWEEP[-1])


def test_bad_inputs():
    with pytest.raises(InvalidParameterError, match="alphas"):
        solve_density(ALPHAS[::-1], SWEEP, SWEEP[0], WI, GRID)
    nan = SWEEP.copy()
    nan[2, 0, 0] = np.nan
    with pytest.raises(InvalidParameterError, match="not computed"):
        solve_density(ALPHAS, nan, SWEEP[0], WI, GRID)
    with pytest.raises(InvalidParameterError, match="tables"):
        solve_density(ALPHAS, SWEEP[:3], SWEEP[0], WI, GRID)
    with pytest.raises(InvalidParameterError, match="alpha"):
        interpolate_tables(ALPHAS, SWEEP, 0.95)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("masked", [False, True])
def test_the_log_metrics_few_pass_newton_terms_are_the_generic_ones(dtype, masked):
    """phi, phi' and phi'' of refine_segment's log path (U = 1 + T cos kept per table) against the metric's analytic
    derivatives, in the middle of a segment and at both of its ends (where the value is the end table's own)."""
    from gamut.match.density import _log_terms, _metric_terms
    from gamut.match.metrics import get_metric

    rng = np.random.default_rng(3)
    n = 4096
    tables = [np.asarray(rng.gamma(0.5, 2.0, n), dtype) for _ in range(3)]
    cos = np.asarray(rng.uniform(0.1, 1.0, n), dtype)
    spec = get_metric("log")
    gy = np.asarray(spec.derivatives(np.asarray(0.3 * tables[1] + 0.7 * tables[2], dtype), cos)[0], dtype)
    weights = np.asarray(rng.uniform(0.0, 2.0 / n, n), dtype) if masked else 1.0 / n
    fast, generic = _log_terms(tables.__getitem__, gy, weights, cos), _metric_terms(tables.__getitem__, gy, weights, cos, spec)
    rtol = 2e-4 if dtype == np.float32 else 1e-10
    for j, s in [(0, 0.0), (0, 0.37), (0, 1.0), (1, 0.0), (1, 0.81), (1, 1.0)]:
        np.testing.assert_allclose(fast(j, s), generic(j, s), rtol=rtol)
    assert fast(1, 0.7)[0] < 1e-9 * fast(0, 0.0)[0]  # the target is the table 70 % of the way along segment 1
