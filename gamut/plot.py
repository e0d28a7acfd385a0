"""Lobe plots: a target's and a match's f cos theta_o in the plane of incidence, as an RGB image (no plotting library).

:func:`lobe_plot` draws one panel per incidence, side by side. In each
panel the exit directions of the plane of incidence run from grazing on the
light's side (left) through the normal (up) to grazing on the mirror side
(right); a curve's distance from the panel's origin (bottom centre) is
``f(wi, wo) cos theta_o`` [1/sr] at that direction, read from the table's
bin nearest to it, on a scale shared by the panel's curves (the largest
value reaches the panel's half disc). A grey ray shows the incidence,
a grey line the surface. The default colours: the target black, the match
orange, further rows blue and green; :func:`gamut.io.png.encode_png` writes
the image, the caller states the legend (e.g. in a PNG text chunk).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gamut.errors import InvalidParameterError
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid

COLOURS = ((20, 20, 20), (235, 120, 20), (40, 90, 200), (40, 160, 70))
"""Curve colours (RGB), in the order of the rows given."""
GREY = (170, 170, 170)
SAMPLES = 721


def in_plane_values(row: FloatArray, wi: FloatArray, grid: HemisphereGrid, samples: int = SAMPLES,
                    ) -> tuple[FloatArray, FloatArray]:
    """Return ``theta`` [rad] in (-pi/2, pi/2) and ``f cos theta_o`` [1/sr] along the plane of incidence of ``wi``.

    ``theta < 0`` is the light's side, ``theta > 0`` the mirror side; each value is the bin nearest to the direction.
    """
    phi_i = float(np.arctan2(wi[1], wi[0])) if np.hypot(wi[0], wi[1]) > 1e-9 else 0.0
    theta = np.linspace(-np.pi / 2, np.pi / 2, samples)[1:-1]
    phi = phi_i + np.pi  # the mirror side
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)
    k = np.argmax(d @ grid.centres.T, axis=1)
    return theta, np.asarray(row)[k] * np.cos(theta)


def _line(img: NDArray[np.uint8], x0: float, y0: float, x1: float, y1: float, colour: tuple[int, int, int],
          width: int = 2) -> None:
    n = int(max(abs(x1 - x0), abs(y1 - y0)) * 2) + 1
    xs = np.rint(np.linspace(x0, x1, n)).astype(int)
    ys = np.rint(np.linspace(y0, y1, n)).astype(int)
    h, w = img.shape[:2]
    for dx in range(-(width // 2), width - width // 2):
        for dy in range(-(width // 2), width - width // 2):
            x, y = xs + dx, ys + dy
            ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            img[y[ok], x[ok]] = colour


def lobe_plot(grid: HemisphereGrid, wi_dir: FloatArray, rows: list[FloatArray], *, panel: int = 240,
              colours: tuple[tuple[int, int, int], ...] = COLOURS) -> NDArray[np.uint8]:
    """Return an RGB image (panel // 2 + 12, panel * n_wi, 3) of the tables ``rows`` ((n_wi, n_wo) each) per incidence.

    Parameters
    ----------
    grid : HemisphereGrid
        The tables' exit bins.
    wi_dir : (n_wi, 3) float
        Incidences (local frame, DESIGN section 3).
    rows : list of (n_wi, n_wo) float [1/sr]
        The tables to draw, e.g. ``[target, match]``; at most ``len(colours)``.
    panel : int
        Panel side [pixels], >= 32.
    """
    wi = np.atleast_2d(np.asarray(wi_dir, float))
    if not rows or len(rows) > len(colours):
        raise InvalidParameterError("rows", f"give 1 to {len(colours)} tables, got {len(rows)}")
    tables = [np.asarray(r, float) for r in rows]
    for t in tables:
        if t.shape != (len(wi), grid.size):
            raise InvalidParameterError("rows", f"each table must have shape ({len(wi)}, {grid.size}), got {t.shape}")
    if panel < 32:
        raise InvalidParameterError("panel", f"must be >= 32 pixels, got {panel}")
    height = panel // 2 + 12
    img = np.full((height, panel * len(wi), 3), 255, np.uint8)
    radius = panel / 2.0 - 8.0  # a half disc of this radius fits the panel
    for i, w in enumerate(wi):
        ox, oy = panel * i + panel / 2.0, height - 4.0
        _line(img, panel * i + 4, oy, panel * (i + 1) - 4, oy, GREY, 1)
        theta_i = float(np.arccos(np.clip(w[2], -1.0, 1.0)))
        _line(img, ox, oy, ox - radius * np.sin(theta_i), oy - radius * np.cos(theta_i), GREY, 1)
        curves = [in_plane_values(t[i], w, grid) for t in tables]
        top = max(float(np.nanmax(np.maximum(v, 0.0))) for _, v in curves) or 1.0
        for (theta, v), colour in zip(curves, colours, strict=False):
            r = np.clip(np.nan_to_num(v), 0.0, None) / top * radius
            x, y = ox + r * np.sin(theta), oy - r * np.cos(theta)
            for j in range(len(x) - 1):
                _line(img, x[j], y[j], x[j + 1], y[j + 1], colour)
    return img
