"""Spatially varying requests: a label map and per-label targets -> the best match per label and one print job.

``POST /v1/svbrdf`` takes a ``multipart/form-data`` body (parsed by python-multipart through FastAPI's ``UploadFile``
and ``Form``) with the fields

==========  ==========================================================================
field       value
==========  ==========================================================================
labels      a PNG label map (:func:`gamut.io.png.read_label_map`): 1-bit or 8-bit
            greyscale (label = value), palette (label = index), RGB or opaque RGBA
            (label = the colour ``0xRRGGBB``); at most 2560 x 1600 pixels and
            256 distinct labels
targets     JSON text ``{"<label>": TargetObject, ...}`` (the targets of POST /v1/match);
            a label is keyed by its decimal number, an RGB colour also by ``"#rrggbb"``;
            at most 1 MiB (Starlette's part limit)
printer     ``polyjet`` or ``dlp``
size_mm     ``"x,y"``: the footprint the label map covers [mm], within the printer's
            build area (:func:`gamut.recipes.svbrdf.footprint_limit_mm`)
==========  ==========================================================================

For each label of the map the best match on that printer (log metric) is
found, its recipe issued (:class:`api.recipes.RecipeStore`, so
``GET /v1/recipes/{id}`` serves it too), and the recipes are laid into one
job (:func:`gamut.recipes.svbrdf.svbrdf_job`, which bounds its size) whose files
``GET /v1/jobs/{job_id}/files/{name}`` serves.

Cost per request. The cheap checks come first (``size_mm`` against the build
area, the targets' JSON); the label map is then decoded in a worker thread, at
most :data:`DECODE_CONCURRENCY` at once per process; the job (matches, recipes,
files) is built in a worker thread, at most :data:`JOB_CONCURRENCY` at once per
process. A request that finds the job slot taken waits at most
:data:`JOB_WAIT_S` seconds, and at most :data:`MAX_WAITING` wait: beyond that it
is answered 503 with ``Retry-After``. No part of it runs on the event loop, so a
slow job delays no other route.

Job files live under the recipes folder, ``jobs/<job_id>/`` (shared by the
service's worker processes), published whole (written beside, then renamed).
The folder is bounded: after each new job the oldest jobs are deleted beyond
:data:`MAX_JOBS` jobs or :data:`MAX_JOB_BYTES` bytes (the newest is always
kept; a PolyJet job is at most about 50 MB, a DLP job a few MB), so a job id
answers 404 once :data:`MAX_JOBS` newer jobs were made.

Errors (422, naming the field): ``labels`` (missing, not a PNG, damaged, too
many pixels, a mode other than the above, more than 256 labels), ``targets``
(not JSON, not an object), ``targets.<key>`` (a label of the map without a
target), ``targets.<key>.<field>`` (an invalid target), ``printer``,
``size_mm`` (not two lengths > 0, larger than the build area, or a PolyJet job
of more than 1,000,000 triangles); 503 when the job slot stays taken.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import threading
import time
import uuid
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Literal, TypeVar

import anyio
import anyio.to_thread
import numpy as np
from pydantic import BaseModel, Field, TypeAdapter, ValidationError

from api.errors import ApiError, field_path
from api.matching import MatchService, to_target
from api.recipes import MEDIA_TYPES, RecipeStore, recipe_options
from api.schemas import MatchOut, TargetSpec
from gamut.errors import InvalidParameterError
from gamut.io.png import PNGFormatError, read_label_map
from gamut.match.gamut import Match
from gamut.recipes.svbrdf import MAX_LABELS, SVJob, check_footprint, svbrdf_job

logger = logging.getLogger(__name__)

_TARGET = TypeAdapter(TargetSpec)
_T = TypeVar("_T")

#: jobs kept in the jobs folder (the oldest beyond are deleted)
MAX_JOBS = 64
#: bytes of job files kept in the jobs folder [bytes] (the oldest jobs beyond are deleted; the newest is always kept)
MAX_JOB_BYTES = 1 << 30
#: jobs built at once per process
JOB_CONCURRENCY = 1
#: requests that may wait for the job slot at once per process (more are answered 503 at once)
MAX_WAITING = 4
#: the longest a request waits for the job slot before it is answered 503 [s]
JOB_WAIT_S = 30.0
#: label maps decoded at once per process (each holds up to about 100 MB while decoded)
DECODE_CONCURRENCY = 2

_JOB_ID = re.compile(r"j_[0-9a-f]{32}")


class SVRegionOut(BaseModel):
    """One region of a spatially varying job: its label, its pixels in the label map, and its best match."""

    label: int = Field(description="the label (grey value, palette index, or RGB colour 0xRRGGBB)")
    target_key: str = Field(description="the key of its target in the request's targets")
    pixels: int = Field(description="pixels of the label map with this label")
    match: MatchOut


class LabelMapOut(BaseModel):
    """The label map as read: its file name, mode and size."""

    filename: str | None
    mode: Literal["1", "L", "P", "RGB", "RGBA"]
    width: int
    height: int


class SVJobOut(BaseModel):
    """A spatially varying print job."""

    job_id: str
    printer: Literal["polyjet", "dlp"]
    label_map: LabelMapOut
    regions: list[SVRegionOut]
    files: list[str] = Field(description="names for GET /v1/jobs/{job_id}/files/{name}")


@dataclass(frozen=True)
class SVRequest:
    """A parsed ``POST /v1/svbrdf``: the label map, a target per label (and its key), the printer and the footprint."""

    labels: np.ndarray
    targets: dict[int, Any]
    keys: dict[int, str]
    printer: str
    size_mm: tuple[float, float]
    label_map: LabelMapOut


def parse_size(text: str, printer: str) -> tuple[float, float]:
    """Return ``size_mm`` from ``"x,y"``; 422 (``size_mm``) unless two lengths > 0 within the printer's build area."""
    try:
        size = tuple(float(v) for v in text.split(","))
    except ValueError:
        size = ()
    if len(size) != 2 or not all(np.isfinite(v) and v > 0.0 for v in size):
        raise ApiError(422, "size_mm: give two lengths > 0 in mm as \"x,y\"", field="size_mm")
    try:
        check_footprint(printer, (size[0], size[1]))
    except InvalidParameterError as exc:
        raise ApiError(422, f"size_mm: {exc.message}", code="invalid_parameter", field="size_mm") from exc
    return size[0], size[1]


