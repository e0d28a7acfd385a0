"""Targets integrated over a gamut's bins: the adaptive quadrature behind :func:`target_table` (DESIGN section 9).

:func:`target_table` evaluates any target of :mod:`gamut.match.targets` as the quantity a gamut store holds, the
cosine-weighted bin average of each incidence and exit bin [1/sr] (DESIGN section 6); :func:`target_mask` says
which bins a tabulated target knows. The analytic targets' specular part is integrated by the equal-area midpoint
rule with one Richardson step and refined bin by bin (the Notes of :func:`target_table`), starting coarse away from
the lobe and using the symmetries of the grid's square (:data:`SQUARE_SYMMETRIES`) that the target shares.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from gamut.errors import InvalidParameterError
from gamut.match.targets import AnalyticTarget, BoolArray, TabulatedTarget, Target
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid, square_to_directions

#: sub-cells per bin side for the analytic targets' quadrature
SUB_RANGE = (2, 8)
#: sub-cells per lobe width (1 sigma) at the starting order
SAMPLES_PER_WIDTH = 1.0
#: the lobe-aware start (below) only for tables of at least this many (incidence, bin) pairs: on fewer its grouping
#: costs more than the evaluations it saves (16 x 16 bins at 3 incidences: 2.7 ms a table with it, 1.6 ms without)
LOBE_AWARE_MIN_BINS = 8192
#: a lobe centred on the mirror direction starts at the lobe's order only in the bins within this many lobe widths
#: along each of u and v (plus a bin's reach) of it; the other bins start at one sub-cell (:func:`_near_lobe`)
NEAR_WIDTHS = 6.0
#: the lobe-aware start's order in the outermost ring of bins (the horizon, where cos theta_o falls to 0 across a bin)
RING_ORDER = 2
#: a bin is refined while its error estimate (:func:`target_table`, Notes) exceeds this fraction of the incident power
POWER_TOLERANCE = 1e-6
#: the reflected power [fraction of the incident] below which the tolerance stops following it (an absolute 1e-9)
POWER_FLOOR = 1e-3
#: the finest quadrature order, sub-cells per bin side
MAX_ORDER = 256
#: evaluations per bin, on average over a table, that the refinement may spend beyond the starting orders: a
#: function that never settles (a measured BRDF's nearest-cell lookup is discontinuous inside a bin) stops there
REFINE_BUDGET = 256
#: directions evaluated at once while refining (bounds the working memory)
REFINE_POINTS = 1 << 21


def _check_directions(wi_dir: ArrayLike) -> FloatArray:
    w = np.atleast_2d(np.asarray(wi_dir, float))
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)) or np.any(w[:, 2] <= 0.0):
        raise InvalidParameterError("wi_dir", f"must be unit vectors above the surface, shape (n_wi, 3), got {w.shape}")
    return np.asarray(w / np.linalg.norm(w, axis=1, keepdims=True))


def quadrature_order(target: AnalyticTarget, grid: HemisphereGrid, cos_theta_i: float = 1.0) -> int:
    """Return the starting sub-cells per bin side for ``target`` at incidence ``cos_theta_i``, in [2, 8].

    ``SAMPLES_PER_WIDTH`` sub-cells per lobe width, the width taken as
    ``lobe_width max(cos theta_i, 0.1)``: towards grazing incidence a lobe is
    squeezed across the plane of incidence by about ``cos theta_i``.
    """
    return int(min(max(math.ceil(_lobe_cells(target, grid, cos_theta_i)), SUB_RANGE[0]), SUB_RANGE[1]))


def _lobe_cells(target: AnalyticTarget, grid: HemisphereGrid, cos_theta_i: float) -> float:
    """Sub-cells per bin side that put ``SAMPLES_PER_WIDTH`` on the lobe's width at incidence ``cos_theta_i`` (unrounded)."""
    return SAMPLES_PER_WIDTH * math.sqrt(grid.solid_angle) / (target.lobe_width * max(cos_theta_i, 0.1))


