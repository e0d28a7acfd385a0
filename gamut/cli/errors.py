"""How the CLI reports bad input: one line on stderr naming the option, exit status 2."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NoReturn

import typer

from gamut.errors import InvalidParameterError

EXIT_USAGE = 2


def fail(option: str, message: str) -> NoReturn:
    """Print ``error: OPTION: MESSAGE`` to stderr and exit with status 2."""
    typer.echo(f"error: {option}: {message}", err=True)
    raise typer.Exit(EXIT_USAGE)


def option_name(param: str) -> str:
    """Return the CLI spelling of a library parameter name (``radius_mm`` -> ``--radius-mm``)."""
    return param if param.startswith("-") else "--" + param.replace("_", "-")


def fail_invalid(exc: InvalidParameterError) -> NoReturn:
    """Report a library :class:`InvalidParameterError` as a CLI usage error."""
    fail(option_name(exc.name), exc.message)


def check_writable(option: str, path: Path) -> None:
    """Exit 2 unless ``path`` can be created or replaced (its folder exists and is writable)."""
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        fail(option, f"{path} is a directory")
    if not parent.is_dir():
        fail(option, f"folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        fail(option, f"{path} is not writable")
