"""Why a match is not closer: out-of-gamut targets get the closest recipe and the reason that holds, in-gamut ones none."""

from __future__ import annotations

import numpy as np
import pytest

from gamut.errors import InvalidParameterError
from gamut.match.limits import (
    ANISOTROPY_MARGIN,
    MARGIN,
    OUTSIDE_RELATIVE_ERROR,
    explain_limits,
    family_reach,
    gamut_reach,
    incidence_stats,
)
from gamut.match.quadrature import target_table
from gamut.match.targets import AshikhminShirleyTarget, BlinnPhongTarget, FunctionTarget, MicrofacetTarget
from gamut.simulate.table import lobe_widths
from tests.match.test_gamut import GRID, KD_BASE, KS, WI, dlp_target, iso_target, matcher


def kinds(reasons):
    return [r.split(":")[0] for r in reasons]


@pytest.mark.parametrize("target", [BlinnPhongTarget(0.0, 0.9, 1e5), MicrofacetTarget.isotropic("ggx", 0.0, 0.9, 0.002)],
                         ids=["blinn-phong-1e5", "ggx-0.002"])
def test_a_near_mirror_is_too_specular_and_gets_the_sharpest_recipe(target):
    for printer in ("polyjet", "dlp"):
        (best,) = matcher().match(target, printer=printer)
        assert "too specular" in kinds(best.limits)
        assert all(k in ("too specular", "too bright", "too dark") for k in kinds(best.limits))  # a mirror is not anisotropic
        if printer == "polyjet":  # the sharpest lobe of its family
            assert best.params.get("m", 100.0) == best.params.get("nu", 100.0) == best.params.get("nv", 100.0) == 100.0
        else:  # the smoothest DLP surface
            assert (best.params["A"], best.params["B"]) == (1.0, 10.0)
    (best,) = matcher().match(target)
    message = next(r for r in best.limits if r.startswith("too specular"))
    assert "1/sr" in message and "sharpest lobe" in message


def test_a_dark_matte_is_too_dark():
    (best,) = matcher().match(BlinnPhongTarget(0.001, 0.0, 1.0))
    assert "too dark" in kinds(best.limits)
    message = next(r for r in best.limits if r.startswith("too dark"))
    assert "albedo 0.001 " in message  # a Lambertian kd = 0.001 reflects 0.001 of the light at every incidence
    assert "too bright" not in kinds(best.limits) and "too specular" not in kinds(best.limits)


def test_a_bright_white_is_too_bright():
    (best,) = matcher().match(BlinnPhongTarget(1.0, 0.0, 1.0), printer="polyjet")
    assert "too bright" in kinds(best.limits) and "too dark" not in kinds(best.limits)


@pytest.mark.parametrize(("target", "printer"), [(iso_target(30.0, 0.45), "any"), (iso_target(100.0, 0.9), "polyjet"),
                                                 (dlp_target(3.0, 50.0), "dlp")])
def test_an_in_gamut_target_has_no_reason(target, printer):
    (best,) = matcher().match(target, printer=printer)
    assert best.error < 1e-4
    assert best.limits == []


def test_anisotropy_beyond_the_gamut():
    """Width ratios u/v of the gamut's lobes lie within about [0.6, 1.7]; nu = 2, nv = 200 gives about 4."""
    target = AshikhminShirleyTarget(0.02, 0.5, 2.0, 200.0)
    (best,) = matcher().match(target, printer="polyjet")
    assert "anisotropy beyond the gamut" in kinds(best.limits)
    assert best.family == "polyjet_anisotropic" and (best.params["nu"], best.params["nv"]) == (30.0, 100.0)
    assert "too specular" not in kinds(best.limits)


def test_a_retro_reflector_is_outside_by_its_error():
    """A lobe about wi (retro-reflection) has albedo, sharpness and width ratio inside the gamut's ranges, but not its place."""

    def retro(wi, wo):
        c = np.clip(np.sum(wi * wo, axis=-1), 0.0, 1.0)
        return KD_BASE / np.pi + 0.3 * (30.0 + 8.0) / (8.0 * np.pi) * c**30.0

    (best,) = matcher().match(FunctionTarget(retro, lobe_width=0.3), printer="polyjet")
    assert len(best.limits) == 1 and best.limits[0].startswith(f"outside the gamut by error {best.error:.3g}")


def test_stats_of_analytic_rows():
    """Lambert: albedo kd, sharpness = max cos / pi, lobe undefined (no power above the floor); widths as lobe_widths."""
    lam = target_table(BlinnPhongTarget(0.4, 0.0, 1.0), WI, GRID)
    s = incidence_stats(lam, GRID)
    np.testing.assert_allclose(s.albedo, 0.4, rtol=1e-6)
    np.testing.assert_allclose(s.sharpness, GRID.centres[:, 2].max() / np.pi, rtol=1e-6)
    assert np.all(np.isnan(s.anisotropy))
    lobe = target_table(AshikhminShirleyTarget(0.0, 0.9, 30.0, 100.0), WI, GRID)
    s = incidence_stats(lobe, GRID)
    for i in range(len(WI)):  # no floor to remove for a lobe alone: the ratio of lobe_widths (up to the row's minimum)
        wu, wv = lobe_widths(lobe[i] - lobe[i].min(), GRID)
        assert s.anisotropy[i] == pytest.approx(wu / wv, rel=1e-9)
        assert s.anisotropy[i] > 1.3  # nu < nv: wider along u
    with pytest.raises(InvalidParameterError, match="tables"):
        incidence_stats(np.full((3, GRID.size), np.nan), GRID)


