"""``gamut match``: ask a running gamut service for the printable BRDFs nearest to a target.

``gamut match --target blinn-phong:kd=0.05,ks=0.4,m=200 --printer any [--k 5] [--url URL] [--json]``
prints the ranked matches (printer, family, parameters, error, recipe id,
limits). A target that does not parse, or a request the service refuses
(422), exits 2 naming the field; a service that cannot be reached exits 1.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer

from gamut.cli.errors import fail

PRINTERS = ("any", "polyjet", "dlp")
METRICS = ("log", "cuberoot")


def match_command(
    target: Annotated[str, typer.Option("--target", help="model:name=value,... e.g. blinn-phong:kd=0.05,ks=0.4,m=200; "
                                                         "or an uploaded file's target id.")],
    printer: Annotated[str, typer.Option("--printer", help="polyjet, dlp or any.")] = "any",
    k: Annotated[int, typer.Option("--k", help="How many matches (1-50).")] = 5,
    metric: Annotated[str, typer.Option("--metric", help="log or cuberoot.")] = "log",
    url: Annotated[str | None, typer.Option("--url", help="The service (env GAMUT_URL; default http://127.0.0.1:8000).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the matches as JSON.")] = False,
) -> None:
    """Find the printable BRDFs nearest to a target on a running gamut service."""
    from dataclasses import asdict

    from gamut.client import APIError, Client, TransportError, ValidationError, parse_target
    from gamut.errors import InvalidParameterError

    if printer not in PRINTERS:
        fail("--printer", f"choose one of {', '.join(PRINTERS)}, got {printer!r}")
    if metric not in METRICS:
        fail("--metric", f"choose one of {', '.join(METRICS)}, got {metric!r}")
    if not 1 <= k <= 50:
        fail("--k", f"must be in [1, 50], got {k}")
    try:
        body = parse_target(target) if ":" in target else target
    except InvalidParameterError as exc:
        fail("--target", exc.message)
    try:
        with Client(url) as client:
            matches = client.match(body, printer=printer, k=k, metric=metric)
    except ValidationError as exc:
        named = exc.field and not exc.message.startswith(f"{exc.field}:")
        fail(f"--{(exc.field or 'target').split('.')[0]}", f"{exc.field}: {exc.message}" if named else exc.message)
    except (TransportError, APIError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from exc
    if as_json:
        typer.echo(json.dumps([{k_: v for k_, v in asdict(m).items() if k_ != "predicted"} for m in matches], indent=2))
        return
    _print_matches(matches)


def _print_matches(matches: list[Any]) -> None:
    """Print the matches as a borderless table that fits 80 columns, each match's limits on lines of their own.

    Recipe ids are never cut (they are what ``GET /v1/recipes/{id}`` takes); the limits, which are sentences, follow
    the table, wrapped to the terminal.
    """
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("#", justify="right", no_wrap=True)
    table.add_column("printer", no_wrap=True)
    table.add_column("family", no_wrap=True)
    table.add_column("parameters", overflow="fold")
    table.add_column("error", justify="right", no_wrap=True)
    table.add_column("recipe", no_wrap=True, min_width=max([len(m.recipe_id or "") for m in matches] + [6]))
    for m in matches:
        params = ", ".join(f"{n}={v:.4g}" if isinstance(v, float) else f"{n}={v}" for n, v in m.params.items())
        family = m.family.removeprefix(f"{m.printer}_")
        table.add_row(str(m.rank), m.printer, family, params, f"{m.error:.4g}", m.recipe_id or "-")
    console.print(table)
    groups: dict[tuple[str, ...], list[str]] = {}  # matches with the same limits share their lines
    for m in matches:
        if m.limits:
            groups.setdefault(tuple(m.limits), []).append(str(m.rank))
    for reasons, ranks in groups.items():
        for reason in reasons:
            console.print(f"{', '.join(ranks)}: {reason}", markup=False, highlight=False)
