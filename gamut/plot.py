"""Lobe plots: a target's and a match's BRDF as figures a researcher can read (matplotlib, Agg).

Two figures, both on one shared scale so that panels compare:

* :func:`lobe_figure`, the slices. One row per incidence, two panels: the
  **in-plane** slice (the plane of incidence, through the normal) and the
  **cross-plane** slice (the great circle through the mirror direction
  perpendicular to the plane of incidence, which shows the lobe's width
  across it). The abscissa is the signed exit angle [deg]: in plane, theta_o
  with the light's side negative and the mirror side positive; across, the
  angle from the mirror direction. The ordinate is the BRDF f [1/sr] (never
  multiplied by cos theta_o) on one logarithmic (default) or linear axis for
  every panel. The target is black, the match orange and dashed; further
  tables take the next colours. The title names the incidence; the caption
  (an argument) states the match's error and limits.
* :func:`polar_figure`, the maps. One row per incidence, one panel per
  table: the exit hemisphere seen from above on the Lambert equal-area disk
  (the grid's own projection, DESIGN section 6: radius sqrt(1 - cos theta_o),
  azimuth kept; the rim is grazing), coloured by f [1/sr] on one shared
  logarithmic colour scale with a colour bar, the mirror direction marked.

Values come from the table's bins: a slice reads the bin holding each
direction (the tables are cosine-weighted bin averages, DESIGN section 6),
so a sharp lobe shows as a staircase of the bin width (about 2.8 degrees at
64 x 64 bins). Figures are returned, not written: ``fig.savefig(path)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

COLOURS = ("black", "tab:orange", "tab:blue", "tab:green")
"""Curve colours, in the order of the tables given (target, match, ...)."""
STYLES = ("-", "--", "-.", ":")
SAMPLES = 361
FLOOR = 1e-4
"""The smallest BRDF value [1/sr] a logarithmic axis shows (a black surface reads as this floor)."""


def _frame(wi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return (mirror direction, in-plane tangent toward the mirror side, cross-plane tangent) for incidence ``wi``."""
    wi = np.asarray(wi, dtype=np.float64)
    mirror = np.array([-wi[0], -wi[1], wi[2]])
    horizontal = np.hypot(wi[0], wi[1])
    phi_mirror = float(np.arctan2(-wi[1], -wi[0])) if horizontal > 1e-9 else 0.0
    toward = np.array([np.cos(phi_mirror), np.sin(phi_mirror), 0.0])  # horizontal direction of the mirror side
    across = np.cross(np.array([0.0, 0.0, 1.0]), toward)  # perpendicular to the plane of incidence
    return mirror, toward, across


def slice_directions(wi: FloatArray, plane: str, samples: int = SAMPLES) -> tuple[FloatArray, FloatArray]:
    """Return the signed angles [rad] and unit exit directions (n, 3) of an in-plane or cross-plane slice.

    Parameters
    ----------
    wi : (3,) float
        Incidence, unit vector toward the light (DESIGN section 3).
    plane : {"in", "cross"}
        ``"in"``: the plane of incidence, angle = theta_o, negative on the
        light's side. ``"cross"``: the great circle through the mirror
        direction perpendicular to the plane of incidence, angle from the
        mirror direction (positive toward +``across``); only its part above
        the horizon is returned.
    samples : int
        Points along the slice.
    """
    mirror, toward, across = _frame(wi)
    if plane == "in":
        t = np.linspace(-np.pi / 2, np.pi / 2, samples)[1:-1]
        d = np.sin(t)[:, None] * toward + np.cos(t)[:, None] * np.array([0.0, 0.0, 1.0])
        return t, d
    if plane == "cross":
        t = np.linspace(-np.pi / 2, np.pi / 2, samples)[1:-1]
        d = np.cos(t)[:, None] * mirror + np.sin(t)[:, None] * across
        keep = d[:, 2] > 1e-6
        return t[keep], d[keep]
    raise InvalidParameterError("plane", f"must be 'in' or 'cross', got {plane!r}")


def slice_values(row: FloatArray, wi: FloatArray, grid: HemisphereGrid, plane: str = "in",
                 samples: int = SAMPLES) -> tuple[FloatArray, FloatArray]:
    """Return the signed angles [deg] and BRDF values f [1/sr] of a table row along a slice (:func:`slice_directions`)."""
    t, d = slice_directions(wi, plane, samples)
    k = grid.bin_index(d)
    return np.degrees(t), np.asarray(row, dtype=np.float64)[k]