def target_table(target: Target, wi_dir: ArrayLike, grid: HemisphereGrid, *, sub: int | None = None,
                 power_tolerance: float | None = None, refine_budget: int | None = None) -> FloatArray:
    """Evaluate ``target`` as the cosine-weighted bin averages a gamut stores, (n_wi, n_wo) [1/sr].

    Parameters
    ----------
    target : Target
        An analytic target, a :class:`~gamut.match.targets.FunctionTarget` or a :class:`~gamut.match.targets.TabulatedTarget`.
    wi_dir : (n_wi, 3) float
        The gamut's incident directions (toward the light), local frame.
    grid : HemisphereGrid
        The gamut's exit bins.
    sub : int, optional
        Coarser quadrature order, sub-cells per bin side, in [1, 32], for
        analytic targets (default: :func:`quadrature_order`); ignored for
        tabulated ones.
    power_tolerance : float, optional
        The refinement's tolerance, a fraction of the row's specular power (default :data:`POWER_TOLERANCE`, 1e-6).
    refine_budget : int, optional
        Evaluations per bin the refinement may spend (default :data:`REFINE_BUDGET`, 256); raise it with a tighter
        tolerance.

    Returns
    -------
    (n_wi, n_wo) float [1/sr]
        ``int_bin f cos theta_o d omega / int_bin cos theta_o d omega``; for a
        :class:`~gamut.match.targets.TabulatedTarget` its binned samples (see its Notes; pair with
        :func:`target_mask`).

    Notes
    -----
    Analytic targets: the diffuse part ``kd / pi`` is every bin's exact
    average; the specular part is integrated with the equal-area midpoint
    rule of :meth:`HemisphereGrid.bin_average` at ``sub`` and ``2 sub``
    sub-cells per side and one Richardson step, ``(4 T_2sub - T_sub) / 3``
    (the rule's error is ``c h^2``; the concentric map's kinks along the
    square's diagonals make it large for a lobe at the pole), clipped at 0.
    Bins whose extrapolated value is further than ``POWER_TOLERANCE``
    (1e-6) of the row's specular power (of ``POWER_FLOOR``, 1e-3 of the
    incident power, where that is less) from the finer plain one (``|T_2sub - T_sub| / 3``) are
    refined, doubling the order, until successive Richardson values agree to
    that tolerance, up to ``MAX_ORDER`` (256), while the refinement has spent
    fewer than ``REFINE_BUDGET`` (256) evaluations per bin of the table on
    average (a function that never settles, such as a measured BRDF's
    nearest-cell lookup, stops there with its last Richardson values; the
    analytic targets settle well within it). A Beckmann lobe of ``alpha = 0.01`` at normal incidence then integrates to
    its albedo within 1e-4, where the plain rule at 6 x 6 sub-cells is 1 % off.

    Lobe-aware start. The analytic targets' lobes are centred on the mirror
    direction of ``wi`` (``lobe_at_mirror``). On a table of at least
    ``LOBE_AWARE_MIN_BINS`` (8192) incidence-bin pairs, every bin starts at
    one sub-cell a side (orders 1 and 2) except the outermost ring (the
    horizon, where ``cos theta_o`` falls to 0 across a bin: 2 and 4) and,
    where the lobe is narrower than a bin, the bins within ``NEAR_WIDTHS``
    (6) standard deviations of the lobe along u and along v (``lobe_widths``;
    an anisotropic lobe is narrow across, long along), measured on the half
    vector, where the lobes are ellipses, plus a bin's reach
    (:func:`_near_lobe`), which start
    at :func:`quadrature_order`; the error estimate then refines the rest as
    above. Most bins of a 64 x 64 table then cost 5 evaluations instead of
    20 or more, with the same error in metric units against a reference
    integrated to 1e-9. Smaller tables, :class:`~gamut.match.targets.FunctionTarget` and an
    explicit ``sub`` start every bin at the order.

    Symmetry. The grid is unchanged by the eight symmetries of its square
    (:data:`SQUARE_SYMMETRIES`: rotations by multiples of 90 degrees about
    the normal, mirrors in x, y and the diagonals). Every analytic target
    here is even in x and in y (``mirror_symmetric``), and an isotropic one
    (``rotation_invariant``: Blinn-Phong, Ashikhmin-Shirley with ``nu = nv``, a
    microfacet target with ``alpha_u = alpha_v``) is unchanged by all eight
    (:func:`symmetry_group`). An incidence that one of the target's
    symmetries maps onto an incidence already integrated is that row with
    its bins permuted (:func:`bin_permutation`): for an isotropic target the
    ``phi = 90`` degree row of the ``phi = 0`` one. An incidence that some
    of them leave in place (its stabiliser) is integrated on one bin of each
    orbit and copied to the rest (:func:`symmetry_domain`): half the bins for
    ``wi_y = 0`` (mirror in y) or, isotropic, ``phi = 45`` degrees (the
    diagonal mirror), an eighth at the pole. The same table as integrating
    every bin, to rounding; at the ``default`` preset's 16 incidences (phi 0,
    45 and 90 degrees) an isotropic target costs about 5 rows' integrations
    instead of 10.
    """
    w = _check_directions(wi_dir)
    if isinstance(target, TabulatedTarget):
        num, den = target.binned(w, grid)
        filled = den > 0.0
        if not filled.any():
            raise InvalidParameterError("wi_tolerance_deg", f"no sample lies within {target.wi_tolerance_deg:g} deg of any "
                                        "incidence of the grid; widen wi_tolerance_deg, or set isotropic=True for an "
                                        "isotropic BRDF")
        out = np.zeros_like(num)
        out[filled] = num[filled] / den[filled]
        centres = grid.centres
        for i in np.flatnonzero(filled.any(axis=1) & ~filled.all(axis=1)):
            have = np.flatnonzero(filled[i])
            _, nearest = cKDTree(centres[have]).query(centres[~filled[i]])
            out[i, ~filled[i]] = out[i, have[nearest]]
        return out
    if sub is not None and not (isinstance(sub, int) and 1 <= sub <= 32):
        raise InvalidParameterError("sub", f"must be an integer in [1, 32], got {sub!r}")
    # a lobe on the mirror direction: one sub-cell to start with, the lobe's order near the lobe (Notes)
    lobe_aware = (sub is None and bool(getattr(target, "lobe_at_mirror", False))
                  and len(w) * grid.size >= LOBE_AWARE_MIN_BINS)
    orders = np.array([quadrature_order(target, grid, float(v[2])) if sub is None else sub for v in w])
    if lobe_aware:  # a lobe at least a bin wide is sampled by one sub-cell per bin: no bin needs a higher start
        narrow = [_lobe_cells(target, grid, float(v[2])) > 1.0 for v in w]
        orders = np.where(narrow, orders, 1)
    tolerance = (POWER_TOLERANCE if power_tolerance is None else power_tolerance,
                 REFINE_BUDGET if refine_budget is None else refine_budget)
    if not (isinstance(tolerance[0], float) and math.isfinite(tolerance[0]) and tolerance[0] > 0.0):
        raise InvalidParameterError("power_tolerance", f"must be a float > 0, got {power_tolerance!r}")
    if not (isinstance(tolerance[1], int) and tolerance[1] >= 0):
        raise InvalidParameterError("refine_budget", f"must be an integer >= 0, got {refine_budget!r}")
    group = symmetry_group(target)
    rows = np.empty((len(w), grid.size))
    copy_of: dict[int, tuple[int, int]] = {}  # incidence -> (the incidence it is an image of, the element mapping it)
    keys: dict[int, tuple[int, tuple[int, ...]]] = {}  # integrated incidences -> (starting order, their stabiliser)
    for row, (j, how) in enumerate(_incidence_plan(w.tobytes(), group)):
        if j >= 0:
            copy_of[row] = (j, how[0])
        else:
            keys[row] = (1 if lobe_aware else int(orders[row]), how)
    for key in sorted(set(keys.values())):  # incidences with the same starting order and stabiliser: together
        chosen = np.array([r for r, kk in keys.items() if kk == key])
        k, stabiliser = key
        near = orders[chosen] if lobe_aware else None
        if len(stabiliser) > 1:
            fundamental, expand = symmetry_domain(grid.n, stabiliser)
            copies = np.bincount(expand, minlength=len(fundamental))  # bins each fundamental one stands for
            rows[chosen] = _specular_rows(target, w[chosen], grid, k, fundamental, near, copies, tolerance)[:, expand]
        else:
            rows[chosen] = _specular_rows(target, w[chosen], grid, k, None, near, None, tolerance)
    for row, (j, g) in copy_of.items():  # f(g wi, wo) = f(wi, g^-1 wo): bin b of this row is bin P_g^-1(b) of row j
        rows[row] = rows[j][bin_permutation(grid.n, INVERSE[g])]
    return np.asarray(target.kd / np.pi + rows)


