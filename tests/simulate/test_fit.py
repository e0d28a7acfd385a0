"""Fitting analytic models: parameters are recovered from exact data; bad samples are refused."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


# -- materials from measured samples (gamut.simulate.material_fit) ------------------------------------------------


@pytest.mark.parametrize(("kd", "lobes"), [
    (0.01, [(0.04, 3000.0), (0.02, 150.0)]),  # glossy black plastic (VeroBlack+-like)
    (0.03, [(0.03, 40.0), (0.01, 4.0)]),  # matte black rubber (TangoBlack+-like)
    (0.4, [(0.3, 800.0), (0.1, 30.0)]),  # a bright glossy material
])
def test_two_lobes_come_back_from_exact_samples_without_collapsing(kd, lobes):
    from gamut.simulate.material_fit import fit_material, sample_directions

    wi, wo = sample_directions()
    fit = fit_material(wi, wo, blinn_phong(kd, lobes).eval(wi, wo), lobes=2)
    assert fit.kd == pytest.approx(kd, rel=1e-3)
    for (ks, m), (ks0, m0) in zip(fit.lobes, lobes, strict=True):
        assert ks == pytest.approx(ks0, rel=1e-3) and m == pytest.approx(m0, rel=1e-3)
    assert fit.rms_log_error < 1e-4 and fit.samples == len(wi)


def test_noise_shows_as_its_own_size_in_the_log_residual():
    from gamut.simulate.material_fit import fit_material, sample_directions

    wi, wo = sample_directions()
    truth = blinn_phong(0.05, [(0.1, 500.0), (0.05, 25.0)]).eval(wi, wo)
    noisy = truth * np.random.default_rng(3).lognormal(0.0, 0.1, truth.shape)
    fit = fit_material(wi, wo, noisy, lobes=2)
    assert fit.rms_log_error == pytest.approx(0.1, rel=0.1)  # RMS of ln-normal noise is its sigma
    assert fit.kd == pytest.approx(0.05, rel=0.05)
    assert [m for _, m in fit.lobes] == pytest.approx([500.0, 25.0], rel=0.1)


def test_fitted_material_conserves_energy_even_when_the_data_do_not():
    from gamut.simulate.material_fit import fit_material, sample_directions
    from gamut.simulate.materials import blinn_phong_albedo

    wi, wo = sample_directions()
    # a "measurement" reflecting 1.3 times the light (a calibration error): the fit must stay physical
    value = 1.3 * blinn_phong(0.6, [(0.3, 100.0)]).eval(wi, wo)
    fit = fit_material(wi, wo, value, lobes=2)
    assert fit.kd + sum(ks * blinn_phong_albedo(m) for ks, m in fit.lobes) <= 1.0 + 1e-12
    assert fit.albedo <= 1.0 + 1e-12
    blinn_phong(fit.kd, list(fit.lobes))  # Material's own energy check accepts it


def test_missing_samples_are_dropped_and_bad_ones_refused():
    from gamut.simulate.material_fit import fit_material, sample_directions

    wi, wo = sample_directions()
    value = blinn_phong(0.1, [(0.2, 50.0)]).eval(wi, wo)
    value[::3] = np.nan  # missing MERL cells
    fit = fit_material(wi, wo, value, lobes=1)
    assert fit.samples == int(np.isfinite(value).sum()) and fit.lobes[0][1] == pytest.approx(50.0, rel=1e-3)
    with pytest.raises(InvalidParameterError, match="lobes"):
        fit_material(wi, wo, value, lobes=3)
    with pytest.raises(InvalidParameterError, match="samples"):
        fit_material(wi, wo, -np.abs(np.nan_to_num(value)) - 1.0, lobes=1)
    with pytest.raises(InvalidParameterError, match="samples"):
        fit_material(wi[:4], wo[:4], value[:4], lobes=2)
    with pytest.raises(InvalidParameterError, match="samples"):
        fit_material(wi, wo, np.zeros(len(wi)), lobes=1)


def test_dielectric_index_comes_back_from_its_fresnel_reflectance():
    from gamut.simulate.material_fit import fit_dielectric_eta
    from gamut.simulate.materials import fresnel_dielectric

    theta = np.arange(0.0, 85.0, 5.0)
    r = fresnel_dielectric(np.cos(np.radians(theta)), 1.49)
    eta, rms = fit_dielectric_eta(theta, r)
    assert eta == pytest.approx(1.49, abs=1e-5) and rms < 1e-7
    # normal incidence alone fixes it: R0 = ((eta - 1) / (eta + 1))^2 = 0.04 at eta = 1.5
    assert fit_dielectric_eta([0.0, 0.0], [0.04, 0.04])[0] == pytest.approx(1.5, abs=1e-4)
    with pytest.raises(InvalidParameterError, match="theta_deg"):
        fit_dielectric_eta([0.0, 95.0], [0.04, 0.5])
    with pytest.raises(InvalidParameterError, match="reflectance"):
        fit_dielectric_eta([0.0, 10.0], [0.04, 1.5])


@settings(max_examples=12, deadline=None)
@given(kd=st.floats(0.005, 0.5), ks1=st.floats(0.01, 0.3), m1=st.floats(80.0, 5000.0), ks2=st.floats(0.005, 0.2),
       ratio=st.floats(8.0, 100.0))
def test_any_two_lobe_material_comes_back_from_its_samples(kd, ks1, m1, ks2, ratio):
    from gamut.simulate.material_fit import fit_material, sample_directions
    from gamut.simulate.materials import blinn_phong_albedo

    # the fit's domain is 1 <= m <= 1e5 (its module docstring): a second lobe below m = 1 (m1 = 80, ratio = 84)
    # is a material it cannot return, and the fit answers the nearest one it can (CI drew that case)
    m2 = max(m1 / ratio, 1.0)
    total = kd + ks1 * blinn_phong_albedo(m1) + ks2 * blinn_phong_albedo(m2)
    kd, ks1, ks2 = (x / max(total, 1.0) for x in (kd, ks1, ks2))  # an energy-conserving material
    wi, wo = sample_directions()
    fit = fit_material(wi, wo, blinn_phong(kd, [(ks1, m1), (ks2, m2)]).eval(wi, wo), lobes=2)
    assert fit.kd == pytest.approx(kd, rel=1e-2, abs=1e-4)
    assert [v for lobe in fit.lobes for v in lobe] == pytest.approx([ks1, m1, ks2, m2], rel=1e-2)
