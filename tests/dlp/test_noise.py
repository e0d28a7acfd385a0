"""Sparse convolution noise: against a plain transcription of DESIGN section 5, and its statistics."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.dlp.noise import NOISE_SCALE, SEED_PERIOD, cell_impulses, lcg_sequence, noise_at, noise_plane
from gamut.errors import InvalidParameterError


def reference_noise(p):
    """Luongo et al. 2020 Appendix A line by line, in plain Python: one LCG sequence t_0 = 0, t_{n+1} = (3125 t_n + 49)
    mod 65536, rnd(t_n) = t_{n+1} / 65536; impulse j of cell q has the sequence index n = 4 (N q.a + j), weight
    rnd(t_n) and offsets rnd(t_{n+1}), rnd(t_{n+2}), rnd(t_{n+3}); the 8 cells around p, the cubic kernel."""
    n_imp = 30

    def t(n):  # the n-th state of the sequence, stepped from t_0 = 0 (memoised: the period is 65536)
        while len(_STATES) <= n:
            _STATES.append((3125 * _STATES[-1] + 49) % 65536)
        return _STATES[n]

    def rnd(n):
        return t(n + 1) / 65536

    q0 = [math.floor(c - 0.5) for c in p]
    total = 0.0
    for i in range(8):
        q = (q0[0] + i % 2, q0[1] + (i // 2) % 2, q0[2] + (i // 4) % 2)
        for j in range(1, n_imp + 1):
            n = (4 * (n_imp * (q[0] * 1 + q[1] * 1000 + q[2] * 576) + j)) % 65536  # Python %: non-negative
            w = rnd(n) * (1 - 2 * (j % 2))
            xi = (rnd(n + 1), rnd(n + 2), rnd(n + 3))
            v = [q[k] + xi[k] - p[k] for k in range(3)]
            vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
            if vv < 0.25:
                total += w * (1 - 4 * vv) ** 3
    return 4 / (5 * n_imp ** (1 / 3)) * total


_STATES = [0]


RNG = np.random.default_rng(20240601)
EDGES = [[0, 0, 0], [0.5, 0.5, 0.5], [-0.5, 3, 1]]  # on cell boundaries
POINTS = np.concatenate([RNG.uniform(-40, 40, (60, 3)), RNG.uniform(-3e4, 3e4, (20, 3)), EDGES])
REFERENCE = np.array([reference_noise(tuple(p)) for p in POINTS])


def test_constants_are_the_published_ones():
    assert NOISE_SCALE == pytest.approx(4 / (5 * 30 ** (1 / 3)), rel=1e-15)
    assert SEED_PERIOD == 8192  # 65536 / gcd(4 N, 65536)


def test_the_sequence_is_the_lcg_from_zero_with_full_period():
    seq = lcg_sequence()
    assert seq[0] == 0 and seq[1] == 49 and seq[2] == (3125 * 49 + 49) % 65536
    assert np.array_equal(seq[1:], (3125 * seq[:-1] + 49) % 65536)
    assert (3125 * int(seq[-1]) + 49) % 65536 == 0  # back to t_0 after 65536 steps
    assert len(np.unique(seq)) == 65536  # full period: every state once


def test_impulses_index_the_one_sequence():
    """Impulse j of cell key s: index n = 4 (N s + j) mod 65536; w = rnd(t_n), xi = rnd(t_{n+1..n+3}), rnd = t_{n+1}/65536."""
    w, xi = cell_impulses([0, -1, 12345])
    seq = lcg_sequence()
    n = (4 * (30 * -1 + 1)) % 65536  # cell key -1, impulse j = 1 (odd: negative weight)
    assert w[1, 0] == -seq[n + 1] / 65536
    assert tuple(xi[1, 0]) == tuple(seq[n + 2 : n + 5] / 65536)
    assert np.all(w[:, 1::2] >= 0) and np.all(w[:, 0::2] <= 0)  # j = 2, 4, ... positive
    assert np.all((xi >= 0) & (xi < 1))


def test_neighbouring_cells_are_not_affine_images_of_each_other():
    """The misreading (n taken as the LCG state) made cell q + (1, 0, 0) hold cell q's impulses shifted by one constant
    per draw; with n an index into the sequence the shifts are spread over [0, 1)."""
    w, xi = cell_impulses(np.arange(-50, 50))
    draws = np.concatenate([np.abs(w)[..., None], xi], axis=-1)
    shift = np.mod(draws[1:] - draws[:-1], 1.0)
    assert np.all(shift.std(axis=(0, 1)) > 0.2)  # uniform on [0, 1) has std 0.289; the misreading had 0


def test_general_path_equals_the_transcription():
    assert np.max(np.abs(noise_at(POINTS) - REFERENCE)) < 1e-12


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-12), (np.float32, 1e-6)])
def test_plane_path_equals_the_transcription(dtype, tol):
    for z in (0.0, 0.37, -2.81):
        pts = POINTS.copy()
        pts[:, 2] = z
        ref = np.array([reference_noise(tuple(p)) for p in pts[:40]])
        assert np.max(np.abs(noise_plane(pts[:40, 0], pts[:40, 1], z, dtype=dtype) - ref)) < tol


@settings(max_examples=40, deadline=None)
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(0.01, 3.0), st.integers(1, 40), st.integers(1, 40))
def test_plane_grid_equals_the_general_path(x0, y0, step, nx, ny):
    x = x0 + step * np.arange(nx)
    y = y0 + step * np.arange(ny)
    grid = noise_plane(x[None, :], y[:, None], dtype=np.float64, threads=2)
    X, Y = np.meshgrid(x, y)
    points = np.stack([X, Y, np.zeros_like(X)], axis=-1)
    assert grid.shape == (ny, nx)
    assert np.max(np.abs(grid - noise_at(points))) < 1e-12


def test_deterministic_and_thread_independent():
    x = np.linspace(-5, 60, 301)
    a = noise_plane(x[None, :], x[:, None], threads=1)
    b = noise_plane(x[None, :], x[:, None], threads=2)
    assert np.array_equal(a, b)
    assert np.array_equal(a, noise_plane(x[None, :], x[:, None], threads=1))


def test_the_seed_period_is_a_symmetry_of_the_definition():
    """Sequence indices depend on q.a modulo 8192: shifts by 8192 cells along x, (1000, -1, 0) or (576, 0, -1) change nothing."""
    p = POINTS[:30]
    for shift in ((8192, 0, 0), (1000, -1, 0), (576, 0, -1)):
        assert np.max(np.abs(noise_at(p + np.array(shift)) - noise_at(p))) < 1e-9


def test_mean_near_zero_and_bounded():
    x = 0.37 * np.arange(1200) - 200.0  # 1.44 million samples over about 200 000 cells
    v = noise_plane(x[None, :], x[:, None])
    assert abs(v.mean()) < 0.01 < 0.1 < v.std()  # mean small against the spread (std about 0.149)
    assert np.max(np.abs(v)) < 1.0  # DESIGN: "in about [-1, 1]"


def test_continuous_with_differences_linear_in_the_step():
    """C^1: neighbouring samples differ by O(step), and halving the step halves the largest difference."""
    base = RNG.uniform(-100, 100, 20000)
    y = RNG.uniform(-100, 100, 20000)
    diffs = []
    for step in (1e-3, 5e-4):
        diffs.append(np.max(np.abs(noise_plane(base + step, y, dtype=np.float64) - noise_plane(base, y, dtype=np.float64))))
    assert diffs[0] / 1e-3 < 10.0  # a Lipschitz constant of order one (the kernel's gradient is at most 3.4)
    assert diffs[0] / diffs[1] == pytest.approx(2.0, rel=0.05)


def test_no_grid_aligned_peaks_in_the_power_spectrum():
    """No lattice artefact worth the name: within one bin of (k, 0), (0, k), (k, k) cycles per cell lies under 0.5 % of
    the variance. (Not zero: consecutive LCG states are correlated, so an impulse's weight and x offset are too, and
    0.14 % of the variance sits near (1, 0) cycles per cell, against 0.008 % for independent impulses: a property of
    the definition, see gamut/dlp/noise.py.)"""
    n, step = 512, 1 / 8  # 64 x 64 cells, 8 samples per cell
    x = (np.arange(n) + 0.5) * step + 3.1
    v = noise_plane(x[None, :], x[:, None], dtype=np.float64)
    power = np.abs(np.fft.fft2(v - v.mean())) ** 2
    total = power.sum()
    df = 1.0 / (n * step)
    for fx, fy in ((1, 0), (0, 1), (1, 1), (1, -1), (2, 0), (0, 2), (2, 2), (3, 0), (0, 3)):
        i, j = round(fx / df), round(fy / df)
        local = max(power[(j + dj) % n, (i + di) % n] for dj in (-1, 0, 1) for di in (-1, 0, 1))
        assert local < 5e-3 * total, (fx, fy, local / total)


def test_bad_points_are_refused():
    with pytest.raises(InvalidParameterError, match="points"):
        noise_at(np.zeros((4, 2)))
    with pytest.raises(InvalidParameterError, match="finite"):
        noise_plane(np.array([0.0, np.nan]), 0.0)


def _pattern_field(b_per_mm=32.0, size_mm=2.0, pitch_um=7.54):
    """noise(B p) over a size x size mm patch sampled at the projector's 1x pitch: (field, sample spacing in cells)."""
    n = round(size_mm * 1000.0 / pitch_um)
    step = pitch_um / 1000.0 * b_per_mm  # cells per sample
    x = (np.arange(n) + 0.5) * step + 0.37
    return noise_plane(x[None, :], x[:, None] + 11.0, dtype=np.float64), step


def test_isotropic_slopes_on_a_2mm_patch_at_b32():
    """Equal slopes along x and y (the misreading: 2.5 times steeper along y): RMS slope ratio y/x in [0.9, 1.1]."""
    v, step = _pattern_field()
    sx = np.sqrt(np.mean(np.diff(v, axis=1) ** 2)) / step
    sy = np.sqrt(np.mean(np.diff(v, axis=0) ** 2)) / step
    assert 0.9 <= sy / sx <= 1.1, sy / sx


def test_no_spectral_lines():
    """Noise without grid artefacts: the top 0.1 % of frequency bins hold well under 40 % of the variance (the misread
    field: 86-90 %), and the standard deviation is about 0.149 (Luongo et al. 2020's reading)."""
    v, _ = _pattern_field()
    power = np.abs(np.fft.fft2(v - v.mean())) ** 2
    flat = np.sort(power.ravel())[::-1]
    top = flat[: max(1, flat.size // 1000)].sum() / flat.sum()
    assert top < 0.2, top  # about 0.10 here
    assert v.std() == pytest.approx(0.149, abs=0.01)
