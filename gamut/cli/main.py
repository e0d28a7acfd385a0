"""The ``gamut`` console script.

Commands: ``gamut dome`` (one dome), ``gamut simulate heightfield|domes`` and
``gamut fit`` (BRDF tables), ``gamut dlp`` (DLP patterns and layers), ``gamut
demo`` (the main job until the matching service exists). Usage errors print one line naming the option and
exit with status 2.

Packages above gamut add command groups through the ``gamut.cli`` entry
point group (``gamut sweep`` comes from ``workers.cli``), so gamut imports
neither workers nor api (DESIGN section 2).
"""

from __future__ import annotations

import logging
from importlib.metadata import entry_points

import typer

from gamut import __version__
from gamut.cli.calibrate import calibrate_app
from gamut.cli.demo import demo_command
from gamut.cli.dlp import dlp_app
from gamut.cli.dome import dome_command
from gamut.cli.match import match_command
from gamut.cli.profile import profile_app
from gamut.cli.simulate import fit_command, simulate_app

app = typer.Typer(
    name="gamut",
    help="The realisable BRDF gamut of 3D printers.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    add_completion=False,
)
app.command("dome")(dome_command)
app.command("demo")(demo_command)
app.add_typer(dlp_app, name="dlp")
app.add_typer(simulate_app, name="simulate")
app.add_typer(calibrate_app, name="calibrate")
app.add_typer(profile_app, name="profile")
app.command("fit")(fit_command)
app.command("match")(match_command)
for _ep in entry_points(group="gamut.cli"):
    _obj = _ep.load()
    if isinstance(_obj, typer.Typer):
        app.add_typer(_obj, name=_ep.name)
    else:
        app.command(_ep.name)(_obj)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(__version__)
        raise typer.Exit(0)


@app.callback()
def _root(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress to stderr."),
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", callback=_print_version, is_eager=True),
) -> None:
    """Set up logging."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def main(argv: list[str] | None = None) -> None:
    """Run the CLI (exit status 2 with a message on bad input)."""
    app(args=argv, prog_name="gamut")


if __name__ == "__main__":
    main()
