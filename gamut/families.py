"""The families of printable microgeometry: per family its printer, its axes and the geometry they make (DESIGN section 7).

A family is what a sweep varies and what a recipe prints. This registry is
the one place a family is defined; sweeps (:mod:`workers.spec`,
:mod:`workers.tasks`), recipes (:mod:`gamut.recipes`) and the store reader
read it, and the geometry a sweep simulates and the geometry a recipe prints
are built by the same :meth:`Family.geometry`:

========================  =========  ====================================================  ==========================
family                    printer    axes (in array order) [unit]                          geometry
========================  =========  ====================================================  ==========================
``polyjet_isotropic``     polyjet    ``m`` [1], ``alpha`` [1] [, ``base_albedo`` [1]]      :class:`DomeLattice`,
                                                                                           Blinn-Phong domes
``polyjet_anisotropic``   polyjet    ``nu``, ``nv`` [1], ``alpha`` [1] [, ``base_albedo``]  :class:`DomeLattice`,
                                                                                           Ashikhmin-Shirley domes
``dlp_noise``             dlp        ``A`` [1], ``B`` [1/mm]                               :class:`PrintedPatch`, noise
``dlp_sinusoid``          dlp        ``lambda_u_um``, ``lambda_v_um`` [um]                 :class:`PrintedPatch`, sinusoid
``dlp_ridges``            dlp        ``pitch_um`` [um], ``inclination_deg`` [degree]       :class:`PrintedPatch`, ridges
========================  =========  ====================================================  ==========================

Valid ranges are each :class:`Axis`'s (``FAMILIES[name].axes``); a value out
of range is refused naming its field. ``base_albedo`` [0, 1] is an axis of
the PolyJet families only where the profile has a coloured base
(``polyjet-clear``); ``orientation_deg`` [degree] of the sinusoid and the
ridges is a print setting a recipe may add and sweeps leave at 0
(:attr:`Family.options`). Angles are degrees here, radians to
:func:`gamut.dlp.make_pattern`.

Geometry and seeds. A PolyJet family's geometry is random (the dome's
blue-noise normals, :func:`gamut.dome.build_dome`): its ``seed`` is the dome's,
which a sweep derives from its own seed, the family and the values of
:attr:`Family.seed_axes` (the NDF parameters: every density shares the dome,
:func:`workers.layout.dome_seed`). A DLP family's geometry has no random
stream: the pattern's noise and the printer's ground noise are fixed
functions of position, so ``seed`` is accepted and has no effect.

Density. :data:`ALPHA_MAX` = pi / (2 sqrt 3) = 0.906899... is the one
density constant: the hexagonal packing at which the footprints' ellipses
touch (:mod:`gamut.simulate.geometry`). A density is accepted up to
:data:`ALPHA_MAX` as printed to four decimals, 0.9069 (the papers' and the
presets' value: the ``alpha`` axis, and
:func:`gamut.simulate.geometry.check_alpha`, which asks that axis), and a
lattice asked for between the two is built at :data:`ALPHA_MAX` (3.4e-5
relative, far below any simulation's noise).

Importing this module is cheap (it builds nothing); the builders import
the dome, DLP and simulation modules when first called.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from gamut.errors import InvalidParameterError

if TYPE_CHECKING:
    from gamut.dlp import DLPPrinter, HeightField, Pattern
    from gamut.dome.build import Dome
    from gamut.ndf import NDF
    from gamut.profiles import Profile
    from gamut.simulate.geometry import Tile
    from gamut.simulate.materials import Material

ALPHA_MAX = math.pi / (2.0 * math.sqrt(3.0))
"""Densest hexagonal packing of the dome footprints, pi / (2 sqrt 3) = 0.906899... (see the module notes)."""

PRINTERS = ("polyjet", "dlp")
"""The printer kinds, in the registry's order."""

NOT_SETTINGS = {
    "ground": "not a print setting: the printer's ground noise is part of the dlp profile (ground_octaves) and every "
              "print carries it; an ideal printer without it is a comparison, never a recipe (a sweep simulates it "
              "apart with compare: {ideal_printer: true})",
}
"""Names once taken as parameters that are model switches, refused with the reason (by specs and recipes alike)."""