@lru_cache(maxsize=64)
def _incidence_plan(wi_key: bytes, group: tuple[int, ...]) -> tuple[tuple[int, tuple[int, ...]], ...]:
    """How :func:`target_table` obtains each incidence's row under the target's symmetries ``group``.

    ``wi_key``: the unit incidences (n_wi, 3) as float64 bytes. For each incidence in order, ``(j, (g,))`` where
    element ``g`` of :data:`SQUARE_SYMMETRIES` maps an earlier integrated incidence ``j`` onto it (its row is row
    ``j`` with the bins permuted), else ``(-1, stabiliser)``: it is integrated, on the bins that the elements of
    ``group`` leaving it in place (its stabiliser) keep distinct. It depends on the incidences and the group alone,
    so it is worked out once per incidence set and kind of target.
    """
    w = np.frombuffer(wi_key).reshape(-1, 3)
    # maps[e, j, i]: element group[e] takes incidence j onto incidence i
    images = np.einsum("gab,jb->gja", np.stack([SQUARE_SYMMETRIES[g] for g in group]), w)
    maps = np.max(np.abs(images[:, :, None, :] - w[None, None, :, :]), axis=-1) <= SYMMETRY_ATOL
    plan: list[tuple[int, tuple[int, ...]]] = []
    integrated: list[int] = []
    for row in range(len(w)):
        image = next(((j, group[e]) for j in integrated for e in range(len(group)) if maps[e, j, row]), None)
        if image is not None:
            plan.append((image[0], (image[1],)))
        else:
            integrated.append(row)
            plan.append((-1, tuple(g for e, g in enumerate(group) if maps[e, row, row])))
    return tuple(plan)


