"""Spatially varying requests: a label map and per-label targets -> the best match per label and one print job.

``POST /v1/svbrdf`` takes a ``multipart/form-data`` body with the fields

==========  ==========================================================================
field       value
==========  ==========================================================================
labels      an 8-bit greyscale PNG; each pixel's value is its label (0..255)
targets     JSON text ``{"<label>": TargetObject, ...}`` (the targets of POST /v1/match)
printer     ``polyjet`` or ``dlp``
size_mm     ``"x,y"``: the footprint the label map covers [mm]
==========  ==========================================================================

For each label of the map the best match on that printer (log metric) is
found, its recipe issued (:class:`api.recipes.RecipeStore`, so
``GET /v1/recipes/{id}`` serves it too), and the recipes are laid into one
job (:func:`gamut.recipes.svbrdf.svbrdf_job`) whose files
``GET /v1/jobs/{job_id}/files/{name}`` serves. Jobs live under the recipe
store's folder, ``jobs/<job_id>/``, in memory for the process's lifetime.

Errors (422, naming the field): ``labels`` (missing, not a PNG, not 8-bit
greyscale), ``targets`` (not JSON, not an object), ``targets.<label>`` (a label
of the map without a target), ``targets.<label>.<field>`` (an invalid
target), ``printer``, ``size_mm``.
"""

from __future__ import annotations

import json
import logging
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, TypeAdapter, ValidationError

from api.errors import ApiError, field_path
from api.matching import MatchService, to_target
from api.recipes import MEDIA_TYPES, RecipeStore, recipe_options
from api.schemas import MatchOut, TargetSpec
from gamut.errors import InvalidParameterError
from gamut.io.png import PNGFormatError, decode_png
from gamut.match.gamut import Match
from gamut.recipes.svbrdf import SVJob, svbrdf_job

logger = logging.getLogger(__name__)

_TARGET = TypeAdapter(TargetSpec)
#: at most this many jobs are kept in memory (their files stay on disk until the recipe store is closed)
MAX_JOBS = 64


class SVRegionOut(BaseModel):
    """One region of a spatially varying job: its label, its pixels in the label map, and its best match."""

    label: int
    pixels: int = Field(description="pixels of the label map with this label")
    match: MatchOut


class SVJobOut(BaseModel):
    """A spatially varying print job."""

    job_id: str
    printer: Literal["polyjet", "dlp"]
    regions: list[SVRegionOut]
    files: list[str] = Field(description="names for GET /v1/jobs/{job_id}/files/{name}")


def form_parts(content_type: str, body: bytes) -> dict[str, tuple[str, bytes]]:
    """Return ``name -> (filename, data)`` of every part of a ``multipart/form-data`` body.

    (:mod:`api.multipart`; :func:`api.matching.upload_content` takes only the first file part.)

    Raises
    ------
    ApiError
        422 (field ``labels``) for a body that is not ``multipart/form-data`` with a boundary.
    """
    from api import multipart

    bound = multipart.boundary(content_type)
    if not multipart.is_multipart(content_type) or not bound:
        raise ApiError(422, "send multipart/form-data with the fields labels (PNG), targets (JSON), printer and size_mm",
                       field="labels")
    return {f["name"]: (f.get("filename", ""), data) for f, data in multipart.parts(body, bound) if "name" in f}


def _text(parts: dict[str, tuple[str, bytes]], name: str) -> str:
    if name not in parts:
        raise ApiError(422, f"the form field {name!r} is required", field=name)
    try:
        return parts[name][1].decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        raise ApiError(422, f"{name}: not UTF-8 text", field=name) from exc


@dataclass(frozen=True)
class SVRequest:
    """A parsed ``POST /v1/svbrdf``: the label map, a target per label, the printer and the footprint."""

    labels: np.ndarray
    targets: dict[int, Any]
    printer: str
    size_mm: tuple[float, float]


