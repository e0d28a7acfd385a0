"""``gamut calibrate``: make the gamut a lab's own printer's, from its measurements.

``gamut calibrate dlp`` fits a DLP profile (cure-depth law, printed-surface
roughness) to measurements (:mod:`gamut.cli.calibrate_dlp`). Each command
lives in its own module and is registered here by one line of
:data:`COMMANDS` (``"name": "module:function"``).
"""

from __future__ import annotations

from importlib import import_module

import typer

COMMANDS = {
    "dlp": "gamut.cli.calibrate_dlp:calibrate_dlp_command",
    "material": "gamut.cli.calibrate_material:calibrate_material_command",
}

calibrate_app = typer.Typer(help="Calibrate printer profiles from a lab's own measurements.", no_args_is_help=True)

for _name, _target in COMMANDS.items():
    _module, _function = _target.split(":")
    calibrate_app.command(_name)(getattr(import_module(_module), _function))
