"""The layout of a gamut store and its units of work: arrays, dimensions, shards and tasks (DESIGN section 7).

Each family is one array ``<family>[axes..., wi, wo]`` of bin-averaged BRDF
values [1/sr] and its standard errors ``<family>_stderr``. Zarr chunks are
one table (``1, ..., 1, n_wi, n_wo``); Zarr shards group ``shard`` tables
along the sweep axes; a :class:`WorkUnit` (one Dask task, one catalog
"shard" row) is a block of ``task`` tables, always a whole number of Zarr
shards (the spec refuses anything else), so no two tasks ever write into one
shard.

Seeds. Every table's random streams derive from ``(spec seed, family,
the table's axis values)`` (:func:`table_seed`), and a dome's blue-noise
normals from ``(spec seed, family, its NDF parameters)``
(:func:`geometry_seed`, :func:`dome_seed`): a table's bytes do
not depend on which task, worker or run computed it, nor on how the sweep is
cut into shards. DESIGN section 7 says "seeded from (sweep id, shard
index)"; we seed from the spec instead, so that the same spec gives the same
bytes under a new sweep id (a rerun in another catalog) and re-sharding
changes no value.

Comparison arrays. With ``compare: {ideal_printer: true}`` each DLP family
``f`` is simulated a second time on an ideal printer (no ground noise) into
``reference/f`` (:func:`reference_array`), a Zarr group apart from the
families: its units are named by that path (``WorkUnit.family`` is the array
path, :func:`is_reference`), come after all printable units, and use the same
table seeds as the printable tables, so the difference between the two shows
the ground noise without independent Monte Carlo noise on top.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from workers.spec import FAMILIES, REFERENCE_PREFIX, FamilySpec, SweepSpec

WI = "wi"
WI_ANISO = "wi_aniso"
WO = "wo"


@dataclass(frozen=True)
class WorkUnit:
    """One Dask task: a block of whole shards of one family's array.

    Attributes
    ----------
    family : str
    index : int
        The unit's number within its family (row order of the task grid).
    start, stop : tuple of int
        The block along the sweep axes, ``[start, stop)``.
    """

    family: str
    index: int
    start: tuple[int, ...]
    stop: tuple[int, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        """Tables along each sweep axis."""
        return tuple(b - a for a, b in zip(self.start, self.stop, strict=True))

    @property
    def tables(self) -> int:
        """Tables in the unit."""
        return math.prod(self.shape)

    @property
    def key(self) -> tuple[str, int]:
        """``(family, index)``, the catalog's key of the unit."""
        return self.family, self.index

    def positions(self) -> list[tuple[int, ...]]:
        """Return the indices of the unit's tables in the family array, in row-major order."""
        return list(itertools.product(*(range(a, b) for a, b in zip(self.start, self.stop, strict=True))))


def wi_dimension(family: FamilySpec) -> str:
    """``wi`` for isotropic families, ``wi_aniso`` for those that need incidence azimuths."""
    return WI_ANISO if family.definition.anisotropic else WI


def incidence_angles(spec: SweepSpec, dim: str) -> tuple[np.ndarray, np.ndarray]:
    """Polar angles and azimuths [deg] of the incidences of dimension ``dim``.

    ``wi``: ``incidence_deg`` at azimuth 0. ``wi_aniso``: every (theta, phi)
    pair, theta major, normal incidence once (its azimuth is meaningless).
    """
    if dim == WI:
        theta = np.asarray(spec.incidence_deg, float)
        return theta, np.zeros_like(theta)
    pairs: list[tuple[float, float]] = []
    for t in spec.incidence_deg:
        pairs.extend([(t, 0.0)] if t == 0.0 else [(t, p) for p in spec.azimuth_deg])
    arr = np.asarray(pairs, float)
    return arr[:, 0], arr[:, 1]


def incidence_dirs(spec: SweepSpec, dim: str) -> np.ndarray:
    """Return the unit incident vectors (n, 3) of dimension ``dim`` (DESIGN section 3 frame)."""
    from gamut.simulate.gonio import incidence_directions

    t, p = incidence_angles(spec, dim)
    return incidence_directions(t, p)


def array_shape(spec: SweepSpec, family: FamilySpec) -> tuple[int, ...]:
    """Shape of the family's array: ``(*axes, n_wi, n_wo)``."""
    return (*family.shape, len(incidence_angles(spec, wi_dimension(family))[0]), spec.bins * spec.bins)


def chunk_shape(spec: SweepSpec, family: FamilySpec) -> tuple[int, ...]:
    """One table per chunk."""
    shape = array_shape(spec, family)
    return (1,) * len(family.shape) + shape[-2:]


