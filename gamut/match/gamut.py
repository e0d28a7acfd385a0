"""The in-memory gamut and the matcher: the k printable settings nearest a target BRDF (DESIGN sections 7 and 8).

A :class:`Gamut` holds, per family, the tables of a sweep
(``polyjet_isotropic[m, alpha, wi, wo]`` and the other layouts of DESIGN
section 7) with their axis values, incidences and exit grid: what
``api.gamut_store.load_gamut`` reads from a store, or what a test builds from
analytic models. A :class:`Matcher` indexes it and answers
:meth:`Matcher.match`.

Algorithm of :meth:`Matcher.match`
----------------------------------
1. The target is evaluated on each eligible family's own incidences
   (:func:`gamut.match.targets.target_table`, once per target and distinct
   incidence set: the matcher keeps the last :data:`TARGET_CACHE` of them,
   keyed by the target, which is hashable: frozen dataclasses compare by
   value, function and tabulated targets by identity) and mapped by
   :func:`gamut.match.metrics.feature_map`.
2. Per family, the ``K' = max(4 k, 16)`` nearest complete tables are taken
   from an :class:`~gamut.match.index.ExactIndex` over the features of all
   its complete tables; above :data:`PCA_ABOVE` (4,096) tables, over their
   64 leading principal components (:func:`~gamut.match.index.fit_pca`,
   DESIGN section 8), with ``K' = max(8 k, 64)`` since the candidates are
   then nearest in the projection only (a target with a partial mask, e.g. a tabulated one,
   is compared with every complete table by
   :func:`~gamut.match.metrics.distances` instead, since the index's features
   carry no mask). ``K'`` doubles until the candidates form ``k`` distinct
   settings (see 3) or the family is exhausted.
3. Continuous axes. Where a family sweeps ``alpha`` (at least two values),
   the candidates are grouped by their other coordinates, and each group's
   density is solved along the whole alpha axis
   (:func:`gamut.match.density.solve_density`), or density and base albedo
   together (:func:`~gamut.match.density.solve_density_albedo`) where
   ``base_albedo`` is swept too. Sweep points not computed yet (NaN) are
   left out of the interpolation; a base-albedo slice with a missing table
   falls back to solving alpha alone at the candidate's base albedo.
4. Every candidate's error is the exact metric of its (interpolated) table.
   Families are merged, settings deduplicated (same family and same
   non-continuous coordinates: one solved density per group), ranked by
   (error, family order, grid position), and the first ``k`` returned, each
   with :func:`gamut.match.limits.explain_limits`' reasons against its
   printer's whole gamut.

The top ``K'`` by grid distance is a heuristic for the best continuous
setting: a group whose sweep points are all far but whose interpolation is
close can be missed; ``K' >= 16`` keeps that rare on smooth sweeps.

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gamut.errors import GamutError, InvalidParameterError
from gamut.match.density import solve_densities, solve_density, solve_density_albedo
from gamut.match.index import APPROXIMATE_INDEXES, PCA, ExactIndex, NeighbourIndex, fit_pca
from gamut.match.limits import GamutReach, gamut_reach, outside_reason, reach_reasons
from gamut.match.metrics import distances, feature_map, get_metric
from gamut.match.targets import Target, target_mask, target_table
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

PRINTERS = ("polyjet", "dlp")
#: axes solved continuously when swept with at least two values, in solving order
CONTINUOUS_AXES = ("alpha", "base_albedo")
#: most results one query may ask for
MAX_K = 50
#: target tables kept by a Matcher (one per target and incidence set), least recently used dropped first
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
        if np.any(np.isinf(t)):
            raise InvalidParameterError("tables", "BRDF values must be finite [1/sr] (NaN marks a table not computed)")
        # a simulated bin is an unbiased Monte Carlo estimate and may dip below 0 within its noise (the splitting
        # estimator, gamut.simulate.gonio); such values are kept, not clipped: both metrics are defined there
        if self.stderr is not None and np.shape(self.stderr) != t.shape:
            raise InvalidParameterError("stderr", f"must have the shape of tables {t.shape}, got {np.shape(self.stderr)}")
        object.__setattr__(self, "axes", tuple(axes))
        object.__setattr__(self, "wi_dir", np.asarray(w))
        object.__setattr__(self, "tables", t)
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
        return np.asarray(~np.isnan(self.tables).any(axis=(-2, -1)))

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


@dataclass
class _Candidate:
    family: int
    position: tuple[int, ...]  # grid position (continuous axes at the solved segment's nearest point)
    params: dict[str, float]
    error: float
    table: FloatArray
    neighbours: dict[str, tuple[float, float]]


def _bracket(values: FloatArray, x: float) -> tuple[float, float]:
    lo = values[values <= x]
    hi = values[values >= x]
    return (float(lo.max()) if len(lo) else float(values[0]), float(hi.min()) if len(hi) else float(values[-1]))


PCA_ABOVE = 4096
"""Complete tables in a family above which the matcher indexes the PCA of their features, not the features."""
PCA_COMPONENTS = 64
"""Principal components the matcher indexes for a large family (99.7 % of the variance of the benchmark's gamut)."""
PCA_SAMPLE = 20_000
"""Most tables a family's PCA is fitted on."""

APPROXIMATE_ABOVE = 50_000
"""Tables in a family above which ``Matcher(index="auto")`` searches it with HNSW (where installed)."""


class Matcher:
    """Nearest printable settings to a target BRDF over a :class:`Gamut` (module docstring).

    Parameters
    ----------
    gamut : Gamut
    metric : {"log", "cuberoot"}
        The distance of :mod:`gamut.match.metrics`.
    index : {"auto", "exact", "hnsw"}
        The candidate search per family. ``auto``: exact up to :data:`APPROXIMATE_ABOVE` tables in a
        family, HNSW above it where hnswlib is installed (:mod:`gamut.match.hnsw`); candidates are
        re-ranked by the exact metric either way.
    """

    def __init__(self, gamut: Gamut, metric: str = "log", index: str = "auto") -> None:
        if not isinstance(gamut, Gamut):
            raise InvalidParameterError("gamut", f"must be a Gamut, got {type(gamut).__name__}")
        get_metric(metric)
        self.gamut = gamut
        self.metric = metric
        self._ids: list[np.ndarray] = []
        if index not in ("auto", "exact", *APPROXIMATE_INDEXES):
            known = ", ".join(APPROXIMATE_INDEXES) or "(no approximate index installed)"
            raise InvalidParameterError("index", f"choose auto, exact or one of {known}, got {index!r}")
        self._index: list[NeighbourIndex | None] = []
        self._pca: list[PCA | None] = []
        self._reach: dict[str, GamutReach] = {}
        self._lock = threading.Lock()  # the target cache is shared by concurrent queries (the API's thread pool)
        self._targets: OrderedDict[tuple[Target, bytes], tuple[FloatArray, FloatArray | None]] = OrderedDict()
        for fam in gamut.families:
            ids = np.flatnonzero(fam.complete.ravel()).astype(np.int64)
            self._ids.append(ids)
            if len(ids) == 0:
                self._index.append(None)
                self._pca.append(None)
                continue
            kind = index if index != "auto" else ("hnsw" if len(ids) > APPROXIMATE_ABOVE and "hnsw" in APPROXIMATE_INDEXES
                                                  else "exact")
            pca = self._fit_pca(fam, ids) if len(ids) > PCA_ABOVE else None
            self._pca.append(pca)
            features = self._features(fam, ids, pca)
            self._index.append(ExactIndex(features, ids) if kind == "exact" else APPROXIMATE_INDEXES[kind](features, ids))

    def _complete_tables(self, fam: FamilyTables, ids: np.ndarray) -> np.ndarray:
        return np.asarray(fam.tables.reshape(-1, *fam.tables.shape[-2:])[ids])

    def _features(self, fam: FamilyTables, ids: np.ndarray, pca: PCA | None = None) -> FloatArray:
        flat = fam.tables.reshape(-1, *fam.tables.shape[-2:])
        parts = []
        for s in range(0, len(ids), CHUNK):
            f = feature_map(flat[ids[s:s + CHUNK]], fam.wi_dir, self.gamut.grid, self.metric)
            parts.append(f if pca is None else pca.transform(f))
        return np.asarray(np.concatenate(parts))

    def _fit_pca(self, fam: FamilyTables, ids: np.ndarray) -> PCA:
        """Fit the leading :data:`PCA_COMPONENTS` principal components of the family's features.

        On a seeded sample of at most :data:`PCA_SAMPLE` tables (fewer where the features are long: 256 MB of them).
        """
        dim = fam.tables.shape[-2] * fam.tables.shape[-1]
        size = int(min(len(ids), PCA_SAMPLE, max(2 * PCA_COMPONENTS, (1 << 25) // dim)))
        sample = np.sort(np.random.default_rng(0).choice(ids, size=size, replace=False))
        return fit_pca(self._features(fam, sample), int(min(PCA_COMPONENTS, size, dim)))

    def reach(self, printer: str) -> GamutReach:
        """Return the per-incidence ranges of ``printer``'s families (:func:`gamut.match.limits.gamut_reach`), cached."""
        if printer not in self._reach:
            fams = [(f.family, self._complete_tables(f, ids), f.wi_dir)
                    for f, ids in zip(self.gamut.families, self._ids, strict=True) if f.printer == printer]
            self._reach[printer] = gamut_reach(printer, fams, self.gamut.grid)
        return self._reach[printer]

    def match(self, target: Target, printer: str = "any", k: int = 1) -> list[Match]:
        """Return the ``k`` settings nearest ``target``, best first (module docstring).

        Parameters
        ----------
        target : Target
            A target of :mod:`gamut.match.targets`; evaluated on each family's incidences and the gamut's grid.
        printer : {"any", "polyjet", "dlp"}
            Restrict the search to one printer's families.
        k : int
            Results wanted, 1 to 50; fewer come back when the gamut holds fewer distinct settings.

        Returns
        -------
        list of Match
            Sorted by error, distinct settings.

        Raises
        ------
        InvalidParameterError
            For an unknown printer or ``k`` out of range.
        NoCandidatesError
            When no computed table is eligible.
        """
        if printer not in ("any", *PRINTERS):
            raise InvalidParameterError("printer", f"must be 'any' or one of {', '.join(PRINTERS)}, got {printer!r}")
        if not (isinstance(k, int | np.integer) and not isinstance(k, bool) and 1 <= k <= MAX_K):
            raise InvalidParameterError("k", f"must be an integer in [1, {MAX_K}], got {k!r}")
        k = int(k)
        grid = self.gamut.grid

        def evaluate(fam: FamilyTables) -> tuple[FloatArray, FloatArray | None]:
            key = (target, fam.wi_dir.tobytes())
            with self._lock:
                hit = self._targets.get(key)
                if hit is not None:
                    self._targets.move_to_end(key)
                    return hit
            y = target_table(target, fam.wi_dir, grid)
            m = target_mask(target, fam.wi_dir, grid)
            value = (y, None if m.all() else m.astype(float))
            with self._lock:
                self._targets[key] = value
                while len(self._targets) > TARGET_CACHE:
                    self._targets.popitem(last=False)
            return value

        eligible = [i for i, f in enumerate(self.gamut.families)
                    if self._index[i] is not None and printer in ("any", f.printer)]
        if not eligible:
            have = ", ".join(f"{f.family} ({f.printer})" for f in self.gamut.families)
            raise NoCandidatesError(f"no computed table for printer {printer!r} in this gamut (families: {have}); finish or "
                                    "resume the sweep, or ask another printer")
        found: list[_Candidate] = []
        for i in eligible:
            y, mask = evaluate(self.gamut.families[i])
            found.extend(self._family_candidates(i, y, mask, k))
        found.sort(key=lambda c: (c.error, c.family, c.position))
        best = found[:k]
        reasons: dict[str, list[str]] = {}  # per printer: what holds whatever the match (limits.reach_reasons)
        sizes: dict[int, float] = {}  # per family: |F(target)|
        out: list[Match] = []
        for rank, c in enumerate(best, start=1):
            fam = self.gamut.families[c.family]
            if fam.printer not in reasons:
                reach = self.reach(fam.printer)
                evals = [evaluate(self.gamut.family(f.family)) for f in reach.families]
                reasons[fam.printer] = reach_reasons([e[0] for e in evals], reach, grid, [e[1] for e in evals])
            if c.family not in sizes:
                y, mask = evaluate(fam)
                sizes[c.family] = float(np.linalg.norm(feature_map(y, fam.wi_dir, grid, self.metric, mask)))
            limits = list(reasons[fam.printer]) or outside_reason(c.error, sizes[c.family], self.metric)
            out.append(Match(rank, fam.printer, fam.family, fam.profile, c.params, c.error, self.metric, c.table,
                             fam.wi_dir, c.neighbours, limits))
        return out

    def _nearest(self, i: int, y: FloatArray, mask: FloatArray | None, count: int) -> np.ndarray:
        """Ids (flat positions) of the ``count`` complete tables of family ``i`` nearest ``y``, nearest first."""
        fam, ids = self.gamut.families[i], self._ids[i]
        if mask is None:
            index = self._index[i]
            if index is None:  # pragma: no cover - eligible families have an index
                return np.empty(0, np.int64)
            f = feature_map(y, fam.wi_dir, self.gamut.grid, self.metric)
            pca = self._pca[i]
            found, _ = index.search(f if pca is None else pca.transform(f[None])[0], count)
            return np.asarray(found)
        d = np.concatenate([distances(self._complete_tables(fam, ids[s:s + CHUNK]), y, fam.wi_dir, self.gamut.grid,
                                      self.metric, mask) for s in range(0, len(ids), CHUNK)])
        order = np.lexsort((ids, d))[:count]
        return np.asarray(ids[order])

    def _family_candidates(self, i: int, y: FloatArray, mask: FloatArray | None, k: int) -> list[_Candidate]:
        fam = self.gamut.families[i]
        cont = [fam.axis_names.index(n) for n in fam.continuous_axes]
        n_total = len(self._ids[i])
        count = max(4 * k, 16) if self._pca[i] is None else max(8 * k, 64)
        while True:
            ids = self._nearest(i, y, mask, min(count, n_total))
            groups: dict[tuple[int, ...], tuple[int, ...]] = {}
            coords = np.stack(np.unravel_index(ids, fam.shape), axis=1).tolist() if len(ids) else []
            for pos_list in coords:
                pos = tuple(pos_list)
                key = tuple(-1 if a in cont else p for a, p in enumerate(pos))
                groups.setdefault(key, pos)
            if len(groups) >= k or count >= n_total:
                break
            count *= 2
        positions = list(groups.values())
        if not cont:  # every candidate a table of its own: one distance computation for all
            tables = np.stack([np.asarray(fam.tables[pos], float) for pos in positions])
            errors = distances(tables, y, fam.wi_dir, self.gamut.grid, self.metric, mask)
            return [_Candidate(i, pos, fam.params(pos), float(e), t, {})
                    for pos, e, t in zip(positions, errors, tables, strict=True)]
        if len(cont) != 1:
            return [self._solve(fam, i, pos, cont, y, mask) for pos in positions]
        # one continuous axis: the groups whose whole alpha slice is computed are solved together
        a_ax = cont[0]
        complete = fam.complete
        slices = [tuple(slice(None) if a == a_ax else p for a, p in enumerate(pos)) for pos in positions]
        whole = [bool(complete[sl].all()) for sl in slices]
        out: dict[int, _Candidate] = {}
        batch = [j for j, ok in enumerate(whole) if ok]
        values = fam.axes[a_ax][1]
        if batch and len(values) >= 2:
            fits = solve_densities(values, np.stack([np.asarray(fam.tables[slices[j]]) for j in batch]), y, fam.wi_dir,
                                   self.gamut.grid, self.metric, mask)
            name = fam.axis_names[a_ax]
            for j, fit in zip(batch, fits, strict=True):
                near = int(np.argmin(np.abs(values - fit.alpha)))
                grid_pos = tuple(near if a == a_ax else p for a, p in enumerate(positions[j]))
                out[j] = _Candidate(i, grid_pos, {**fam.params(positions[j]), name: fit.alpha}, fit.error, fit.table,
                                    {name: _bracket(values, fit.alpha)})
        return [out[j] if j in out else self._solve(fam, i, pos, cont, y, mask) for j, pos in enumerate(positions)]

    def _solve(self, fam: FamilyTables, i: int, pos: tuple[int, ...], cont: list[int], y: FloatArray,
               mask: FloatArray | None) -> _Candidate:
        grid, wi = self.gamut.grid, fam.wi_dir
        params = fam.params(pos)
        if not cont:
            table = np.asarray(fam.tables[pos], float)
            err = float(distances(table[None], y, wi, grid, self.metric, mask)[0])
            return _Candidate(i, pos, params, err, table, {})
        values = {a: fam.axes[a][1] for a in cont}
        complete = fam.complete
        if len(cont) == 2:
            index = tuple(slice(None) if a in cont else p for a, p in enumerate(pos))
            if bool(complete[index].all()):
                a_ax, b_ax = cont
                fit2 = solve_density_albedo(values[a_ax], values[b_ax], fam.tables[index], y, wi, grid, self.metric, mask)
                solved = {fam.axis_names[a_ax]: fit2.alpha, fam.axis_names[b_ax]: fit2.base_albedo}
                near = {a: int(np.argmin(np.abs(values[a] - solved[fam.axis_names[a]]))) for a in cont}
                grid_pos = tuple(near.get(a, p) for a, p in enumerate(pos))
                neighbours = {fam.axis_names[a]: _bracket(values[a], solved[fam.axis_names[a]]) for a in cont}
                return _Candidate(i, grid_pos, {**params, **solved}, fit2.error, fit2.table, neighbours)
        # one axis: alpha (or the 2-D slice is incomplete: alpha alone at the candidate's base albedo)
        a_ax = cont[0]
        index = tuple(slice(None) if a == a_ax else p for a, p in enumerate(pos))
        keep = np.asarray(complete[index])
        alphas = values[a_ax][keep]
        tables = np.asarray(fam.tables[index])[keep]
        name = fam.axis_names[a_ax]
        if len(alphas) < 2:
            table = np.asarray(tables[0], float)
            err = float(distances(table[None], y, wi, grid, self.metric, mask)[0])
            return _Candidate(i, pos, params, err, table, {name: (float(alphas[0]), float(alphas[0]))})
        fit = solve_density(alphas, tables, y, wi, grid, self.metric, mask)
        j = int(np.flatnonzero(keep)[int(np.argmin(np.abs(alphas - fit.alpha)))])
        grid_pos = tuple(j if a == a_ax else p for a, p in enumerate(pos))
        return _Candidate(i, grid_pos, {**params, name: fit.alpha}, fit.error, fit.table, {name: _bracket(alphas, fit.alpha)})

