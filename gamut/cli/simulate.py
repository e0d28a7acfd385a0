"""``gamut simulate heightfield|domes`` and ``gamut fit``: the virtual gonioreflectometer on the command line.

Every option is checked before any work, so bad input exits 2 with one line
naming the option and writes nothing. Simulation shows a progress bar on
stderr and prints a JSON summary on stdout.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from gamut.cli.dlp import (
    AmplitudeOpt,
    FrequencyOpt,
    GreyOpt,
    InclinationOpt,
    LambdaUOpt,
    LambdaVOpt,
    LensOpt,
    OrientationOpt,
    PatternOpt,
    PitchOpt,
    pattern_from_options,
)
from gamut.cli.errors import check_writable, fail, fail_invalid
from gamut.cli.options import float_list, ndf_from_options
from gamut.errors import BackendError, InvalidParameterError
from gamut.ndf.base import FloatArray

simulate_app = typer.Typer(help="Simulate the BRDF table of printable microgeometry (Mitsuba 3).", no_args_is_help=True)

MATERIAL_CHOICES = ("mirror", "lambert", "dielectric", "resin")

OutOpt = Annotated[Path, typer.Option("--out", help="The BRDF table (gamut.brdf/1 Zarr folder, .zarr).")]
ThetaOpt = Annotated[str, typer.Option("--theta-i-deg", help="Incidence polar angles [deg], e.g. 0,30,60.")]
PhiOpt = Annotated[str, typer.Option("--phi-i-deg", help="Incidence azimuth(s) [deg].")]
PathsOpt = Annotated[int, typer.Option("--paths", help="Paths per incidence.")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the random streams (and of a dome's normals).")]
BinsOpt = Annotated[int, typer.Option("--bins", help="Exit bins per side of the hemisphere grid.")]
SplitsOpt = Annotated[int, typer.Option("--splits", help="Samples of each path's first scattering event (1: plain).")]


def _incidences(theta: str, phi: str) -> FloatArray:
    from gamut.simulate.gonio import incidence_directions

    t = float_list("--theta-i-deg", theta)
    p = float_list("--phi-i-deg", phi)
    if len(p) not in (1, len(t)):
        fail("--phi-i-deg", f"give one azimuth or one per incidence ({len(t)}), got {len(p)}")
    try:
        return incidence_directions(t, p if len(p) > 1 else p[0])
    except InvalidParameterError as exc:
        fail("--theta-i-deg" if exc.name == "theta_i_deg" else "--phi-i-deg", exc.message)


def _check_out(out: Path) -> None:
    """Accept a new ``.zarr`` path in a writable folder, or an existing ``gamut.brdf/1`` table (replaced atomically)."""
    import os

    if out.suffix != ".zarr":
        fail("--out", f"a BRDF table is a Zarr folder ending in .zarr, got {out.name!r}")
    if out.is_dir():
        try:
            meta = json.loads((out / "zarr.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            meta = {}
        if meta.get("attributes", {}).get("format") != "gamut.brdf/1":
            fail("--out", f"{out} exists and is not a gamut.brdf/1 table; remove it or choose another path")
        parent = out.parent if str(out.parent) else Path(".")
        if not os.access(parent, os.W_OK):
            fail("--out", f"folder {parent} is not writable")
        return
    check_writable("--out", out)


def _check_common(out: Path, paths: int, seed: int, bins: int, splits: int = 16) -> None:
    _check_out(out)
    if not 1 <= splits <= 64:
        fail("--splits", f"must be in [1, 64], got {splits}")
    if paths < 1000:
        fail("--paths", f"must be >= 1000, got {paths}")
    if seed < 0:
        fail("--seed", f"must be >= 0, got {seed}")
    if not 4 <= bins <= 1024:
        fail("--bins", f"must be in [4, 1024], got {bins}")


def _run(label: str, work: Any) -> Any:
    """Run ``work(progress_callback)`` under a rich progress bar on stderr; map backend errors to exit 1."""
    console = Console(stderr=True)
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,} paths"),
               TimeRemainingColumn())
    with Progress(*columns, console=console, transient=not console.is_terminal) as bar:
        task = bar.add_task(label, total=1)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            return work(progress)
        except BackendError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from exc


def _summary(table: Any, out: Path) -> dict[str, Any]:
    return {
        "out": str(out),
        "theta_i_deg": np.degrees(np.arccos(table.wi_dir[:, 2])).round(6).tolist(),
        "albedo": table.albedo().tolist(),
        "albedo_stderr": table.albedo_stderr().tolist(),
        "paths": table.attrs["paths"],
        "segments_per_second": table.attrs["segments_per_second"],
        "seconds": table.attrs["seconds"],
        **{k: table.attrs[k] for k in ("eq1_relative_l1", "eq1_model_l1", "eq1_model_l1_stderr", "eq1_model_l1_bias_bound",
                                       "eq1_noise_l1", "eq1_albedo") if k in table.attrs},
    }


@simulate_app.command("heightfield")
def heightfield_command(
    heights: Annotated[Path, typer.Argument(help="2D float .npy of heights [um] on a square periodic grid.")],
    pitch_um: Annotated[float, typer.Option("--pitch-um", help="Grid pitch [um], > 0.")],
    out: OutOpt,
    material: Annotated[str, typer.Option("--material", help="mirror, lambert, dielectric or resin (dlp profile).")] = "mirror",
    albedo: Annotated[float, typer.Option("--albedo", help="Albedo of lambert, body albedo of dielectric, in [0, 1].")] = 1.0,
    eta: Annotated[float, typer.Option("--eta", help="Index of refraction of dielectric, in (1, 4].")] = 1.5,
    theta_i_deg: ThetaOpt = "0,30,60",
    phi_i_deg: PhiOpt = "0",
    paths: PathsOpt = 4_000_000,
    seed: SeedOpt = 0,
    bins: BinsOpt = 64,
    splits: SplitsOpt = 16,
) -> None:
    """Simulate the BRDF of a periodic height field."""
    from gamut.simulate.geometry import check_heights, heightfield_tile
    from gamut.simulate.materials import dielectric, lambert, mirror

    if material not in MATERIAL_CHOICES:
        fail("--material", f"unknown material {material!r}; choose one of {', '.join(MATERIAL_CHOICES)}")
    _check_common(out, paths, seed, bins, splits)
    wi = _incidences(theta_i_deg, phi_i_deg)
    if not heights.is_file():
        fail("HEIGHTS", f"{heights} does not exist")
    try:
        h = np.load(heights, allow_pickle=False)
    except (ValueError, OSError) as exc:
        fail("HEIGHTS", f"{heights} is not a .npy array ({exc})")
    try:
        h = check_heights(h, pitch_um)
        if material == "mirror":
            mat = mirror()
        elif material == "lambert":
            mat = lambert(albedo)
        elif material == "dielectric":
            if not eta > 1.0:
                fail("--eta", f"must be > 1, got {eta:g}")
            mat = dielectric(eta, albedo)
        else:
            from gamut.profiles import load_profile

            mat = load_profile("dlp").materials()["resin"]
    except InvalidParameterError as exc:
        if exc.name == "heights":
            fail("HEIGHTS", exc.message)
        fail_invalid(exc if exc.name != "rho" else InvalidParameterError("albedo", exc.message))
    tile = heightfield_tile(h, pitch_um, mat)
    _simulate_and_write(tile, wi, out, paths, seed, bins, splits, f"heightfield {h.shape[1]}x{h.shape[0]}")


def _simulate_and_write(tile: Any, wi: FloatArray, out: Path, paths: int, seed: int, bins: int, splits: int,
                        label: str) -> None:
    from gamut.io.brdf_zarr import write_brdf_table
    from gamut.simulate.bins import HemisphereGrid
    from gamut.simulate.gonio import simulate_brdf

    table = _run(label, lambda cb: simulate_brdf(tile, wi, paths=paths, seed=seed, grid=HemisphereGrid(bins), splits=splits,
                                                 progress=cb))
    write_brdf_table(out, table)
    typer.echo(json.dumps(_summary(table, out), indent=2))


@simulate_app.command("domes")
def domes_command(
    out: OutOpt,
    alpha: Annotated[float, typer.Option("--alpha", help="Dome density (covered fraction), in (0, 0.9069].")],
    profile: Annotated[str, typer.Option("--profile", help="polyjet-black or polyjet-clear.")] = "polyjet-black",
    ndf: Annotated[str, typer.Option("--ndf", help="blinn-phong or ashikhmin-shirley.")] = "blinn-phong",
    m: Annotated[float | None, typer.Option("--m", help="Blinn-Phong exponent (> 0).")] = None,
    nu: Annotated[float | None, typer.Option("--nu", help="Ashikhmin-Shirley exponent along x (>= 0).")] = None,
    nv: Annotated[float | None, typer.Option("--nv", help="Ashikhmin-Shirley exponent along y (>= 0).")] = None,
    base_albedo: Annotated[float | None, typer.Option("--base-albedo", help="Albedo of a coloured base (polyjet-clear).")] = None,
    facets: Annotated[int | None, typer.Option("--facets", help="Facets per dome (default: the profile's).")] = None,
    quantise: Annotated[bool, typer.Option("--quantise/--no-quantise", help="Stair-step domes at the layer thickness.")] = False,
    eq1: Annotated[bool, typer.Option("--eq1/--no-eq1", help="Also evaluate the paper's Eq. 1 (stored as brdf_eq1).")] = True,
    theta_i_deg: ThetaOpt = "0,30,60",
    phi_i_deg: PhiOpt = "0",
    paths: PathsOpt = 1_000_000,
    seed: SeedOpt = 0,
    bins: BinsOpt = 64,
    splits: SplitsOpt = 16,
) -> None:
    """Simulate the BRDF of a PolyJet dome lattice (domes of an NDF at density alpha over the base)."""
    from gamut.dome.build import check_facets
    from gamut.profiles import load_profile
    from gamut.simulate.geometry import check_alpha

    model = ndf_from_options(ndf, m, nu, nv)
    try:
        prof = load_profile(profile)
        if prof.printer != "polyjet":
            fail("--profile", f"{profile} is a {prof.printer} profile; domes need a polyjet one")
        mats = prof.materials(base_albedo)
        check_alpha(alpha)
        n_facets = int(facets if facets is not None else prof.dome.get("facets", 1000))
        check_facets(n_facets)
    except InvalidParameterError as exc:
        fail_invalid(exc)
    _check_common(out, paths, seed, bins, splits)
    wi = _incidences(theta_i_deg, phi_i_deg)
    layer_mm = prof.layer_um / 1000.0 if quantise else None

    def work(cb: Any) -> Any:
        from gamut.simulate.bins import HemisphereGrid
        from gamut.simulate.polyjet import simulate_domes

        return simulate_domes(model, alpha, mats["dome"], mats["base"], wi, facets=n_facets,
                              radius_mm=float(prof.dome.get("radius_mm", 2.0)), layer_mm=layer_mm, paths=paths, seed=seed,
                              grid=HemisphereGrid(bins), eq1=eq1, splits=splits, progress=cb)

    from gamut.io.brdf_zarr import write_brdf_table

    t0 = time.perf_counter()
    res = _run(f"domes {model.name} {model.params()} alpha={alpha:g}", work)
    table = res.table.with_attrs(profile=prof.name, profile_note=prof.note, seconds=time.perf_counter() - t0)
    write_brdf_table(out, table, extra={"brdf_eq1": res.eq1.brdf} if eq1 else None)
    typer.echo(json.dumps(_summary(table, out), indent=2))


def fit_command(
    table_path: Annotated[Path, typer.Argument(help="A gamut.brdf/1 table (.zarr).")],
    model: Annotated[str, typer.Option("--model", help="blinn-phong or ashikhmin-shirley.")] = "blinn-phong",
    metric: Annotated[str, typer.Option("--metric", help="linear (power per bin) or cuberoot.")] = "linear",
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Fit Lambert + Blinn-Phong or Lambert + Ashikhmin-Shirley to a BRDF table."""
    from gamut.io.brdf_zarr import FormatError, read_brdf_table
    from gamut.simulate.fit import METRICS, MODELS, fit_table

    if model not in MODELS:
        fail("--model", f"unknown model {model!r}; choose one of {', '.join(MODELS)}")
    if metric not in METRICS:
        fail("--metric", f"unknown metric {metric!r}; choose one of {', '.join(METRICS)}")
    if not table_path.exists():
        fail("TABLE", f"{table_path} does not exist")
    try:
        table = read_brdf_table(table_path)
    except FormatError as exc:
        fail("TABLE", str(exc))
    res = fit_table(table, model, metric)
    if as_json:
        typer.echo(json.dumps(res.to_dict(), indent=2))
    else:
        params = ", ".join(f"{k}={v:.6g}" for k, v in res.params.items())
        typer.echo(f"{model}: {params}; relative L1 {res.relative_l1:.4f}, RMS cube-root residual {res.rms_cuberoot:.4g}")


