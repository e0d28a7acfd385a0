"""Sweeps started over HTTP: ``POST /v1/sweeps`` validates a spec and runs it in a background thread of the API process.

The request names a shipped preset (``{"preset": "small"}``) or gives a spec
(``{"spec": {...}}``, the fields of :mod:`workers.spec`), optionally the store
to write (default ``<name>.zarr`` next to the service's ``settings.store``)
and the workers of the embedded cluster. The spec is validated first (422
naming ``spec.<field>``, from :class:`workers.spec.SpecError`), the store
must be new (409 with the reason), then :func:`workers.driver.run_sweep` runs
in a daemon thread on the embedded ``LocalCluster`` (or the scheduler at
``DASK_SCHEDULER_ADDRESS``), recording into the service's catalog
(``settings.db_url``). The answer (202) comes once the sweep is recorded, with
its id; ``GET /v1/sweeps/{id}`` follows it.

The store is a path or URL the service itself writes to: behind the deployed
service's API key, a client that may start sweeps may choose where they go.
"""

from __future__ import annotations

import logging
import posixpath
import threading
import time

from pydantic import BaseModel, ConfigDict, Field

from api.errors import ApiError
from api.settings import Settings
from workers.spec import SpecError, SweepSpec, load_preset, parse_spec
from workers.store import StoreError, check_new_store, store_attrs

logger = logging.getLogger(__name__)

#: how long a request waits for the background thread to record the sweep [s]
RECORD_TIMEOUT_S = 60.0


class SweepRequest(BaseModel):
    """A sweep to start: a preset or a spec, and optionally its store and the embedded cluster's workers."""

    model_config = ConfigDict(extra="forbid")

    preset: str | None = Field(None, description="a shipped preset (workers/presets), e.g. `small`")
    spec: dict[str, object] | None = Field(None, description="a sweep spec (the fields of workers.spec)")
    store: str | None = Field(None, description="the new store to write; default `<name>.zarr` next to the service's store")
    workers: int | None = Field(None, ge=1, le=256, description="workers of the embedded LocalCluster (default: one per core)")


class SweepStarted(BaseModel):
    """A sweep started in the background."""

    sweep_id: int
    status_url: str = Field(description="`/v1/sweeps/<id>`: its progress")
    store: str


def request_spec(req: SweepRequest) -> SweepSpec:
    """Return the validated spec of a request; 422 naming ``preset`` or ``spec.<field>``."""
    if (req.preset is None) == (req.spec is None):
        raise ApiError(422, "give either 'preset' (e.g. \"small\") or 'spec', not both or neither", field="preset")
    try:
        if req.preset is not None:
            return load_preset(req.preset)
        return parse_spec(req.spec)
    except SpecError as exc:
        field = "preset" if req.preset is not None else f"spec.{exc.name}" if exc.name != "spec" else "spec"
        raise ApiError(422, f"{field}: {exc.message}", code="invalid_parameter", field=field) from exc


def default_store(settings: Settings, spec: SweepSpec) -> str:
    """Return ``<spec name>.zarr`` next to ``settings.store`` (a path or URL)."""
    return posixpath.join(posixpath.dirname(settings.store.rstrip("/")), f"{spec.name}.zarr")


def _recorded_id(store: str) -> int | None:
    try:
        attrs = store_attrs(store)
    except (StoreError, OSError):  # being created right now
        return None
    sweep_id = (attrs or {}).get("sweep_id")
    return sweep_id if isinstance(sweep_id, int) else None


def start_sweep(req: SweepRequest, settings: Settings) -> SweepStarted:
    """Validate, check the store is new, start the sweep in a daemon thread and return its id once it is recorded.

    Raises
    ------
    ApiError
        422 for the spec (naming its field), 409 for a store that exists, 503 if the sweep could not be recorded.
    """
    from workers.driver import run_sweep

    spec = request_spec(req)
    store = req.store or default_store(settings, spec)
    try:
        check_new_store(store)
    except StoreError as exc:
        raise ApiError(409, str(exc), code="conflict", field="store") from exc
    failure: list[BaseException] = []

    def run() -> None:
        try:
            outcome = run_sweep(spec, store=store, db_url=settings.db_url, workers=req.workers)
            logger.info("sweep %d into %s: %s", outcome.sweep_id, store, outcome.status)
        except BaseException as exc:  # reported to the request (if still waiting) and logged
            failure.append(exc)
            logger.error("sweep into %s failed: %s", store, exc, exc_info=exc)

    thread = threading.Thread(target=run, name=f"gamut-sweep-{spec.name}", daemon=True)
    thread.start()
    deadline = time.monotonic() + RECORD_TIMEOUT_S
    while (sweep_id := _recorded_id(store)) is None:
        if failure:
            err = failure[0]
            if isinstance(err, StoreError):
                raise ApiError(409, str(err), code="conflict", field="store") from err
            if isinstance(err, SpecError):
                field = f"spec.{err.name}"
                raise ApiError(422, f"{field}: {err.message}", code="invalid_parameter", field=field) from err
            raise ApiError(503, f"the sweep could not be started: {type(err).__name__}: {err}") from err
        if time.monotonic() > deadline:
            raise ApiError(503, f"the sweep was not recorded within {RECORD_TIMEOUT_S:g} s; see the server log")
        time.sleep(0.05)
    logger.info("sweep %d started in the background into %s", sweep_id, store)
    return SweepStarted(sweep_id=sweep_id, status_url=f"/v1/sweeps/{sweep_id}", store=store)


__all__ = ["SweepRequest", "SweepStarted", "default_store", "request_spec", "start_sweep"]
