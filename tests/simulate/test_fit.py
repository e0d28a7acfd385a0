"""Fitting analytic models: parameters are recovered from exact data; bad samples are refused."""

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.simulate import HemisphereGrid, blinn_phong, incidence_directions
from gamut.simulate.fit import ashikhmin_shirley_brdf, fit_samples, fit_table
from gamut.simulate.reference import analytic_table
from gamut.simulate.table import BRDFTable


def random_directions(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize(("kd", "ks", "m"), [(0.1, 0.5, 200.0), (0.4, 0.2, 8.0), (0.02, 0.9, 2000.0)])
@pytest.mark.parametrize("metric", ["linear", "cuberoot"])
def test_blinn_phong_parameters_come_back_from_their_table(kd, ks, m, metric):
    grid = HemisphereGrid(64)
    wi = incidence_directions([0.0, 30.0, 60.0])
    table = BRDFTable(analytic_table(blinn_phong(kd, [(ks, m)]), wi, grid, sub=4), np.zeros((3, grid.size)), wi, grid)
    res = fit_table(table, "blinn-phong", metric)
    assert res.params["kd"] == pytest.approx(kd, rel=1e-3, abs=1e-4)
    assert res.params["ks"] == pytest.approx(ks, rel=1e-3)
    assert res.params["m"] == pytest.approx(m, rel=1e-3)
    assert res.relative_l1 < 1e-3


def test_ashikhmin_shirley_parameters_come_back_from_samples():
    rng = np.random.default_rng(0)
    wi, wo = random_directions(rng, 4000), random_directions(rng, 4000)
    value = ashikhmin_shirley_brdf(wi, wo, 0.2, 0.3, 50.0, 400.0)
    res = fit_samples(wi, wo, value, "ashikhmin-shirley")
    for k, v in {"kd": 0.2, "ks": 0.3, "nu": 50.0, "nv": 400.0}.items():
        assert res.params[k] == pytest.approx(v, rel=1e-4)


def test_noisy_samples_fit_within_their_noise():
    rng = np.random.default_rng(1)
    wi, wo = random_directions(rng, 5000), random_directions(rng, 5000)
    truth = blinn_phong(0.3, [(0.4, 50.0)]).eval(wi, wo)
    noisy = truth * rng.lognormal(0.0, 0.05, truth.shape)
    res = fit_samples(wi, wo, noisy, "blinn-phong")
    assert res.params["m"] == pytest.approx(50.0, rel=0.05)
    assert res.params["kd"] == pytest.approx(0.3, rel=0.05)


def test_bad_samples():
    wi = np.tile([0.0, 0.0, 1.0], (10, 1))
    with pytest.raises(InvalidParameterError, match="samples"):
        fit_samples(wi, wi[:5], np.ones(10))
    with pytest.raises(InvalidParameterError, match="samples"):
        fit_samples(wi, -wi, np.ones(10))
    with pytest.raises(InvalidParameterError, match="samples"):
        fit_samples(wi, wi, np.full(10, np.nan))
    with pytest.raises(InvalidParameterError, match="model"):
        fit_samples(wi, wi, np.ones(10), model="phong")