#: the symmetries of the square ``[-1, 1]^2`` (the dihedral group of order 8) acting on directions' (x, y): the
#: identity, rotations by 90, 180, 270 degrees about the normal, mirrors in x and in y, and in the two diagonals. The
#: concentric map commutes with each, so each maps the grid's bins (and their sub-cells) onto bins.
SQUARE_SYMMETRIES = tuple(np.array([[a, b, 0.0], [c, d, 0.0], [0.0, 0.0, 1.0]]) for a, b, c, d in (
    (1, 0, 0, 1), (0, -1, 1, 0), (-1, 0, 0, -1), (0, 1, -1, 0), (-1, 0, 0, 1), (1, 0, 0, -1), (0, 1, 1, 0), (0, -1, -1, 0)))
#: all eight: the symmetries of an isotropic target
ALL_SYMMETRIES = tuple(range(8))
#: each element's inverse (its position in SQUARE_SYMMETRIES)
INVERSE = (0, 3, 2, 1, 4, 5, 6, 7)
#: the mirrors in x and y (and the rotation by 180 degrees they compose to): what an analytic target even in x and y keeps
MIRRORS = (0, 2, 4, 5)
#: how far apart two incidences may be [unit-vector components] and still be taken as images of each other
SYMMETRY_ATOL = 1e-12


def symmetry_group(target: Target) -> tuple[int, ...]:
    """Return the elements of :data:`SQUARE_SYMMETRIES` that leave ``target`` unchanged (``f(g wi, g wo) = f(wi, wo)``).

    All eight for an isotropic target (``rotation_invariant``), the mirrors for one even in x and in y
    (``mirror_symmetric``), else the identity alone.
    """
    if not getattr(target, "mirror_symmetric", False):
        return (0,)
    return ALL_SYMMETRIES if getattr(target, "rotation_invariant", False) else MIRRORS


