"""``POST /v1/svbrdf`` (a label map and per-label targets -> one print job) and ``/v1/jobs`` (the job's files).

The form is parsed by python-multipart through FastAPI's ``UploadFile`` and ``Form`` (files over 1 MB spool to
disk); the label map is decoded and the job built in worker threads, bounded per process (:mod:`api.svbrdf`).
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, UploadFile
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from api.deps import JobsDep, MatchingDep, RecipesDep
from api.downloads import Download
from api.errors import error_response, responses
from api.routers.match import match_out
from api.svbrdf import JobStore, SVJobOut, SVRegionOut, make_job, parse_request

router = APIRouter(tags=["svbrdf"])

_JOB_ERRORS = responses(404, 422, 503, _404="unknown target_id",
                        _503="the gamut store cannot be read, or other print jobs hold the job slot (with Retry-After)")
_FILE_ERRORS = responses(404, _404="unknown (or expired) job, or no such file")
_FILE_TYPES = ("model/stl", "image/png", "application/zip", "application/json")


@router.post("/v1/svbrdf", response_model=SVJobOut, operation_id="svbrdf", responses=_JOB_ERRORS)
async def post_svbrdf(
    labels: Annotated[UploadFile, File(description="the label map: a PNG, 1-bit or 8-bit greyscale, palette, RGB or "
                                                   "opaque RGBA, at most 2560 x 1600 pixels and 256 labels")],
    targets: Annotated[str, Form(description='JSON text {"<label>": target, ...}; an RGB colour may be keyed "#rrggbb"')],
    printer: Annotated[Literal["polyjet", "dlp"], Form()],
    size_mm: Annotated[str, Form(description='"x,y": the footprint the label map covers [mm]')],
    service: MatchingDep, recipes: RecipesDep, jobs: JobsDep,
) -> SVJobOut:
    """Match every label of a label map to its target and return one print job with a recipe per region."""
    query = await jobs.decode(parse_request, labels.file, labels.filename, targets, printer, size_mm)
    async with jobs.turn():
        job_id, job, found = await run_in_threadpool(make_job, query, service, recipes, jobs)
    gamut = service.gamut()
    regions = [SVRegionOut(label=label, target_key=query.keys[label], pixels=job.pixels[label],
                           match=match_out(m, gamut, rid)) for label, (m, rid) in found.items()]
    return SVJobOut(job_id=job_id, printer=job.printer, label_map=query.label_map, regions=regions, files=list(job.files))


@router.get("/v1/jobs/{job_id}/files/{name}", response_class=FileResponse, operation_id="job_file",
            responses={**_FILE_ERRORS, 200: {"content": {t: {} for t in _FILE_TYPES}, "description": "the file"}})
def get_job_file(job_id: str, name: str, jobs: JobsDep) -> FileResponse:
    """Download one file of a spatially varying job (PNG, layer archive, STL, JSON)."""
    return _job_file(job_id, name, jobs)


@router.head("/v1/jobs/{job_id}/files/{name}", response_class=FileResponse, operation_id="job_file_head",
             responses=_FILE_ERRORS)
def head_job_file(job_id: str, name: str, jobs: JobsDep) -> FileResponse:
    """Return the headers of a job file's download (type, length) without its body."""
    return _job_file(job_id, name, jobs)


def _job_file(job_id: str, name: str, jobs: JobStore) -> Download:
    """Return the job's file as a download; 404 also where newer jobs push the job out before the file is sent."""
    path, media_type = jobs.file(job_id, name)
    return Download(path, media_type=media_type, filename=name, missing=lambda: error_response(
        404, f"job {job_id} expired while its file was asked for: newer jobs took its place"))
