"""Printer profiles: the materials and machine parameters of each printer (data files in this package).

``polyjet-black``, ``polyjet-clear`` and ``dlp`` ship with the package
(``gamut/profiles/data/*.json``). Each says whether its numbers are
measured; the PolyJet materials are illustrative defaults and say so. A
material parameter written ``"$base_albedo"`` takes the profile's (or the
caller's) base albedo.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from gamut.errors import InvalidParameterError
from gamut.simulate.materials import Material


@dataclass(frozen=True)
class Profile:
    """A printer profile.

    Attributes
    ----------
    name, printer, description, note : str
    measured : bool
        Whether the material numbers come from measurements.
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


def profile_names() -> list[str]:
    """Names of the profiles shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("gamut.profiles").joinpath("data").iterdir() if p.name.endswith(".json"))


def load_profile(name: str) -> Profile:
    """Load a shipped profile by name.

    Raises
    ------
    InvalidParameterError
        For an unknown name (the message lists the known ones).
    """
    names = profile_names()
    if name not in names:
        raise InvalidParameterError("profile", f"unknown profile {name!r}; known: {', '.join(names)}")
    d = json.loads(resources.files("gamut.profiles").joinpath("data", f"{name}.json").read_text(encoding="utf-8"))
    return Profile(
        name=d["name"], printer=d["printer"], description=d["description"], note=d["note"], measured=bool(d["measured"]),
        layer_um=float(d["layer_um"]), base_albedo=d.get("base_albedo"), dome=d.get("dome", {}), dlp=d.get("dlp", {}),
        raw_materials=d["materials"],
    )