def _check(grid: HemisphereGrid, wi_dir: FloatArray, tables: Sequence[FloatArray], labels: Sequence[str]) -> FloatArray:
    wi = np.asarray(wi_dir, dtype=np.float64)
    if wi.ndim != 2 or wi.shape[1] != 3 or len(wi) == 0:
        raise InvalidParameterError("wi_dir", f"must be (n_wi, 3) unit vectors, got shape {wi.shape}")
    if not tables or len(tables) > len(COLOURS):
        raise InvalidParameterError("tables", f"give 1 to {len(COLOURS)} tables, got {len(tables)}")
    if len(labels) != len(tables):
        raise InvalidParameterError("labels", f"one label per table: {len(labels)} labels for {len(tables)} tables")
    for t in tables:
        if np.shape(t) != (len(wi), grid.size):
            raise InvalidParameterError("tables", f"each must be (n_wi, n_wo) = ({len(wi)}, {grid.size}), got {np.shape(t)}")
    return wi


def _layout(caption: str) -> Any:
    """Constrained layout, leaving a strip at the bottom for the caption."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    return ConstrainedLayoutEngine(rect=(0.0, 0.06, 1.0, 0.94) if caption else (0.0, 0.0, 1.0, 1.0))


def _theta_deg(w: FloatArray) -> float:
    return float(np.degrees(np.arccos(np.clip(w[2], -1.0, 1.0))))


def _phi_deg(w: FloatArray) -> float:
    return float(np.degrees(np.arctan2(w[1], w[0]))) if np.hypot(w[0], w[1]) > 1e-9 else 0.0


def lobe_figure(grid: HemisphereGrid, wi_dir: FloatArray, tables: Sequence[FloatArray], *,
                labels: Sequence[str] = ("target", "match"), caption: str = "", scale: str = "log") -> Any:
    """Return a matplotlib Figure of in-plane and cross-plane slices of ``tables`` per incidence (module notes).

    Parameters
    ----------
    grid : HemisphereGrid
        The tables' exit bins.
    wi_dir : (n_wi, 3) float
        Incidences, unit vectors toward the light.
    tables : sequence of (n_wi, n_wo) float [1/sr]
        Target first, then the match (and up to two more).
    labels : sequence of str
        Legend entries, one per table.
    caption : str
        Text under the panels (the match's error and limits).
    scale : {"log", "linear"}
        The one ordinate scale of every panel.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    if scale not in ("log", "linear"):
        raise InvalidParameterError("scale", f"must be 'log' or 'linear', got {scale!r}")
    wi = _check(grid, wi_dir, tables, labels)
    n = len(wi)
    fig = Figure(figsize=(10.0, 2.9 * n + 0.9), layout=_layout(caption))
    axes = fig.subplots(n, 2, squeeze=False, sharey=True)
    top, low = 0.0, np.inf
    for i, w in enumerate(wi):
        for j, plane in enumerate(("in", "cross")):
            ax = axes[i, j]
            for k, (table, label) in enumerate(zip(tables, labels, strict=True)):
                x, f = slice_values(np.asarray(table)[i], w, grid, plane)
                top = max(top, float(np.nanmax(f)) if f.size else 0.0)
                low = min(low, float(np.min(f[f > 0])) if np.any(f > 0) else np.inf)
                ax.plot(x, np.maximum(f, FLOOR) if scale == "log" else f, color=COLOURS[k], linestyle=STYLES[k],
                        linewidth=1.6, label=label, drawstyle="steps-mid")
            if plane == "in":
                ax.axvline(_theta_deg(w), color="0.6", linewidth=0.8, linestyle=":")  # the mirror angle
                ax.axvline(-_theta_deg(w), color="0.8", linewidth=0.8)  # the light
                ax.set_xlabel("θo [deg]  (light's side < 0 < mirror side)")
                title = "in the plane of incidence"
            else:
                ax.axvline(0.0, color="0.6", linewidth=0.8, linestyle=":")
                ax.set_xlabel("angle from the mirror direction, across [deg]")
                title = "across, through the mirror direction"
            ax.set_xlim(-90.0, 90.0)
            ax.set_title(f"θi = {_theta_deg(w):.0f}°, φi = {_phi_deg(w):.0f}°: {title}", fontsize=10)
            ax.grid(True, which="major", color="0.9")
            if j == 0:
                ax.set_ylabel("f [1/sr]")
    ax0 = axes[0, 0]
    ax0.set_yscale(scale)
    if scale == "log":
        hi = 10.0 ** np.ceil(np.log10(max(top, FLOOR * 10)))
        lo = max(FLOOR, 10.0 ** np.floor(np.log10(low))) if np.isfinite(low) else FLOOR
        ax0.set_ylim(min(lo, hi / 10.0), hi)
    else:
        ax0.set_ylim(0.0, 1.05 * max(top, 1e-12))
    handles, names = ax0.get_legend_handles_labels()
    fig.legend(handles, names, loc="outside upper right", ncols=len(names))
    fig.suptitle("BRDF slices, one scale for every panel (bin averages)", fontsize=11)
    if caption:
        fig.text(0.01, 0.002, caption, fontsize=9, va="bottom", ha="left", wrap=True)
    return fig


def polar_figure(grid: HemisphereGrid, wi_dir: FloatArray, tables: Sequence[FloatArray], *,
                 labels: Sequence[str] = ("target", "match"), caption: str = "") -> Any:
    """Return a matplotlib Figure of each table as a map over the exit hemisphere, one shared log colour scale.

    The hemisphere is drawn on the Lambert equal-area disk (x = r cos phi_o,
    y = r sin phi_o, r = sqrt(1 - cos theta_o)), the grid's own projection,
    so every bin has the same area on the page; a cross marks the mirror
    direction. Parameters as :func:`lobe_figure`.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    wi = _check(grid, wi_dir, tables, labels)
    n, m = len(wi), len(tables)
    res = 4 * grid.n  # pixels across the disk image
    u = (np.arange(res) + 0.5) / res * 2.0 - 1.0
    px, py = np.meshgrid(u, u)
    r2 = px**2 + py**2
    inside = r2 < 1.0
    cos_t = 1.0 - np.minimum(r2, 1.0)  # r = sqrt(1 - cos theta)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
    r = np.sqrt(np.maximum(r2, 1e-300))
    d = np.stack([sin_t * px / r, sin_t * py / r, cos_t], axis=-1)[inside]
    k = grid.bin_index(d)
    positive = [np.asarray(t)[np.asarray(t) > 0] for t in tables]
    vmax = max(float(p.max()) for p in positive if p.size) if any(p.size for p in positive) else 1.0
    floor = max(FLOOR, vmax * 1e-3)
    norm = LogNorm(vmin=floor, vmax=vmax)
    fig = Figure(figsize=(3.2 * m + 1.2, 3.0 * n + 0.8), layout=_layout(caption))
    axes = fig.subplots(n, m, squeeze=False)
    image = None
    for i, w in enumerate(wi):
        mirror = _frame(w)[0]
        mr = np.sqrt(max(0.0, 1.0 - mirror[2]))
        mphi = np.arctan2(mirror[1], mirror[0])
        for j, (table, label) in enumerate(zip(tables, labels, strict=True)):
            img = np.full((res, res), np.nan)
            img[inside] = np.asarray(table, dtype=np.float64)[i][k]
            ax = axes[i, j]
            image = ax.imshow(np.ma.masked_invalid(np.maximum(img, floor)), origin="lower", extent=(-1, 1, -1, 1),
                              norm=norm, cmap="magma", interpolation="nearest")
            ax.add_patch(matplotlib.patches.Circle((0, 0), 1.0, fill=False, color="0.5", linewidth=0.8))
            ax.plot([mr * np.cos(mphi)], [mr * np.sin(mphi)], marker="+", color="cyan", markersize=9)
            ax.set_title(f"{label}, θi = {_theta_deg(w):.0f}°, φi = {_phi_deg(w):.0f}°", fontsize=10)
            ax.set_xlabel("x (equal-area disk)")
            ax.set_ylabel("y")
            ax.set_xticks([-1, 0, 1])
            ax.set_yticks([-1, 0, 1])
            ax.set_aspect("equal")
    if image is not None:
        fig.colorbar(image, ax=axes, label="f [1/sr] (log scale)", shrink=0.8)
    fig.suptitle("BRDF over the exit hemisphere (rim: grazing; +: mirror direction)", fontsize=11)
    if caption:
        fig.text(0.01, 0.002, caption, fontsize=9, va="bottom", ha="left", wrap=True)
    return fig


__all__ = ["COLOURS", "FLOOR", "lobe_figure", "polar_figure", "slice_directions", "slice_values"]
