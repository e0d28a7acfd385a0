"""gamut: the realisable BRDF gamut of 3D printers.

The science lives here as pure functions on arrays (DESIGN section 2): NDF
models and blue-noise sampling (:mod:`gamut.ndf`), PolyJet domes
(:mod:`gamut.dome`) and file formats (:mod:`gamut.io`). The command line is
:mod:`gamut.cli`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("gamut")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
