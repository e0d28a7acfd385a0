"""Printer profiles: the materials and machine parameters of each printer (data files in this package, or a lab's own).

``polyjet-black``, ``polyjet-clear`` and ``dlp`` ship with the package
(``gamut/profiles/data/*.json``); a lab's own profile is a JSON file of the
same shape (``gamut profile new`` writes one from measured materials), given
by its path wherever a profile name is taken. A material parameter written
``"$base_albedo"`` takes the profile's (or the caller's) base albedo.

Provenance. Every profile says where its numbers come from:

``measured`` (bool)
    Whether all of the profile's material numbers come from measurements.
``source`` (str)
    Where the profile as a whole comes from.
``provenance`` (dict)
    Per section (``"layer_um"``, ``"base_albedo"``, ``"dome"``, ``"dlp"``,
    ``"materials.<key>"``): ``{"measured": bool, "source": str, ...}``, with
    whatever else the calibration recorded (a fit's residual, the measured
    file's sha256, the date). A section without an entry inherits
    ``measured``.

Identity. :attr:`Profile.content_hash` is the SHA-256 of the profile's
canonical JSON (keys sorted, no spaces), so two files that differ only in
layout have the same hash and any change of a number changes it. A profile
loaded from a file has the :attr:`Profile.reference` ``<absolute
path>@sha256:<hash>``; :func:`load_profile` of a reference refuses the file
once its content has changed, which is how a sweep notices that the profile
it recorded was edited.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from gamut.errors import InvalidParameterError
from gamut.simulate.materials import Material

#: separator of a file profile's path and its content hash in a :attr:`Profile.reference`
REFERENCE_SEPARATOR = "@sha256:"
_REFERENCE = re.compile(r"^(?P<path>.+)@sha256:(?P<hash>[0-9a-f]{64})$")
PRINTERS = ("polyjet", "dlp")
#: the materials a profile of each printer must define
REQUIRED_MATERIALS = {"polyjet": ("base", "dome"), "dlp": ()}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
#: largest profile file read [bytes]
MAX_PROFILE_BYTES = 1 << 20


def canonical_json(data: Any) -> str:
    """Return the canonical JSON text of plain data: keys sorted, no spaces, UTF-8 kept."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


@dataclass(frozen=True)
class Profile:
    """A printer profile.

    Attributes
    ----------
    name, printer, description, note : str
    measured : bool
        Whether all the material numbers come from measurements.
    layer_um : float [um]
        Layer thickness.
    base_albedo : float or None
        Default albedo of a coloured base (profiles that have one).
    dome : dict
        PolyJet dome defaults: ``radius_mm``, ``facets``.
    dlp : dict
        DLP printer parameters (cure-depth fit, projector, pitches).
    raw_materials : dict
        Material definitions as stored.
    source : str
        Where the profile comes from.
    provenance : dict
        Per section, ``{"measured": bool, "source": str, ...}`` (module notes).
    data : dict
        The whole profile as stored (what :attr:`content_hash` hashes).
    path : str or None
        The absolute path of a profile read from a file; None for a shipped one.
    """

    name: str
    printer: str
    description: str
    note: str
    measured: bool
    layer_um: float
    base_albedo: float | None = None
    dome: dict[str, Any] = field(default_factory=dict)
    dlp: dict[str, Any] = field(default_factory=dict)
    raw_materials: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: str = ""
    provenance: dict[str, dict[str, Any]] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    path: str | None = None

    def materials(self, base_albedo: float | None = None) -> dict[str, Material]:
        """Return the profile's materials, with ``$base_albedo`` replaced by ``base_albedo`` (or the default)."""
        if base_albedo is not None and self.base_albedo is None:
            raise InvalidParameterError("base_albedo", f"profile {self.name} has no coloured base")
        albedo = self.base_albedo if base_albedo is None else base_albedo
        if albedo is not None and not (0.0 <= albedo <= 1.0):
            raise InvalidParameterError("base_albedo", f"must be in [0, 1], got {albedo!r}")
        out = {}
        for key, spec in self.raw_materials.items():
            d = {k: (albedo if v == "$base_albedo" else v) for k, v in spec.items()}
            out[key] = Material.from_dict(d)
        return out

    @property
    def content_hash(self) -> str:
        """SHA-256 (hex) of the profile's canonical JSON (module notes)."""
        return hashlib.sha256(canonical_json(self.data).encode()).hexdigest()

    @property
    def reference(self) -> str:
        """What names this very profile: the shipped name, or ``<absolute path>@sha256:<content hash>``."""
        return self.name if self.path is None else f"{self.path}{REFERENCE_SEPARATOR}{self.content_hash}"

    def section_provenance(self, section: str) -> dict[str, Any]:
        """Return ``{"measured", "source", ...}`` of a section (``"materials.dome"``, ``"layer_um"``...).

        A section without its own entry inherits the profile's ``measured`` and ``source``.
        """
        entry = dict(self.provenance.get(section, {}))
        entry.setdefault("measured", self.measured)
        entry.setdefault("source", self.source)
        return entry

    def materials_measured(self) -> dict[str, bool]:
        """Whether each material's numbers are measured (True) or illustrative (False)."""
        return {key: bool(self.section_provenance(f"materials.{key}")["measured"]) for key in self.raw_materials}

    def to_dict(self) -> dict[str, Any]:
        """Return the profile as stored (a copy): what a profile file holds."""
        return json.loads(canonical_json(self.data))


