"""Spatially varying print jobs: a label map and one recipe per label give a single print job (DESIGN section 9).

:func:`svbrdf_job` lays a label map (an integer image, one label per pixel)
over a footprint of ``size_mm`` and fills each label's region with that
label's recipe:

===========  =========================================================  ======================================
printer      the job                                                    files
===========  =========================================================  ======================================
``dlp``      ONE greyscale top layer at the projector pitch: each       ``layer.png``, ``stack.zip``,
             region holds its own pattern's calibrated grey levels      ``job.json``
``polyjet``  ONE dome placement: per region a hexagonal lattice at      ``job.stl``, ``placement.json``
             that region's density, of that region's dome
===========  =========================================================  ======================================

Geometry. The label map's pixel (row r, column c) of an (H, W) map covers
``x in [c X / W, (c + 1) X / W]``, ``y in [r Y / H, (r + 1) Y / H]`` of the
footprint ``(X, Y) = size_mm``, row 0 at y = 0 (the layer image convention of
:mod:`gamut.dlp.layers`). The label at a point is the label of the map pixel
that holds it (nearest neighbour).

DLP. The footprint is ``printer.region_px(size_mm)`` projector pixels; each
projector pixel takes the label at its centre. Each recipe's pattern is
evaluated at its own region's pixel centres, the positions
:func:`gamut.dlp.layer_image` takes over the whole footprint (origin at the
footprint's corner), so a region's pixels are those of the single-recipe
layer image at the same positions (the patterns are continuous across the
footprint; at a region boundary the grey level jumps from one pattern to the
other). Deviation: the noise patterns are evaluated in float32 in groups of
points (:func:`gamut.dlp.noise.noise_plane`), so a point evaluated among
other points can round to the next grey level: measured, 1 pixel in about
500,000 differs from the whole-footprint image, by one level. All recipes must be for the same
printer profile (pitch and calibration). The stack is ``max(layers)`` of the
recipes: full layers over the footprint, then the composite top layer.

PolyJet. Region ``l``'s domes stand on its recipe's lattice (cell ``Lx x Ly``,
axes at ``(i Lx, j Ly)`` and ``((i + 1/2) Lx, (j + 1/2) Ly)``, offset by the
footprint half-widths ``(ax, ay)`` from the plate's corner). Boundary handling:

* a dome belongs to the region that holds its axis (the footprint centre);
* a dome is placed only if its whole footprint (its bounding ellipse
  ``ax x ay``) lies on the plate: no dome is clipped, so a band of about one
  footprint half-width along the plate's edges carries fewer domes;
* at a boundary between two regions, domes of the two lattices may overlap
  (within one footprint half-width of the boundary); the STL is a
  concatenation of closed shells, which slicers print as their union.

Region ``l``'s covered fraction ``n_l A_fp / area_l`` is therefore its
recipe's alpha up to these bands: the relative deficit is at most about
``perimeter_l (ax + max(Lx, Ly)) / area_l``.

Bounds. A job's cost is bounded before it is built (``InvalidParameterError``
naming the input):

==================  ===================================================================================
input               bound
==================  ===================================================================================
``labels``          at most :data:`MAX_LABELS` (256) distinct labels: a match and a recipe per label
``size_mm`` (DLP)   the projector frame at the recipes' pitch (2560 x 1600 pixels: 19.3 x 12.1 mm at the
                    1x lens, 38.6 x 24.1 mm at 2x; :meth:`gamut.dlp.DLPPrinter.region_px`)
``size_mm``         the tray, :data:`POLYJET_TRAY_MM` (490 x 390 mm, the Stratasys Objet500 Connex's net
(PolyJet)           build size), and at most :data:`MAX_TRIANGLES` triangles in ``job.stl`` (a binary
                    STL of 50 bytes per triangle: 50 MB), counted from the placement before the mesh is
                    made
==================  ===================================================================================

:func:`footprint_limit_mm` gives the footprint bound of a printer before any
recipe is known (for DLP the coarsest lens's frame). Each DLP pattern is
evaluated only at its own region's projector pixels, so a DLP job costs one
frame's evaluation whatever the number of labels.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray

from gamut.dlp.layers import in_frame
from gamut.dlp.printer import LENS_PITCH_UM, DLPPrinter, grey_to_bytes
from gamut.errors import InvalidParameterError
from gamut.io.atomic import atomic_write
from gamut.io.layerstack import write_sl1
from gamut.io.png import write_png
from gamut.io.stl import write_stl
from gamut.recipes.dlp import DLPRecipe
from gamut.recipes.polyjet import PolyJetRecipe
from gamut.recipes.tile import plate

log = logging.getLogger(__name__)

Recipe = PolyJetRecipe | DLPRecipe

FILES: dict[str, tuple[str, ...]] = {"dlp": ("layer.png", "stack.zip", "job.json"), "polyjet": ("job.stl", "placement.json")}
"""printer -> the files :meth:`SVJob.write_files` writes."""

MAX_LABELS = 256
"""The most distinct labels of a job's label map (each costs a match and a recipe)."""

