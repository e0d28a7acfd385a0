"""Request and response models of the matching, target and recipe endpoints (pydantic).

A match request's ``target`` is one of (a union tagged by ``model``; an
uploaded file is referred to by ``target_id`` instead):

=====================  ======================================================================  ==================
``model``              fields (dimensionless unless noted)                                      library target
=====================  ======================================================================  ==================
``blinn-phong``        ``kd``, ``ks`` in [0, 1], ``m`` in [1, 1e5]                              BlinnPhongTarget
``ashikhmin-shirley``  ``kd``, ``ks``, ``nu``, ``nv`` in [1, 1e5]                               AshikhminShirley...
``ggx``, ``beckmann``  ``kd``, ``ks``, and ``alpha`` or both ``alpha_u``, ``alpha_v`` in        MicrofacetTarget
                       [0.002, 1]
``tabulated``          ``samples``: ``[{"wi": [x, y, z], "wo": [x, y, z], "value": f}]``,       TabulatedTarget
                       at most 50,000, ``f`` [1/sr] in [0, 1e5], directions in the local
                       frame (DESIGN section 3), finite
(none)                 ``target_id`` from ``POST /v1/targets``                                  FunctionTarget
=====================  ======================================================================  ==================

Ranges checked here are the library's; what depends on several fields
(energy: ``kd + ks a(m) <= 1``...) is checked by the library and answered
422 naming the field as well.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, StrictBool, Tag

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Exponent = Annotated[float, Field(ge=1.0, le=1.0e5, allow_inf_nan=False)]
Roughness = Annotated[float, Field(ge=0.002, le=1.0, allow_inf_nan=False)]
Vector3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3, description="[x, y, z], local frame")]

#: most samples a tabulated target may carry: twice the bins of a 64 x 64 grid at 6 incidences (a denser
#: measurement is a file for POST /v1/targets); the bound keeps one request's parse under about 0.1 s of CPU
MAX_SAMPLES = 50_000
#: largest BRDF value a tabulated sample may give [1/sr] (a Blinn-Phong lobe of exponent 1e5, the largest accepted,
#: peaks near (m + 8) / (8 pi) = 4e3; measured materials stay far below)
MAX_BRDF_VALUE = 1.0e5


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


#: the lobe's Fresnel factor (:mod:`gamut.match.targets`): ``none`` (ks constant) or ``schlick`` (ks at normal incidence)
FresnelField = Annotated[Literal["none", "schlick"], Field(
    description="the lobe's Fresnel factor: 'none' (ks a constant reflectance) or 'schlick' (ks the reflectance at "
                "normal incidence, rising towards grazing as a plastic's or resin's does)")]


class BlinnPhongSpec(_Strict):
    """Lambert plus an energy-normalised Blinn-Phong lobe."""

    model: Literal["blinn-phong"]
    kd: Fraction = Field(description="diffuse albedo")
    ks: Fraction = Field(description="specular weight; kd + ks a(m) <= 1")
    m: Exponent = Field(description="Blinn-Phong exponent")
    fresnel: FresnelField = "none"


class AshikhminShirleySpec(_Strict):
    """Lambert plus an Ashikhmin-Shirley anisotropic lobe (u = +x)."""

    model: Literal["ashikhmin-shirley"]
    kd: Fraction
    ks: Fraction = Field(description="specular weight; kd + ks <= 1")
    nu: Exponent = Field(description="exponent along u (+x)")
    nv: Exponent = Field(description="exponent along v (+y)")
    fresnel: FresnelField = "none"


class MicrofacetSpec(_Strict):
    """Lambert plus a GGX or Beckmann microfacet lobe: ``alpha`` (isotropic) or ``alpha_u`` and ``alpha_v``."""

    model: Literal["ggx", "beckmann"]
    kd: Fraction
    ks: Fraction = Field(description="specular weight; kd + ks <= 1")
    alpha: Roughness | None = Field(None, description="isotropic roughness")
    alpha_u: Roughness | None = Field(None, description="roughness along u (+x)")
    alpha_v: Roughness | None = Field(None, description="roughness along v (+y)")
    fresnel: FresnelField = "none"


class Sample(_Strict):
    """One measured value ``f(wi, wo)``."""

    wi: Vector3 = Field(description="incident direction (toward the light)")
    wo: Vector3 = Field(description="exit direction (toward the viewer)")
    value: float = Field(ge=0.0, le=MAX_BRDF_VALUE, allow_inf_nan=False, description="BRDF value [1/sr], in [0, 1e5]")


class TabulatedSpec(_Strict):
    """A BRDF known at scattered samples, binned onto the gamut's grid (bins without a sample are not compared)."""

    model: Literal["tabulated"]
    samples: list[Sample] = Field(min_length=1, max_length=MAX_SAMPLES)
    isotropic: bool = Field(False, description="match incidences by polar angle only")
    wi_tolerance_deg: float = Field(2.0, gt=0.0, le=30.0, description="a sample's wi is within this of a grid incidence [deg]")


