"""The work of one Dask task: simulate the tables of a :class:`~workers.layout.WorkUnit` and write its shards.

:func:`run_unit` is what the driver submits. It is idempotent (the same
unit gives the same bytes, :mod:`workers.layout` on seeds), computes every
table of the unit, then writes the unit's block of the two arrays in one
assignment, whole shards only: a task killed before the write leaves its
shards as they were, one killed during it leaves at most ``*.partial``
files (removed on resume) and, on a local store, shard files that are each
either old or new.

Per family, a table is the geometry :meth:`gamut.families.Family.geometry`
builds for its axis values, with the spec's profile and options
(:func:`workers.layout.geometry_options`) and seed
(:func:`workers.layout.geometry_seed`), traced by
:func:`gamut.simulate.gonio.simulate_brdf` with the table's seed
(:func:`workers.layout.table_seed`): the very function a recipe builds its
geometry with, so a recipe prints what was simulated. For the PolyJet
families that is the dome for the NDF tiled at density ``alpha`` with the
polyjet profile's materials (each NDF's dome built once per unit, for all
its densities); for the DLP families the pattern printed by the dlp
profile's printer (its calibration, membrane and ground noise, with the
spec's lens) with its resin. Every printable table carries the printer's
ground noise; a comparison unit (``reference/<family>``, ``compare:
{ideal_printer: true}``) simulates the same pattern, with the same seed,
without it.

Fault injection (for tests and failure drills): ``GAMUT_FAULT_UNITS`` holds
comma-separated ``family/index`` entries; such a unit raises
:class:`InjectedFault` (``family/index:kill``: its worker process exits at
once, as if killed). It is read in the worker's environment.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gamut.errors import GamutError
from gamut.families import Geometry
from workers.layout import (
    WorkUnit,
    geometry_options,
    geometry_seed,
    incidence_dirs,
    is_reference,
    reference_array,
    table_params,
    table_seed,
    wi_dimension,
)
from workers.spec import FamilySpec, SweepSpec

log = logging.getLogger(__name__)
FAULT_ENV = "GAMUT_FAULT_UNITS"


class InjectedFault(GamutError):
    """Raised by a unit named in ``GAMUT_FAULT_UNITS``."""


@dataclass(frozen=True)
class UnitResult:
    """What a finished task reports to the driver.

    Attributes
    ----------
    family : str
    index : int
    tables : int
    seconds : float [s]
        Wall time of the task on its worker (simulation and write).
    seconds_writing : float [s]
    worker : str or None
        The Dask worker's address.
    bytes_raw : int
        Uncompressed bytes written (both arrays).
    """

    family: str
    index: int
    tables: int
    seconds: float
    seconds_writing: float
    worker: str | None
    bytes_raw: int


def _worker_name() -> str | None:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return None


def _inject_fault(unit: WorkUnit) -> None:
    for entry in filter(None, (e.strip() for e in os.environ.get(FAULT_ENV, "").split(","))):
        target, _, mode = entry.partition(":")
        if target == f"{unit.family}/{unit.index}":
            if mode == "kill":
                log.error("fault injection: killing this worker process in unit %s", target)
                os._exit(70)
            raise InjectedFault(f"injected fault in unit {target} ({FAULT_ENV})")


class TableSimulator:
    """Simulates single tables of one family of a spec, caching what tables of a unit share (domes).

    ``ideal_printer`` (DLP families only) leaves out the printer's ground noise: the comparison arrays of
    ``compare: {ideal_printer: true}``, never printable tables.
    """

    def __init__(self, spec: SweepSpec, family: FamilySpec, *, ideal_printer: bool = False) -> None:
        from gamut.profiles import load_profile
        from gamut.simulate.bins import HemisphereGrid

        if ideal_printer and family.definition.printer != "dlp":
            raise GamutError(f"{family.name}: only DLP families have an ideal-printer comparison (no ground noise)")
        self.spec = spec
        self.family = family
        self.ideal_printer = ideal_printer
        self.grid = HemisphereGrid(spec.bins)
        self.wi = incidence_dirs(spec, wi_dimension(family))
        self.profile = load_profile(spec.profiles[family.definition.printer])
        array = reference_array(family.name) if ideal_printer else family.name
        self.options = geometry_options(spec, array)
        self._domes: dict[Any, Any] = {}

    def geometry(self, params: dict[str, Any]) -> Geometry:
        """Return the geometry of the table at axis values ``params`` (what :meth:`table` simulates)."""
        fam = self.family.definition
        seed = geometry_seed(self.spec.seed, fam.name, params)
        if fam.printer == "polyjet":
            return fam.geometry(params, self.profile, seed, cache=self._domes, **self.options)
        return fam.geometry(params, self.profile, seed, **self.options)

    def table(self, params: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(brdf, stderr)`` (n_wi, n_wo) [1/sr] of the table at axis values ``params``."""
        from gamut.simulate.gonio import simulate_brdf

        table = simulate_brdf(self.geometry(params).tile(), self.wi, paths=self.spec.paths,
                              seed=table_seed(self.spec.seed, self.family.name, params), grid=self.grid,
                              splits=self.spec.splits)
        return table.brdf, table.brdf_stderr


def compute_unit(spec: SweepSpec, unit: WorkUnit) -> tuple[np.ndarray, np.ndarray]:
    """Simulate every table of ``unit``; return its block ``(brdf, stderr)`` of shape ``(*unit.shape, n_wi, n_wo)``."""
    family = spec.family(unit.family)
    sim = TableSimulator(spec, family, ideal_printer=is_reference(unit.family))
    n_wo = spec.bins * spec.bins
    brdf = np.empty((*unit.shape, len(sim.wi), n_wo), np.float32)
    stderr = np.empty_like(brdf)
    for pos in unit.positions():
        local = tuple(p - a for p, a in zip(pos, unit.start, strict=True))
        b, s = sim.table(table_params(family, pos))
        brdf[local], stderr[local] = b, s
    return brdf, stderr


def run_unit(spec: SweepSpec, location: str, unit: WorkUnit) -> UnitResult:
    """Compute ``unit`` and write its shards to the store at ``location`` (the Dask task)."""
    from workers.store import write_block

    t0 = time.perf_counter()
    _inject_fault(unit)
    brdf, stderr = compute_unit(spec, unit)
    t1 = time.perf_counter()
    nbytes = write_block(location, unit.family, unit.start, unit.stop, brdf, stderr)
    t2 = time.perf_counter()
    return UnitResult(unit.family, unit.index, unit.tables, t2 - t0, t2 - t1, _worker_name(), nbytes)