def profile_names() -> list[str]:
    """Names of the profiles shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("gamut.profiles").joinpath("data").iterdir() if p.name.endswith(".json"))


def _fail(where: str, field_name: str, message: str) -> InvalidParameterError:
    return InvalidParameterError(f"profile.{field_name}", f"{message} (in {where})")


def _number(d: dict[str, Any], key: str, where: str, low: float, high: float) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not low <= v <= high:
        raise _fail(where, key, f"must be a number in [{low:g}, {high:g}], got {v!r}")
    return float(v)


def profile_from_dict(d: Any, where: str = "profile", path: str | None = None) -> Profile:
    """Validate a profile's plain data and return the :class:`Profile`.

    Parameters
    ----------
    d : dict
        The profile as stored (module notes; the shipped files are examples).
    where : str
        Where it comes from, for messages (a file name).
    path : str or None
        The absolute path of its file, if any.

    Raises
    ------
    InvalidParameterError
        Naming the field as ``profile.<field>`` (``profile.materials.dome.kd``)
        and where it was read.
    """
    if not isinstance(d, dict):
        raise InvalidParameterError("profile", f"must be a JSON object, got {type(d).__name__} (in {where})")
    try:
        canonical_json(d)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError("profile", f"must be plain JSON without NaN or infinity: {exc} (in {where})") from exc
    name = d.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise _fail(where, "name", f"required: 1-128 letters, digits, '.', '-' or '_', got {name!r}")
    printer = d.get("printer")
    if printer not in PRINTERS:
        raise _fail(where, "printer", f"must be one of {', '.join(PRINTERS)}, got {printer!r}")
    for key in ("description", "note"):
        if not isinstance(d.get(key, ""), str):
            raise _fail(where, key, "must be text")
    if not isinstance(d.get("measured"), bool):
        raise _fail(where, "measured", f"required: true or false, got {d.get('measured')!r}")
    layer_um = _number(d, "layer_um", where, 0.1, 1000.0)
    base_albedo = d.get("base_albedo")
    if base_albedo is not None:
        base_albedo = _number(d, "base_albedo", where, 0.0, 1.0)
    for key in ("dome", "dlp"):
        if not isinstance(d.get(key, {}), dict):
            raise _fail(where, key, "must be a mapping")
    if "radius_mm" in d.get("dome", {}):
        _number(d["dome"], "radius_mm", where + ", dome", 0.01, 100.0)
    source = d.get("source", "")
    if not isinstance(source, str):
        raise _fail(where, "source", "must be text")
    prov = d.get("provenance", {})
    if not isinstance(prov, dict) or not all(isinstance(v, dict) for v in prov.values()):
        raise _fail(where, "provenance", "must map sections to {measured, source, ...}")
    for section, entry in prov.items():
        if "measured" in entry and not isinstance(entry["measured"], bool):
            raise _fail(where, f"provenance.{section}.measured", "must be true or false")
        if "source" in entry and not isinstance(entry["source"], str):
            raise _fail(where, f"provenance.{section}.source", "must be text")
    mats = d.get("materials")
    if not isinstance(mats, dict) or not mats or not all(isinstance(v, dict) for v in mats.values()):
        raise _fail(where, "materials", "required: a mapping of material names to definitions")
    missing = [k for k in REQUIRED_MATERIALS[printer] if k not in mats]
    if missing:
        raise _fail(where, f"materials.{missing[0]}", f"required for a {printer} profile")
    for key, spec in mats.items():
        probe = {k: (base_albedo if base_albedo is not None else 0.5) if v == "$base_albedo" else v for k, v in spec.items()}
        probe.setdefault("name", key)
        try:
            Material.from_dict(probe)
        except InvalidParameterError as exc:
            raise _fail(where, f"materials.{key}.{exc.name}", exc.message) from exc
        except (TypeError, ValueError) as exc:
            raise _fail(where, f"materials.{key}", f"not a material definition: {exc}") from exc
    return Profile(
        name=name, printer=printer, description=d.get("description", ""), note=d.get("note", ""),
        measured=d["measured"], layer_um=layer_um, base_albedo=base_albedo, dome=d.get("dome", {}),
        dlp=d.get("dlp", {}), raw_materials=mats, source=source, provenance=prov, data=d, path=path,
    )


def read_profile_file(path: str | Path) -> Profile:
    """Read and validate a profile file (JSON).

    Raises
    ------
    InvalidParameterError
        ``profile`` for a file that cannot be read or is not JSON; otherwise the field (:func:`profile_from_dict`).
    """
    p = Path(path).expanduser().resolve()
    try:
        if p.stat().st_size > MAX_PROFILE_BYTES:
            raise InvalidParameterError("profile", f"{p} is larger than {MAX_PROFILE_BYTES} bytes; not a profile")
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidParameterError("profile", f"cannot read the profile file {p}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise InvalidParameterError("profile", f"{p} is not UTF-8 text: not a profile file") from exc
    try:
        d = json.loads(text)
    except ValueError as exc:
        raise InvalidParameterError("profile", f"{p} is not valid JSON: {exc}") from exc
    return profile_from_dict(d, p.name, str(p))


def load_profile(name: str | Path) -> Profile:
    """Load a shipped profile by name, a profile file by path, or a :attr:`Profile.reference`.

    A string that names a shipped profile is that profile; anything else is
    a path (relative to the working directory). A reference
    (``<path>@sha256:<hash>``) loads the file and checks that its content
    still has that hash.

    Raises
    ------
    InvalidParameterError
        ``profile`` for an unknown name (the message lists the known ones), a
        file that cannot be read or is not a profile, or a reference whose
        file has changed; ``profile.<field>`` for an invalid field.
    """
    text = str(name)
    ref = _REFERENCE.match(text)
    if ref is not None:
        p = read_profile_file(ref["path"])
        if p.content_hash != ref["hash"]:
            raise InvalidParameterError(
                "profile", f"{ref['path']} has changed since it was recorded (sha256 {ref['hash'][:12]}..., now "
                           f"{p.content_hash[:12]}...); restore the file, or run the sweep again as a new sweep")
        return p
    names = profile_names()
    if text in names:
        d = json.loads(resources.files("gamut.profiles").joinpath("data", f"{text}.json").read_text(encoding="utf-8"))
        return profile_from_dict(d, f"shipped profile {text}")
    candidate = Path(text).expanduser()
    if candidate.is_file():
        return read_profile_file(candidate)
    if text.endswith(".json") or "/" in text:
        raise InvalidParameterError("profile", f"no profile file {text}")
    raise InvalidParameterError("profile", f"unknown profile {text!r}; known: {', '.join(names)}, or the path of a "
                                           "profile file (.json)")


def profile_reference(name: str | Path) -> str:
    """Return the :attr:`Profile.reference` of what :func:`load_profile` loads for ``name``."""
    return load_profile(name).reference
