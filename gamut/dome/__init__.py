"""PolyJet microfacet domes (Rouiller et al. 2013; DESIGN section 4.1)."""

from gamut.dome.build import MAX_FACETS, MIN_FACETS, Dome, build_dome, facet_normals
from gamut.dome.quality import dome_report, edge_manifold_defects, ks_cos_theta, ks_phi

__all__ = [
    "MAX_FACETS",
    "MIN_FACETS",
    "Dome",
    "build_dome",
    "dome_report",
    "edge_manifold_defects",
    "facet_normals",
    "ks_cos_theta",
    "ks_phi",
]