class UploadedSpec(_Strict):
    """A file uploaded with ``POST /v1/targets``."""

    target_id: str = Field(min_length=1, max_length=100)


def _target_tag(value: Any) -> str | None:
    if isinstance(value, dict):
        if "model" in value:
            return str(value["model"])
        return "uploaded" if "target_id" in value else None
    if isinstance(value, BaseModel):
        return "uploaded" if isinstance(value, UploadedSpec) else str(getattr(value, "model", ""))
    return None


TargetSpec = Annotated[
    Annotated[BlinnPhongSpec, Tag("blinn-phong")]
    | Annotated[AshikhminShirleySpec, Tag("ashikhmin-shirley")]
    | Annotated[MicrofacetSpec, Tag("ggx")]
    | Annotated[MicrofacetSpec, Tag("beckmann")]
    | Annotated[TabulatedSpec, Tag("tabulated")]
    | Annotated[UploadedSpec, Tag("uploaded")],
    Discriminator(_target_tag, custom_error_type="invalid_target",
                  custom_error_message="needs a model (blinn-phong, ashikhmin-shirley, ggx, beckmann, tabulated) or a "
                                       "target_id from POST /v1/targets"),
]


class MatchRequest(_Strict):
    """A query: the ``k`` printable settings nearest a target."""

    target: TargetSpec
    printer: Literal["polyjet", "dlp", "any"] = "any"
    k: int = Field(5, ge=1, le=50, description="results wanted")
    metric: Literal["log", "cuberoot"] = Field("log", description="distance (gamut.match.metrics)")
    predicted: StrictBool = Field(True, description="include each match's predicted table (n_wi x n_wo values: on a 64 x 64 "
                                              "grid at 16 incidences about 0.6 MB of JSON a match); false: the "
                                              "settings, errors and recipe ids alone")


class Predicted(BaseModel):
    """A match's predicted BRDF: bin averages on the gamut's grid."""

    wi: list[list[float]] = Field(description="incident directions (n_wi, 3), local frame")
    wo: list[list[float]] = Field(description="exit bin centres (n_wo, 3)")
    wo_solid_angle: list[float] = Field(description="solid angle of each exit bin [sr]")
    brdf: list[list[float]] = Field(description="cosine-weighted bin averages (n_wi, n_wo) [1/sr]")


class MatchOut(BaseModel):
    """One printable setting near the target."""

    rank: int
    printer: str
    family: str
    profile: str
    params: dict[str, float] = Field(description="sweep axis values, every one a print setting (DESIGN section 7 names); "
                                                 "alpha and base_albedo solved continuously")
    error: float = Field(description="distance to the target, in the unit of the metric")
    metric: str
    recipe_id: str = Field(description="GET /v1/recipes/{recipe_id}")
    predicted: Predicted | None = Field(None, description="absent when the request set predicted to false")
    limits: list[str] = Field(description="why the match is not closer; empty when nothing limits it")


class MatchResponse(BaseModel):
    """The matches, best first."""

    matches: list[MatchOut]


class UploadedTarget(BaseModel):
    """A target file the service has read."""

    target_id: str
    format: Literal["merl", "rgl"]
    name: str = Field(description="the material's name (file stem or description)")
    missing_fraction: float = Field(description="fraction of the file's cells without data (MERL), filled as described "
                                                "in POST /v1/targets")