def test_explain_limits_thresholds():
    """Margins: a target 5 % beyond the range gets no reason, 20 % does; the generic reason switches at its threshold."""
    tables = np.stack([eq * (1.0 - a) + a * target_table(BlinnPhongTarget(0.0, KS, 30.0), WI, GRID)
                       for a, eq in ((0.2, KD_BASE / np.pi), (0.8, KD_BASE / np.pi))])
    reach = gamut_reach("polyjet", [("polyjet_isotropic", tables, WI)], GRID)
    darkest = tables[0]
    assert explain_limits([darkest * (1 - MARGIN / 2)], reach, GRID, error=0.0, target_size=1.0) == []
    (reason,) = explain_limits([darkest * (1 - 2 * MARGIN)], reach, GRID, error=0.0, target_size=1.0)
    assert reason.startswith("too dark")
    assert explain_limits([darkest], reach, GRID, error=0.9 * OUTSIDE_RELATIVE_ERROR, target_size=1.0) == []
    (generic,) = explain_limits([darkest], reach, GRID, error=1.1 * OUTSIDE_RELATIVE_ERROR, target_size=1.0)
    assert generic.startswith("outside the gamut by error 0.11")
    assert family_reach("f", tables, WI, GRID).tables == 2
    assert gamut_reach("dlp", [("dlp_noise", tables[:0], WI)], GRID).families == ()
    with pytest.raises(InvalidParameterError, match="targets"):
        explain_limits([darkest, darkest], reach, GRID, error=0.0, target_size=1.0)


def test_an_isotropic_target_is_never_anisotropy_beyond_the_gamut():
    """A family whose oblique lobes are elongated (as the domes' are) and round at normal incidence, as every
    isotropic surface's: a round Blinn-Phong target lies within its reach; only normal incidence compares anisotropy."""
    round_rows = target_table(BlinnPhongTarget(0.0, KS, 100.0), WI, GRID)
    long_rows = target_table(AshikhminShirleyTarget(0.0, KS, 30.0, 100.0), WI, GRID)
    rows = np.where((np.arange(len(WI)) == 0)[:, None], round_rows, long_rows)  # round at 0 deg, wider along u beyond
    tables = np.stack([KD_BASE / np.pi * (1.0 - a) + a * rows for a in (0.3, 0.9)])
    reach = gamut_reach("polyjet", [("polyjet_isotropic", tables, WI)], GRID)
    stats = incidence_stats(tables, GRID)
    assert np.all(stats.anisotropy[:, 1:] > 1.2 * ANISOTROPY_MARGIN) and np.allclose(stats.anisotropy[:, 0], 1.0, atol=0.02)
    target = target_table(BlinnPhongTarget(KD_BASE * 0.4, 0.6 * KS, 100.0), WI, GRID)
    assert abs(incidence_stats(target, GRID).anisotropy[1] - 1.0) < 0.05  # round at 30 deg, outside the family's ratios there
    assert "anisotropy beyond the gamut" not in kinds(explain_limits([target], reach, GRID, error=0.0, target_size=1.0))
    wide = target_table(AshikhminShirleyTarget(KD_BASE * 0.4, 0.6 * KS, 2.0, 200.0), WI, GRID)  # ratio ~4 at 0 deg
    assert "anisotropy beyond the gamut" in kinds(explain_limits([wide], reach, GRID, error=0.0, target_size=1.0))


def test_a_reason_quotes_the_incidence_it_holds_at_most_and_skips_unknown_and_undefined_ones():
    """Too dark at 0, 30 and 60 degrees by 2x, 4x and 4x: the message quotes 30 degrees (the first of the worst);
    60 degrees alone when 30 is not known; a range no table defines (NaN) and a statistic none can (NaN) say nothing."""
    from gamut.match.limits import FamilyReach, IncidenceStats, _violations
    from gamut.simulate import incidence_directions

    wi = incidence_directions([0.0, 30.0, 60.0])
    ranges = np.array([[0.2, 0.5]] * 3)
    fam = FamilyReach("f", wi, ranges, np.array([[1.0, 2.0], [1.0, 2.0], [np.nan, np.nan]]), ranges, 4)
    stats = IncidenceStats(np.array([0.1, 0.05, 0.05]), np.ones(3), np.array([5.0, np.nan, 9.0]), np.full(3, np.nan))
    worst = _violations(stats, fam, np.ones(3, bool), "polyjet")
    assert worst["dark"][0] == pytest.approx(4.0) and "theta_i = 30 deg" in worst["dark"][1]
    assert "theta_i = 60 deg" in _violations(stats, fam, np.array([True, False, True]), "polyjet")["dark"][1]
    # too specular at 0 degrees only: 30 has no statistic, 60 no range
    assert worst["specular"][0] == pytest.approx(2.5) and "theta_i = 0 deg" in worst["specular"][1]
    assert set(worst) == {"dark", "specular"}