POLYJET_TRAY_MM = (490.0, 390.0)
"""The PolyJet tray (x, y) [mm]: the Stratasys Objet500 Connex's net build size, 490 x 390 x 200 mm."""

MAX_TRIANGLES = 1_000_000
"""The most triangles of a PolyJet job's ``job.stl`` (50 MB as binary STL; module notes)."""

PLATE_TRIANGLES = 12
"""Triangles of the base plate (a box) of a PolyJet job."""


def footprint_limit_mm(printer: str, dlp: DLPPrinter | None = None) -> tuple[float, float]:
    """Return the largest footprint (x, y) [mm] of a job on ``printer`` (module notes).

    Parameters
    ----------
    printer : {"dlp", "polyjet"}
    dlp : DLPPrinter, optional
        DLP: the profile whose projector frame bounds the job; default the largest frame of any lens (2560 x 1600
        pixels at the coarsest pitch), a bound to check before the recipes are known.
    """
    if printer == "polyjet":
        return POLYJET_TRAY_MM
    if printer != "dlp":
        raise InvalidParameterError("printer", f"unknown printer {printer!r}; choose one of {', '.join(FILES)}")
    if dlp is not None:
        return dlp.projector_mm
    return max((DLPPrinter(lens=lens).projector_mm for lens in LENS_PITCH_UM), key=lambda xy: xy[0] * xy[1])


def check_footprint(printer: str, size_mm: tuple[float, float], dlp: DLPPrinter | None = None) -> None:
    """Refuse a footprint of two lengths > 0 [mm] that is larger than :func:`footprint_limit_mm` (``size_mm``).

    Raises
    ------
    InvalidParameterError
        ``size_mm``, saying the bound.
    """
    if len(size_mm) != 2 or not all(np.isfinite(v) and v > 0.0 for v in size_mm):
        raise InvalidParameterError("size_mm", f"must be two lengths (x, y) > 0 mm, got {size_mm!r}")
    fx, fy = footprint_limit_mm(printer, dlp)
    if size_mm[0] > fx or size_mm[1] > fy:
        where = "the PolyJet tray (Stratasys Objet500 Connex)" if printer == "polyjet" else (
            "the DLP projector's frame (2560 x 1600 pixels" + (f" of {dlp.pitch_um:g} um)" if dlp else " at the 2x lens)"))
        raise InvalidParameterError("size_mm", f"{size_mm[0]:g} x {size_mm[1]:g} mm is larger than {where}, "
                                               f"{fx:.4g} x {fy:.4g} mm")


