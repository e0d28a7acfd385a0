"""Sparse convolution noise: against a plain transcription of DESIGN section 5, and its statistics."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gamut.dlp.noise import NOISE_SCALE, SEED_PERIOD, cell_impulses, noise_at, noise_plane
from gamut.errors import InvalidParameterError


def reference_noise(p):
    """DESIGN section 5 line by line, in plain Python: the 8 cells, N = 30 reseeded impulses each, the cubic kernel."""
    n_imp = 30
    q0 = [math.floor(c - 0.5) for c in p]
    total = 0.0
    for i in range(8):
        q = (q0[0] + i % 2, q0[1] + (i // 2) % 2, q0[2] + (i // 4) % 2)
        for j in range(1, n_imp + 1):
            t = (4 * (n_imp * (q[0] * 1 + q[1] * 1000 + q[2] * 576) + j)) % 65536  # Python %: non-negative

            def draw():
                nonlocal t
                t = (3125 * t + 49) % 65536
                return t / 65536

            w = draw() * (1 - 2 * (j % 2))
            xi = (draw(), draw(), draw())
            v = [q[k] + xi[k] - p[k] for k in range(3)]
            vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
            if vv < 0.25:
                total += w * (1 - 4 * vv) ** 3
    return 4 / (5 * n_imp ** (1 / 3)) * total


RNG = np.random.default_rng(20240601)
EDGES = [[0, 0, 0], [0.5, 0.5, 0.5], [-0.5, 3, 1]]  # on cell boundaries
POINTS = np.concatenate([RNG.uniform(-40, 40, (60, 3)), RNG.uniform(-3e4, 3e4, (20, 3)), EDGES])
REFERENCE = np.array([reference_noise(tuple(p)) for p in POINTS])


def test_constants_are_the_published_ones():
    assert NOISE_SCALE == pytest.approx(4 / (5 * 30 ** (1 / 3)), rel=1e-15)
    assert SEED_PERIOD == 8192  # 65536 / gcd(4 N, 65536)


def test_impulses_follow_the_lcg_in_draw_order():
    w, xi = cell_impulses([0, -1, 12345])
    t = (4 * (30 * -1 + 1)) % 65536  # cell key -1, impulse j = 1 (odd: negative weight)
    seq = []
    for _ in range(4):
        t = (3125 * t + 49) % 65536
        seq.append(t / 65536)
    assert w[1, 0] == -seq[0] and tuple(xi[1, 0]) == tuple(seq[1:])
    assert np.all(w[:, 1::2] >= 0) and np.all(w[:, 0::2] <= 0)  # j = 2, 4, ... positive
    assert np.all((xi >= 0) & (xi < 1))


def test_neighbouring_cells_are_affine_images_of_each_other():
    """A property of the definition (affine LCG, affine seeds): cell q + (1, 0, 0) holds the impulses of cell q shifted by
    3125^k 120 / 65536 modulo 1 in its k-th draw, for every cell and impulse."""
    w, xi = cell_impulses(np.arange(-50, 50))
    draws = np.concatenate([np.abs(w)[..., None], xi], axis=-1)  # the four draws of each impulse
    shift = np.mod(draws[1:] - draws[:-1], 1.0)
    expected = [(120 * 3125**k) % 65536 / 65536 for k in range(1, 5)]
    assert np.allclose(shift, expected, atol=1e-12)
    assert expected == pytest.approx([0.722, 0.3934, 0.4769, 0.4022], abs=1e-4)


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
    """Seeds depend on q.a modulo 8192: shifts by 8192 cells along x, (1000, -1, 0) or (576, 0, -1) change nothing."""
    p = POINTS[:30]
    for shift in ((8192, 0, 0), (1000, -1, 0), (576, 0, -1)):
        assert np.max(np.abs(noise_at(p + np.array(shift)) - noise_at(p))) < 1e-9


def test_mean_near_zero_and_bounded():
    x = 0.37 * np.arange(1200) - 200.0  # 1.44 million samples over about 200 000 cells
    v = noise_plane(x[None, :], x[:, None])
    assert abs(v.mean()) < 0.01 < 0.2 < v.std()  # mean small against the spread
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
    """No lattice artefact: at (k, 0), (0, k), (k, k) cycles per cell the power is of the order of its ring's median."""
    n, step = 512, 1 / 8  # 64 x 64 cells, 8 samples per cell
    x = (np.arange(n) + 0.5) * step + 3.1
    v = noise_plane(x[None, :], x[:, None], dtype=np.float64)
    power = np.abs(np.fft.fft2(v - v.mean())) ** 2
    f = np.fft.fftfreq(n, d=step)
    df = f[1]
    ring = np.rint(np.hypot(f[None, :], f[:, None]) / df).astype(int)
    median = np.array([np.median(power[ring == r]) for r in range(ring.max() + 1)])
    for fx, fy in ((1, 0), (0, 1), (1, 1), (1, -1), (2, 0), (0, 2), (2, 2), (3, 0), (0, 3)):
        i, j = round(fx / df), round(fy / df)
        local = max(power[(j + dj) % n, (i + di) % n] for dj in (-1, 0, 1) for di in (-1, 0, 1))
        assert local < 20 * median[ring[j % n, i % n]], (fx, fy)


def test_bad_points_are_refused():
    with pytest.raises(InvalidParameterError, match="points"):
        noise_at(np.zeros((4, 2)))
    with pytest.raises(InvalidParameterError, match="finite"):
        noise_plane(np.array([0.0, np.nan]), 0.0)
