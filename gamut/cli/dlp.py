"""``gamut dlp``: DLP greyscale microstructure patterns and layer images (DESIGN section 5)."""

from __future__ import annotations

import typer

dlp_app = typer.Typer(help="DLP greyscale microstructure: patterns, height fields, layer images.", no_args_is_help=True)