@simulate_app.command("dlp")
def dlp_command(
    out: OutOpt,
    pattern: PatternOpt = "noise",
    amplitude: AmplitudeOpt = None,
    frequency: FrequencyOpt = None,
    lambda_u_um: LambdaUOpt = None,
    lambda_v_um: LambdaVOpt = None,
    pitch_um: PitchOpt = None,
    inclination_deg: InclinationOpt = None,
    orientation_deg: OrientationOpt = None,
    lens: LensOpt = "1x",
    grey_levels: GreyOpt = 256,
    size_mm: Annotated[str, typer.Option("--size-mm", help="Simulated patch WxH [mm].")] = "2x2",
    supersample: Annotated[int, typer.Option("--supersample", help="Height samples per pixel pitch (>= 1).")] = 1,
    ideal_printer: Annotated[bool, typer.Option(
        "--ideal-printer",
        help="Comparison only: simulate an ideal printer without its ground noise (no printer makes this surface; "
             "the table is labelled ideal_printer and is not a gamut entry). Default: the printer as it prints, "
             "ground noise included.")] = False,
    theta_i_deg: ThetaOpt = "0,30,60",
    phi_i_deg: PhiOpt = "0",
    paths: PathsOpt = 1_000_000,
    seed: SeedOpt = 0,
    bins: BinsOpt = 64,
    splits: SplitsOpt = 16,
) -> None:
    """Simulate the BRDF of a DLP greyscale pattern as the printer prints it (resin of the dlp profile)."""
    printer, pat, size, _, _ = pattern_from_options(
        pattern, lens, grey_levels, size_mm, "0x0", amplitude=amplitude, frequency=frequency, lambda_u_um=lambda_u_um,
        lambda_v_um=lambda_v_um, pitch_um=pitch_um, inclination_deg=inclination_deg, orientation_deg=orientation_deg)
    if supersample < 1:
        fail("--supersample", f"must be >= 1, got {supersample}")
    _check_common(out, paths, seed, bins, splits)
    wi = _incidences(theta_i_deg, phi_i_deg)

    def work(cb: Any) -> Any:
        from gamut.simulate.bins import HemisphereGrid
        from gamut.simulate.dlp import simulate_dlp

        return simulate_dlp(pat, wi, printer=printer, size_mm=size, supersample=supersample, ground=not ideal_printer,
                            paths=paths, seed=seed, grid=HemisphereGrid(bins), splits=splits, progress=cb)

    from gamut.io.brdf_zarr import write_brdf_table

    table = _run(f"dlp {pat.name}" + (" (ideal printer: no ground noise)" if ideal_printer else ""), work)
    table = table.with_attrs(ideal_printer=ideal_printer, printable=not ideal_printer)
    write_brdf_table(out, table)
    typer.echo(json.dumps({**_summary(table, out), "sa_um": table.attrs["sa_um"], "sq_um": table.attrs["sq_um"]}, indent=2))
