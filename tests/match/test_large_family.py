"""A large family (more tables than principal directions): the reduced search answers as the exact search does.

The family is synthetic: 72 x 72 = 5,184 tables of ``dlp_noise[A, B]``, each a
smooth mixture of Beckmann lobes and a Lambertian floor on a 16 x 16 grid at 0, 30 and 60 degrees, so
neighbouring settings are near one another as in a sweep.
"""

from __future__ import annotations

import numpy as np
import pytest

from gamut.match.gamut import FamilyTables, Gamut, Matcher
from gamut.match.quadrature import target_table
from gamut.match.reduced import RANK
from gamut.match.targets import FunctionTarget, MicrofacetTarget
from gamut.simulate import HemisphereGrid, incidence_directions

GRID = HemisphereGrid(16)
WI = incidence_directions([0.0, 30.0, 60.0])
A = np.linspace(0.5, 3.0, 72)
B = np.linspace(10.0, 60.0, 72)


@pytest.fixture(scope="module")
def large() -> Gamut:
    lobes = np.stack([target_table(MicrofacetTarget.isotropic("beckmann", 0.0, 0.85, r), WI, GRID)
                      for r in np.geomspace(0.05, 0.6, 12)])
    centre = np.log(0.1 * A[:, None] * (1.0 + B[None, :] / 100.0))  # log roughness of each setting
    pos = (centre - np.log(0.05)) / (np.log(0.6) - np.log(0.05)) * (len(lobes) - 1)
    weights = np.exp(-0.5 * (pos[..., None] - np.arange(len(lobes))) ** 2)
    weights /= weights.sum(axis=-1, keepdims=True)
    floor = 0.02 + 0.01 * (B[None, :] / 60.0) * np.ones_like(pos)
    tables = np.einsum("abl,lij->abij", weights, lobes) + (floor / np.pi)[..., None, None]
    fam = FamilyTables("dlp_noise", "dlp", "dlp", (("A", A), ("B", B)), tables, WI)
    assert fam.n_tables > 50 * RANK
    return Gamut((fam,), GRID)


def entry_target(table: np.ndarray) -> FunctionTarget:
    """Piecewise constant over the exit bins at each of the family's incidences: its bin averages are ``table``."""

    def f(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        wi, wo = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
        row = np.argmax(wi @ WI.T, axis=-1)
        k = GRID.bin_index(wo)
        return np.where(k >= 0, table[row, np.maximum(k, 0)], 0.0)

    return FunctionTarget(f)


def test_the_reduced_search_finds_what_the_exact_search_finds(large: Gamut) -> None:
    reduced, reference = Matcher(large), Matcher(large, index="exact")
    (red,) = reduced.reductions("log")
    assert red is not None and red.basis.shape[0] == RANK and len(red.ids) == large.families[0].n_tables
    fam = large.families[0]
    rng = np.random.default_rng(5)
    for _ in range(6):
        i, j = int(rng.integers(len(A))), int(rng.integers(len(B)))
        table = fam.tables[i, j]
        noisy = table * np.exp(0.02 * rng.standard_normal(table.shape))  # Monte Carlo-like noise: not an entry
        for target, is_entry in ((entry_target(table), True), (entry_target(noisy), False)):
            a, b = reduced.match(target, k=5), reference.match(target, k=5)
            assert [m.params for m in a] == [m.params for m in b]
            np.testing.assert_allclose([m.error for m in a], [m.error for m in b], rtol=1e-12, atol=1e-15)
            if is_entry:  # an entry comes back as itself
                assert a[0].params == {"A": float(A[i]), "B": float(B[j])} and a[0].error < 1e-9
