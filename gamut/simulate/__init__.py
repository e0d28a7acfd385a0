"""The virtual gonioreflectometer (DESIGN section 6).

Periodic microgeometry (:mod:`~gamut.simulate.geometry`) with its materials
(:mod:`~gamut.simulate.materials`) is path-traced with Mitsuba 3
(:mod:`~gamut.simulate.kernel`, loaded by :mod:`~gamut.simulate.backend`),
exit directions are binned on an equal-solid-angle grid
(:mod:`~gamut.simulate.bins`) into a :class:`~gamut.simulate.table.BRDFTable`
(:func:`~gamut.simulate.gonio.simulate_brdf`). :mod:`~gamut.simulate.polyjet`
does the dome lattice and the paper's Eq. 1, :mod:`~gamut.simulate.reference`
the analytic and Mitsuba references, :mod:`~gamut.simulate.fit` the analytic
fits. Importing this package does not import Mitsuba; simulating does.
"""

from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.geometry import ALPHA_MAX, Tile, dome_lattice_tile, flat_tile, heightfield_tile
from gamut.simulate.gonio import incidence_directions, simulate_brdf
from gamut.simulate.materials import Material, blinn_phong, dielectric, lambert, mirror
from gamut.simulate.table import BRDFTable

__all__ = [
    "ALPHA_MAX",
    "BRDFTable",
    "HemisphereGrid",
    "Material",
    "Tile",
    "blinn_phong",
    "dielectric",
    "dome_lattice_tile",
    "flat_tile",
    "heightfield_tile",
    "incidence_directions",
    "lambert",
    "mirror",
    "simulate_brdf",
]
