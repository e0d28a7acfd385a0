"""The numerical core of matching (DESIGN section 8): targets, metrics, continuous density, nearest neighbours.

:mod:`~gamut.match.targets` evaluates a target BRDF as the cosine-weighted
bin averages a gamut stores; :mod:`~gamut.match.metrics` measures distances
between such tables and maps them to vectors where the distance is
Euclidean; :mod:`~gamut.match.index` searches those vectors;
:mod:`~gamut.match.density` solves a candidate's continuous density (and
base albedo) between sweep points. Pure numerics: the store, the catalog and
HTTP live in ``workers/`` and ``api/``.
"""

from gamut.match.density import DensityAlbedoFit, DensityFit, interpolate_tables, solve_density, solve_density_albedo
from gamut.match.index import PCA, ApproximateIndex, ExactIndex, NeighbourIndex, fit_pca, make_index
from gamut.match.metrics import METRICS, distance, distances, feature_map, metric_weights
from gamut.match.targets import (
    AshikhminShirleyTarget,
    BlinnPhongTarget,
    FunctionTarget,
    MicrofacetTarget,
    TabulatedTarget,
    Target,
    target_mask,
    target_table,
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
    "FunctionTarget",
    "MicrofacetTarget",
    "NeighbourIndex",
    "TabulatedTarget",
    "Target",
    "distance",
    "distances",
    "feature_map",
    "fit_pca",
    "interpolate_tables",
    "make_index",
    "metric_weights",
    "solve_density",
    "solve_density_albedo",
    "target_mask",
    "target_table",
]