@lru_cache(maxsize=64)
def bin_permutation(n: int, g: int) -> NDArray[np.int64]:
    """``P_g`` (n^2,): the bin that element ``g`` of :data:`SQUARE_SYMMETRIES` maps each bin of an ``n x n`` grid to."""
    grid = HemisphereGrid(n)
    out = np.asarray(grid.bin_index(grid.centres @ SQUARE_SYMMETRIES[g].T), np.int64)
    if np.any(np.sort(out) != np.arange(n * n)):  # pragma: no cover - the concentric map commutes with the square's symmetries
        raise AssertionError("a symmetry of the square does not permute the grid's bins")
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def symmetry_domain(n: int, elements: tuple[int, ...]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return the bins of an ``n x n`` grid that a group of :data:`SQUARE_SYMMETRIES` elements leaves distinct.

    Returns ``(fundamental, expand)``: one bin of each orbit (its lowest index), increasing, and for every bin of the
    grid the position in ``fundamental`` of its orbit's bin. A row unchanged by the group (an incidence it fixes, for
    a target it leaves unchanged) is its values on ``fundamental``, indexed by ``expand``.
    """
    full = np.min(np.stack([bin_permutation(n, g) for g in elements]), axis=0)  # every bin's representative
    fundamental = np.unique(full)
    expand = np.searchsorted(fundamental, full)
    fundamental.setflags(write=False)
    expand.setflags(write=False)
    return fundamental, expand


def symmetry_layout(wi_dir: ArrayLike, grid: HemisphereGrid, group: tuple[int, ...]) -> tuple[NDArray[np.int64],
                                                                                                NDArray[np.int64]]:
    """Return where a table of a target with the symmetries ``group`` repeats itself: ``(distinct, index)``.

    ``distinct`` (d,): positions in the flattened (n_wi, n_wo) table of the values :func:`target_table` integrates
    for such a target (one bin of each orbit of each integrated incidence); ``index`` (n_wi n_wo,): for every
    position of the table, the position in ``distinct`` it is a copy of, so that
    ``table.ravel() == table.ravel()[distinct][index]`` exactly. At the ``default`` preset's 16 incidences an
    isotropic target's table (group: all of :data:`SQUARE_SYMMETRIES`) has 21,168 distinct values of 65,536.
    """
    w = _check_directions(wi_dir)
    n_wo = grid.size
    rows: dict[int, NDArray[np.int64]] = {}  # each incidence's row as positions in the flattened table
    distinct: list[NDArray[np.int64]] = []
    for row, (j, how) in enumerate(_incidence_plan(w.tobytes(), group)):
        if j >= 0:  # as in target_table: bin b of this row is bin P_g^-1(b) of row j
            rows[row] = rows[j][bin_permutation(grid.n, INVERSE[how[0]])]
            continue
        fundamental, expand = symmetry_domain(grid.n, how) if len(how) > 1 else (np.arange(n_wo), np.arange(n_wo))
        rows[row] = row * n_wo + np.asarray(fundamental)[expand]
        distinct.append(row * n_wo + np.asarray(fundamental))
    positions = np.concatenate(distinct)
    full = np.concatenate([rows[r] for r in range(len(w))])  # every position's source position
    return positions, np.searchsorted(positions, full)


@lru_cache(maxsize=16)
def bin_reach(n: int) -> float:
    """Largest angle between a bin's centre and one of its corners on an ``n x n`` grid [rad]."""
    t = np.linspace(-1.0, 1.0, n + 1)
    a, b = np.meshgrid(t, t)
    corners = square_to_directions(a, b)  # (n + 1, n + 1, 3), row index along b
    centres = HemisphereGrid(n).centres.reshape(n, n, 3)
    worst = 0.0
    for dr in (0, 1):
        for dc in (0, 1):
            c = corners[dr:dr + n, dc:dc + n]
            worst = max(worst, float(np.max(np.arccos(np.clip(np.sum(c * centres, axis=-1), -1.0, 1.0)))))
    return worst