def parse_request(parts: dict[str, tuple[str, bytes]]) -> SVRequest:
    """Validate the form fields (module table); 422 naming the field at fault."""
    if "labels" not in parts:
        raise ApiError(422, "the form field 'labels' is required: an 8-bit greyscale PNG of labels", field="labels")
    try:
        labels = decode_png(parts["labels"][1]).values.astype(np.int64)
    except PNGFormatError as exc:
        raise ApiError(422, f"labels: {exc}", code="invalid_parameter", field="labels") from exc
    printer = _text(parts, "printer")
    if printer not in ("polyjet", "dlp"):
        raise ApiError(422, f"printer: must be polyjet or dlp, got {printer!r}", field="printer")
    try:
        size = tuple(float(v) for v in _text(parts, "size_mm").split(","))
    except ValueError:
        size = ()
    if len(size) != 2 or not all(np.isfinite(v) and v > 0.0 for v in size):
        raise ApiError(422, "size_mm: give two lengths > 0 in mm as \"x,y\"", field="size_mm")
    try:
        raw = json.loads(_text(parts, "targets"))
    except json.JSONDecodeError as exc:
        raise ApiError(422, f"targets: not valid JSON ({exc})", field="targets") from exc
    if not isinstance(raw, dict):
        raise ApiError(422, "targets: must be a JSON object {\"<label>\": target, ...}", field="targets")
    targets: dict[int, Any] = {}
    for label in np.unique(labels).tolist():
        if str(label) not in raw:
            raise ApiError(422, f"targets.{label}: label {label} is in the label map but has no target", field=f"targets.{label}")
        try:
            targets[label] = _TARGET.validate_python(raw[str(label)])
        except ValidationError as exc:
            first = exc.errors()[0]
            field = field_path(first["loc"], prefix=f"targets.{label}")
            given = first.get("input")
            if first.get("type") == "invalid_target" and isinstance(given, dict) and "model" in given:
                field = f"{field}.model"
            raise ApiError(422, f"{field}: {first['msg']}", field=field) from exc
    return SVRequest(labels, targets, printer, (size[0], size[1]))


class JobStore:
    """The spatially varying jobs of one app, their files under ``<recipes folder>/jobs/<job_id>/``."""

    def __init__(self, recipes: RecipeStore) -> None:
        self._recipes = recipes
        self._lock = threading.Lock()
        self._jobs: dict[str, dict[str, Path]] = {}

    def add(self, job: SVJob) -> str:
        """Write the job's files; return its new id."""
        job_id = f"j_{uuid.uuid4().hex}"
        paths = job.write_files(self._recipes.folder / "jobs" / job_id)
        with self._lock:
            self._jobs[job_id] = paths
            while len(self._jobs) > MAX_JOBS:
                self._jobs.pop(next(iter(self._jobs)))
        return job_id

    def file(self, job_id: str, name: str) -> tuple[Path, str]:
        """Return the path and media type of the job's file ``name``; 404 for an unknown job or file."""
        with self._lock:
            paths = self._jobs.get(job_id)
        folder = self._recipes.folder / "jobs" / job_id
        if paths is None and job_id.startswith("j_") and job_id[2:].isalnum() and folder.is_dir():
            paths = {p.name: p for p in sorted(folder.iterdir()) if p.is_file()}  # written by another worker
        if paths is None:
            raise ApiError(404, f"no job {job_id!r}: job ids come with the answers of POST /v1/svbrdf")
        if name not in paths:
            raise ApiError(404, f"job {job_id} has no file {name!r}; it has {', '.join(paths)}")
        return paths[name], MEDIA_TYPES.get(paths[name].suffix, "application/octet-stream")


def make_job(req: SVRequest, service: MatchService, recipes: RecipeStore,
             jobs: JobStore) -> tuple[str, SVJob, dict[int, tuple[Match, str]]]:
    """Match every label's target on the printer, issue the recipes, build and write the job.

    Returns
    -------
    job_id, job, label -> (match, recipe_id)
    """
    spec = service.spec()
    found: dict[int, tuple[Match, str]] = {}
    built = {}
    for label, target_spec in req.targets.items():
        try:
            target = to_target(target_spec, service.uploaded)
        except ApiError as exc:
            field = f"targets.{label}{(exc.field or 'target').removeprefix('target')}"
            message = exc.message.replace("target", field, 1) if exc.message.startswith("target") else exc.message
            raise ApiError(exc.status, message, code=exc.code, field=field) from exc
        (best,) = service.match(target, req.printer, 1, "log")
        options = recipe_options(best.printer, best.family, best.params, spec)
        recipe_id = recipes.issue(best.printer, best.family, best.params, options)
        found[label] = (best, recipe_id)
        built[label] = recipes.recipe(recipe_id)
    try:
        job = svbrdf_job(req.labels, built, size_mm=req.size_mm, printer=req.printer)
    except InvalidParameterError as exc:
        field = exc.name if exc.name in ("size_mm", "labels") else f"targets.{exc.name.removeprefix('recipes.')}"
        raise ApiError(422, f"{field}: {exc.message}", code="invalid_parameter", field=field) from exc
    job_id = jobs.add(job)
    logger.info("svbrdf job %s: %s, %d regions", job_id, req.printer, len(found))
    return job_id, job, found


__all__ = ["JobStore", "SVJobOut", "SVRegionOut", "SVRequest", "form_parts", "make_job", "parse_request"]
