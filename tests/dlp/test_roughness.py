"""Sa and Sq against closed forms."""

import math

import numpy as np
import pytest

from gamut.dlp.roughness import levelled, sa_um, sq_um
from gamut.errors import InvalidParameterError


def test_sinusoid_closed_forms():
    """z = a sin(2 pi x / L) over whole periods: Sq = a / sqrt(2), Sa = 2 a / pi."""
    x = (np.arange(4000) + 0.5) / 4000 * 5.0
    z = np.tile(3.0 * np.sin(2 * np.pi * x) + 7.0, (10, 1))
    assert sq_um(z) == pytest.approx(3.0 / math.sqrt(2), rel=1e-6)
    assert sa_um(z) == pytest.approx(6.0 / math.pi, rel=1e-5)  # midpoint rule on the kink of |sin|


def test_gaussian_heights_have_sa_over_sq_sqrt_two_over_pi():
    z = np.random.default_rng(1).normal(4.0, 2.0, (600, 600))
    assert sq_um(z) == pytest.approx(2.0, rel=0.01)
    assert sa_um(z) / sq_um(z) == pytest.approx(math.sqrt(2 / math.pi), rel=0.01)


def test_flat_is_zero_and_plane_levelling_removes_a_tilt():
    k, i = np.indices((50, 80), dtype=float)
    tilted = 0.3 * i - 0.1 * k + 5.0
    assert sa_um(np.full((5, 5), 2.5)) == 0.0
    assert sq_um(tilted) > 1.0 and sq_um(tilted, level="plane") < 1e-12
    bumps = tilted + np.sin(i)
    assert sq_um(bumps, level="plane") == pytest.approx(sq_um(np.sin(i)), rel=0.05)
    assert np.allclose(levelled(bumps, "plane").mean(), 0.0)


def test_bad_input_is_refused():
    with pytest.raises(InvalidParameterError):
        sa_um(np.zeros((3, 3)), level="robust")
    with pytest.raises(InvalidParameterError):
        sq_um(np.zeros(0))
