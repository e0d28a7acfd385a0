"""The ``gamut`` command line (typer). Entry point: :func:`gamut.cli.main.main`."""