class FamilyInfo(BaseModel):
    """A family of a printer in the gamut."""

    family: str
    profile: str
    axes: list[str]


class PrinterInfo(BaseModel):
    """A printer in the gamut, with its profiles and families."""

    printer: str
    profiles: list[str]
    families: list[FamilyInfo]


class MaterialProvenance(BaseModel):
    """Whether a profile's material is measured, and where its numbers come from."""

    measured: bool = Field(description="true: fitted to a lab's measurements; false: illustrative or chosen")
    source: str | None = Field(description="where the numbers come from (a measured file and its sha256, a fit, a default)")


class ProfileProvenance(BaseModel):
    """A printer profile the gamut was simulated with, and the provenance of its numbers."""

    name: str
    printer: str
    reference: str = Field(description="how the sweep named it: a shipped profile's name, or <path>@sha256:<content hash>")
    content_hash: str | None = Field(description="SHA-256 of the profile's canonical JSON (null: recorded before hashes)")
    measured: bool = Field(description="whether all of its material numbers are measured")
    materials: dict[str, MaterialProvenance] = Field(description="per material (base, dome, resin...)")
    source: str | None = Field(description="where the profile comes from (a file's path, or the package)")
    recorded_in: Literal["catalog", "profile"] = Field(
        description="catalog: as the sweep recorded it; profile: read from the profile itself (the catalog does not know "
                    "the sweep)")


class PrintersResponse(BaseModel):
    """The printers of the gamut, and the profiles it was simulated with."""

    printers: list[PrinterInfo]
    profiles: list[ProfileProvenance] = Field(default_factory=list, description="one per printer whose profile is known")


class HealthV1(BaseModel):
    """Liveness and the gamut the service matches against."""

    status: Literal["ok", "degraded"] = Field(description="`ok`, or `degraded` when the gamut store cannot be read")
    version: str
    gamut: dict[str, Any] | None = Field(description="Gamut.summary() (GET /v1/gamut), or null without a readable store "
                                                     "or without the API key where one is required")
    reason: str | None = Field(None, description="why the store cannot be read (null without the API key)")


class RecipeOut(BaseModel):
    """A recipe's ``to_dict()`` with the names of its files (``GET /v1/recipes/{id}/files/{name}``)."""

    model_config = ConfigDict(extra="allow")

    recipe_id: str
    files: list[str]


# -- health and sweeps ------------------------------------------------------------------------


class Health(BaseModel):
    """Liveness of the service and reachability of its catalog."""

    status: Literal["ok", "unavailable"] = Field(description="`ok`, or `unavailable` when the catalog cannot be reached")
    version: str = Field(description="gamut's version")
    db: Literal["ok", "catalog unreachable"] = Field(description="`ok` or `catalog unreachable` (the service log says why)")


class SweepTimings(BaseModel):
    """When a sweep ran and how much compute its done shards took."""

    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    elapsed_s: float | None = Field(description="wall time since the start (to the end if finished) [s]")
    shard_seconds: float = Field(description="summed compute time of the done shards [s]")
    mean_shard_seconds: float | None = Field(description="mean compute time per done shard [s]")


class SweepSummary(BaseModel):
    """A sweep and its progress."""

    id: int
    name: str
    status: str = Field(description="pending, running, completed, failed or interrupted")
    profiles: list[str]
    counts: dict[str, int] = Field(description="shards per status (pending, running, done, failed)")
    total_shards: int
    tables: int = Field(description="BRDF tables over all shards")
    tables_done: int = Field(description="BRDF tables in done shards")
    fraction_done: float = Field(description="tables_done / tables (0 without tables)")
    error: str | None
    timings: SweepTimings


class FailedShard(BaseModel):
    """A shard whose last attempt failed."""

    family: str
    index: int
    attempts: int
    error: str | None
    worker: str | None
    finished_at: datetime | None


class SweepProgress(SweepSummary):
    """A sweep with its spec, its driver and its failed shards."""

    spec: dict[str, Any]
    spec_hash: str
    seed: int
    store_url: str
    driver: str | None = Field(description="host:pid of the driver that ran it last")
    failed: list[FailedShard]