@dataclass(frozen=True, eq=False)
class SVJob:
    """One print job of a label map with a recipe per label; build it with :func:`svbrdf_job`.

    Attributes
    ----------
    printer : {"dlp", "polyjet"}
    size_mm : (float, float) [mm]
        The footprint (x, y); for DLP whole projector pixels.
    labels : ndarray (H, W) of int
        The label map as given.
    recipes : dict
        label -> recipe, for the labels of the map.
    pixels : dict
        label -> pixels of the label map with that label.
    grid_labels : ndarray (n_y, n_x) of int
        DLP: the label of each projector pixel of the footprint; PolyJet: the label map.
    top : ndarray (n_y, n_x) of uint8 or None
        DLP: the composite top layer (bytes round(255 g)).
    centres_mm : ndarray (K, 2) [mm] or None
        PolyJet: the dome axes on the plate.
    dome_labels : ndarray (K,) of int or None
        PolyJet: the region of each dome.
    plate_mm : float [mm]
        PolyJet: plate thickness (dome bases on z = plate_mm).
    """

    printer: Literal["dlp", "polyjet"]
    size_mm: tuple[float, float]
    labels: NDArray[np.int64] = field(repr=False)
    recipes: dict[int, Recipe] = field(repr=False)
    pixels: dict[int, int]
    grid_labels: NDArray[np.int64] = field(repr=False)
    top: NDArray[np.uint8] | None = field(default=None, repr=False)
    centres_mm: NDArray[np.float64] | None = field(default=None, repr=False)
    dome_labels: NDArray[np.int64] | None = field(default=None, repr=False)
    plate_mm: float = 1.0

    @property
    def files(self) -> tuple[str, ...]:
        """The names of the job's files."""
        return FILES[self.printer]

    def covered_fraction(self, label: int) -> float:
        """PolyJet: ``n_l A_fp / area_l`` of region ``label`` (region area from the label map) [1]."""
        if self.centres_mm is None or self.dome_labels is None:
            raise InvalidParameterError("printer", "covered_fraction is a PolyJet placement's")
        recipe = cast(PolyJetRecipe, self.recipes[label])  # a placement holds PolyJet recipes (svbrdf_job checks)
        area = self.pixels[label] / self.labels.size * self.size_mm[0] * self.size_mm[1]
        return float(np.count_nonzero(self.dome_labels == label) * recipe.dome.footprint_area_mm2 / area)

    def to_dict(self) -> dict[str, Any]:
        """Return the job as plain JSON-ready data (recipes by their ``to_dict()``, no arrays)."""
        regions = []
        for label, recipe in self.recipes.items():
            region: dict[str, Any] = {"label": label, "pixels": self.pixels[label], "recipe": recipe.to_dict()}
            if self.dome_labels is not None:
                region["domes"] = int(np.count_nonzero(self.dome_labels == label))
                region["covered_fraction"] = self.covered_fraction(label)
            regions.append(region)
        out: dict[str, Any] = {"printer": self.printer, "size_mm": list(self.size_mm),
                               "label_map_px": list(self.labels.shape[::-1]), "regions": regions, "files": list(self.files)}
        if self.centres_mm is not None and self.dome_labels is not None:
            out["plate_mm"] = self.plate_mm
            out["domes"] = [{"x_mm": float(x), "y_mm": float(y), "label": int(lab)}
                            for (x, y), lab in zip(self.centres_mm, self.dome_labels, strict=True)]
        return out

    def write_files(self, folder: str | Path) -> dict[str, Path]:
        """Write the job's files (module table) into ``folder`` (created if missing); return name -> path."""
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        paths = {name: out / name for name in self.files}
        if self.printer == "dlp":
            self._write_dlp(paths)
        else:
            self._write_polyjet(paths)
        return paths

    def _write_dlp(self, paths: dict[str, Path]) -> None:
        if self.top is None:
            raise InvalidParameterError("printer", "this job has no DLP layer image")
        first = cast(DLPRecipe, next(iter(self.recipes.values())))  # a DLP job holds DLP recipes (svbrdf_job checks)
        printer = first.printer
        layers = max(r.layers for r in self.recipes.values() if isinstance(r, DLPRecipe))
        text = {"Description": "gamut spatially varying DLP top layer: per region f^-1 of its pattern's relative height",
                "regions": json.dumps({str(k): r.to_dict()["pattern"] for k, r in self.recipes.items()}),
                "grey_levels": str(printer.grey_levels), "calibration": json.dumps(printer.calibration())}
        write_png(paths["layer.png"], self.top, pitch_um=printer.pitch_um, text=text)
        top = in_frame(self.top, printer)
        bulk = in_frame(np.full(self.top.shape, 255, dtype=np.uint8), printer)
        write_sl1(paths["stack.zip"], [bulk] * (layers - 1) + [top], pitch_um=printer.pitch_um, layer_height_um=printer.tau_um,
                  job_name="gamut-svbrdf", notes={"gamut_regions": len(self.recipes),
                                                  **{f"gamut_{k}": v for k, v in printer.calibration().items()}})
        with atomic_write(paths["job.json"], "w") as fh:
            fh.write(json.dumps(self.to_dict(), indent=2) + "\n")

    def _write_polyjet(self, paths: dict[str, Path]) -> None:
        if self.centres_mm is None or self.dome_labels is None:
            raise InvalidParameterError("printer", "this job has no dome placement")
        verts, tris = plate(self.size_mm[0], self.size_mm[1], self.plate_mm)
        all_v, all_t, count = [verts], [tris], len(verts)
        for (x, y), label in zip(self.centres_mm, self.dome_labels, strict=True):
            recipe = cast(PolyJetRecipe, self.recipes[int(label)])
            all_v.append(recipe.dome.vertices + np.array([x, y, self.plate_mm]))
            all_t.append(recipe.dome.triangles + count)
            count += len(recipe.dome.vertices)
        write_stl(paths["job.stl"], np.concatenate(all_v), np.concatenate(all_t), name="gamut spatially varying dome placement")
        with atomic_write(paths["placement.json"], "w") as fh:
            fh.write(json.dumps(self.to_dict(), indent=2) + "\n")


