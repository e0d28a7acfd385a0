"""Sweep specs: what a sweep simulates, read from YAML and validated before anything is written (DESIGN section 7).

A spec names the gamut, its seed, the printer profiles, the incidences, the
path budget and, per family, the values of each sweep axis::

    name: small
    seed: 7
    profiles: {polyjet: polyjet-black, dlp: dlp}
    incidence_deg: [0, 30, 60]
    azimuth_deg: [0, 45, 90]          # anisotropic families only
    paths: 20000
    compare: {ideal_printer: false}   # optional: also simulate an ideal DLP printer, stored apart
    families:
      polyjet_isotropic:
        m: [10, 100, 1000]
        alpha: [0.3, 0.6, 0.9069]
        shard: {alpha: 3}             # tables per Zarr shard along each axis (default 1)
        task: {m: 1, alpha: 3}        # tables per Dask task (default: one shard)

The families, their axes in array order, units and valid ranges are
defined once, in :mod:`gamut.families` (:data:`FAMILIES` here is that
registry): ``polyjet_isotropic[m, alpha]``, ``polyjet_anisotropic[nu, nv,
alpha]``, ``dlp_noise[A, B]``, ``dlp_sinusoid[lambda_u_um, lambda_v_um]``,
``dlp_ridges[pitch_um, inclination_deg]``. ``base_albedo`` is an axis only
where the polyjet profile has a coloured base (``polyjet-clear``).
Isotropic families are simulated at the incidences ``incidence_deg`` in the
x-z plane (dimension ``wi``); the anisotropic ones (``polyjet_anisotropic``,
``dlp_sinusoid``, ``dlp_ridges``) at every pair of ``incidence_deg`` and
``azimuth_deg`` (dimension ``wi_aniso``; normal incidence once).

Only print settings are axes
----------------------------
Every axis is a setting the printer can be given, so every table of a sweep
is a recipe the printer can make (DESIGN section 7). What the printer does by
itself belongs to its profile, and model switches kept for comparison are
stored apart (``compare``). The audit of every axis and option:

=========================================  ===================  ==========================================
axis or option                             kind                 where it lives
=========================================  ===================  ==========================================
``m``; ``nu``, ``nv``                      print setting        axis (the dome's NDF, printed as facets)
``alpha``                                  print setting        axis (dome density on the lattice)
``base_albedo``                            print setting        axis (a base colour the printer prints)
``A``, ``B``                               print setting        axis (the noise pattern's grey levels)
``lambda_u_um``, ``lambda_v_um``           print setting        axis (the sinusoid pattern)
``pitch_um``, ``inclination_deg``          print setting        axis (the ridge pattern)
ground noise (was ``ground``)              printer property     the dlp profile (``ground_octaves``):
                                                                every DLP table carries it
ideal printer (no ground noise)            model switch         ``compare.ideal_printer``: arrays under
                                                                the store's ``reference`` group, never
                                                                loaded as a family, never a recipe
``dome.quantise`` (stair-stepping)         printer property     the polyjet profile's ``dome.quantise``
                                                                (absent: false); the spec may restate
                                                                the profile's value, not change it
``dome.facets``, ``dome.radius_mm``        print setting        spec option; the recipe prints that dome
``dlp.lens``                               print setting        spec option (the lens fitted for the job);
                                                                the recipe carries it
``dlp.size_mm``, ``dlp.supersample``       simulation setting   spec option (patch and height sampling)
estimator, exit grid, incidences          simulation setting   spec options ``paths``, ``splits``,
                                                                ``bins``, ``seed``, ``incidence_deg``,
                                                                ``azimuth_deg``
=========================================  ===================  ==========================================

A spec that still sweeps ``ground`` is refused with a message saying so
(``families.dlp_noise.ground``).

Every error is a :class:`SpecError` naming the field by its path in the
spec (``families.dlp_ridges.inclination_deg``), so the CLI can report it
and exit 2 before any write.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, cast

from gamut.errors import InvalidParameterError
from gamut.families import BASE_ALBEDO, FAMILIES, NOT_SETTINGS, Axis, Family

SPEC_VERSION = 1
#: path prefix of the comparison arrays (an ideal printer), a Zarr group apart from the families (``reference/dlp_noise``)
REFERENCE_PREFIX = "reference/"


class SpecError(InvalidParameterError):
    """A sweep spec is invalid; ``name`` is the field's path in the spec."""


