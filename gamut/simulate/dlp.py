"""The BRDF of DLP greyscale microstructure (DESIGN sections 5 and 6; Luongo et al. 2020).

:func:`simulate_dlp` prints a pattern in the printer model
(:func:`gamut.dlp.surface.printed_surface`: cure-depth calibration, grey
depth, ground noise, membrane clamp), takes the printed height field of a
planar patch and simulates it with the resin material of the ``dlp`` profile
(a smooth dielectric of index 1.5 over an absorbing body: the specular part
comes from the top interface).

Periodicity. The printed surface is not periodic (noise is not), and the
simulator wraps the patch: the seams add one row and one column of
spurious slopes, a fraction ``(nx + ny) / (nx ny)`` of the surface, which
the table's attributes report as ``seam_fraction`` (0.75 % for the default
2 x 2 mm patch at the 1x lens). Sinusoids and ridges are periodic on the
patch when its size is a whole number of their periods; then the seams are
invisible.
"""

from __future__ import annotations

from typing import Any

from gamut.dlp.patterns import Pattern
from gamut.dlp.printer import DLPPrinter
from gamut.dlp.roughness import sa_um, sq_um
from gamut.dlp.surface import printed_surface
from gamut.ndf.base import FloatArray
from gamut.simulate.bins import HemisphereGrid
from gamut.simulate.geometry import heightfield_tile
from gamut.simulate.gonio import DEFAULT_SPLITS, Progress, simulate_brdf
from gamut.simulate.materials import Material
from gamut.simulate.table import BRDFTable


def resin() -> Material:
    """Return the ``dlp`` profile's resin material."""
    from gamut.profiles import load_profile

    return load_profile("dlp").materials()["resin"]


def simulate_dlp(
    pattern: Pattern, wi_dir: FloatArray, *, printer: DLPPrinter | None = None, size_mm: tuple[float, float] = (2.0, 2.0),
    supersample: int = 1, ground: bool = True, material: Material | None = None, paths: int = 1_000_000, seed: int = 0,
    grid: HemisphereGrid | None = None, progress: Progress | None = None, splits: int = DEFAULT_SPLITS,
) -> BRDFTable:
    """Simulate the BRDF table of ``pattern`` as the DLP printer prints it.

    Parameters
    ----------
    pattern : Pattern
        Noise, sinusoid or ridges (:func:`gamut.dlp.patterns.make_pattern`).
    wi_dir : (n_wi, 3) float
        Incidences (:func:`~gamut.simulate.gonio.incidence_directions`).
    printer : DLPPrinter, optional
        Default: the published profile (1x lens, 8 bit).
    size_mm : (float, float) [mm]
        The simulated patch.
    supersample : int
        Height samples per pixel pitch (>= 1).
    ground : bool
        Include the printer's ground noise.
    material : Material, optional
        Default: the ``dlp`` profile's resin.
    paths, seed, grid, progress, splits
        As :func:`~gamut.simulate.gonio.simulate_brdf`.
    """
    printer = printer or DLPPrinter()
    hf = printed_surface(pattern, printer, size_mm, supersample=supersample, ground=ground)
    tile = heightfield_tile(hf.heights_um, hf.spacing_um, material or resin())
    table = simulate_brdf(tile, wi_dir, paths=paths, seed=seed, grid=grid, progress=progress, splits=splits)
    ny, nx = hf.shape
    extra: dict[str, Any] = {
        "printer": "dlp", "pattern": pattern.name, "pattern_params": pattern.params(), "lens": printer.lens,
        "pitch_um": printer.pitch_um, "spacing_um": hf.spacing_um, "size_mm": list(hf.size_mm), "ground": ground,
        "sa_um": sa_um(hf.heights_um), "sq_um": sq_um(hf.heights_um), "seam_fraction": (nx + ny) / (nx * ny),
    }
    return table.with_attrs(**extra)
