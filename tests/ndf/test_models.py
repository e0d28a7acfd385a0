"""NDF models: normalisation by quadrature, sampler against pdf, limits and identities."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from gamut.errors import InvalidParameterError
from gamut.ndf import AshikhminShirley, BlinnPhong, fold_azimuth, make_ndf
from gamut.ndf.base import azimuth, directions_from_angles, ks_distance

MODELS = [BlinnPhong(1.0), BlinnPhong(10.0), BlinnPhong(100.0), BlinnPhong(1000.0), BlinnPhong(1e4),
          AshikhminShirley(20.0, 400.0), AshikhminShirley(100.0, 10.0), AshikhminShirley(0.0, 1000.0), AshikhminShirley(5.0, 5.0)]


def hemisphere_quadrature(width: float, n_theta: int = 200, n_phi: int = 2048):
    """Gauss-Legendre nodes (directions) and solid-angle weights, dense near the pole for sharp lobes."""
    x, w = np.polynomial.legendre.leggauss(n_theta)
    edges = np.unique(np.clip([0.0, 3 * width, 10 * width, 30 * width, np.pi / 2], 0, np.pi / 2))
    th, wt = [], []
    for a, b in itertools.pairwise(edges):
        th.append(0.5 * (b - a) * (x + 1) + a)
        wt.append(0.5 * (b - a) * w)
    th, wt = np.concatenate(th), np.concatenate(wt)
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi  # periodic: midpoint rule is spectrally accurate
    T, P = np.meshgrid(th, phi, indexing="ij")
    W = (wt * np.sin(th))[:, None] * (2 * np.pi / n_phi)
    return directions_from_angles(np.cos(T), P), W


def lobe_width(ndf) -> float:
    p = ndf.params()
    e = p["m"] if "m" in p else min(p["nu"], p["nv"])
    return 1.0 / np.sqrt(e + 1.0)


@pytest.mark.parametrize("ndf", MODELS, ids=repr)
def test_normalisations_integrate_to_one(ndf):
    h, w = hemisphere_quadrature(lobe_width(ndf))
    area = np.sum(ndf.evaluate(h, "area") * h[..., 2] * w)
    solid = np.sum(ndf.evaluate(h, "solid_angle") * w)
    assert area == pytest.approx(1.0, abs=1e-6)
    assert solid == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("ndf", MODELS, ids=repr)
def test_sampler_matches_pdf_chi_square(ndf):
    """Counts of 200 000 samples in (cos theta, phi) bins against the pdf integrated by quadrature."""
    rng = np.random.default_rng(12345)
    h = ndf.sample(rng.random((200_000, 2)))
    n_mu, n_phi = 12, 16
    # cos-theta bin edges roughly equiprobable for the lobe width (any edges are valid)
    e = 1.0 / lobe_width(ndf) ** 2 - 1.0
    mu_edges = np.linspace(0, 1, n_mu + 1) ** (1.0 / (e + 1.0))
    mu_edges[0], mu_edges[-1] = 0.0, 1.0
    phi_edges = np.linspace(0, 2 * np.pi, n_phi + 1)
    counts, _, _ = np.histogram2d(h[:, 2], azimuth(h), bins=[mu_edges, phi_edges])
    gx, gw = np.polynomial.legendre.leggauss(24)
    expected = np.zeros((n_mu, n_phi))
    for i in range(n_mu):
        a, b = mu_edges[i], mu_edges[i + 1]
        # composite rule: pieces shrinking geometrically towards b resolve mu^e for large e
        cuts = 1.0 - (1.0 - b) * 2.0 ** np.arange(0, 40)
        sub = np.unique(np.concatenate([[a, b], cuts[(cuts > a) & (cuts < b)]]))
        mu = np.concatenate([0.5 * (q - p) * (gx + 1) + p for p, q in itertools.pairwise(sub)])
        wm = np.concatenate([0.5 * (q - p) * gw for p, q in itertools.pairwise(sub)])
        for j in range(n_phi):
            ph = 0.5 * (phi_edges[j + 1] - phi_edges[j]) * (gx + 1) + phi_edges[j]
            wp = 0.5 * (phi_edges[j + 1] - phi_edges[j]) * gw
            M, P = np.meshgrid(mu, ph, indexing="ij")
            expected[i, j] = np.sum(ndf.pdf(directions_from_angles(M, P)) * wm[:, None] * wp[None, :])  # d omega = d mu d phi
    assert expected.sum() == pytest.approx(1.0, abs=1e-6)
    expected *= len(h)
    keep = expected > 5
    chi2, p = stats.chisquare(counts[keep], expected[keep] * counts[keep].sum() / expected[keep].sum())
    assert p > 1e-3, f"chi2={chi2:.1f}, p={p:.2e}"


@pytest.mark.parametrize("ndf", MODELS, ids=repr)
def test_marginal_cdfs_match_samples(ndf):
    h = ndf.sample(np.random.default_rng(7).random((100_000, 2)))
    # 1.95 / sqrt(n) is the 0.1 % critical value of the KS distance
    assert ks_distance(h[:, 2], ndf.cdf_cos_theta) < 1.95 / np.sqrt(len(h))
    assert ks_distance(fold_azimuth(azimuth(h)), ndf.cdf_phi_folded) < 1.95 / np.sqrt(len(h))


@given(m=st.floats(0.5, 5000.0), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=50, deadline=None)
def test_ashikhmin_shirley_isotropic_equals_blinn_phong(m, seed):
    u = np.random.default_rng(seed).random((64, 2))
    bp, aniso = BlinnPhong(m), AshikhminShirley(m, m)
    h = bp.sample(u)
    np.testing.assert_allclose(aniso.sample(u), h, atol=1e-12)
    for norm in ("area", "solid_angle"):
        np.testing.assert_allclose(aniso.evaluate(h, norm), bp.evaluate(h, norm), rtol=1e-10)


@given(nu=st.floats(0.0, 3000.0), nv=st.floats(0.0, 3000.0), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=50, deadline=None)
def test_samples_are_unit_upper_hemisphere_and_pdf_positive(nu, nv, seed):
    ndf = AshikhminShirley(nu, nv)
    h = ndf.sample(np.random.default_rng(seed).random((256, 2)))
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-12)
    assert np.all(h[:, 2] >= 0.0)
    assert np.all(ndf.pdf(h[h[:, 2] > 1e-3]) > 0.0)
    # the area and solid-angle forms differ only by their constants
    ratio = ndf.evaluate(h, "area") / np.maximum(ndf.evaluate(h, "solid_angle"), 1e-300)
    ok = ndf.evaluate(h, "solid_angle") > 1e-290
    np.testing.assert_allclose(ratio[ok], np.sqrt((nu + 2) * (nv + 2) / ((nu + 1) * (nv + 1))), rtol=1e-9)


def test_below_horizon_is_zero_and_symmetry():
    ndf = AshikhminShirley(20.0, 400.0)
    h = ndf.sample(np.random.default_rng(3).random((100, 2)))
    assert np.all(ndf.evaluate(h * [1, 1, -1]) == 0.0)
    for mirror in ([-1, -1, 1], [-1, 1, 1], [1, -1, 1]):
        np.testing.assert_allclose(ndf.evaluate(h * mirror), ndf.evaluate(h), rtol=1e-12)


def test_anisotropy_axis_convention():
    """n_u is the exponent along +x: a large n_u makes the lobe narrow in x, so D falls faster along x."""
    ndf = AshikhminShirley(400.0, 20.0)
    tilt = np.deg2rad(5.0)
    along_x = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    along_y = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    assert ndf.evaluate(along_x) < ndf.evaluate(along_y)


@pytest.mark.parametrize(
    ("name", "params", "bad"),
    [("blinn-phong", {"m": 0.0}, "m"), ("blinn-phong", {"m": -1.0}, "m"), ("blinn-phong", {"m": float("nan")}, "m"),
     ("ashikhmin-shirley", {"nu": -1.0, "nv": 1.0}, "nu"), ("ashikhmin-shirley", {"nu": 1.0, "nv": -0.5}, "nv"),
     ("phong", {"m": 1.0}, "ndf"), ("blinn-phong", {}, "m"), ("blinn-phong", {"m": 1.0, "nu": 2.0}, "nu")],
)
def test_bad_parameters_are_named(name, params, bad):
    with pytest.raises(InvalidParameterError) as err:
        make_ndf(name, **params)
    assert err.value.name == bad
    assert isinstance(err.value, ValueError)
