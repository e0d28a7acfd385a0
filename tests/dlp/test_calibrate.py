"""Calibration fits: round trips from known parameters with noise, refusals, and the shipped fit against Table 1."""

import math

import numpy as np
import pytest

from gamut.dlp import DLPPrinter
from gamut.dlp.calibrate import LUONGO2020_TABLE1, UNFITTED_CELL, fit_cure_law, fit_surface, model_roughness
from gamut.errors import InvalidParameterError
from gamut.profiles import load_profile

TRUE = {"alpha_um": 17.71, "beta_um": 10.24, "gamma": -0.01}  # the published law [Luongo2020]_
GREY = np.linspace(0.0, 1.0, 21)


def gradient_print(rng, sigma_um=0.3, grey=GREY, law=TRUE):
    """Heights of a gradient print under the law, measured with Gaussian noise; pads below the threshold grow 0."""
    h = np.asarray(DLPPrinter(**law).cure_height(grey)) * 18.0
    grown = h > 0
    return grey, np.where(grown, np.maximum(h + rng.normal(0.0, sigma_um, grey.size), 1e-3), 0.0)


def test_cure_law_round_trip_recovers_the_parameters_within_their_errors():
    g, h = gradient_print(np.random.default_rng(1))
    fit = fit_cure_law(g, h)
    for key, value in TRUE.items():
        est = getattr(fit, key)
        assert abs(est - value) < 3 * fit.stderr[key], (key, est, fit.stderr[key])
        lo, hi = fit.ci95[key]
        assert lo < est < hi
    assert fit.threshold == pytest.approx(math.exp(-17.71 / 10.24) - 0.01, abs=3 * fit.threshold_stderr)
    assert 0 < fit.rms_um < 0.3 and fit.dof == int(np.sum(h > 0)) - 3  # the least-squares residual is below the noise
    assert fit.highest_zero is not None and fit.highest_zero < fit.threshold


def test_cure_law_confidence_intervals_cover_the_truth_95_percent_of_the_time():
    rng = np.random.default_rng(2026)
    trials = 300
    covered = {k: 0 for k in TRUE}
    z = {k: [] for k in TRUE}
    for _ in range(trials):
        fit = fit_cure_law(*gradient_print(rng, sigma_um=0.4))
        for key, value in TRUE.items():
            lo, hi = fit.ci95[key]
            covered[key] += lo <= value <= hi
            z[key].append((getattr(fit, key) - value) / fit.stderr[key])
    for key, n in covered.items():
        # binomial(300, 0.95): 285 +- 3.8; the t-interval of a non-linear fit is approximate
        assert 0.90 <= n / trials <= 0.99, (key, n / trials)
        # the standard errors are the spread of the estimates: z-scores of mean ~0 and std ~1
        assert abs(np.mean(z[key])) < 0.25 and 0.8 < np.std(z[key]) < 1.25, (key, np.mean(z[key]), np.std(z[key]))


def test_cure_law_without_zero_pads_and_with_repeated_levels():
    rng = np.random.default_rng(3)
    grey = np.repeat(np.linspace(0.3, 1.0, 5), 3)
    g, h = gradient_print(rng, sigma_um=0.2, grey=grey)
    fit = fit_cure_law(g, h)
    assert fit.highest_zero is None and fit.dof == 15 - 3
    assert abs(fit.beta_um - 10.24) < 3 * fit.stderr["beta_um"]


@pytest.mark.parametrize(
    ("grey", "height", "name", "words"),
    [
        ([0.1, 0.5, 0.8, 1.0], [0.0, 11.0, 15.4, 17.8], "height_um", "at least 4"),  # 3 grown levels
        ([0.1, 0.2, 0.5, 1.0], [0.0, 0.0, 0.0, 0.0], "height_um", "no level grew"),
        ([0.2, 0.4, math.nan, 0.8, 1.0], [1.0, 8.0, 11.0, 15.0, 17.8], "grey", "finite"),
        ([0.2, 0.4, 0.6, 0.8, 1.0], [1.0, 8.0, math.inf, 15.0, 17.8], "height_um", "finite"),
        ([0.2, 0.4, 0.6, 0.8, 255.0], [1.0, 8.0, 12.0, 15.0, 17.8], "grey", "[0, 1]"),
        ([0.2, 0.4, 0.6, 0.8, 1.0], [1.0, -8.0, 12.0, 15.0, 17.8], "height_um", ">= 0"),
        ([0.2, 0.4, 0.6], [1.0, 8.0], "grey", "values"),
    ],
)
def test_cure_law_refuses_what_cannot_determine_it(grey, height, name, words):
    with pytest.raises(InvalidParameterError) as exc:
        fit_cure_law(grey, height)
    assert exc.value.name == name and words in exc.value.message


def test_cure_law_refuses_a_level_that_grew_nothing_far_above_the_threshold():
    g, h = gradient_print(np.random.default_rng(5), sigma_um=0.1)
    h = h.copy()
    h[np.isclose(g, 0.6)] = 0.0  # a pad at 60 % exposure that grew nothing: the law would give 12.6 um
    with pytest.raises(InvalidParameterError) as exc:
        fit_cure_law(g, h)
    assert exc.value.name == "height_um" and "grew nothing" in exc.value.message