def _keys(label: int, mode: str) -> tuple[str, ...]:
    """Return the targets keys of a label: its decimal number, and for an RGB map its colour ``#rrggbb``."""
    return (str(label), f"#{label:06x}") if mode in ("RGB", "RGBA") else (str(label),)


def parse_request(labels: BinaryIO, filename: str | None, targets: str, printer: str, size_mm: str) -> SVRequest:
    """Validate the form fields (module table), the cheap ones first; 422 naming the field at fault.

    Decodes the label map: call it in a worker thread.
    """
    size = parse_size(size_mm, printer)
    try:
        raw = json.loads(targets)
    except json.JSONDecodeError as exc:
        raise ApiError(422, f"targets: not valid JSON ({exc})", field="targets") from exc
    if not isinstance(raw, dict):
        raise ApiError(422, "targets: must be a JSON object {\"<label>\": target, ...}", field="targets")
    try:
        label_map = read_label_map(labels)
    except PNGFormatError as exc:
        raise ApiError(422, f"labels: {exc}", code="invalid_parameter", field="labels") from exc
    present = np.unique(label_map.labels).tolist()
    if len(present) > MAX_LABELS:
        raise ApiError(422, f"labels: the map has {len(present)} distinct labels; a job takes at most {MAX_LABELS}",
                       code="invalid_parameter", field="labels")
    given = {str(k).lower(): v for k, v in raw.items()}
    found: dict[int, Any] = {}
    keys: dict[int, str] = {}
    for label in present:
        names = _keys(label, label_map.mode)
        key = next((k for k in names if k in given), None)
        if key is None:
            raise ApiError(422, f"targets.{names[-1]}: label {' = '.join(names)} is in the label map but has no target",
                           field=f"targets.{names[-1]}")
        try:
            found[label] = _TARGET.validate_python(given[key])
        except ValidationError as exc:
            first = exc.errors()[0]
            field = field_path(first["loc"], prefix=f"targets.{key}")
            value = first.get("input")
            if first.get("type") == "invalid_target" and isinstance(value, dict) and "model" in value:
                field = f"{field}.model"
            raise ApiError(422, f"{field}: {first['msg']}", field=field) from exc
        keys[label] = key
    height, width = label_map.labels.shape
    out = LabelMapOut(filename=filename, mode=label_map.mode, width=width, height=height)  # type: ignore[arg-type]
    return SVRequest(label_map.labels, found, keys, printer, size, out)