@dataclass(frozen=True)
class Axis:
    """One parameter of a family: its name, unit and valid range ``[low, high]`` (``(low, high]`` if ``low_open``).

    ``log`` says whether its natural spacing is logarithmic (for the docs and presets).
    """

    name: str
    unit: str
    low: float
    high: float
    low_open: bool = False
    log: bool = False

    @property
    def range_text(self) -> str:
        """The range as the refusals print it, ``(0, 0.9069] [1]``."""
        return f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}] [{self.unit}]"

    def check(self, value: Any, name: str | None = None) -> float:
        """Return ``value`` as a float if it is a finite number in range.

        Raises
        ------
        InvalidParameterError
            Naming ``name`` (default the axis's own name).
        """
        where = name or self.name
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise InvalidParameterError(where, f"must be a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise InvalidParameterError(where, f"must be finite, got {value!r}")
        if (x <= self.low if self.low_open else x < self.low) or x > self.high:
            raise InvalidParameterError(where, f"must be in {self.range_text}, got {x:g}")
        return x


ALPHA = Axis("alpha", "1", 0.0, round(ALPHA_MAX, 4), low_open=True)
"""Dome density, the covered fraction of the base: (0, 0.9069] (module notes)."""
BASE_ALBEDO = Axis("base_albedo", "1", 0.0, 1.0)
"""Albedo of a coloured PolyJet base (profiles that have one, ``polyjet-clear``)."""
ORIENTATION = Axis("orientation_deg", "degree", -360.0, 360.0)
"""Rotation of a sinusoid or ridge pattern (a recipe's print setting; sweeps print at 0)."""


@dataclass(frozen=True, kw_only=True)
class Family:
    """A family of printable microgeometry (use a :data:`FAMILIES` entry; subclasses build its geometry).

    Attributes
    ----------
    name : str
    printer : str
        ``polyjet`` or ``dlp``.
    axes : tuple of Axis
        The sweep axes, in array order.
    anisotropic : bool
        Whether its tables need incidence azimuths (the store's ``wi_aniso`` dimension).
    extra_axes : tuple of Axis
        Axes a sweep adds where the profile has them (``base_albedo``), after :attr:`axes`.
    options : tuple of Axis
        Print settings a recipe may give that sweeps leave at their default (``orientation_deg``).
    """

    name: str
    printer: str
    axes: tuple[Axis, ...]
    anisotropic: bool
    extra_axes: tuple[Axis, ...] = ()
    options: tuple[Axis, ...] = ()

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the family's own axes."""
        return tuple(a.name for a in self.axes)

    @property
    def seed_axes(self) -> tuple[str, ...]:
        """The axes the geometry's random stream depends on (none: see the module notes)."""
        return ()

    def seed_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """Return the values of :attr:`seed_axes` in ``params``: what a sweep seeds the geometry from."""
        return {k: params[k] for k in self.seed_axes if k in params}

    def parameter(self, name: str) -> Axis:
        """Return the axis or option called ``name``.

        Raises
        ------
        KeyError
            If the family has no such parameter.
        """
        for a in (*self.axes, *self.extra_axes, *self.options):
            if a.name == name:
                return a
        raise KeyError(name)

    def check(self, params: Mapping[str, Any]) -> dict[str, float]:
        """Validate a point of the family; return its values as floats (axes, then extra axes and options given).

        A value of ``None`` counts as not given.

        Raises
        ------
        InvalidParameterError
            Naming the first model switch (``ground``), missing, unknown, non-numeric or out-of-range parameter.
        """
        optional = (*self.extra_axes, *self.options)
        takes = ", ".join(a.name for a in (*self.axes, *optional))
        banned = [k for k in params if k in NOT_SETTINGS]
        if banned:
            raise InvalidParameterError(banned[0], NOT_SETTINGS[banned[0]])
        missing = [a.name for a in self.axes if params.get(a.name) is None]
        if missing:
            raise InvalidParameterError(missing[0], f"required by the {self.name} family (it takes {takes})")
        known = {a.name for a in (*self.axes, *optional)}
        unknown = [k for k in params if k not in known]
        if unknown:
            raise InvalidParameterError(unknown[0], f"not a parameter of the {self.name} family (it takes {takes})")
        return {a.name: a.check(params[a.name]) for a in (*self.axes, *optional) if params.get(a.name) is not None}

    def geometry(self, params: Mapping[str, Any], profile: Any, seed: int = 0, **options: Any) -> Geometry:
        """Build the geometry of the point ``params`` on ``profile``'s printer (see the subclasses)."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class DomeLattice:
    """What a PolyJet table simulates: domes of one NDF on the hexagonal lattice at density ``alpha`` over the base.

    Attributes
    ----------
    family : str
    ndf : NDF
        The domes' target normal distribution.
    dome : Dome
        The dome, ``build_dome(ndf, facets, radius_mm, seed=seed)`` [mm].
    alpha : float
        Density as asked, in (0, 0.9069] (built at ``min(alpha, ALPHA_MAX)``).
    materials : dict of Material
        The profile's, base albedo applied: ``dome`` and ``base`` (f_s and f_b).
    base_albedo : float or None
        The albedo of a coloured base (the profile's default unless given); None for profiles without one.
    layer_mm : float or None [mm]
        Stair-stepping of the simulated domes at the profile's layer thickness (None: smooth facets).
    facets : int
        Facets asked for.
    seed : int
        Seed of the dome's normals.
    profile : str
        The profile's reference (:attr:`gamut.profiles.Profile.reference`).
    layer_um : float [um]
        The profile's layer thickness.
    """

    family: str
    ndf: NDF = field(repr=False)
    dome: Dome = field(repr=False)
    alpha: float
    materials: dict[str, Material] = field(repr=False)
    base_albedo: float | None
    layer_mm: float | None
    facets: int
    seed: int
    profile: str
    layer_um: float

    @property
    def cell_mm(self) -> tuple[float, float]:
        """The two-dome rectangular cell ``(Lx, Ly)`` [mm] (:func:`gamut.simulate.geometry.lattice_cell`)."""
        from gamut.simulate.geometry import lattice_cell

        return lattice_cell(self.dome, self.alpha)

    def tile(self) -> Tile:
        """Return the periodic tile the simulator traces (:func:`gamut.simulate.geometry.dome_lattice_tile`)."""
        from gamut.simulate.geometry import dome_lattice_tile

        return dome_lattice_tile(self.dome, self.alpha, self.materials["dome"], self.materials["base"],
                                 layer_mm=self.layer_mm)


@dataclass(frozen=True, eq=False)
class PrintedPatch:
    """What a DLP table simulates: a pattern as the printer prints it on a planar patch.

    Attributes
    ----------
    family : str
    pattern : Pattern
        The wanted relief (angles in radians).
    printer : DLPPrinter
        The profile's printer with its lens.
    surface : HeightField
        The printed heights [um] (:func:`gamut.dlp.printed_surface`), ground noise included unless ``ground`` is False.
    material : Material
        The resin.
    ground : bool
        Whether the printer's ground noise is in :attr:`surface` (False only for an ideal-printer comparison).
    """

    family: str
    pattern: Pattern = field(repr=False)
    printer: DLPPrinter = field(repr=False)
    surface: HeightField = field(repr=False)
    material: Material = field(repr=False)
    ground: bool = True

    def tile(self) -> Tile:
        """Return the periodic tile the simulator traces (:func:`gamut.simulate.geometry.heightfield_tile`)."""
        from gamut.simulate.geometry import heightfield_tile

        return heightfield_tile(self.surface.heights_um, self.surface.spacing_um, self.material)


Geometry = DomeLattice | PrintedPatch


def _profile(profile: Any, printer: str) -> Profile:
    from gamut.profiles import Profile, load_profile

    prof = profile if isinstance(profile, Profile) else load_profile(profile)
    if prof.printer != printer:
        raise InvalidParameterError("profile", f"{prof.name} is a {prof.printer} profile, not a {printer} one")
    return prof


@dataclass(frozen=True, kw_only=True)
class DomeFamily(Family):
    """A PolyJet family: domes built for an NDF (``ndf``, of the axes ``ndf_axes``), tiled at density ``alpha``."""

    ndf: str
    ndf_axes: tuple[str, ...]

    @property
    def seed_axes(self) -> tuple[str, ...]:
        """The NDF's axes: one dome (and one seed) per NDF, shared by every density and base albedo."""
        return self.ndf_axes

    def geometry(  # type: ignore[override]
        self, params: Mapping[str, Any], profile: Any, seed: int = 0, *, facets: int | None = None,
        radius_mm: float | None = None, quantise: bool | None = None,
        cache: MutableMapping[Any, Dome] | None = None,
    ) -> DomeLattice:
        """Build the dome lattice of the point ``params`` with ``profile``'s materials.

        Parameters
        ----------
        params : mapping
            The family's axes (:meth:`Family.check`): the NDF's, ``alpha`` and, for a profile with a coloured
            base, optionally ``base_albedo``.
        profile : Profile or str
            A polyjet profile or its name or path (:func:`gamut.profiles.load_profile`).
        seed : int
            Seed of the dome's normals (a sweep's: :func:`workers.layout.dome_seed`).
        facets : int, optional
            Facets of the dome, 8 to 20000; default the profile's ``dome.facets`` (1000 if it has none).
        radius_mm : float, optional [mm]
            Footprint radius, > 0; default the profile's ``dome.radius_mm`` (2 mm if it has none).
        quantise : bool, optional
            Stair-step the simulated domes at the profile's layer thickness; default the profile's
            ``dome.quantise`` (False if it has none): stair-stepping is what the printer does by itself.
        cache : mutable mapping, optional
            Domes this method built before, keyed by everything that determines them (NDF, facets, radius,
            seed); one mapping for the tables of a sweep unit builds each NDF's dome once for all its densities.

        Raises
        ------
        InvalidParameterError
            Naming the field, before the dome is built.
        """
        from gamut.dome.build import build_dome, check_facets
        from gamut.ndf import make_ndf

        values = self.check(params)
        prof = _profile(profile, "polyjet")
        facets = prof.dome.get("facets", 1000) if facets is None else facets
        if isinstance(facets, bool) or not isinstance(facets, numbers.Integral):
            raise InvalidParameterError("facets", f"must be an integer, got {facets!r}")
        check_facets(int(facets))
        given = prof.dome.get("radius_mm", 2.0) if radius_mm is None else radius_mm
        radius = float(given) if isinstance(given, numbers.Real) and not isinstance(given, bool) else math.nan
        if not (math.isfinite(radius) and radius > 0.0):
            raise InvalidParameterError("radius_mm", f"must be > 0 mm, got {given!r}")
        quantise = bool(prof.dome.get("quantise", False)) if quantise is None else quantise
        if not isinstance(quantise, bool):
            raise InvalidParameterError("quantise", f"must be true or false, got {quantise!r}")
        albedo = values.get("base_albedo")
        materials = prof.materials(base_albedo=albedo)
        ndf_params = {k: values[k] for k in self.ndf_axes}
        ndf = make_ndf(self.ndf, **ndf_params)
        key = (self.ndf, tuple(ndf_params.items()), int(facets), radius, int(seed))
        dome = None if cache is None else cache.get(key)
        if dome is None:
            dome = build_dome(ndf, int(facets), radius, seed=int(seed))
            if cache is not None:
                cache[key] = dome
        return DomeLattice(
            family=self.name, ndf=ndf, dome=dome, alpha=values["alpha"], materials=materials,
            base_albedo=None if prof.base_albedo is None else float(prof.base_albedo if albedo is None else albedo),
            layer_mm=prof.layer_um / 1000.0 if quantise else None, facets=int(facets), seed=int(seed),
            profile=prof.reference, layer_um=prof.layer_um,
        )


def profile_printer(profile: Any = None, *, lens: str = "1x") -> DLPPrinter:
    """Return the :class:`~gamut.dlp.DLPPrinter` of a dlp profile with ``lens`` fitted: what sweeps simulate and recipes print.

    Parameters
    ----------
    profile : Profile or str, optional
        A dlp profile or its name or path (:func:`gamut.profiles.load_profile`); default ``dlp``.
    lens : str
        ``1x`` or ``2x``.

    Notes
    -----
    The profile's ``dlp`` section is read by :meth:`~gamut.dlp.DLPPrinter.from_profile`: a key it leaves out keeps
    the printer's default, the published model of Luongo et al. 2020 (ground noise included).
    """
    from gamut.dlp import DLPPrinter

    prof = _profile(profile or "dlp", "dlp")
    return DLPPrinter.from_profile(prof.dlp, lens=lens, name=prof.name)


@dataclass(frozen=True, kw_only=True)
class PatternFamily(Family):
    """A DLP family: a greyscale pattern (``pattern``), its parameters given by the axes (``pattern_params``)."""

    pattern: str
    pattern_params: tuple[tuple[str, str], ...]
    """(field, pattern parameter) pairs, axes and options; a field ``*_deg`` is given in degrees, taken in radians."""

    def make_pattern(self, params: Mapping[str, Any], printer: DLPPrinter) -> Pattern:
        """Return the pattern of the point ``params`` for ``printer`` (whose cure depth bounds the ridges' height).

        Raises
        ------
        InvalidParameterError
            Naming the family's field (``inclination_deg``, not the pattern's ``inclination``).
        """
        from gamut.dlp import make_pattern

        names = dict(self.pattern_params)
        kwargs = {names[k]: (math.radians(v) if k.endswith("_deg") else v) for k, v in self.check(params).items()}
        try:
            return make_pattern(self.pattern, tau_um=printer.tau_um, top=printer.reachable_fraction, **kwargs)
        except InvalidParameterError as exc:
            back = {p: f for f, p in self.pattern_params}
            raise InvalidParameterError(back.get(exc.name, exc.name), exc.message) from exc

    def geometry(  # type: ignore[override]
        self, params: Mapping[str, Any], profile: Any, seed: int = 0, *, lens: str | None = None,
        size_mm: tuple[float, float] = (2.0, 2.0), supersample: int = 1, ground: bool = True,
    ) -> PrintedPatch:
        """Print the point ``params`` on ``profile``'s printer over a planar patch.

        Parameters
        ----------
        params : mapping
            The family's axes and options (:meth:`Family.check`), angles in degrees.
        profile : Profile, str or DLPPrinter
            A dlp profile or its name or path (its printer with ``lens`` fitted, :func:`profile_printer`, and its
            resin); or a printer itself (then ``lens`` must be its own or None, and the resin is the shipped ``dlp``
            profile's, as :func:`gamut.simulate.dlp.simulate_dlp` takes by default).
        seed : int
            No effect (module notes).
        lens : str, optional
            ``1x`` (default) or ``2x``.
        size_mm : (float, float) [mm]
            The patch (x, y), rounded to whole pixels; at most the projector frame.
        supersample : int
            Height samples per pixel pitch, >= 1.
        ground : bool
            Include the printer's ground noise; False only for an ideal-printer comparison (never printable).

        Raises
        ------
        InvalidParameterError
            Naming the field: an out-of-range or unknown parameter, a pattern the printer cannot make
            (ridges taller than a full exposure cures: ``inclination_deg``), a patch off the frame (``size_mm``).
        """
        from gamut.dlp import DLPPrinter, printed_surface

        del seed  # the geometry has no random stream (module notes)
        self.check(params)
        if isinstance(profile, DLPPrinter):
            if lens not in (None, profile.lens):
                raise InvalidParameterError("lens", f"the printer given has the {profile.lens} lens, not {lens}")
            printer = profile
            material = _profile("dlp", "dlp").materials()["resin"]
        else:
            prof = _profile(profile or "dlp", "dlp")
            printer = DLPPrinter.from_profile(prof.dlp, lens=lens or "1x", name=prof.name)
            material = prof.materials()["resin"]
        pattern = self.make_pattern(params, printer)
        surface = printed_surface(pattern, printer, (size_mm[0], size_mm[1]), supersample=supersample, ground=ground)
        return PrintedPatch(family=self.name, pattern=pattern, printer=printer, surface=surface, material=material,
                            ground=bool(ground))


_OPEN = {"low_open": True}
FAMILIES: dict[str, DomeFamily | PatternFamily] = {
    f.name: f
    for f in (
        DomeFamily(name="polyjet_isotropic", printer="polyjet", anisotropic=False,
                   axes=(Axis("m", "1", 0.0, 1e5, log=True, **_OPEN), ALPHA), extra_axes=(BASE_ALBEDO,),
                   ndf="blinn-phong", ndf_axes=("m",)),
        DomeFamily(name="polyjet_anisotropic", printer="polyjet", anisotropic=True,
                   axes=(Axis("nu", "1", 0.0, 1e5, log=True), Axis("nv", "1", 0.0, 1e5, log=True), ALPHA),
                   extra_axes=(BASE_ALBEDO,), ndf="ashikhmin-shirley", ndf_axes=("nu", "nv")),
        PatternFamily(name="dlp_noise", printer="dlp", anisotropic=False,
                      axes=(Axis("A", "1", 0.0, 100.0), Axis("B", "1/mm", 0.0, 1e4, **_OPEN)),
                      pattern="noise", pattern_params=(("A", "amplitude"), ("B", "frequency"))),
        PatternFamily(name="dlp_sinusoid", printer="dlp", anisotropic=True,
                      axes=(Axis("lambda_u_um", "um", 0.0, 1e5, **_OPEN), Axis("lambda_v_um", "um", 0.0, 1e5, **_OPEN)),
                      options=(ORIENTATION,), pattern="sinusoid",
                      pattern_params=(("lambda_u_um", "lambda_u_um"), ("lambda_v_um", "lambda_v_um"),
                                      ("orientation_deg", "orientation"))),
        PatternFamily(name="dlp_ridges", printer="dlp", anisotropic=True,
                      axes=(Axis("pitch_um", "um", 0.0, 1e5, **_OPEN), Axis("inclination_deg", "degree", 0.0, 90.0)),
                      options=(ORIENTATION,), pattern="ridges",
                      pattern_params=(("pitch_um", "pitch_um"), ("inclination_deg", "inclination"),
                                      ("orientation_deg", "orientation"))),
    )
}
"""family name -> :class:`Family`, in the store's order."""


def get_family(name: str, printer: str | None = None) -> DomeFamily | PatternFamily:
    """Return the family ``name`` (of ``printer``, if given).

    Raises
    ------
    InvalidParameterError
        ``family`` for an unknown name or a family of another printer.
    """
    fam = FAMILIES.get(name)
    choices = [n for n, f in FAMILIES.items() if printer is None or f.printer == printer]
    if fam is None or (printer is not None and fam.printer != printer):
        kind = f"{printer} " if printer else ""
        raise InvalidParameterError("family", f"unknown {kind}family {name!r}; choose one of {', '.join(choices)}")
    return fam


def families_of(printer: Literal["polyjet", "dlp"] | str) -> tuple[str, ...]:
    """Names of the families of ``printer``, in the registry's order."""
    return tuple(n for n, f in FAMILIES.items() if f.printer == printer)


__all__ = [
    "ALPHA",
    "ALPHA_MAX",
    "BASE_ALBEDO",
    "FAMILIES",
    "NOT_SETTINGS",
    "ORIENTATION",
    "PRINTERS",
    "Axis",
    "DomeFamily",
    "DomeLattice",
    "Family",
    "Geometry",
    "PatternFamily",
    "PrintedPatch",
    "families_of",
    "get_family",
    "profile_printer",
]