def test_surface_round_trip_recovers_known_parameters():
    """Synthetic Sa, Sq from k = 1.5, s = 1.2 with 3 % measurement noise; the fit finds them within 3 standard errors."""
    cells = np.array([(0.625, 16.0), (2.0, 16.0), (3.0, 16.0), (0.625, 32.0), (3.0, 32.0), (1.0, 24.0)])
    truth = DLPPrinter(step_gain=1.5, ground_scale=1.2)
    size = (1.0, 1.0)
    clean = model_roughness(truth, cells[:, 0], cells[:, 1], size_mm=size)
    noisy = clean * (1.0 + 0.03 * np.random.default_rng(11).standard_normal(clean.shape))
    noisy[:, 1] = np.maximum(noisy[:, 1], noisy[:, 0])
    fit = fit_surface(cells[:, 0], cells[:, 1], noisy[:, 0], noisy[:, 1], DLPPrinter(), size_mm=size)
    for key, value in (("step_gain", 1.5), ("ground_scale", 1.2)):
        est = getattr(fit, key)
        assert abs(est - value) < 3 * fit.stderr[key], (key, est, fit.stderr)
        assert fit.ci95[key][0] < est < fit.ci95[key][1]
    assert fit.rms_relative < 0.06 and fit.dof == 2 * len(cells) - 2


def test_surface_fit_refuses_bad_tables():
    for kwargs, name in (
        ({"amplitude": [1.0], "frequency": [16.0], "sa": [2.0], "sq": [2.5]}, "A"),  # one sample
        ({"amplitude": [1.0, 2.0], "frequency": [16.0, 0.0], "sa": [2.0, 3.0], "sq": [2.5, 3.5]}, "B"),
        ({"amplitude": [1.0, 2.0], "frequency": [16.0, 32.0], "sa": [2.0, 3.0], "sq": [2.5, 2.9]}, "sq_um"),  # Sq < Sa
        ({"amplitude": [1.0, 2.0], "frequency": [16.0, 32.0], "sa": [2.0, math.nan], "sq": [2.5, 3.5]}, "sa_um"),
    ):
        with pytest.raises(InvalidParameterError) as exc:
            fit_surface(**kwargs)
        assert exc.value.name == name


@pytest.fixture(scope="module")
def shipped():
    profile = load_profile("dlp")
    printer = DLPPrinter.from_profile(profile.dlp)
    table = np.array(LUONGO2020_TABLE1)
    model = model_roughness(printer, [*table[:, 0], UNFITTED_CELL[0]], [*table[:, 1], UNFITTED_CELL[1]])
    return profile, printer, table, model


def test_shipped_profile_reproduces_luongo2020_table1_within_its_recorded_residuals(shipped):
    profile, printer, _, model = shipped
    prov = profile.section_provenance("dlp.surface")
    assert printer.step_gain > 0 and printer.ground_scale > 0 and prov["measured"] is False
    rows = prov["residuals"]
    assert [(r["A"], r["B"], r["sa_um"], r["sq_um"]) for r in rows] == [tuple(c) for c in LUONGO2020_TABLE1]
    for row, (sa, sq) in zip(rows, model[:5], strict=True):
        assert sa / row["sa_um"] - 1 == pytest.approx(row["residual_sa"], abs=0.002)
        assert sq / row["sq_um"] - 1 == pytest.approx(row["residual_sq"], abs=0.002)
        assert abs(sa / row["sa_um"] - 1) < 0.2 and abs(sq / row["sq_um"] - 1) < 0.2
    pred = prov["predictions"][0]
    assert (pred["A"], pred["B"]) == UNFITTED_CELL and pred["model_sq_um"] == pytest.approx(model[5, 1], abs=0.01)


def test_shipped_model_has_the_trends_the_paper_measured(shipped):
    """Roughness rises with A and with B (31-44 % from B = 16 to 32), and Sq at (3, 32) exceeds one layer's 9 um."""
    _, _, _, model = shipped
    sa = {(a, b): v for (a, b, *_), v in zip(LUONGO2020_TABLE1, model[:5, 0], strict=True)}
    sq = {(a, b): v for (a, b, *_), v in zip(LUONGO2020_TABLE1, model[:5, 1], strict=True)}
    for a in (0.625, 3.0):
        assert sa[(a, 32.0)] > 1.1 * sa[(a, 16.0)] and sq[(a, 32.0)] > 1.1 * sq[(a, 16.0)]
    assert sa[(0.625, 16.0)] < sa[(2.0, 16.0)] < sa[(3.0, 16.0)]
    assert sq[(3.0, 32.0)] > 9.0
    assert sa[(2.0, 16.0)] < model[5, 0] < sa[(3.0, 32.0)]  # the unfitted cell between its neighbours


def test_published_model_does_not_see_the_frequency():
    """Without the over-shoot B only rescales x: Sa at B = 16 and 32 agree (why the calibration needs a lateral term)."""
    m = model_roughness(DLPPrinter(), [3.0, 3.0], [16.0, 32.0])
    assert m[1, 0] == pytest.approx(m[0, 0], rel=0.03)