class JobStore:
    """The spatially varying jobs of one app, their files under ``<recipes folder>/jobs/<job_id>/`` (module notes).

    Parameters
    ----------
    recipes : RecipeStore
        Whose folder holds the jobs.
    max_jobs, max_bytes : int
        The jobs folder's bounds: jobs, and bytes of job files [bytes].
    concurrency, max_waiting : int
        Jobs built at once, and requests that may wait for a turn.
    wait_s : float [s]
        The longest a request waits for its turn.
    decode_concurrency : int
        Label maps decoded at once.
    """

    def __init__(self, recipes: RecipeStore, *, max_jobs: int = MAX_JOBS, max_bytes: int = MAX_JOB_BYTES,
                 concurrency: int = JOB_CONCURRENCY, max_waiting: int = MAX_WAITING, wait_s: float = JOB_WAIT_S,
                 decode_concurrency: int = DECODE_CONCURRENCY) -> None:
        self._recipes = recipes
        self.max_jobs = max_jobs
        self.max_bytes = max_bytes
        self.wait_s = wait_s
        self.max_waiting = max_waiting
        self._sizes = (concurrency, decode_concurrency)
        self._limiters: tuple[anyio.CapacityLimiter, anyio.CapacityLimiter] | None = None
        self._prune_lock = threading.Lock()

    @property
    def folder(self) -> Path:
        """The jobs folder."""
        return self._recipes.folder / "jobs"

    def _limiter(self, which: int) -> anyio.CapacityLimiter:
        if self._limiters is None:  # made on the app's event loop, at its first request
            self._limiters = (anyio.CapacityLimiter(self._sizes[0]), anyio.CapacityLimiter(self._sizes[1]))
        return self._limiters[which]

    @property
    def building(self) -> int:
        """Jobs being built now (holding the job slot)."""
        return 0 if self._limiters is None else int(self._limiters[0].borrowed_tokens)

    async def decode(self, fn: Callable[..., _T], *args: Any) -> _T:
        """Run ``fn(*args)`` in a worker thread, at most ``decode_concurrency`` at once."""
        return await anyio.to_thread.run_sync(fn, *args, limiter=self._limiter(1))

    @asynccontextmanager
    async def turn(self) -> AsyncIterator[None]:
        """Hold the job slot; 503 with ``Retry-After`` when too many wait, or the wait passes ``wait_s``."""
        limiter = self._limiter(0)
        busy = ApiError(503, "the service is building other print jobs; retry later", headers={"Retry-After": "10"})
        if limiter.available_tokens < 1 and limiter.statistics().tasks_waiting >= self.max_waiting:
            raise busy
        try:
            with anyio.fail_after(self.wait_s):
                await limiter.acquire()
        except TimeoutError:
            raise busy from None
        try:
            yield
        finally:
            limiter.release()

    def add(self, job: SVJob) -> str:
        """Write the job's files, publish them whole, prune the folder (module notes); return the new job's id."""
        job_id = f"j_{uuid.uuid4().hex}"
        scratch = self.folder / f".{job_id}"
        try:
            job.write_files(scratch)
            os.replace(scratch, self.folder / job_id)
        except BaseException:
            shutil.rmtree(scratch, ignore_errors=True)
            raise
        self.prune(keep=job_id)
        return job_id

    def prune(self, keep: str | None = None) -> list[str]:
        """Delete the oldest jobs beyond ``max_jobs`` or ``max_bytes`` (never ``keep``); return the ids deleted.

        Unfinished job folders (``.j_*``) older than an hour, left by a process that died writing them, go too.
        """
        deleted = []
        with self._prune_lock:
            jobs = []
            for entry in os.scandir(self.folder):
                if entry.name.startswith(".j_") and time.time() - entry.stat().st_mtime > 3600.0:
                    shutil.rmtree(entry.path, ignore_errors=True)
                elif _JOB_ID.fullmatch(entry.name):
                    try:
                        size = sum(f.stat().st_size for f in os.scandir(entry.path))
                        jobs.append((entry.stat().st_mtime, entry.name, size))
                    except FileNotFoundError:  # deleted by another worker meanwhile
                        continue
            jobs.sort(reverse=True)  # newest first
            count, total = 0, 0
            for _mtime, name, size in jobs:
                count, total = count + 1, total + size
                if name != keep and (count > self.max_jobs or total > self.max_bytes):
                    shutil.rmtree(self.folder / name, ignore_errors=True)
                    deleted.append(name)
        if deleted:
            logger.info("svbrdf jobs: deleted %d old jobs (%s)", len(deleted), ", ".join(deleted))
        return deleted

    def file(self, job_id: str, name: str) -> tuple[Path, str]:
        """Return the path and media type of the job's file ``name``; 404 for an unknown (or deleted) job or file."""
        folder = self.folder / job_id
        try:
            names = sorted(p.name for p in folder.iterdir() if p.is_file()) if _JOB_ID.fullmatch(job_id) else None
        except (FileNotFoundError, NotADirectoryError):  # never made, or pushed out (by another worker, too) meanwhile
            names = None
        if names is None:
            raise ApiError(404, f"no job {job_id!r}: job ids come with the answers of POST /v1/svbrdf, and the "
                                f"{self.max_jobs} newest jobs are kept")
        if name not in names:
            raise ApiError(404, f"job {job_id} has no file {name!r}; it has {', '.join(names)}")
        path = folder / name
        return path, MEDIA_TYPES.get(path.suffix, "application/octet-stream")


