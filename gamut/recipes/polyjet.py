"""PolyJet print recipes: the dome, its lattice and materials, and the files to print them (DESIGN section 9).

A recipe is the answer to "how do I print this gamut point": for a sweep
family's parameters (the table axes of :mod:`workers.spec`),

=======================  ===========================  ===========================================
family                   NDF (:func:`make_ndf`)        parameters
=======================  ===========================  ===========================================
``polyjet_isotropic``    ``blinn-phong``               ``m``, ``alpha`` [, ``base_albedo``]
``polyjet_anisotropic``  ``ashikhmin-shirley``         ``nu``, ``nv``, ``alpha`` [, ``base_albedo``]
=======================  ===========================  ===========================================

it builds the geometry with the very function the sweep simulated it with,
:meth:`gamut.families.Family.geometry` (the dome for the NDF with the same
facet count, radius and seed: pass the sweep's dome seed,
:func:`workers.layout.dome_seed`, to get the simulated dome bit for bit; the
profile's materials, the base albedo applied where the profile has a
coloured base), places it on the hexagonal lattice at density ``alpha``
(:func:`gamut.simulate.geometry.lattice_cell`), and writes:

* ``dome.stl``, ``dome.3mf``: one closed dome [mm], base on z = 0;
* ``tile.stl``: whole lattice cells of domes on a 1 mm base plate, about
  20 x 20 mm (:mod:`gamut.recipes.tile`: edge domes clipped to the plate, one
  STL of closed shells);
* ``recipe.json``: :meth:`PolyJetRecipe.to_dict`.

Lattice spacing. The lattice is the hexagonal one stretched by the
footprint's half-widths ``(ax, ay)`` (:mod:`gamut.simulate.geometry`): cell
``Lx x Ly`` with two domes, lattice vectors ``(Lx, 0)`` and ``(Lx/2, Ly/2)``,
``alpha = 2 A_fp / (Lx Ly)``. For a round footprint (``ax = ay``) this is the
regular hexagonal lattice, all six neighbours at ``d = Lx`` and
``alpha = A_fp / ((sqrt 3 / 2) d^2)``; the recipe reports the nearest-neighbour
distance ``min(Lx, |(Lx/2, Ly/2)|)``.

Stair-stepping. ``quantise`` (default: the profile's ``dome.quantise``) only
records that the simulation stair-stepped the domes at the profile's layer
thickness (DESIGN section 4.2; ``geometry.tile()`` is the stepped tile the
sweep traced): the printer does that itself, so the files hold the smooth
dome either way.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from gamut.dome.build import Dome
from gamut.dome.quality import dome_report
from gamut.errors import InvalidParameterError
from gamut.families import ALPHA_MAX, FAMILIES, DomeFamily, DomeLattice, get_family
from gamut.io import write_mesh
from gamut.io.atomic import atomic_write
from gamut.io.stl import write_stl
from gamut.profiles import load_profile
from gamut.recipes.tile import TileLayout, check_tile, tile_layout, tile_mesh
from gamut.simulate.materials import Material

log = logging.getLogger(__name__)

POLYJET_FAMILIES: dict[str, tuple[str, tuple[str, ...]]] = {
    name: (f.ndf, f.ndf_axes) for name, f in FAMILIES.items() if isinstance(f, DomeFamily)
}
"""family -> (NDF model, NDF parameters), from :data:`gamut.families.FAMILIES`; every family also takes ``alpha``
and, optionally, ``base_albedo``."""


@dataclass(frozen=True, eq=False)
class PolyJetRecipe:
    """How to print one PolyJet gamut point; build it with :func:`polyjet_recipe`.

    Attributes
    ----------
    family : str
        ``polyjet_isotropic`` or ``polyjet_anisotropic``.
    params : dict
        The parameters as given (sweep axis names).
    ndf : str
        NDF model name.
    ndf_params : dict
        Its parameters (``m``, or ``nu`` and ``nv``).
    alpha : float
        Density, the covered fraction of the base, as asked (the lattice is built at
        ``min(alpha, ALPHA_MAX)``, :data:`gamut.families.ALPHA_MAX`).
    cell_mm : (float, float) [mm]
        The two-dome rectangular cell ``(Lx, Ly)``.
    spacing_mm : float [mm]
        Nearest-neighbour distance of the dome axes.
    radius_mm : float [mm]
        Dome footprint radius (largest base-vertex distance from the axis).
    facets : int
        Facet count asked for (the dome's own count of non-vanished facets is in ``quality``).
    seed : int
        Seed of the dome's normals.
    profile : str
        Printer profile name.
    materials : dict of Material
        ``base`` (between the domes) and ``dome``, base albedo applied.
    base_albedo : float or None
        The base albedo used (profiles with a coloured base only).
    quantise : bool
        Whether the simulation stair-stepped the domes at ``layer_um``.
    layer_um : float [um]
        The profile's layer thickness.
    dome : Dome
        The dome, identical to ``build_dome(ndf, facets, radius_mm, seed=seed)``.
    quality : dict
        Figures of the dome (:func:`gamut.dome.dome_report`): ``area_cv``,
        ``vanished_facets``, ``watertight``, ``ks_cos_theta``, ``ks_phi``, ``ks_2d``...
    tile : TileLayout
        The printable tile's layout.
    geometry : DomeLattice
        What the sweep simulated for this point (:meth:`gamut.families.Family.geometry`); ``geometry.tile()`` is the
        simulated periodic tile.
    """

    family: str
    params: dict[str, float]
    ndf: str
    ndf_params: dict[str, float]
    alpha: float
    cell_mm: tuple[float, float]
    spacing_mm: float
    radius_mm: float
    facets: int
    seed: int
    profile: str
    materials: dict[str, Material]
    base_albedo: float | None
    quantise: bool
    layer_um: float
    dome: Dome = field(repr=False)
    quality: dict[str, Any] = field(repr=False)
    tile: TileLayout = field(repr=False)
    geometry: DomeLattice = field(repr=False)

    @property
    def printer_kind(self) -> str:
        """The printer kind, ``polyjet``."""
        return "polyjet"

    def to_dict(self) -> dict[str, Any]:
        """Return the recipe as plain JSON-ready data (no arrays)."""
        return {
            "printer": self.printer_kind,
            "family": self.family,
            "params": dict(self.params),
            "ndf": {"model": self.ndf, **self.ndf_params},
            "alpha": self.alpha,
            "lattice": {
                "kind": "hexagonal (stretched by the footprint's half-widths)",
                "alpha_built": min(self.alpha, ALPHA_MAX),
                "cell_mm": list(self.cell_mm),
                "vectors_mm": [[self.cell_mm[0], 0.0], [0.5 * self.cell_mm[0], 0.5 * self.cell_mm[1]]],
                "spacing_mm": self.spacing_mm,
            },
            "dome": {
                "radius_mm": self.radius_mm,
                "height_mm": self.dome.height_mm,
                "facets": self.facets,
                "seed": self.seed,
                "footprint_area_mm2": self.dome.footprint_area_mm2,
                "footprint_extent_mm": list(self.dome.footprint_extent_mm),
                "quality": dict(self.quality),
            },
            "profile": self.profile,
            "materials": {k: m.to_dict() for k, m in self.materials.items()},
            "base_albedo": self.base_albedo,
            "quantise": self.quantise,
            "layer_um": self.layer_um,
            "tile": self.tile.to_dict(),
            "files": list(FILES),
        }

    def write_files(self, folder: str | Path) -> dict[str, Path]:
        """Write the recipe's files into ``folder`` (created if missing); return name -> path.

        Files: ``dome.stl`` and ``dome.3mf`` (the dome [mm], base on z = 0),
        ``tile.stl`` (the lattice tile, :mod:`gamut.recipes.tile`) and
        ``recipe.json``. Each is written atomically.
        """
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        paths = {name: out / name for name in FILES}
        title = f"gamut dome {self.ndf} {self.ndf_params}"
        write_mesh(paths["dome.stl"], self.dome.vertices, self.dome.triangles, name=title)
        write_mesh(paths["dome.3mf"], self.dome.vertices, self.dome.triangles, name=title)
        mesh = tile_mesh(self.dome, self.tile)
        write_stl(paths["tile.stl"], mesh.vertices, mesh.triangles, name=f"gamut tile alpha {self.alpha:.4g}")
        with atomic_write(paths["recipe.json"], "w") as fh:
            fh.write(json.dumps(self.to_dict(), indent=2) + "\n")
        return paths


FILES = ("dome.stl", "dome.3mf", "tile.stl", "recipe.json")
"""The files :meth:`PolyJetRecipe.write_files` writes."""


def polyjet_recipe(
    family: str,
    params: Mapping[str, Any],
    *,
    profile: str = "polyjet-black",
    facets: int = 1000,
    radius_mm: float = 2.0,
    seed: int = 0,
    quantise: bool | None = None,
    tile_mm: float = 20.0,
    plate_mm: float = 1.0,
) -> PolyJetRecipe:
    """Return the recipe for the PolyJet gamut point ``params`` of ``family``.

    Parameters
    ----------
    family : str
        A key of :data:`POLYJET_FAMILIES`.
    params : mapping
        ``m`` (Blinn-Phong exponent, in (0, 1e5]) or ``nu``, ``nv`` (Ashikhmin-Shirley
        exponents, in [0, 1e5]), ``alpha`` (density in (0, 0.9069]), and
        ``base_albedo`` in [0, 1] for profiles with a coloured base (:data:`gamut.families.FAMILIES`).
    profile : str
        A PolyJet profile (:func:`gamut.profiles.load_profile`).
    facets : int
        Facets of the dome, 8 to 20000.
    radius_mm : float [mm]
        Footprint radius, > 0.
    seed : int
        Seed of the dome's normals; the sweep's is :func:`workers.layout.dome_seed`.
    quantise : bool, optional
        Record that the simulation stair-stepped the domes (default: the profile's ``dome.quantise``; the files are
        the same either way).
    tile_mm, plate_mm : float [mm]
        Wanted side of the tile and its plate thickness (:func:`gamut.recipes.tile.tile_layout`).

    Raises
    ------
    InvalidParameterError
        Naming the field: an unknown family or profile, a missing or unknown
        parameter, a value out of range, a ``base_albedo`` for a profile
        without a coloured base. Everything is checked before the dome is built.
    """
    fam = cast(DomeFamily, get_family(family, "polyjet"))  # every polyjet family builds domes
    values = fam.check(params)
    prof = load_profile(profile)
    if prof.printer != "polyjet":
        raise InvalidParameterError("profile", f"{profile} is a {prof.printer} profile; use polyjet-black or polyjet-clear")
    check_tile(tile_mm, plate_mm)

    geometry = fam.geometry(values, prof, seed, facets=facets, radius_mm=radius_mm, quantise=quantise)
    dome = geometry.dome
    lx, ly = geometry.cell_mm
    report = dome_report(dome, dome.seconds_sampling + dome.seconds_balancing)
    quality = {k: report[k] for k in ("area_cv", "vanished_facets", "watertight", "ks_cos_theta", "ks_phi", "ks_2d")}
    quality["facets"] = dome.facets
    layout = tile_layout(dome, geometry.alpha, tile_mm=tile_mm, plate_mm=plate_mm)
    log.info("polyjet recipe %s %s: cell %.4g x %.4g mm, tile %d x %d cells", family, dict(params), lx, ly, *layout.cells)
    return PolyJetRecipe(
        family=family,
        params=values,
        ndf=fam.ndf,
        ndf_params={k: values[k] for k in fam.ndf_axes},
        alpha=geometry.alpha,
        cell_mm=(lx, ly),
        spacing_mm=float(min(lx, np.hypot(0.5 * lx, 0.5 * ly))),
        radius_mm=dome.radius_mm,
        facets=geometry.facets,
        seed=geometry.seed,
        profile=prof.name,
        materials=geometry.materials,
        base_albedo=geometry.base_albedo,
        quantise=geometry.layer_mm is not None,
        layer_um=prof.layer_um,
        dome=dome,
        quality=quality,
        tile=layout,
        geometry=geometry,
    )


__all__ = ["FILES", "POLYJET_FAMILIES", "PolyJetRecipe", "polyjet_recipe"]