def _near_lobe(target: AnalyticTarget, wis: FloatArray, grid: HemisphereGrid, bins: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Return which bins lie within ``NEAR_WIDTHS`` lobe widths of each incidence's lobe, (m, len(bins)) bool.

    Measured on the half vector ``h`` of the incidence and the bin's centre, where the analytic lobes are ellipses
    aligned with u and v: ``(h_x / s_u)^2 + (h_y / s_v)^2 <= 1`` with ``s = NEAR_WIDTHS w / 2`` for the lobe's widths
    ``w`` along u and v (``lobe_widths``, exit directions, where angles are twice the half vector's), each
    component first brought closer by the bin's reach in ``h`` (:func:`bin_reach` over ``|wi + wo|``, how far ``h``
    moves as ``wo`` crosses the bin). An elongated lobe is so covered along its length without the band around it
    across; a target without ``lobe_widths`` is taken as round, of its ``lobe_length`` (or ``lobe_width``).
    """
    widths = getattr(target, "lobe_widths", None)
    if widths is None:
        length = float(getattr(target, "lobe_length", target.lobe_width))
        widths = (length, length)
    s = wis[:, None, :] + grid.centres[bins][None, :, :]  # (m, len(bins), 3): the half vectors, unnormalised
    norm = np.maximum(np.linalg.norm(s, axis=-1), 1e-12)
    reach = bin_reach(grid.n) / norm  # how far h moves within the bin
    q = np.zeros(norm.shape)
    for axis, width in enumerate(widths):
        c = np.maximum(np.abs(s[..., axis]) / norm - reach, 0.0) / (0.5 * NEAR_WIDTHS * float(width))
        q += c * c
    return np.asarray(q <= 1.0)


def _specular_rows(target: AnalyticTarget, wis: FloatArray, grid: HemisphereGrid, sub: int,
                   only: NDArray[np.int64] | None = None, near_orders: NDArray[np.int64] | None = None,
                   copies: NDArray[np.int64] | None = None, tolerance: tuple[float, int] | None = None) -> FloatArray:
    """Bin averages of ``target.specular(wi, .)`` for each of ``wis`` (m, 3), (m, n_wo) [1/sr] (:func:`target_table`).

    ``sub``: the starting order of every bin. ``only``: the bins to integrate (default all), giving (m, len(only));
    ``copies``: how many bins of the row each of them stands for (mirror images), for the row's power.
    ``near_orders`` (m,): the starting order of the bins near each incidence's lobe (:func:`_near_lobe`), where it
    exceeds ``sub``, and the outermost ring of bins starts at 2 or more (None: every bin starts at ``sub``).
    ``tolerance``: ``(power tolerance, refinement budget)`` (default :data:`POWER_TOLERANCE`, :data:`REFINE_BUDGET`).

    The first two orders cover every bin of several incidences at once (what depends on ``wo`` alone, e.g. a
    microfacet lobe's ``G1(wo)``, is then evaluated once for all of them); the bins near the lobe and each
    refinement take the listed bins of all incidences at once, grouped by order.
    """

    def average(wi: FloatArray, bins: NDArray[np.int64] | None, k: int) -> FloatArray:
        d = grid.subcell_directions(k) if bins is None else grid.subcell_directions_of(bins, k)
        f = target.specular(wi, d)  # wi (..., 1, 1, 3) or (3,) broadcasts against the exit directions
        w = grid.projected_solid_angle if bins is None else grid.projected_solid_angle[bins]
        # sum over the k^2 sub-cells of f cos theta_o: einsum, 4x faster than sum(f * cos, axis=-1) over a short axis
        return np.asarray(np.einsum("...k,...k->...", f, d[..., 2]) * (grid.solid_angle / (k * k)) / w)

    bins_all = np.arange(grid.size) if only is None else np.asarray(only, np.int64)

    def whole_grid(k: int) -> FloatArray:
        step = max(1, REFINE_POINTS // (len(bins_all) * k * k))
        return np.concatenate([average(wis[i:i + step, None, None, :], only, k) for i in range(0, len(wis), step)])

    def entries(rows: NDArray[np.int64], cols: NDArray[np.int64], k: int) -> FloatArray:
        """Bin averages at order ``k`` of the (incidence, bin) pairs ``(rows, cols)`` (cols: positions in bins_all)."""
        batch = max(1, REFINE_POINTS // (k * k))
        bins = bins_all[cols]
        parts = [average(wis[rows[i:i + batch], None, :], bins[i:i + batch], k) for i in range(0, len(cols), batch)]
        return np.concatenate(parts) if parts else np.empty(0)

    coarse_all, fine_all = whole_grid(sub), whole_grid(2 * sub)
    out = (4.0 * fine_all - coarse_all) / 3.0
    order = np.full(out.shape, 2 * sub)  # the finer order behind each value
    if near_orders is not None:
        # a lobe at least a bin wide at every incidence (orders of 1) has no bin that starts finer for it
        lobe_orders = np.asarray(near_orders)
        near = (_near_lobe(target, wis, grid, bins_all) if np.any(lobe_orders > sub)
                else np.zeros((len(wis), len(bins_all)), bool))
        # the outermost ring of bins starts at RING_ORDER or more
        row, col = np.divmod(bins_all, grid.n)
        ring = (np.minimum(row, col) == 0) | (np.maximum(row, col) == grid.n - 1)
        start = np.where(near, np.asarray(near_orders)[:, None], sub)
        start[:, ring] = np.maximum(start[:, ring], RING_ORDER)
        # the orders present in start, from the incidences' orders (not a pass over every incidence and bin)
        levels = {int(o) for o in lobe_orders} | ({RING_ORDER} if ring.any() else set())
        for kn in sorted(o for o in levels if o > sub):
            rows, cols = np.nonzero(start == kn)
            if not len(rows):  # no bin near the lobe at that order (the lobe lies beyond the bins integrated)
                continue
            coarse, fine = entries(rows, cols, kn), entries(rows, cols, 2 * kn)
            out[rows, cols], fine_all[rows, cols], order[rows, cols] = (4.0 * fine - coarse) / 3.0, fine, 2 * kn
    psa = grid.projected_solid_angle[bins_all]
    # the first error estimate (two orders only) is the extrapolated value's distance from the finer plain one,
    # |R - T_2k| = |T_2k - T_k| / 3: the extrapolation is at least as good as the finer rule it improves on;
    # after that, successive Richardson values. The flagged bins of every incidence are refined together.
    # the tolerance is relative to the row's specular power (down to POWER_FLOOR): the same decisions for a lobe and
    # for the lobe scaled by any weight (the table of alpha * lobe is alpha times the lobe's, which the sweep's
    # tables, linear in alpha, need for an entry to match itself), and a non-physical scale (values of 1e30) does
    # not flag every bin down to the finest order
    power = np.abs(out) @ (psa if copies is None else psa * copies)
    power_tolerance, refine_budget = (POWER_TOLERANCE, REFINE_BUDGET) if tolerance is None else tolerance
    tol = power_tolerance * np.maximum(POWER_FLOOR, power)[:, None]
    rows, cols = np.nonzero(np.abs(out - fine_all) * psa > tol)  # cols: positions in bins_all
    coarse, previous, k = fine_all[rows, cols], out[rows, cols], order[rows, cols]
    budget = refine_budget * out.size  # evaluations the refinement may spend, whatever the function
    while len(cols):
        keep = 2 * k <= MAX_ORDER
        rows, cols, coarse, previous, k = rows[keep], cols[keep], coarse[keep], previous[keep], 2 * k[keep]
        cost = int(np.sum(k * k))
        if not len(cols) or cost > budget:
            break
        budget -= cost
        fine = np.empty(len(cols))
        for kk in np.unique(k):
            at = k == kk
            fine[at] = entries(rows[at], cols[at], int(kk))
        extrapolated = (4.0 * fine - coarse) / 3.0
        out[rows, cols] = extrapolated
        flagged = np.abs(extrapolated - previous) * psa[cols] > tol[rows, 0]
        rows, cols, coarse, previous, k = rows[flagged], cols[flagged], fine[flagged], extrapolated[flagged], k[flagged]
    return np.asarray(np.maximum(out, 0.0))


def target_mask(target: Target, wi_dir: ArrayLike, grid: HemisphereGrid) -> BoolArray:
    """Bins where ``target`` is known, (n_wi, n_wo) bool: everywhere for analytic targets, the filled bins for tabulated ones."""
    w = _check_directions(wi_dir)
    if isinstance(target, TabulatedTarget):
        return np.asarray(target.binned(w, grid)[1] > 0.0)
    return np.ones((len(w), grid.size), bool)
