"""``POST /v1/svbrdf`` (a label map and per-label targets -> one print job) and ``/v1/jobs`` (the job's files)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from api.deps import JobsDep, MatchingDep, RecipesDep
from api.routers.common import ERRORS
from api.routers.match import match_out
from api.svbrdf import SVJobOut, SVRegionOut, form_parts, make_job, parse_request

router = APIRouter(tags=["svbrdf"])

_FORM = {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
    "type": "object", "required": ["labels", "targets", "printer", "size_mm"],
    "properties": {"labels": {"type": "string", "format": "binary"}, "targets": {"type": "string"},
                   "printer": {"type": "string", "enum": ["polyjet", "dlp"]}, "size_mm": {"type": "string"}}}}}}}


@router.post("/v1/svbrdf", response_model=SVJobOut, responses={**ERRORS, 404: {"description": "unknown target_id"}},
             openapi_extra=_FORM)
async def post_svbrdf(request: Request, service: MatchingDep, recipes: RecipesDep, jobs: JobsDep) -> SVJobOut:
    """Match every label of a label map to its target and return one print job with a recipe per region."""
    parts = form_parts(request.headers.get("content-type", ""), await request.body())
    query = parse_request(parts)
    job_id, job, found = await run_in_threadpool(make_job, query, service, recipes, jobs)
    gamut = service.gamut()
    regions = [SVRegionOut(label=label, pixels=job.pixels[label], match=match_out(m, gamut, rid))
               for label, (m, rid) in found.items()]
    return SVJobOut(job_id=job_id, printer=job.printer, regions=regions, files=list(job.files))


@router.get("/v1/jobs/{job_id}/files/{name}", response_class=FileResponse,
            responses={404: {"description": "unknown job or file"}})
def get_job_file(job_id: str, name: str, jobs: JobsDep) -> FileResponse:
    """Download one file of a spatially varying job (PNG, layer archive, STL, JSON)."""
    path, media_type = jobs.file(job_id, name)
    return FileResponse(path, media_type=media_type, filename=name)


@router.head("/v1/jobs/{job_id}/files/{name}", response_class=FileResponse,
             responses={404: {"description": "unknown job or file"}})
def head_job_file(job_id: str, name: str, jobs: JobsDep) -> FileResponse:
    """Return the headers of a job file's download (type, length) without its body."""
    path, media_type = jobs.file(job_id, name)
    return FileResponse(path, media_type=media_type, filename=name)