def _label_at(labels: NDArray[np.int64], size_mm: tuple[float, float], x: NDArray[np.floating[Any]],
              y: NDArray[np.floating[Any]]) -> NDArray[np.int64]:
    """Return the label of the map pixel that holds each point (x, y) [mm] (nearest neighbour, module notes)."""
    h, w = labels.shape
    col = np.clip(np.floor(x / size_mm[0] * w).astype(np.int64), 0, w - 1)
    row = np.clip(np.floor(y / size_mm[1] * h).astype(np.int64), 0, h - 1)
    return labels[row, col]


def _dlp_job(labels: NDArray[np.int64], recipes: dict[int, DLPRecipe], size_mm: tuple[float, float],
             pixels: dict[int, int]) -> SVJob:
    first = next(iter(recipes.values()))
    printer = first.printer
    for label, recipe in recipes.items():
        if recipe.printer.to_dict() != printer.to_dict():
            raise InvalidParameterError(f"recipes.{label}", "is for another DLP profile (pitch or calibration) than "
                                                           f"label {next(iter(recipes))}'s; one job has one printer profile")
    nx, ny = printer.region_px(size_mm)
    pitch_mm = printer.pitch_um / 1000.0
    size = (nx * pitch_mm, ny * pitch_mm)
    x = (np.arange(nx) + 0.5) * pitch_mm
    y = (np.arange(ny) + 0.5) * pitch_mm
    grid = _label_at(labels, size, x[None, :], y[:, None])
    top = np.zeros((ny, nx), dtype=np.uint8)
    x_um = (np.arange(nx, dtype=np.float64) + 0.5) * printer.pitch_um  # the pixel centres of gamut.dlp.layer_image
    y_um = (np.arange(ny, dtype=np.float64) + 0.5) * printer.pitch_um
    order = np.argsort(grid, axis=None, kind="stable")  # the pixels grouped by label, one sort for all regions
    ordered = grid.ravel()[order]
    for label, recipe in recipes.items():
        region = order[np.searchsorted(ordered, label, "left"):np.searchsorted(ordered, label, "right")]
        if len(region):  # the layer image's values at the region's pixels, nowhere else
            rows, cols = np.divmod(region, nx)
            height = recipe.pattern.relative_height(x_um[cols], y_um[rows])
            top[rows, cols] = grey_to_bytes(printer.exposure(height))
    log.info("svbrdf dlp job: %d regions on %d x %d px", len(recipes), nx, ny)
    return SVJob("dlp", size, labels, dict(recipes), pixels, grid, top=top)