DEFAULT_PROFILES = {"polyjet": "polyjet-black", "dlp": "dlp"}
TOP_KEYS = {"name", "seed", "profiles", "incidence_deg", "azimuth_deg", "paths", "bins", "splits", "retries", "dome", "dlp",
            "compare", "families", "description"}
#: model switches that are not print settings: once sweep axes, now refused there (axis name -> what to do instead)
NOT_AXES = {k: f"{v}; remove this axis" for k, v in NOT_SETTINGS.items()}


@dataclass(frozen=True)
class FamilySpec:
    """One family of a sweep: its axes' values and its sharding.

    Attributes
    ----------
    name : str
        A key of :data:`FAMILIES`.
    axes : tuple of (str, tuple)
        Axis name and its values, in array order.
    shard : tuple of int
        Tables per Zarr shard along each axis.
    task : tuple of int
        Tables per Dask task along each axis (a whole number of shards, or the whole axis).
    """

    name: str
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    shard: tuple[int, ...]
    task: tuple[int, ...]

    @property
    def definition(self) -> Family:
        """The family's definition (:data:`gamut.families.FAMILIES`)."""
        return FAMILIES[self.name]

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values along each axis."""
        return tuple(len(v) for _, v in self.axes)

    @property
    def tables(self) -> int:
        """Number of tables in the family."""
        return math.prod(self.shape)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module notes); :meth:`to_dict` is its canonical form."""

    name: str
    seed: int
    profiles: dict[str, str]
    incidence_deg: tuple[float, ...]
    azimuth_deg: tuple[float, ...]
    paths: int
    bins: int
    splits: int
    retries: int
    dome: dict[str, float]
    dlp: dict[str, Any]
    families: tuple[FamilySpec, ...]
    description: str = ""
    compare: dict[str, bool] = field(default_factory=lambda: {"ideal_printer": False})
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def tables(self) -> int:
        """Tables over all families."""
        return sum(f.tables for f in self.families)

    def family(self, name: str) -> FamilySpec:
        """Return the family ``name`` (or the family of a comparison array ``reference/<family>``)."""
        base = name.removeprefix(REFERENCE_PREFIX)
        for f in self.families:
            if f.name == base and (base == name or f in self.reference_families):
                return f
        raise KeyError(name)

    @property
    def reference_families(self) -> tuple[FamilySpec, ...]:
        """The families also simulated on the ideal printer (``compare.ideal_printer``: the DLP ones), stored apart."""
        if not self.compare.get("ideal_printer"):
            return ()
        return tuple(f for f in self.families if f.definition.printer == "dlp")

    def to_dict(self) -> dict[str, Any]:
        """Return the canonical dict (every default filled in); :func:`parse_spec` of it gives the same spec."""
        fams: dict[str, Any] = {}
        for f in self.families:
            d: dict[str, Any] = {k: list(v) for k, v in f.axes}
            d["shard"] = dict(zip((k for k, _ in f.axes), f.shard, strict=True))
            d["task"] = dict(zip((k for k, _ in f.axes), f.task, strict=True))
            fams[f.name] = d
        return {
            "name": self.name, "description": self.description, "seed": self.seed, "profiles": dict(self.profiles),
            "incidence_deg": list(self.incidence_deg), "azimuth_deg": list(self.azimuth_deg), "paths": self.paths,
            "bins": self.bins, "splits": self.splits, "retries": self.retries, "dome": dict(self.dome), "dlp": dict(self.dlp),
            "compare": dict(self.compare), "families": fams,
        }

    @property
    def spec_hash(self) -> str:
        """SHA-256 of the canonical JSON form: two specs with the same hash simulate the same bytes."""
        text = json.dumps({"version": SPEC_VERSION, **self.to_dict()}, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _number(path: str, value: Any, *, integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(path, f"must be a number, got {value!r}")
    if integer and not float(value).is_integer():
        raise SpecError(path, f"must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(path, f"must be finite, got {value!r}")
    return float(value)


def _int(path: str, value: Any, low: int, high: int) -> int:
    v = int(_number(path, value, integer=True))
    if not low <= v <= high:
        raise SpecError(path, f"must be in [{low}, {high}], got {v}")
    return v


def _list(path: str, value: Any) -> list[Any]:
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise SpecError(path, f"must be a non-empty list of values, got {value!r}")
    return value


def _axis_values(path: str, axis: Axis, raw: Any) -> tuple[Any, ...]:
    values = _list(path, raw)
    out: list[Any] = []
    for i, v in enumerate(values):
        try:
            out.append(axis.check(v))
        except InvalidParameterError as exc:
            raise SpecError(f"{path}[{i}]", exc.message) from None
    if len(set(out)) != len(out):
        raise SpecError(path, f"values must be distinct, got {values!r}")
    return tuple(out)


def _sizes(path: str, raw: Any, names: tuple[str, ...], default: tuple[int, ...]) -> tuple[int, ...]:
    if raw is None:
        return default
    if not isinstance(raw, dict):
        raise SpecError(path, f"must map axis names to table counts, e.g. {{{names[-1]}: 2}}, got {raw!r}")
    unknown = [k for k in raw if k not in names]
    if unknown:
        raise SpecError(f"{path}.{unknown[0]}", f"not an axis of this family (axes: {', '.join(names)})")
    return tuple(_int(f"{path}.{k}", raw[k], 1, 10**6) if k in raw else d for k, d in zip(names, default, strict=True))


def _check_alignment(path: str, names: tuple[str, ...], shape: tuple[int, ...], shard: tuple[int, ...],
                     task: tuple[int, ...]) -> None:
    """Refuse a task size that would split a shard between two tasks (DESIGN section 7: one writer per shard)."""
    for name, n, s, t in zip(names, shape, shard, task, strict=True):
        s_eff, t_eff = min(s, n), min(t, n)
        if t_eff < n and t_eff % s_eff != 0:
            raise SpecError(
                f"{path}.task.{name}",
                f"{t} tables per task along {name} would split shards of {s} between two tasks (partial shard writes from "
                f"two writers lose data); use a multiple of {s_eff} or the whole axis ({n})",
            )


def _family(path: str, name: str, raw: Any, base_albedo_axis: bool) -> FamilySpec:
    if name not in FAMILIES:
        raise SpecError(path, f"unknown family {name!r}; choose from {', '.join(FAMILIES)}")
    if not isinstance(raw, dict):
        raise SpecError(path, f"must map the family's axes to values, got {raw!r}")
    fdef = FAMILIES[name]
    axes = list(fdef.axes)
    if "base_albedo" in raw and BASE_ALBEDO in fdef.extra_axes:
        if not base_albedo_axis:
            raise SpecError(f"{path}.base_albedo", "only a profile with a coloured base has this axis (polyjet-clear)")
        axes.append(BASE_ALBEDO)
    names = tuple(a.name for a in axes)
    banned = [k for k in raw if k in NOT_AXES]
    if banned:
        raise SpecError(f"{path}.{banned[0]}", NOT_AXES[banned[0]])
    unknown = [k for k in raw if k not in (*names, "shard", "task")]
    if unknown:
        raise SpecError(f"{path}.{unknown[0]}", f"not an axis of {name} (axes: {', '.join(names)}; and shard, task)")
    values = []
    for a in axes:
        if a.name not in raw:
            raise SpecError(f"{path}.{a.name}", f"required: the values of the {a.name} axis [{a.unit}]")
        values.append((a.name, _axis_values(f"{path}.{a.name}", a, raw[a.name])))
    shape = tuple(len(v) for _, v in values)
    shard = _sizes(f"{path}.shard", raw.get("shard"), names, (1,) * len(names))
    task = _sizes(f"{path}.task", raw.get("task"), names, shard)
    _check_alignment(path, names, shape, shard, task)
    shard = tuple(min(s, n) for s, n in zip(shard, shape, strict=True))
    task = tuple(min(t, n) for t, n in zip(task, shape, strict=True))
    return FamilySpec(name, tuple(values), shard, task)


def _check_ridges(fam: FamilySpec, dlp: dict[str, Any], profile: str) -> None:
    """Refuse ridges the spec's own dlp printer cannot cure (the one the tasks simulate and the recipes print)."""
    from gamut.families import PatternFamily, profile_printer

    printer = profile_printer(profile, lens=dlp["lens"])
    ridges = cast(PatternFamily, FAMILIES["dlp_ridges"])
    pitches = dict(fam.axes)["pitch_um"]
    for i, incl in enumerate(dict(fam.axes)["inclination_deg"]):
        for p in pitches:
            try:
                ridges.make_pattern({"pitch_um": p, "inclination_deg": incl}, printer)
            except InvalidParameterError as exc:
                raise SpecError(f"families.dlp_ridges.inclination_deg[{i}]", f"with pitch_um {p:g}: {exc.message}") from exc


def parse_spec(raw: Any) -> SweepSpec:
    """Validate a spec given as a dict (from YAML or :meth:`SweepSpec.to_dict`).

    Raises
    ------
    SpecError
        Naming the first invalid field by its path.
    """
    from gamut.profiles import load_profile

    if not isinstance(raw, dict):
        raise SpecError("spec", f"must be a mapping of fields, got {type(raw).__name__}")
    unknown = sorted(k for k in raw if k not in TOP_KEYS)
    if unknown:
        raise SpecError(unknown[0], f"unknown field; a spec has {', '.join(sorted(TOP_KEYS))}")
    name = raw.get("name")
    if not (isinstance(name, str) and name.strip() and len(name) <= 100 and all(c.isalnum() or c in "-_." for c in name)):
        raise SpecError("name", f"required: 1-100 letters, digits, '-', '_' or '.', got {name!r}")
    if "seed" not in raw:
        raise SpecError("seed", "required: the seed every table's random streams derive from")
    seed = _int("seed", raw["seed"], 0, 2**63 - 1)
    # A profile is a shipped name or a profile file's path; the spec keeps its reference (the name, or
    # "<absolute path>@sha256:<content hash>"), so the spec hash changes with the file's content and a
    # recorded spec whose file was edited since is refused (gamut.profiles.load_profile).
    def resolve(where: str, value: Any) -> Any:
        if not isinstance(value, str) or not value:
            raise SpecError(where, f"must be a profile name or the path of a profile file (.json), got {value!r}")
        try:
            return load_profile(value)
        except InvalidParameterError as exc:
            raise SpecError(where, exc.message if exc.name == "profile" else f"{exc.name}: {exc.message}") from exc

    profiles = dict(DEFAULT_PROFILES)
    rp = raw.get("profiles", {})
    if isinstance(rp, list):  # a list of profile names or paths: each names its printer
        rp = {p.printer: p.reference for p in (resolve(f"profiles[{i}]", n) for i, n in enumerate(rp))}
    if not isinstance(rp, dict):
        raise SpecError("profiles", f"must map printers (polyjet, dlp) to profile names or paths, got {rp!r}")
    for printer, pname in rp.items():
        if printer not in DEFAULT_PROFILES:
            raise SpecError(f"profiles.{printer}", f"unknown printer; printers: {', '.join(DEFAULT_PROFILES)}")
        prof = resolve(f"profiles.{printer}", pname)
        if prof.printer != printer:
            raise SpecError(f"profiles.{printer}", f"profile {prof.name!r} is for the {prof.printer} printer")
        profiles[printer] = prof.reference
    inc = tuple(_number(f"incidence_deg[{i}]", v) for i, v in enumerate(_list("incidence_deg", raw.get("incidence_deg"))))
    for i, t in enumerate(inc):
        if not 0.0 <= t <= 89.0:
            raise SpecError(f"incidence_deg[{i}]", f"must be in [0, 89] degrees, got {t:g}")
    if len(set(inc)) != len(inc):
        raise SpecError("incidence_deg", "values must be distinct")
    az = tuple(_number(f"azimuth_deg[{i}]", v) for i, v in enumerate(_list("azimuth_deg", raw.get("azimuth_deg", [0.0]))))
    for i, p in enumerate(az):
        if not 0.0 <= p < 360.0:
            raise SpecError(f"azimuth_deg[{i}]", f"must be in [0, 360) degrees, got {p:g}")
    if len(set(az)) != len(az):
        raise SpecError("azimuth_deg", "values must be distinct")
    if "paths" not in raw:
        raise SpecError("paths", "required: paths per incidence and table (>= 1000)")
    paths = _int("paths", raw["paths"], 1000, 10**10)
    bins = _int("bins", raw.get("bins", 64), 4, 256)
    splits = _int("splits", raw.get("splits", 16), 1, 64)
    retries = _int("retries", raw.get("retries", 2), 0, 10)
    dome = _dome(raw.get("dome", {}), profiles["polyjet"])
    dlp = _dlp(raw.get("dlp", {}))
    compare = _compare(raw.get("compare", {}))
    rf = raw.get("families")
    if not isinstance(rf, dict) or not rf:
        raise SpecError("families", f"required: at least one of {', '.join(FAMILIES)}")
    has_base = load_profile(profiles["polyjet"]).base_albedo is not None
    fams = tuple(_family(f"families.{k}", k, v, has_base) for k, v in rf.items())
    fams = tuple(sorted(fams, key=lambda f: list(FAMILIES).index(f.name)))
    shared: dict[str, tuple[str, tuple[Any, ...]]] = {}
    for f in fams:
        for axis, values in f.axes:
            if axis in shared and shared[axis][1] != values:
                raise SpecError(
                    f"families.{f.name}.{axis}",
                    f"differs from families.{shared[axis][0]}.{axis}: families in one gamut share axis coordinates "
                    "(DESIGN section 7); use the same values or run two sweeps",
                )
            shared.setdefault(axis, (f.name, values))
        if f.name == "dlp_ridges":
            _check_ridges(f, dlp, profiles["dlp"])
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise SpecError("description", "must be text")
    return SweepSpec(name=name, seed=seed, profiles=profiles, incidence_deg=inc, azimuth_deg=az, paths=paths, bins=bins,
                     splits=splits, retries=retries, dome=dome, dlp=dlp, families=fams, description=desc, compare=compare)


def _dome(raw: Any, profile_name: str) -> dict[str, float]:
    from gamut.profiles import load_profile

    if not isinstance(raw, dict):
        raise SpecError("dome", f"must be a mapping (facets, radius_mm, quantise), got {raw!r}")
    defaults = load_profile(profile_name).dome
    unknown = [k for k in raw if k not in ("facets", "radius_mm", "quantise")]
    if unknown:
        raise SpecError(f"dome.{unknown[0]}", "unknown field; dome has facets, radius_mm, quantise")
    facets = _int("dome.facets", raw.get("facets", defaults.get("facets", 1000)), 8, 100_000)
    radius = _number("dome.radius_mm", raw.get("radius_mm", defaults.get("radius_mm", 2.0)))
    if not 0.01 <= radius <= 100.0:
        raise SpecError("dome.radius_mm", f"must be in [0.01, 100] mm, got {radius:g}")
    # stair-stepping at the layer thickness is what the printer does by itself: the profile's, restated or left out here
    quantise = defaults.get("quantise", False)
    if not isinstance(quantise, bool):
        raise SpecError("dome.quantise", f"the profile {profile_name} has dome.quantise {quantise!r}; it must be true or false")
    if "quantise" in raw and raw["quantise"] is not quantise:
        raise SpecError("dome.quantise", f"stair-stepping is a property of the printer, not a spec option: the profile "
                                         f"{profile_name} says {str(quantise).lower()}; leave it out (or set the profile's "
                                         "dome.quantise)")
    return {"facets": facets, "radius_mm": radius, "quantise": quantise}


def _dlp(raw: Any) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise SpecError("dlp", f"must be a mapping (size_mm, lens, supersample), got {raw!r}")
    unknown = [k for k in raw if k not in ("size_mm", "lens", "supersample")]
    if unknown:
        raise SpecError(f"dlp.{unknown[0]}", "unknown field; dlp has size_mm, lens, supersample")
    size = raw.get("size_mm", [2.0, 2.0])
    size = [size, size] if isinstance(size, int | float) and not isinstance(size, bool) else size
    if not (isinstance(size, list) and len(size) == 2):
        raise SpecError("dlp.size_mm", f"must be [x, y] in mm, got {size!r}")
    sx, sy = (_number(f"dlp.size_mm[{i}]", v) for i, v in enumerate(size))
    if not (0.05 <= sx <= 19.3 and 0.05 <= sy <= 12.06):
        raise SpecError("dlp.size_mm", f"must be within the projector frame (0.05 to 19.30 x 12.06 mm), got {size!r}")
    lens = raw.get("lens", "1x")
    if lens not in ("1x", "2x"):
        raise SpecError("dlp.lens", f"must be 1x or 2x, got {lens!r}")
    supersample = _int("dlp.supersample", raw.get("supersample", 1), 1, 16)
    return {"size_mm": [sx, sy], "lens": lens, "supersample": supersample}


def _compare(raw: Any) -> dict[str, bool]:
    if not isinstance(raw, dict):
        raise SpecError("compare", f"must be a mapping (ideal_printer), got {raw!r}")
    unknown = [k for k in raw if k != "ideal_printer"]
    if unknown:
        raise SpecError(f"compare.{unknown[0]}", "unknown field; compare has ideal_printer")
    ideal = raw.get("ideal_printer", False)
    if not isinstance(ideal, bool):
        raise SpecError("compare.ideal_printer", f"must be true or false, got {ideal!r}")
    return {"ideal_printer": ideal}


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a YAML spec file.

    Raises
    ------
    SpecError
        ``spec`` for a file that cannot be read or is not YAML; otherwise the field's path.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError("spec", f"cannot read {path}: {exc.strerror or exc}") from exc
    return parse_spec(_read_yaml(text, str(path)))


def _read_yaml(text: str, source: str) -> Any:
    """Parse a spec's YAML, refusing a key given twice in one mapping (YAML would silently keep the last one).

    Raises
    ------
    SpecError
        ``spec`` for text that is not YAML; the repeated key's path (``families.dlp_noise.A``) for a duplicate.
    """
    import yaml

    try:
        _refuse_duplicate_keys(yaml.compose(text, Loader=yaml.SafeLoader))
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpecError("spec", f"{source} is not valid YAML: {exc}") from exc


def _refuse_duplicate_keys(node: Any, path: str = "") -> None:
    import yaml

    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key_node, value_node in node.value:
            key = str(key_node.value) if isinstance(key_node, yaml.ScalarNode) else "?"
            field = f"{path}.{key}" if path else key
            line = key_node.start_mark.line + 1
            if key in seen:
                raise SpecError(field, f"is given twice (lines {seen[key]} and {line}); give each key once")
            seen[key] = line
            _refuse_duplicate_keys(value_node, field)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _refuse_duplicate_keys(item, f"{path}[{i}]")


def preset_names() -> list[str]:
    """Names of the shipped presets (``workers/presets/*.yaml``)."""
    return sorted(p.name[:-5] for p in resources.files("workers").joinpath("presets").iterdir() if p.name.endswith(".yaml"))


def load_preset(name: str) -> SweepSpec:
    """Load a shipped preset by name (``default``: the papers' ranges; ``small``: a few minutes on 2 cores)."""
    if name not in preset_names():
        raise SpecError("preset", f"unknown preset {name!r}; known: {', '.join(preset_names())}")
    text = resources.files("workers").joinpath("presets", f"{name}.yaml").read_text(encoding="utf-8")
    return parse_spec(_read_yaml(text, f"preset {name}"))