def make_job(req: SVRequest, service: MatchService, recipes: RecipeStore,
             jobs: JobStore) -> tuple[str, SVJob, dict[int, tuple[Match, str]]]:
    """Match every label's target on the printer, issue the recipes, build and write the job (a worker thread).

    Returns
    -------
    job_id, job, label -> (match, recipe_id)
    """
    spec = service.spec()
    found: dict[int, tuple[Match, str]] = {}
    built = {}
    for label, target_spec in req.targets.items():
        key = req.keys[label]
        try:
            target = to_target(target_spec, service.uploaded)
        except ApiError as exc:
            field = f"targets.{key}{(exc.field or 'target').removeprefix('target')}"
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
        if exc.name in ("size_mm", "labels"):
            field = exc.name
        else:
            name = exc.name.removeprefix("recipes.")
            field = f"targets.{req.keys.get(int(name), name) if name.isdigit() else name}"
        raise ApiError(422, f"{field}: {exc.message}", code="invalid_parameter", field=field) from exc
    job_id = jobs.add(job)
    logger.info("svbrdf job %s: %s, %d regions", job_id, req.printer, len(found))
    return job_id, job, found


__all__ = ["JobStore", "LabelMapOut", "SVJobOut", "SVRegionOut", "SVRequest", "make_job", "parse_request", "parse_size"]