def _polyjet_job(labels: NDArray[np.int64], recipes: dict[int, PolyJetRecipe], size_mm: tuple[float, float],
                 pixels: dict[int, int]) -> SVJob:
    width, depth = size_mm
    centres, owners = [], []
    for label, recipe in recipes.items():
        lx, ly = recipe.cell_mm
        ax, ay = recipe.dome.footprint_extent_mm
        i = np.arange(int(np.ceil(width / lx)) + 1)
        j = np.arange(int(np.ceil(depth / ly)) + 1)
        gx, gy = np.meshgrid(i * lx, j * ly, indexing="ij")
        pts = np.concatenate([np.column_stack([gx.ravel(), gy.ravel()]),
                              np.column_stack([gx.ravel() + 0.5 * lx, gy.ravel() + 0.5 * ly])]) + np.array([ax, ay])
        inside = (pts[:, 0] + ax <= width) & (pts[:, 1] + ay <= depth)
        pts = pts[inside]
        pts = pts[_label_at(labels, size_mm, pts[:, 0], pts[:, 1]) == label]
        centres.append(pts)
        owners.append(np.full(len(pts), label, dtype=np.int64))
    triangles = PLATE_TRIANGLES + sum(len(c) * len(recipes[label].dome.triangles) for label, c in zip(recipes, centres,
                                                                                                      strict=True))
    if triangles > MAX_TRIANGLES:
        domes = sum(len(c) for c in centres)
        raise InvalidParameterError("size_mm", f"{width:g} x {depth:g} mm places {domes} domes, {triangles} triangles: more "
                                               f"than a job may have ({MAX_TRIANGLES}, a {50 * MAX_TRIANGLES / 1e6:.0f} MB "
                                               "STL); give a smaller footprint")
    plate = next(iter(recipes.values())).tile.plate_mm
    log.info("svbrdf polyjet job: %d regions, %d domes", len(recipes), sum(len(c) for c in centres))
    return SVJob("polyjet", size_mm, labels, dict(recipes), pixels, labels, centres_mm=np.concatenate(centres),
                 dome_labels=np.concatenate(owners), plate_mm=plate)


def svbrdf_job(labels: NDArray[np.integer[Any]], recipes: Mapping[int, Recipe], *, size_mm: tuple[float, float],
               printer: str) -> SVJob:
    """Return the single print job of a label map with one recipe per label (module notes).

    Parameters
    ----------
    labels : ndarray (H, W) of int
        The label map; row 0 at y = 0, column 0 at x = 0.
    recipes : mapping
        label -> recipe (:class:`~gamut.recipes.DLPRecipe` or :class:`~gamut.recipes.PolyJetRecipe`), one for every
        label of the map; recipes of labels absent from the map are ignored.
    size_mm : (float, float) [mm]
        The footprint (x, y) the map covers, > 0, within the bounds of the module notes.
    printer : {"dlp", "polyjet"}
        The printer; every recipe must be for it.

    Raises
    ------
    InvalidParameterError
        ``labels`` for a map that is not a 2-D integer array or has more than :data:`MAX_LABELS` labels;
        ``recipes.<label>`` for a label without a recipe or with
        one for another printer (or, DLP, another profile); ``size_mm`` outside the bounds; ``printer``.
    """
    arr = np.asarray(labels)
    if arr.ndim != 2 or arr.size == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise InvalidParameterError("labels", f"must be a non-empty 2-D integer array, got shape {arr.shape} of {arr.dtype}")
    if printer not in FILES:
        raise InvalidParameterError("printer", f"unknown printer {printer!r}; choose one of {', '.join(FILES)}")
    if printer == "polyjet":
        check_footprint(printer, size_mm)
    elif len(size_mm) != 2 or not all(np.isfinite(v) and v > 0.0 for v in size_mm):
        raise InvalidParameterError("size_mm", f"must be two lengths (x, y) > 0 mm, got {size_mm!r}")
    arr = arr.astype(np.int64)
    present, counts = np.unique(arr, return_counts=True)
    if len(present) > MAX_LABELS:
        raise InvalidParameterError("labels", f"the map has {len(present)} distinct labels; a job takes at most {MAX_LABELS}")
    kind = DLPRecipe if printer == "dlp" else PolyJetRecipe
    chosen: dict[int, Any] = {}
    for label in present.tolist():
        recipe = recipes.get(label)
        if recipe is None:
            raise InvalidParameterError(f"recipes.{label}", f"label {label} is in the map but has no recipe; give one for "
                                                            "every label of the map")
        if not isinstance(recipe, kind):
            raise InvalidParameterError(f"recipes.{label}", f"is a {recipe.printer_kind} recipe, not a {printer} one")
        chosen[label] = recipe
    pixels = {int(k): int(n) for k, n in zip(present, counts, strict=True)}
    size = (float(size_mm[0]), float(size_mm[1]))
    if printer == "dlp":
        return _dlp_job(arr, chosen, size, pixels)
    return _polyjet_job(arr, chosen, size, pixels)


__all__ = ["FILES", "MAX_LABELS", "MAX_TRIANGLES", "POLYJET_TRAY_MM", "SVJob", "check_footprint", "footprint_limit_mm",
           "svbrdf_job"]
