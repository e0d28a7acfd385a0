"""``gamut profile``: make and inspect printer profiles from a lab's own measurements.

``gamut profile new --from polyjet-black --dome M1.json --base M2.json --out my-polyjet.json``
writes a profile that is the base profile with the measured materials
(``gamut calibrate material`` files) in place of its illustrative ones; the
profile records, per section, whether its numbers are measured and where
they came from (the material file, its sha256, the fit's residual).

For a clear profile (``--from polyjet-clear``) the dome is a smooth
dielectric over the base's colour: its index is ``--dome-eta`` (chosen) or
fitted to measured specular reflectance against angle (``--dome-specular
R.csv``, columns ``theta_deg,reflectance``, through the Fresnel equations).
The base is either measured (``--base M2.json``: the base is that material,
between the domes and under them, where light refracted through a clear
dome lands; the profile then has no coloured-base axis) or a chosen albedo
(``--base-albedo 0.4``: the default of the ``base_albedo`` axis, which stays
a print setting). A base profile whose clear dome is the older coat model
(``rho``) gets the base's ``kd`` as the coat's body albedo.

``gamut profile show PROFILE`` prints a profile (name or path) with its
content hash and which materials are measured.
"""

from __future__ import annotations

import csv
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from gamut.cli.errors import check_writable, fail
from gamut.errors import InvalidParameterError

profile_app = typer.Typer(help="Make printer profiles from a lab's measured materials.", no_args_is_help=True)