def shard_shape(spec: SweepSpec, family: FamilySpec) -> tuple[int, ...]:
    """``shard`` tables per Zarr shard along the sweep axes."""
    shape = array_shape(spec, family)
    return (*family.shard, *shape[-2:])


def reference_array(family: str) -> str:
    """Return the path of a family's comparison array (ideal printer), ``reference/<family>``."""
    return REFERENCE_PREFIX + family


def is_reference(array: str) -> bool:
    """Whether an array path (a unit's ``family``) is a comparison array, never a family a match may search."""
    return array.startswith(REFERENCE_PREFIX)


def work_units(spec: SweepSpec) -> list[WorkUnit]:
    """All units of the sweep, family by family, in row-major order of each family's task grid.

    The printable families come first, then the comparison arrays of ``spec.reference_families``
    (named ``reference/<family>``, see the module notes).
    """
    units: list[WorkUnit] = []
    arrays = [(f.name, f) for f in spec.families] + [(reference_array(f.name), f) for f in spec.reference_families]
    for array, fam in arrays:
        ranges = [range(0, n, t) for n, t in zip(fam.shape, fam.task, strict=True)]
        for i, start in enumerate(itertools.product(*ranges)):
            stop = tuple(min(a + t, n) for a, t, n in zip(start, fam.task, fam.shape, strict=True))
            units.append(WorkUnit(array, i, tuple(start), stop))
    return units


def check_units_own_shards(spec: SweepSpec, units: list[WorkUnit]) -> None:
    """Assert the invariant the spec guarantees: every unit's block starts and ends on shard boundaries.

    Raises
    ------
    workers.spec.SpecError
        If a unit would share a shard with another (never for a spec from :func:`~workers.spec.parse_spec`).
    """
    from workers.spec import SpecError

    for u in units:
        fam = spec.family(u.family)
        for a, b, s, n, (axis, _) in zip(u.start, u.stop, fam.shard, fam.shape, fam.axes, strict=True):
            if a % s or (b % s and b != n):
                raise SpecError(f"families.{u.family}.task.{axis}", f"unit {u.index} [{a}, {b}) does not own whole shards of {s}")


def table_params(family: FamilySpec, position: tuple[int, ...]) -> dict[str, Any]:
    """Axis values of the table at ``position`` (axis name -> value)."""
    return {name: values[i] for (name, values), i in zip(family.axes, position, strict=True)}


def _hash_seed(*parts: Any) -> int:
    text = json.dumps(parts, sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little") >> 1


def table_seed(seed: int, family: str, params: dict[str, Any]) -> int:
    """Seed in [0, 2^63) of the table of ``family`` at axis values ``params`` (see the module notes)."""
    return _hash_seed("table", seed, family, params)


def dome_seed(seed: int, family: str, ndf_params: dict[str, Any]) -> int:
    """Seed of a dome's normals: shared by every density ``alpha`` (and base albedo) of the same NDF."""
    return _hash_seed("dome", seed, family, ndf_params)


def geometry_seed(seed: int, family: str, params: dict[str, Any]) -> int:
    """Seed of the geometry of ``family``'s table at axis values ``params`` (:meth:`gamut.families.Family.geometry`).

    A PolyJet family's is its dome's, :func:`dome_seed` of the NDF's axes
    (:attr:`gamut.families.Family.seed_params`); a DLP family's geometry has no
    random stream, and its seed is 0.
    """
    fam = FAMILIES[family.removeprefix(REFERENCE_PREFIX)]
    return dome_seed(seed, fam.name, fam.seed_params(params)) if fam.seed_axes else 0


def geometry_options(spec: SweepSpec, array: str) -> dict[str, Any]:
    """Keyword options of :meth:`gamut.families.Family.geometry` for the tables of ``array`` (a family or its comparison).

    PolyJet: the spec's ``dome`` section (``facets``, ``radius_mm``, ``quantise``, the profile's). DLP: its ``dlp``
    section (``lens``, ``size_mm``, ``supersample``) and ``ground``: False for a comparison array (ideal printer).
    """
    fam = spec.family(array).definition
    if fam.printer == "polyjet":
        return {"facets": int(spec.dome["facets"]), "radius_mm": float(spec.dome["radius_mm"]),
                "quantise": bool(spec.dome["quantise"])}
    size = spec.dlp["size_mm"]
    return {"lens": spec.dlp["lens"], "size_mm": (size[0], size[1]), "supersample": int(spec.dlp["supersample"]),
            "ground": not is_reference(array)}
