"""The in-memory gamut and the matcher: the k printable settings nearest a target BRDF (DESIGN sections 7 and 8).

A :class:`Gamut` holds, per family, the tables of a sweep
(``polyjet_isotropic[m, alpha, wi, wo]`` and the other layouts of DESIGN
section 7) with their axis values, incidences and exit grid: what
``api.gamut_store.load_gamut`` reads from a store, or what a test builds from
analytic models. A :class:`Matcher` indexes it and answers
:meth:`Matcher.match`.

Algorithm of :meth:`Matcher.match`
----------------------------------
0. Once per family and metric (at construction for the default metric):
   :func:`gamut.match.reduced.reduce_family`, the principal components of
   the family's feature vectors and each complete table's coordinates and
   left-out norm.
1. Once per target (:meth:`Matcher.prepare`; the matcher keeps the last
   :data:`TARGET_CACHE` prepared targets, keyed by the target, which is
   hashable: frozen dataclasses compare by value, function and tabulated
   targets by identity): its table on each distinct incidence set
   (:func:`gamut.match.quadrature.target_table`, or for an isotropic analytic target interpolated from the
   unit lobes' tables of :class:`gamut.match.lobe_tables.LobeTables`), per family its metric map,
   weights and reduced coordinates, and per printer the reach reasons
   (:func:`gamut.match.limits.reach_reasons`).
2. Every setting of every eligible family is scored in the reduced space
   (:meth:`~gamut.match.reduced.Reduction.scores`): each complete table, and
   where a family sweeps ``alpha`` each segment between neighbouring complete
   sweep points at its closed-form best ``t``; a setting's score is its best
   (a table wins ties). The ``k`` best settings over all families, and up to
   :data:`REFINE_EXTRA` more whose score is within :data:`REFINE_MARGIN` of
   the ``k``-th (:data:`MASKED_FACTOR` times as many, unconditionally, for a
   masked target, whose scores rank without the left-out term), go on.
3. Each is evaluated with the exact metric on the stored tables, in their
   precision (float32 for a store): its density refined by safeguarded Newton
   steps from the reduced ``t`` (:func:`gamut.match.density.refine_segment`,
   moving to a neighbouring segment where the slope says so), or its one
   table's distance. Where ``base_albedo`` is swept too, the setting's
   density and base albedo are solved together
   (:func:`~gamut.match.density.solve_density_albedo`). Sweep points not
   computed (NaN) are left out: segments join neighbouring complete points.
4. The evaluated settings are ranked by (exact error, family order, grid
   position) and the first ``k`` returned, each with
   :func:`gamut.match.limits.explain_limits`' reasons.

``Matcher(index="exact")`` skips 2 and evaluates every setting exactly
(:func:`~gamut.match.density.solve_densities` over each setting's whole
alpha axis): the reference the reduced search is measured against.

Cost. Step 0 reads every table once (the tables may be a memory map).
Step 1 costs the target's quadrature (or, for an isotropic analytic
target, its interpolation from the lobe tables) and one projection per
family (``O(r D)``, ``D`` = incidences x bins; for an isotropic target,
whose table repeats its values by the grid's symmetries, ``O(r d)`` with
the family's basis folded onto the ``d`` distinct values,
:meth:`~gamut.match.reduced.Reduction.fold`: a third of ``D`` on the
``default`` preset's anisotropic incidences). Step 2 is ``O((N + S) r)`` for
``N`` tables and ``S`` segments, ``r`` <= :data:`gamut.match.reduced.RANK`.
Step 3 is a few passes over ``D`` values per evaluated setting, whatever
the gamut's size. A reduced score is not a bound: a setting ranked beyond
the evaluated ones by the reduced space but better in the exact metric is
missed (``benchmarks/match.py`` measures how often, against ``index="exact"``).

Errors across families. Families may have different incidence sets (``wi``
and ``wi_aniso``). The metric is a weighted RMS over (wi, wo) whose weights
are normalised to sum to one per family (:func:`gamut.match.metrics.metric_weights`),
so every error is an RMS per (incidence, bin) pair of the same quantity and
errors of different families are comparable, though measured on different
incidences.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gamut.errors import GamutError, InvalidParameterError
from gamut.match.density import refine_segment, solve_densities, solve_density, solve_density_albedo
from gamut.match.limits import GamutReach, IncidenceStats, gamut_reach, incidence_stats, outside_reason, reach_reasons
from gamut.match.lobe_tables import LobeTables
from gamut.match.metrics import distances, get_metric, metric_weights
from gamut.match.quadrature import ALL_SYMMETRIES, symmetry_group, symmetry_layout, target_mask, target_table
from gamut.match.reduced import FoldedBasis, Reduction, reduce_family
from gamut.match.targets import TabulatedTarget, Target
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

PRINTERS = ("polyjet", "dlp")
#: axes solved continuously when swept with at least two values, in solving order
CONTINUOUS_AXES = ("alpha", "base_albedo")
#: most results one query may ask for
MAX_K = 50
#: prepared targets kept by a Matcher (one per target and metric), least recently used dropped first
TARGET_CACHE = 64
#: tables mapped to features at once (bounds the float64 working memory)
CHUNK = 256


class NoCandidatesError(GamutError):
    """No computed table is eligible for a query (empty gamut, or none for the printer asked)."""


@dataclass(frozen=True, eq=False)
class FamilyTables:
    """One family's tables, as a sweep stores them (DESIGN section 7).

    Attributes
    ----------
    family : str
        The family's name (``polyjet_isotropic``...).
    printer : {"polyjet", "dlp"}
    profile : str
        The printer profile the sweep simulated.
    axes : tuple of (str, ndarray)
        Sweep axes in array order, each with its values (floats); units of DESIGN section 7. Every axis is a print
        setting: a model switch (an ideal printer's missing ground noise) is never an axis, and a boolean axis is
        refused.
    tables : (*axis lengths, n_wi, n_wo) float [1/sr]
        Cosine-weighted bin averages; NaN where not computed.
    wi_dir : (n_wi, 3) float
        The family's incident directions (toward the light, local frame of DESIGN section 3).
    stderr : same shape as ``tables``, optional
        Their standard errors [1/sr].
    """

    family: str
    printer: str
    profile: str
    axes: tuple[tuple[str, np.ndarray], ...]
    tables: np.ndarray
    wi_dir: FloatArray
    stderr: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.family, str) and self.family):
            raise InvalidParameterError("family", f"must be a non-empty name, got {self.family!r}")
        if self.printer not in PRINTERS:
            raise InvalidParameterError("printer", f"must be one of {', '.join(PRINTERS)}, got {self.printer!r}")
        if not isinstance(self.profile, str):
            raise InvalidParameterError("profile", f"must be a profile name, got {self.profile!r}")
        axes: list[tuple[str, np.ndarray]] = []
        for item in self.axes:
            if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)):
                raise InvalidParameterError("axes", f"must be (name, values) pairs, got {item!r}")
            name, raw = item
            values = np.asarray(raw)
            if values.ndim != 1 or len(values) == 0:
                raise InvalidParameterError("axes", f"axis {name!r} needs a non-empty 1-D array, got shape {values.shape}")
            if values.dtype == bool:
                raise InvalidParameterError("axes", f"axis {name!r} is boolean: a model switch, not a print setting "
                                                    "(DESIGN section 7); keep only the tables the printer makes")
            values = values.astype(float)
            if not np.all(np.isfinite(values)):
                raise InvalidParameterError("axes", f"axis {name!r} holds non-finite values")
            if name in CONTINUOUS_AXES and np.any(np.diff(values) <= 0.0):
                raise InvalidParameterError("axes", f"axis {name!r} must be strictly increasing, got {values.tolist()}")
            axes.append((name, values))
        names = [n for n, _ in axes]
        if len(set(names)) != len(names):
            raise InvalidParameterError("axes", f"axis names must be distinct, got {names}")
        w = np.asarray(self.wi_dir, float)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) == 0 or not np.all(np.isfinite(w)) or np.any(w[:, 2] <= 0.0):
            raise InvalidParameterError("wi_dir", f"must be directions above the surface, shape (n_wi, 3), got {w.shape}")
        w = w / np.linalg.norm(w, axis=1, keepdims=True)
        t = np.asarray(self.tables)
        if not np.issubdtype(t.dtype, np.floating):
            t = t.astype(float)
        lead = tuple(len(v) for _, v in axes)
        if t.ndim != len(axes) + 2 or t.shape[:-2] != lead or t.shape[-2] != len(w):
            raise InvalidParameterError("tables", f"must have shape (*axes {lead}, n_wi = {len(w)}, n_wo), got {t.shape}")
        flat = t.reshape(-1, *t.shape[-2:])
        complete = np.empty(len(flat), bool)
        for s in range(0, len(flat), CHUNK):  # in chunks: the tables may be a memory map larger than memory
            block = np.asarray(flat[s:s + CHUNK])
            if np.any(np.isinf(block)):
                raise InvalidParameterError("tables", "BRDF values must be finite [1/sr] (NaN marks a table not computed)")
            complete[s:s + CHUNK] = ~np.isnan(block).any(axis=(-2, -1))
        # a simulated bin is an unbiased Monte Carlo estimate and may dip below 0 within its noise (the splitting
        # estimator, gamut.simulate.gonio); such values are kept, not clipped: both metrics are defined there
        if self.stderr is not None and np.shape(self.stderr) != t.shape:
            raise InvalidParameterError("stderr", f"must have the shape of tables {t.shape}, got {np.shape(self.stderr)}")
        object.__setattr__(self, "axes", tuple(axes))
        object.__setattr__(self, "wi_dir", np.asarray(w))
        object.__setattr__(self, "tables", t)
        object.__setattr__(self, "_complete", complete.reshape(lead))
        if self.stderr is not None:
            object.__setattr__(self, "stderr", np.asarray(self.stderr))

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the sweep axes, in array order."""
        return tuple(n for n, _ in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values along each sweep axis."""
        return tuple(int(n) for n in self.tables.shape[:-2])

    @property
    def n_tables(self) -> int:
        """Tables in the family, computed or not."""
        return math.prod(self.shape)

    @property
    def complete(self) -> np.ndarray:
        """Which tables are computed (no NaN), bool of :attr:`shape`."""
        return np.array(self._complete)  # type: ignore[attr-defined]

    @property
    def continuous_axes(self) -> tuple[str, ...]:
        """The axes of :data:`CONTINUOUS_AXES` this family sweeps with at least two values."""
        return tuple(n for n, v in self.axes if n in CONTINUOUS_AXES and len(v) >= 2)

    def params(self, position: Sequence[int]) -> dict[str, float]:
        """Return the axis values (name -> float) of the table at ``position``."""
        return {n: float(v[i]) for (n, v), i in zip(self.axes, position, strict=True)}


@dataclass(frozen=True, eq=False)
class Gamut:
    """A printer gamut in memory: its families' tables on one exit grid.

    Parameters
    ----------
    families : sequence of FamilyTables
        Distinct family names; every table has ``grid.size`` exit bins.
    grid : HemisphereGrid
        The exit bins shared by every family.
    """

    families: tuple[FamilyTables, ...]
    grid: HemisphereGrid
    _by_name: dict[str, FamilyTables] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        fams = tuple(self.families)
        if not fams or not all(isinstance(f, FamilyTables) for f in fams):
            raise InvalidParameterError("families", "must be a non-empty sequence of FamilyTables")
        if not isinstance(self.grid, HemisphereGrid):
            raise InvalidParameterError("grid", f"must be a HemisphereGrid, got {type(self.grid).__name__}")
        for f in fams:
            if f.tables.shape[-1] != self.grid.size:
                raise InvalidParameterError("families", f"{f.family} has {f.tables.shape[-1]} exit bins; the grid has "
                                                        f"{self.grid.size} ({self.grid.n} x {self.grid.n})")
            if f.family in self._by_name:
                raise InvalidParameterError("families", f"family {f.family!r} appears twice")
            self._by_name[f.family] = f
        object.__setattr__(self, "families", fams)

    def family(self, name: str) -> FamilyTables:
        """Return the family ``name``; :class:`InvalidParameterError` naming the known ones otherwise."""
        if name not in self._by_name:
            raise InvalidParameterError("family", f"no family {name!r} in this gamut; it has {', '.join(self._by_name)}")
        return self._by_name[name]

    @property
    def printers(self) -> tuple[str, ...]:
        """The printers with at least one family, in family order."""
        return tuple(dict.fromkeys(f.printer for f in self.families))

    def summary(self) -> dict[str, Any]:
        """Describe the gamut: per family its printer, profile, axes (size and range), tables and missing ones.

        Returns
        -------
        dict
            ``{"bins", "tables", "complete", "missing", "families": [{"family", "printer", "profile", "n_wi",
            "axes": [{"name", "size", "min", "max"}], "tables", "complete", "missing"}]}``; JSON-serialisable.
        """
        fams: list[dict[str, Any]] = []
        total = done_all = 0
        for f in self.families:
            done = int(f.complete.sum())
            axes = [{"name": n, "size": len(v), "min": float(v.min()), "max": float(v.max())} for n, v in f.axes]
            fams.append({"family": f.family, "printer": f.printer, "profile": f.profile, "n_wi": len(f.wi_dir), "axes": axes,
                         "tables": f.n_tables, "complete": done, "missing": f.n_tables - done})
            total += f.n_tables
            done_all += done
        return {"bins": self.grid.n, "tables": total, "complete": done_all, "missing": total - done_all, "families": fams}


@dataclass(frozen=True, eq=False)
class Match:
    """One recipe found by :meth:`Matcher.match`.

    Attributes
    ----------
    rank : int
        1 for the best.
    printer, family, profile : str
    params : dict of str to float or bool
        The family's axis values (DESIGN section 7 names); ``alpha`` and ``base_albedo`` as solved (continuous).
    error : float
        Distance to the target (unit of :attr:`metric`).
    metric : str
    table : (n_wi, n_wo) float [1/sr]
        The predicted BRDF (interpolated where ``alpha`` was solved).
    wi_dir : (n_wi, 3) float
        Its incidences: the family's.
    grid_neighbours : dict of str to (float, float)
        For each solved axis, the sweep points ``(lower, upper)`` that bracket its value (equal at a sweep point).
    limits : list of str
        Why the match is not closer (:func:`gamut.match.limits.explain_limits`); empty when nothing limits it.
    """

    rank: int
    printer: str
    family: str
    profile: str
    params: dict[str, float]
    error: float
    metric: str
    table: FloatArray
    wi_dir: FloatArray
    grid_neighbours: dict[str, tuple[float, float]]
    limits: list[str]


def _bracket(values: FloatArray, x: float) -> tuple[float, float]:
    lo = values[values <= x]
    hi = values[values >= x]
    return (float(lo.max()) if len(lo) else float(values[0]), float(hi.min()) if len(hi) else float(values[-1]))


@dataclass(frozen=True, eq=False)
class _FamilyTarget:
    """A target on one family under one metric: what its queries need, computed once."""

    table: FloatArray  # (n_wi, n_wo) [1/sr]
    mask: FloatArray | None  # (n_wi, n_wo) weights, or None (every bin)
    gy: dict[type, np.ndarray]  # (n,) g(target), flattened, in the precision of the family's tables (its dtype the key)
    weights: dict[type, np.ndarray | float]  # (n,) metric weights in that precision, or the scalar where all are equal
    z: FloatArray  # reduced coordinates
    e: float  # left-out norm
    quad: FloatArray | None  # the masked form (reduced.Reduction.masked_form), or None
    size: float  # |F(target)|


@dataclass(frozen=True, eq=False)
class PreparedTarget:
    """A target reduced once for one :class:`Matcher` and metric: :meth:`Matcher.prepare`.

    Holds the target's tables on each incidence set of the gamut, and per family its metric map, weights and
    reduced coordinates; :meth:`Matcher.match` then costs the search alone. Immutable; safe to share between
    threads. ``families[i]`` is None for a family without a computed table.
    """

    target: Target
    metric: str
    families: tuple[_FamilyTarget | None, ...]
    reasons: dict[str, list[str]]  # per printer: the reasons that hold whatever the match (limits.reach_reasons)
    reductions: tuple[Reduction | None, ...] = field(repr=False, default=())  # what it was reduced against


@dataclass
class _Candidate:
    family: int
    position: tuple[int, ...]  # grid position (continuous axes at the solved point's nearest sweep point)
    params: dict[str, float]
    error: float
    table: FloatArray | Callable[[], FloatArray]  # or what makes it: only the k returned need their table
    neighbours: dict[str, tuple[float, float]]

    def predicted(self) -> FloatArray:
        """Return the candidate's table, making it now where it was left to be made."""
        return self.table() if callable(self.table) else self.table


#: extra candidates per query evaluated with the exact metric beyond the k asked, at least (module docstring)
REFINE_EXTRA = 3
#: and at least this multiple of k
REFINE_FACTOR = 1.5
#: candidates beyond the k best are evaluated exactly while their reduced score is within this factor of the k-th's
REFINE_MARGIN = 1.1
#: masked targets: their reduced scores are a ranking only, so this many times more candidates are evaluated
MASKED_FACTOR = 4


class Matcher:
    """Nearest printable settings to a target BRDF over a :class:`Gamut` (module docstring).

    Thread-safe: queries share only immutable reductions and a bounded cache of prepared targets.

    Parameters
    ----------
    gamut : Gamut
    metric : {"log", "cuberoot"}
        The default distance of :mod:`gamut.match.metrics` (its reductions are built now; another metric's at its
        first query).
    index : {"auto", "exact"}
        ``auto``: the reduced search of the module docstring. ``exact``: every setting of every family solved with
        the exact metric (:func:`~gamut.match.density.solve_densities`), the reference the reduced search is
        measured against; its cost grows with every table's bins.
    lobe_tables : bool
        Isotropic analytic targets' tables interpolated from unit tables integrated once per matcher
        (:class:`~gamut.match.lobe_tables.LobeTables`: a tenth of the quadrature's time, and closer to the exact
        integral than it); ``False``: every target integrated by :func:`~gamut.match.quadrature.target_table`.
    """

    def __init__(self, gamut: Gamut, metric: str = "log", index: str = "auto", lobe_tables: bool = True) -> None:
        if not isinstance(gamut, Gamut):
            raise InvalidParameterError("gamut", f"must be a Gamut, got {type(gamut).__name__}")
        get_metric(metric)
        if index not in ("auto", "exact"):
            raise InvalidParameterError("index", f"choose auto (the reduced search) or exact (every setting solved "
                                                 f"exactly), got {index!r}")
        self.gamut = gamut
        self.metric = metric
        self.index = index
        self._lock = threading.Lock()  # guards the lazily built state below; queries read it without the lock
        self._complete = [fam.complete for fam in gamut.families]
        self._reductions: dict[str, tuple[Reduction | None, ...]] = {}
        self._reach: dict[str, GamutReach] = {}
        self._prepared: OrderedDict[tuple[Target, str], PreparedTarget] = OrderedDict()
        self._wi_keys = [fam.wi_dir.tobytes() for fam in gamut.families]
        # the distinct incidence sets, and their union's distinct incidences with where each set's rows are in it: an
        # incidence shared by several sets is integrated once for a new target (_target_tables)
        self._wi_sets = {key: fam.wi_dir for fam, key in zip(gamut.families, self._wi_keys, strict=True)}
        union = np.concatenate(list(self._wi_sets.values()))
        _, first, inverse = np.unique(np.round(union, 12), axis=0, return_index=True, return_inverse=True)
        self._wi_union = union[first]
        splits = np.cumsum([len(w) for w in self._wi_sets.values()])[:-1]
        self._wi_picks = dict(zip(self._wi_sets, np.split(np.asarray(inverse).ravel(), splits), strict=True))
        self._cos: dict[tuple[int, type], np.ndarray] = {}  # _cosines (a dict's item assignment is atomic)
        self.lobe_tables = LobeTables(self._wi_union, gamut.grid) if lobe_tables else None
        self._folded: dict[tuple[str, int], FoldedBasis] = {}  # (metric, family) -> its basis for isotropic targets
        self.reductions(metric)

    # -- state built once ------------------------------------------------------------------------------------------

    def reductions(self, metric: str) -> tuple[Reduction | None, ...]:
        """Return the per-family :class:`~gamut.match.reduced.Reduction` under ``metric``, built at its first use."""
        get_metric(metric)
        found = self._reductions.get(metric)
        if found is not None:
            return found
        with self._lock:
            if metric not in self._reductions:
                out = []
                for fam, complete in zip(self.gamut.families, self._complete, strict=True):
                    cont = fam.continuous_axes
                    out.append(reduce_family(fam.tables, fam.wi_dir, self.gamut.grid, metric, fam.axis_names,
                                             cont[0] if cont else None, complete) if complete.any() else None)
                self._reductions[metric] = tuple(out)
            return self._reductions[metric]

    def reach(self, printer: str) -> GamutReach:
        """Return the per-incidence ranges of ``printer``'s families (:func:`gamut.match.limits.gamut_reach`), cached."""
        found = self._reach.get(printer)
        if found is not None:
            return found
        with self._lock:
            if printer not in self._reach:
                fams = []
                for f, c in zip(self.gamut.families, self._complete, strict=True):
                    if f.printer == printer:
                        flat = f.tables.reshape(-1, *f.tables.shape[-2:])  # a view: a memory map stays one
                        fams.append((f.family, flat if c.all() else flat[np.flatnonzero(c.ravel())], f.wi_dir))
                self._reach[printer] = gamut_reach(printer, fams, self.gamut.grid)
            return self._reach[printer]

    # -- targets ---------------------------------------------------------------------------------------------------

    def prepare(self, target: Target, metric: str | None = None) -> PreparedTarget:
        """Evaluate ``target`` on the gamut once and reduce it for ``metric`` (default the matcher's).

        What a service does once for an uploaded target: its tables on each incidence set of the gamut
        (:func:`gamut.match.quadrature.target_table`: the costly part for measured BRDFs), their metric maps and
        reduced coordinates per family, and the printers' reach reasons. Pass the result to :meth:`match`.
        """
        if isinstance(target, PreparedTarget):
            raise InvalidParameterError("target", "is prepared already")
        metric = self.metric if metric is None else metric
        spec = get_metric(metric)
        reductions = self.reductions(metric)
        grid = self.gamut.grid
        tables = self._target_tables(target)
        isotropic = symmetry_group(target) == ALL_SYMMETRIES
        # what depends on the incidence set alone (and the tables' dtype) is computed once per set: families on the
        # same incidences (three of the default preset's five) share the target's features, weights and g(target)
        per_set: dict[bytes, tuple[FloatArray, FloatArray, FloatArray, float]] = {}
        per_dtype: dict[tuple[bytes, type], tuple[np.ndarray, np.ndarray | float]] = {}
        fams: list[_FamilyTarget | None] = []
        for i, (fam, red, key) in enumerate(zip(self.gamut.families, reductions, self._wi_keys, strict=True)):
            if red is None:
                fams.append(None)
                continue
            y, mask = tables[key]
            if key not in per_set:
                w = metric_weights(fam.wi_dir, grid, mask)
                g = np.asarray(spec.transform(y, fam.wi_dir[:, 2]), float)
                w0 = w if mask is None else metric_weights(fam.wi_dir, grid)
                feat = (g * np.sqrt(w0)).ravel()  # unmasked features: the reduced space's
                per_set[key] = (w, g, feat, float(np.sqrt(np.sum(w * g * g))))
            w, g, feat, size = per_set[key]
            # an isotropic analytic target's table (and features) repeats its values by the grid's symmetries
            z, e = red.project_folded(feat, self._folded_basis(metric, i)) if isotropic else red.project(feat)
            # g(target) as the exact stage computes g(table), in the family's precision (its tables': float32 from a
            # store): an entry's own distance is then 0
            t = np.float64 if fam.tables.dtype == np.float64 else np.float32
            if (key, t) not in per_dtype:
                per_dtype[key, t] = (np.asarray(spec.derivatives(y.ravel().astype(t), self._cosines(i, t))[0], t),
                                     float(w.flat[0]) if mask is None else np.asarray(w.ravel(), t))
            gy_t, w_t = per_dtype[key, t]
            quad = None if mask is None else red.masked_form(w.ravel())
            fams.append(_FamilyTarget(y, mask, {t: gy_t}, {t: w_t}, z, e, quad, size))
        reasons: dict[str, list[str]] = {}
        stats: dict[bytes, IncidenceStats] = {}  # the target's statistics per incidence set, shared by the printers
        for printer in dict.fromkeys(f.printer for f, r in zip(self.gamut.families, reductions, strict=True) if r is not None):
            reach = self.reach(printer)
            keys = [self.gamut.family(f.family).wi_dir.tobytes() for f in reach.families]
            for key in keys:
                if key not in stats:
                    stats[key] = incidence_stats(tables[key][0], grid)
            reasons[printer] = reach_reasons([tables[key][0] for key in keys], reach, grid, [tables[key][1] for key in keys],
                                             stats=[stats[key] for key in keys])
        return PreparedTarget(target, metric, tuple(fams), reasons, reductions)

    def _folded_basis(self, metric: str, i: int) -> FoldedBasis:
        """Family ``i``'s basis folded for isotropic targets (:meth:`~gamut.match.reduced.Reduction.fold`), built once."""
        found = self._folded.get((metric, i))
        if found is not None:
            return found
        red = self.reductions(metric)[i]
        if red is None:  # pragma: no cover - prepare folds only families with a reduction
            raise InvalidParameterError("family", "has no computed table")
        with self._lock:
            if (metric, i) not in self._folded:
                layout = symmetry_layout(self.gamut.families[i].wi_dir, self.gamut.grid, ALL_SYMMETRIES)
                self._folded[metric, i] = red.fold(*layout)
            return self._folded[metric, i]

    def _target_tables(self, target: Target) -> dict[bytes, tuple[FloatArray, FloatArray | None]]:
        """Return the target's table and mask (None: every bin) on each distinct incidence set of the gamut.

        An incidence shared by several sets (the isotropic families' are among the anisotropic ones') is integrated
        once; a tabulated target is binned per set, as its samples are assigned to a set's incidences.
        """
        grid = self.gamut.grid
        if not isinstance(target, TabulatedTarget):  # known in every bin (target_mask)
            y = self.lobe_tables.table(target) if self.lobe_tables is not None else None
            if y is None:  # anisotropic, a function, or lobe tables off
                y = target_table(target, self._wi_union, grid)
            return {key: (np.asarray(y[pick]), None) for key, pick in self._wi_picks.items()}
        rows = {key: (target_table(target, w, grid), target_mask(target, w, grid)) for key, w in self._wi_sets.items()}
        return {key: (y, None if m.all() else m.astype(float)) for key, (y, m) in rows.items()}

    def _prepared_target(self, target: Target | PreparedTarget, metric: str) -> PreparedTarget:
        if isinstance(target, PreparedTarget):
            if target.metric != metric or target.reductions is not self.reductions(metric):
                raise InvalidParameterError("target", f"was prepared for another matcher or metric ({target.metric}); "
                                                      f"prepare it with this matcher for metric {metric!r}")
            return target
        key = (target, metric)
        with self._lock:
            hit = self._prepared.get(key)
            if hit is not None:
                self._prepared.move_to_end(key)
                return hit
        prepared = self.prepare(target, metric)
        with self._lock:
            self._prepared[key] = prepared
            while len(self._prepared) > TARGET_CACHE:
                self._prepared.popitem(last=False)
        return prepared

    # -- the query -------------------------------------------------------------------------------------------------

    def match(self, target: Target | PreparedTarget, printer: str = "any", k: int = 1,
              metric: str | None = None) -> list[Match]:
        """Return the ``k`` settings nearest ``target``, best first (module docstring).

        Parameters
        ----------
        target : Target or PreparedTarget
            A target of :mod:`gamut.match.targets` (prepared at its first query and kept in a cache of
            :data:`TARGET_CACHE`), or what :meth:`prepare` returned.
        printer : {"any", "polyjet", "dlp"}
            Restrict the search to one printer's families.
        k : int
            Results wanted, 1 to 50; fewer come back when the gamut holds fewer distinct settings.
        metric : {"log", "cuberoot"}, optional
            Default: the matcher's.

        Returns
        -------
        list of Match
            Sorted by error, distinct settings.

        Raises
        ------
        InvalidParameterError
            For an unknown printer or metric, ``k`` out of range, or a target prepared for another matcher or metric.
        NoCandidatesError
            When no computed table is eligible.
        """
        if printer not in ("any", *PRINTERS):
            raise InvalidParameterError("printer", f"must be 'any' or one of {', '.join(PRINTERS)}, got {printer!r}")
        if not (isinstance(k, int | np.integer) and not isinstance(k, bool) and 1 <= k <= MAX_K):
            raise InvalidParameterError("k", f"must be an integer in [1, {MAX_K}], got {k!r}")
        k = int(k)
        metric = self.metric if metric is None else metric
        reductions = self.reductions(metric)
        eligible = [i for i, f in enumerate(self.gamut.families)
                    if reductions[i] is not None and printer in ("any", f.printer)]
        if not eligible:
            have = ", ".join(f"{f.family} ({f.printer})" for f in self.gamut.families)
            raise NoCandidatesError(f"no computed table for printer {printer!r} in this gamut (families: {have}); finish or "
                                    "resume the sweep, or ask another printer")
        prepared = self._prepared_target(target, metric)
        # 1. every setting of every eligible family scored in the reduced space; the best few of each kept
        masked = any(prepared.families[i].mask is not None for i in eligible)  # type: ignore[union-attr]
        n_refine = self._n_refine(k, masked)
        if self.index == "exact":
            found = [c for i in eligible for c in self._exhaustive(i, prepared.families[i], metric)]  # type: ignore[arg-type]
            return self._matches(found, prepared, k, metric)
        scored: list[tuple[float, int, int, int, float]] = []  # (score, family, group, segment or -1 - row, t)
        for i in eligible:
            red, ft = reductions[i], prepared.families[i]
            if red is None or ft is None:  # pragma: no cover - eligible families have both
                continue
            score, where, t = red.setting_scores(ft.z, ft.e, ft.quad)
            top = np.arange(len(score)) if len(score) <= n_refine else np.argpartition(score, n_refine)[:n_refine]
            for g in top[np.lexsort((top, score[top]))]:
                scored.append((float(score[g]), i, int(g), int(where[g]), float(t[g])))
        scored.sort(key=lambda c: (c[0], c[1], c[2]))
        # 2. the best few evaluated with the exact metric
        # beyond the k best, only those whose score is within REFINE_MARGIN of the k-th (the reduced scores rank to a
        # few per cent of the squared distance; a clearly worse setting is not evaluated)
        kth = scored[min(k, len(scored)) - 1][0]
        chosen = scored[:k] + [c for c in scored[k:n_refine] if masked or c[0] <= REFINE_MARGIN * kth + 1e-300]
        found = [self._exact(i, reductions[i], prepared.families[i], g, w, t, metric)  # type: ignore[arg-type]
                 for _, i, g, w, t in chosen]
        return self._matches(found, prepared, k, metric)

    def _matches(self, found: list[_Candidate], prepared: PreparedTarget, k: int, metric: str) -> list[Match]:
        found.sort(key=lambda c: (c.error, c.family, c.position))
        out: list[Match] = []
        for rank, c in enumerate(found[:k], start=1):
            fam = self.gamut.families[c.family]
            ft = prepared.families[c.family]
            size = ft.size if ft is not None else 0.0
            limits = list(prepared.reasons[fam.printer]) or outside_reason(c.error, size, metric)
            out.append(Match(rank, fam.printer, fam.family, fam.profile, c.params, c.error, metric, c.predicted(),
                             fam.wi_dir, c.neighbours, limits))
        return out

    def _cosines(self, i: int, dtype: type) -> np.ndarray:
        """Each (incidence, bin) value's incidence cosine for family ``i``, flattened, in ``dtype`` (made once)."""
        key = (i, dtype)
        found = self._cos.get(key)
        if found is None:
            found = np.repeat(np.asarray(self.gamut.families[i].wi_dir[:, 2], dtype), self.gamut.grid.size)
            found.setflags(write=False)
            self._cos[key] = found
        return found

    @staticmethod
    def _n_refine(k: int, masked: bool) -> int:
        n = max(k + REFINE_EXTRA, math.ceil(REFINE_FACTOR * k))
        return n * MASKED_FACTOR if masked else n

    def _exact(self, i: int, red: Reduction, ft: _FamilyTarget, group: int, where: int, t0: float,
               metric: str) -> _Candidate:
        """Evaluate one setting of family ``i`` with the exact metric, its density refined from the reduced ``t*``."""
        fam = self.gamut.families[i]
        flat = fam.tables.reshape(-1, *fam.tables.shape[-2:])
        shape = fam.shape
        cont = [fam.axis_names.index(n) for n in fam.continuous_axes]
        rows = red.rows_of(group)  # the setting's complete tables, along alpha where it is swept
        if len(cont) == 2:  # density and base albedo: the two-axis solve where the setting's slice is complete
            pos0 = tuple(int(x) for x in np.unravel_index(int(red.ids[rows[0]]), shape))
            return self._solve2(fam, i, pos0, cont, ft, metric)
        dtype = np.float64 if fam.tables.dtype == np.float64 else np.float32  # the tables' precision (the store's: float32)
        cos = self._cosines(i, dtype)
        if not cont or len(rows) < 2:
            r = int(rows[0]) if where >= 0 else -1 - where
            pos = tuple(int(x) for x in np.unravel_index(int(red.ids[r]), shape))
            raw = np.asarray(flat[red.ids[r]])
            g = get_metric(metric).derivatives(raw.ravel().astype(dtype), cos)[0] - ft.gy[dtype]
            err = float(np.sqrt(max(float(np.dot(g * ft.weights[dtype], g)), 0.0)))
            table = np.asarray(raw, float)
            neighbours = {fam.axis_names[cont[0]]: (float(fam.axes[cont[0]][1][pos[cont[0]]]),) * 2} if cont else {}
            return _Candidate(i, pos, fam.params(pos), err, table, neighbours)
        a_ax = cont[0]
        values = fam.axes[a_ax][1]
        positions = list(zip(*(a.tolist() for a in np.unravel_index(red.ids[rows], shape)), strict=True))  # along alpha
        alphas = np.asarray([values[p[a_ax]] for p in positions])
        if where >= 0:  # a segment: its lower end's place along the setting's rows
            segment = int(np.flatnonzero(rows == red.seg_lo[where])[0])
        else:
            j = int(np.flatnonzero(rows == -1 - where)[0])
            segment, t0 = (j, 0.0) if j < len(rows) - 1 else (j - 1, 1.0)

        def table_at(j: int) -> np.ndarray:
            return np.asarray(flat[red.ids[rows[j]]], dtype).ravel()

        fit = refine_segment(alphas, table_at, ft.gy[dtype], ft.weights[dtype], cos, metric, segment, t0)
        j, s = fit.segment, fit.s
        lo_id, hi_id = int(red.ids[rows[j]]), int(red.ids[rows[j + 1]])

        def interpolated() -> FloatArray:  # (1 - s) T_j + s T_{j+1} in float64, made for the returned candidates only
            if s in (0.0, 1.0):
                return np.asarray(flat[lo_id if s == 0.0 else hi_id], float)
            return np.asarray((1.0 - s) * np.asarray(flat[lo_id], float) + s * np.asarray(flat[hi_id], float))

        if s == 0.0:
            alpha, near = float(alphas[j]), j
        elif s == 1.0:
            alpha, near = float(alphas[j + 1]), j + 1
        else:
            alpha = float(alphas[j] + s * (alphas[j + 1] - alphas[j]))
            near = j if s < 0.5 else j + 1
        name = fam.axis_names[a_ax]
        error = float(np.sqrt(max(fit.sq, 0.0)))
        return _Candidate(i, positions[near], {**fam.params(positions[near]), name: alpha}, error, interpolated,
                          {name: _bracket(alphas, alpha)})

    def _exhaustive(self, i: int, ft: _FamilyTarget, metric: str) -> list[_Candidate]:
        """Every setting of family ``i`` with the exact metric (``index="exact"``): the reference search."""
        fam, grid = self.gamut.families[i], self.gamut.grid
        complete = self._complete[i]
        cont = [fam.axis_names.index(n) for n in fam.continuous_axes]
        if not cont:
            out = []
            positions = [tuple(int(x) for x in p) for p in np.argwhere(complete)]
            for s in range(0, len(positions), CHUNK):
                part = positions[s:s + CHUNK]
                tables = np.stack([np.asarray(fam.tables[p], float) for p in part])
                errors = distances(tables, ft.table, fam.wi_dir, grid, metric, ft.mask)
                out += [_Candidate(i, p, fam.params(p), float(e), t, {}) for p, e, t in zip(part, errors, tables, strict=True)]
            return out
        if len(cont) == 2:
            pairs = {tuple(0 if a in cont else int(x) for a, x in enumerate(p)) for p in np.argwhere(complete)}
            return [self._solve2(fam, i, key, cont, ft, metric) for key in sorted(pairs)]
        a_ax = cont[0]
        values = fam.axes[a_ax][1]
        name = fam.axis_names[a_ax]
        keys = sorted({tuple(0 if a == a_ax else int(x) for a, x in enumerate(p)) for p in np.argwhere(complete)})
        slices = [tuple(slice(None) if a == a_ax else p for a, p in enumerate(key)) for key in keys]
        whole = [key for key, sl in zip(keys, slices, strict=True) if bool(complete[sl].all())]
        out = [self._alpha_alone(fam, i, key, a_ax, ft, metric)
               for key, sl in zip(keys, slices, strict=True) if not bool(complete[sl].all())]
        for s in range(0, len(whole), 16):
            part = whole[s:s + 16]
            tables = np.stack([np.asarray(fam.tables[tuple(slice(None) if a == a_ax else p for a, p in enumerate(key))], float)
                               for key in part])
            fits = solve_densities(values, tables, ft.table, fam.wi_dir, grid, metric, ft.mask)
            for key, fit in zip(part, fits, strict=True):
                near = int(np.argmin(np.abs(values - fit.alpha)))
                pos = tuple(near if a == a_ax else p for a, p in enumerate(key))
                out.append(_Candidate(i, pos, {**fam.params(pos), name: fit.alpha}, fit.error, fit.table,
                                      {name: _bracket(values, fit.alpha)}))
        return out

    def _solve2(self, fam: FamilyTables, i: int, pos: tuple[int, ...], cont: list[int], ft: _FamilyTarget,
                metric: str) -> _Candidate:
        """Density and base albedo solved together (:func:`~gamut.match.density.solve_density_albedo`), or alpha alone."""
        grid, wi = self.gamut.grid, fam.wi_dir
        params = fam.params(pos)
        values = {a: fam.axes[a][1] for a in cont}
        complete = self._complete[i]
        index = tuple(slice(None) if a in cont else p for a, p in enumerate(pos))
        if bool(complete[index].all()):
            a_ax, b_ax = cont
            fit2 = solve_density_albedo(values[a_ax], values[b_ax], np.asarray(fam.tables[index], float), ft.table, wi, grid,
                                        metric, ft.mask)
            solved = {fam.axis_names[a_ax]: fit2.alpha, fam.axis_names[b_ax]: fit2.base_albedo}
            near = {a: int(np.argmin(np.abs(values[a] - solved[fam.axis_names[a]]))) for a in cont}
            grid_pos = tuple(near.get(a, p) for a, p in enumerate(pos))
            neighbours = {fam.axis_names[a]: _bracket(values[a], solved[fam.axis_names[a]]) for a in cont}
            return _Candidate(i, grid_pos, {**params, **solved}, fit2.error, fit2.table, neighbours)
        return self._alpha_alone(fam, i, pos, cont[0], ft, metric)  # the 2-D slice is incomplete

    def _alpha_alone(self, fam: FamilyTables, i: int, pos: tuple[int, ...], a_ax: int, ft: _FamilyTarget,
                     metric: str) -> _Candidate:
        """Alpha solved over the setting's complete sweep points (:func:`~gamut.match.density.solve_density`)."""
        grid, wi = self.gamut.grid, fam.wi_dir
        params = fam.params(pos)
        complete = self._complete[i]
        values = fam.axes[a_ax][1]
        index = tuple(slice(None) if a == a_ax else p for a, p in enumerate(pos))
        keep = np.asarray(complete[index])
        alphas = values[keep]
        tables = np.asarray(fam.tables[index], float)[keep]
        name = fam.axis_names[a_ax]
        if len(alphas) < 2:
            table = np.asarray(tables[0], float)
            err = float(distances(table[None], ft.table, wi, grid, metric, ft.mask)[0])
            return _Candidate(i, pos, params, err, table, {name: (float(alphas[0]), float(alphas[0]))})
        fit = solve_density(alphas, tables, ft.table, wi, grid, metric, ft.mask)
        j = int(np.flatnonzero(keep)[int(np.argmin(np.abs(alphas - fit.alpha)))])
        grid_pos = tuple(j if a == a_ax else p for a, p in enumerate(pos))
        return _Candidate(i, grid_pos, {**params, name: fit.alpha}, fit.error, fit.table, {name: _bracket(alphas, fit.alpha)})