def _read_material(option: str, path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a ``gamut calibrate material`` file: the material (profile shape) and its provenance entry."""
    from gamut.cli.calibrate_material import file_sha256
    from gamut.simulate.materials import Material

    if not path.is_file():
        fail(option, f"{path} is not a file")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        fail(option, f"cannot read {path} as JSON: {exc}")
    if not isinstance(d, dict) or "kd" not in d or "lobes" not in d:
        fail(option, f"{path.name} is not a material file: it needs kd and lobes (write one with gamut calibrate material)")
    material = {"name": str(d.get("name") or path.stem), "kd": d["kd"], "lobes": d["lobes"]}
    try:
        Material.from_dict(material)
    except InvalidParameterError as exc:
        fail(option, f"{path.name}: {exc.name}: {exc.message}")
    except (TypeError, ValueError) as exc:
        fail(option, f"{path.name}: not a material definition: {exc}")
    prov: dict[str, Any] = d["provenance"] if isinstance(d.get("provenance"), dict) else {}
    measured = bool(prov.get("measured", False))
    material["note"] = d.get("note") or ("measured" if measured else "given, not measured")
    entry: dict[str, Any] = {
        "measured": measured,
        "source": f"{path.name} (sha256 {file_sha256(path)})" + (f", fitted to {prov['source']} (sha256 {prov.get('sha256')})"
                                                                 if "source" in prov else ""),
    }
    for key in ("rms_log_error", "samples"):
        if key in d:
            entry[key] = d[key]
    for key in ("fit_metric", "channel", "format", "date"):
        if key in prov:
            entry[key] = prov[key]
    return material, entry


def _read_specular(path: Path) -> tuple[list[float], list[float]]:
    if not path.is_file():
        fail("--dome-specular", f"{path} is not a file")
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            cols = [c.strip() for c in (reader.fieldnames or [])]
            if "theta_deg" not in cols or "reflectance" not in cols:
                fail("--dome-specular", f"{path.name}: needs the columns theta_deg,reflectance, got {','.join(cols)}")
            theta, refl = [], []
            for i, row in enumerate(reader, start=2):
                clean = {k.strip(): v for k, v in row.items() if k is not None}
                try:
                    theta.append(float(clean["theta_deg"]))
                    refl.append(float(clean["reflectance"]))
                except (TypeError, ValueError):
                    fail("--dome-specular", f"{path.name} line {i}: theta_deg and reflectance must be numbers")
    except (OSError, UnicodeDecodeError) as exc:
        fail("--dome-specular", f"cannot read {path}: {exc}")
    return theta, refl


@profile_app.command("new")
def new_command(
    base_profile: Annotated[str, typer.Option("--from", help="The PolyJet profile to start from (name or path).")],
    out: Annotated[Path, typer.Option("--out", help="The profile file to write (.json).")],
    dome: Annotated[Path | None, typer.Option("--dome", help="Measured dome material (gamut calibrate material).")] = None,
    base: Annotated[Path | None, typer.Option("--base", help="Measured base material (gamut calibrate material).")] = None,
    layer_um: Annotated[float | None, typer.Option("--layer-um", help="Layer thickness [um] (default: the base's).")] = None,
    dome_eta: Annotated[float | None, typer.Option("--dome-eta", help="Clear profiles: index of the dome.")] = None,
    dome_specular: Annotated[Path | None, typer.Option(
        "--dome-specular", help="Clear profiles: CSV theta_deg,reflectance of the dome; fits its index.")] = None,
    base_albedo: Annotated[float | None, typer.Option("--base-albedo", help="Clear profiles: base albedo [0, 1].")] = None,
    name: Annotated[str | None, typer.Option("--name", help="Profile name (default: the --out file's stem).")] = None,
) -> None:
    """Write a new PolyJet profile from a base profile with measured materials in place of its defaults."""
    from gamut.profiles import canonical_json, load_profile, profile_from_dict

    try:
        start = load_profile(base_profile)
    except InvalidParameterError as exc:
        fail("--from", exc.message)
    if start.printer != "polyjet":
        fail("--from", f"profile {start.name} is for the {start.printer} printer; profile new makes PolyJet profiles "
                       "(a DLP profile comes from gamut calibrate dlp)")
    if out.suffix.lower() != ".json":
        fail("--out", f"a profile file ends in .json, got {out.name!r}")
    check_writable("--out", out)
    clear = float(start.raw_materials["dome"].get("eta", 1.0)) > 1.0
    if not clear:
        for option, value in (("--dome-eta", dome_eta), ("--dome-specular", dome_specular), ("--base-albedo", base_albedo)):
            if value is not None:
                fail(option, f"only applies to a clear profile (--from polyjet-clear); {start.name} has glossy domes")
        if dome is None and base is None:
            fail("--dome", "give --dome and/or --base: the measured materials to put in the profile")
    else:
        if dome is not None:
            fail("--dome", f"{start.name} has clear dielectric domes: give --dome-eta or --dome-specular instead")
        if dome_eta is not None and dome_specular is not None:
            fail("--dome-eta", "give --dome-eta or --dome-specular, not both")
        if base is not None and base_albedo is not None:
            fail("--base-albedo", "give --base (measured) or --base-albedo (chosen), not both")
        if dome_eta is not None and not 1.0 < dome_eta <= 4.0:
            fail("--dome-eta", f"must be in (1, 4], got {dome_eta:g}")
        if base_albedo is not None and not 0.0 <= base_albedo <= 1.0:
            fail("--base-albedo", f"must be in [0, 1], got {base_albedo:g}")
        if dome_eta is None and dome_specular is None and base is None and base_albedo is None:
            fail("--dome-eta", "give --dome-eta or --dome-specular, and/or --base or --base-albedo")
    if layer_um is not None and not 0.1 <= layer_um <= 1000.0:
        fail("--layer-um", f"must be in [0.1, 1000] um, got {layer_um:g}")
    pname = name if name is not None else out.stem
    d = start.to_dict()
    d["name"] = pname
    prov: dict[str, Any] = {k: dict(v) for k, v in d.get("provenance", {}).items()}
    today = datetime.now(UTC).replace(microsecond=0).isoformat()
    if layer_um is not None:
        d["layer_um"] = float(layer_um)
        prov["layer_um"] = {"measured": False, "source": f"given on the command line ({today})"}
    if dome is not None:
        d["materials"]["dome"], prov["materials.dome"] = _read_material("--dome", dome)
    if base is not None:
        d["materials"]["base"], prov["materials.base"] = _read_material("--base", base)
    if clear:
        coat = dict(d["materials"]["dome"])
        if dome_specular is not None:
            from gamut.simulate.material_fit import fit_dielectric_eta

            theta, refl = _read_specular(dome_specular)
            try:
                eta, rms = fit_dielectric_eta(theta, refl)
            except InvalidParameterError as exc:
                fail("--dome-specular", f"{dome_specular.name}: {exc.name}: {exc.message}")
            from gamut.cli.calibrate_material import file_sha256

            coat["eta"] = eta
            coat["note"] = "measured: index fitted to specular reflectance (Fresnel)"
            prov["materials.dome"] = {"measured": True, "source": f"{dome_specular.name} (sha256 {file_sha256(dome_specular)})",
                                      "fit": "Fresnel reflectance of a smooth dielectric, least squares in eta",
                                      "rms_reflectance_error": rms, "samples": len(theta), "date": today}
        elif dome_eta is not None:
            coat["eta"] = float(dome_eta)
            coat["note"] = "index chosen, not measured"
            prov["materials.dome"] = {"measured": False, "source": f"index {dome_eta:g} given on the command line ({today})"}
        coated = not coat.get("clear", False)  # a coat model has its body's albedo; a clear dome shows the base itself
        if base is not None:  # one measured base colour: no coloured-base axis
            if coated:
                coat["rho"] = float(d["materials"]["base"]["kd"])
            d["base_albedo"] = None
            prov["base_albedo"] = {"measured": prov["materials.base"]["measured"],
                                   "source": "the measured base's kd (the base is measured: no coloured-base axis)"}
        elif base_albedo is not None:
            d["base_albedo"] = float(base_albedo)
            d["materials"]["base"] = {"name": "coloured-base", "kd": "$base_albedo", "note": "chosen albedo, not measured"}
            if coated:
                coat["rho"] = "$base_albedo"
            prov["base_albedo"] = {"measured": False, "source": f"chosen: --base-albedo {base_albedo:g} ({today})"}
            prov["materials.base"] = {"measured": False, "source": "Lambertian of the chosen base albedo"}
        if coat.get("clear"):  # a traced clear body has no coat albedo: the base it sees is the profile's base
            coat.pop("rho", None)
        d["materials"]["dome"] = coat
    d["provenance"] = prov
    d["measured"] = all(bool(prov.get(f"materials.{k}", {}).get("measured", False)) for k in d["materials"])
    d["source"] = f"gamut profile new --from {start.name} ({today})"
    measured = sorted(k for k in d["materials"] if prov.get(f"materials.{k}", {}).get("measured"))
    d["note"] = (f"Made from {start.name}; measured materials: {', '.join(measured) or 'none'}. Each section's origin is "
                 "in provenance.")
    try:
        profile = profile_from_dict(d, out.name, str(out.resolve()))
    except InvalidParameterError as exc:
        if exc.name == "profile.name":
            fail("--name", exc.message if name is not None else f"{exc.message}; the default is the --out file's stem: "
                                                                 "give --name")
        fail("--from", f"{exc.name}: {exc.message}")
    from gamut.io.atomic import atomic_write

    with atomic_write(out) as fh:
        fh.write((json.dumps(json.loads(canonical_json(d)), indent=2) + "\n").encode())
    typer.echo(json.dumps(_summary(profile), indent=2))


def _summary(profile: Any) -> dict[str, Any]:
    return {"name": profile.name, "printer": profile.printer, "content_hash": profile.content_hash,
            "reference": profile.reference, "measured": profile.measured, "materials_measured": profile.materials_measured(),
            "source": profile.source}


@profile_app.command("show")
def show_command(
    profile: Annotated[str, typer.Argument(help="A shipped profile's name or a profile file's path.")],
) -> None:
    """Print a profile with its content hash and which of its materials are measured."""
    from gamut.profiles import load_profile

    try:
        p = load_profile(profile)
    except InvalidParameterError as exc:
        fail("PROFILE", f"{exc.name}: {exc.message}" if exc.name != "profile" else exc.message)
    typer.echo(json.dumps({**_summary(p), "profile": p.to_dict()}, indent=2))
