"""The numerical core of matching (DESIGN section 8): targets, metrics, continuous density, nearest neighbours.

:mod:`~gamut.match.targets` evaluates a target BRDF as the cosine-weighted
bin averages a gamut stores; :mod:`~gamut.match.metrics` measures distances
between such tables and maps them to vectors where the distance is
Euclidean; :mod:`~gamut.match.index` searches those vectors;
:mod:`~gamut.match.density` solves a candidate's continuous density (and
base albedo) between sweep points; :mod:`~gamut.match.reduced` reduces a
family's tables to principal components for the search;
:mod:`~gamut.match.gamut` holds a gamut's tables and ranks candidates across
families and printers
(:class:`Matcher`), and :mod:`~gamut.match.limits` says why a match is not
closer. Pure numerics: the store, the catalog and
HTTP live in ``workers/`` and ``api/``.
"""

from gamut.match import hnsw as _hnsw  # noqa: F401  (registers "hnsw" where hnswlib is installed)
from gamut.match.density import DensityAlbedoFit, DensityFit, interpolate_tables, solve_density, solve_density_albedo
from gamut.match.gamut import FamilyTables, Gamut, Match, Matcher, NoCandidatesError, PreparedTarget
from gamut.match.index import PCA, ApproximateIndex, ExactIndex, NeighbourIndex, fit_pca, make_index
from gamut.match.limits import (
    FamilyReach,
    GamutReach,
    IncidenceStats,
    explain_limits,
    family_reach,
    gamut_reach,
    incidence_stats,
)
from gamut.match.metrics import METRICS, distance, distances, feature_map, metric_weights
from gamut.match.quadrature import target_mask, target_table
from gamut.match.targets import (
    AshikhminShirleyTarget,
    BlinnPhongTarget,
    FunctionTarget,
    MicrofacetTarget,
    TabulatedTarget,
    Target,
)

__all__ = [
    "METRICS",
    "PCA",
    "ApproximateIndex",
    "AshikhminShirleyTarget",
    "BlinnPhongTarget",
    "DensityAlbedoFit",
    "DensityFit",
    "ExactIndex",
    "FamilyReach",
    "FamilyTables",
    "FunctionTarget",
    "Gamut",
    "GamutReach",
    "IncidenceStats",
    "Match",
    "Matcher",
    "MicrofacetTarget",
    "NeighbourIndex",
    "NoCandidatesError",
    "PreparedTarget",
    "TabulatedTarget",
    "Target",
    "distance",
    "distances",
    "explain_limits",
    "family_reach",
    "feature_map",
    "fit_pca",
    "gamut_reach",
    "incidence_stats",
    "interpolate_tables",
    "make_index",
    "metric_weights",
    "solve_density",
    "solve_density_albedo",
    "target_mask",
    "target_table",
]
