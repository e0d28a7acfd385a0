"""Sweeps started over HTTP: ``POST /v1/sweeps`` records a sweep in the request and executes it in the background.

The request names a shipped preset (``{"preset": "small"}``) or gives a spec
(``{"spec": {...}}``, the fields of :mod:`workers.spec`, its ``profiles``
naming shipped profiles only: the service reads no file a client names),
optionally the name of the store to write and the workers of the embedded
cluster.

Stores are names, never paths or URLs. A store given over HTTP is a name
matching :data:`STORE_NAME` (default ``<spec name>.zarr``), created as a
folder directly under the service's store root (setting ``store_root``,
``GAMUT_STORE_ROOT``). Anything else -- a URL, an absolute path, ``..``, a
slash -- is refused with 422 naming ``store`` before any file is looked at,
so no answer depends on what exists outside the root and the service sends
no request anywhere on a client's behalf. A name inside the root that is
taken (a store, a file, another sweep's claim) answers 409.

Cost is bounded. At most ``max_sweeps`` sweeps started over HTTP run at
once on a host, counted by exclusive locks (``flock``) on the slot files
``.sweep-slots/<n>`` in the store root, which every worker process of the
service shares and the kernel releases when a process dies; a request
beyond them answers 429 with ``Retry-After``. Each sweep runs on
``workers`` embedded workers, at most ``sweep_workers`` (the default), or
on the cluster at ``DASK_SCHEDULER_ADDRESS``.

Order of work. The spec is validated (422 naming ``spec.<field>``, from
:class:`workers.spec.SpecError`), a slot is taken (429), then
:func:`workers.driver.record_sweep` claims the store and records the sweep
in the service's catalog (409 for a store that is taken), all within the
request, which answers 202 with the new id; a daemon thread then executes
it (:func:`workers.driver.resume_sweep`) and frees the slot when it ends.
``GET /v1/sweeps/{id}`` follows it; a sweep whose process stopped is left
``running`` with a driver that is gone, and ``gamut sweep resume ID``
finishes it.
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import re
import threading
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from api.errors import ApiError
from workers.catalog import CatalogError
from workers.spec import SpecError, SweepSpec, load_preset, parse_spec
from workers.store import StoreError

logger = logging.getLogger(__name__)

#: what a store given over HTTP may be called: 1 to 64 letters, digits, ``.``, ``_`` or ``-``, not starting with a dot
STORE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
#: the folder of slot files under the store root (a name no store can have: it starts with a dot)
SLOTS = ".sweep-slots"
#: what a 429 asks a client to wait before trying again [s]
RETRY_AFTER_S = 30


class SweepRequest(BaseModel):
    """A sweep to start: a preset or a spec, and optionally the name of its store and the embedded cluster's workers."""

    model_config = ConfigDict(extra="forbid")

    preset: str | None = Field(None, description="a shipped preset (workers/presets), e.g. `small`")
    spec: dict[str, object] | None = Field(None, description="a sweep spec (the fields of workers.spec)")
    store: str | None = Field(None, max_length=256,
                              description="the name of the new store, created under the service's store root: 1 to "
                                          "64 letters, digits, `.`, `_` or `-`, starting with a letter or digit "
                                          "(no paths, no URLs); default `<spec name>.zarr`")
    workers: int | None = Field(None, ge=1, le=256,
                                description="workers of the embedded LocalCluster, at most the service's "
                                            "`sweep_workers` (the default)")


class SweepStarted(BaseModel):
    """A sweep recorded and started in the background."""

    sweep_id: int
    status_url: str = Field(description="`/v1/sweeps/<id>`: its progress")
    store: str = Field(description="the name of its store under the service's store root")


def request_spec(req: SweepRequest) -> SweepSpec:
    """Return the validated spec of a request; 422 naming ``preset`` or ``spec.<field>``."""
    if (req.preset is None) == (req.spec is None):
        raise ApiError(422, "give either 'preset' (e.g. \"small\") or 'spec', not both or neither", field="preset")
    if req.spec is not None:
        _shipped_profiles_only(req.spec.get("profiles"))
    try:
        if req.preset is not None:
            return load_preset(req.preset)
        return parse_spec(req.spec)
    except SpecError as exc:
        raise _spec_error(exc, preset=req.preset is not None) from exc


def _shipped_profiles_only(profiles: object) -> None:
    """Refuse (422) a spec that names a profile other than a shipped one: the service reads no file a client names."""
    from gamut.profiles import profile_names

    shipped = profile_names()
    if isinstance(profiles, dict):
        named = [(f"spec.profiles.{k}", v) for k, v in profiles.items()]
    elif isinstance(profiles, list):
        named = [(f"spec.profiles[{i}]", v) for i, v in enumerate(profiles)]
    else:
        return  # absent (the defaults), or a wrong type that parse_spec names
    for field, value in named:
        if value not in shipped:
            raise ApiError(422, f"{field}: over HTTP a spec names shipped profiles only ({', '.join(shipped)}); "
                                "a profile file is swept with the command line (gamut sweep run)",
                           code="invalid_parameter", field=field)


def _spec_error(exc: SpecError, *, preset: bool = False) -> ApiError:
    field = "preset" if preset else f"spec.{exc.name}" if exc.name != "spec" else "spec"
    return ApiError(422, f"{field}: {exc.message}", code="invalid_parameter", field=field)


def store_name(name: str) -> str:
    """Return ``name`` if it may name a store under the store root (:data:`STORE_NAME`); else 422 naming ``store``.

    Nothing is looked up: the answer depends on the text alone.
    """
    if not STORE_NAME.fullmatch(name):
        raise ApiError(422, "store: give the name of a new store under the service's store root: 1 to 64 letters, "
                            "digits, '.', '_' or '-', starting with a letter or digit (paths, URLs and '..' are not "
                            "accepted)", code="invalid_parameter", field="store")
    return name


def sweep_workers(req: SweepRequest, limit: int) -> int:
    """Return the embedded workers of the request's sweep: ``req.workers``, at most ``limit`` (the default)."""
    if req.workers is None:
        return limit
    if req.workers > limit:
        raise ApiError(422, f"workers: at most {limit} workers per sweep on this service (setting sweep_workers), "
                            f"got {req.workers}", code="invalid_parameter", field="workers")
    return req.workers


class SweepSlot:
    """One of the ``max_sweeps`` slots of a store root, held as an exclusive ``flock`` on its slot file.

    :meth:`take` returns a held slot or ``None`` when every slot is held (by a thread of this process or of any
    other process on the host). The kernel drops the lock when the file is closed, also when its process dies.
    """

    def __init__(self, fd: int, number: int) -> None:
        self._fd: int | None = fd
        self.number = number

    @classmethod
    def take(cls, root: Path, max_sweeps: int) -> SweepSlot | None:
        """Hold the first free slot of ``root`` among ``max_sweeps``; ``None`` if all are held."""
        folder = root / SLOTS
        folder.mkdir(parents=True, exist_ok=True)
        for number in range(max_sweeps):
            fd = os.open(folder / str(number), os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    continue
                raise
            return cls(fd, number)
        return None

    def release(self) -> None:
        """Free the slot (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)  # closing the only descriptor of the open file drops its flock
            self._fd = None


def start_sweep(req: SweepRequest, *, db_url: str, store_root: Path | str, max_sweeps: int,
                max_workers: int) -> SweepStarted:
    """Validate, take a slot, record the sweep (its store claimed), start executing it in a thread; return its id.

    Parameters
    ----------
    req : SweepRequest
    db_url : str
        The service's catalog.
    store_root : path
        The folder the store is created in (made if missing).
    max_sweeps : int
        Sweeps started over HTTP that may run at once on this host (>= 1).
    max_workers : int
        The most embedded workers one sweep may ask for, and the default (>= 1).

    Raises
    ------
    ApiError
        422 for the spec, the store name or the workers (naming the field), 429 when ``max_sweeps`` sweeps run,
        409 for a store name that is taken, 503 if the catalog cannot record the sweep.
    """
    from workers.driver import record_sweep

    spec = request_spec(req)
    workers = sweep_workers(req, max_workers)
    name = store_name(req.store if req.store is not None else f"{spec.name}.zarr")
    root = Path(store_root).absolute()
    try:
        root.mkdir(parents=True, exist_ok=True)
        slot = SweepSlot.take(root, max_sweeps)
    except OSError as exc:
        logger.error("store root %s cannot be used: %s", root, exc)
        raise ApiError(503, "the service's store root cannot be written; see the server log") from exc
    if slot is None:
        raise ApiError(429, f"{max_sweeps} sweep(s) started over HTTP are running, the most this service runs at once "
                            "(setting max_sweeps); try again when one has finished (GET /v1/sweeps)",
                       code="too_many_sweeps", headers={"Retry-After": str(RETRY_AFTER_S)})
    try:
        location = root / name
        if location.is_symlink():  # a link planted in the root must not lead a sweep outside it
            raise StoreError(f"{name} is taken")
        sweep_id = record_sweep(spec, store=str(location), db_url=db_url)
    except StoreError as exc:
        slot.release()
        logger.info("store %s refused: %s", name, exc)
        raise ApiError(409, f"store: {name!r} is taken under the service's store root (a store, a file or another "
                            "sweep's claim); choose another name", code="conflict", field="store") from exc
    except SpecError as exc:
        slot.release()
        raise _spec_error(exc) from exc
    except CatalogError as exc:
        slot.release()
        logger.error("sweep into %s could not be recorded: %s", name, exc)
        raise ApiError(503, "the catalog could not record the sweep; see the server log") from exc
    except BaseException:
        slot.release()
        raise
    thread = threading.Thread(target=_execute, args=(sweep_id, db_url, workers, slot),
                              name=f"gamut-sweep-{sweep_id}", daemon=True)
    thread.start()
    logger.info("sweep %d recorded into %s, executing in the background on %d workers", sweep_id, location, workers)
    return SweepStarted(sweep_id=sweep_id, status_url=f"/v1/sweeps/{sweep_id}", store=name)


def _execute(sweep_id: int, db_url: str, workers: int, slot: SweepSlot) -> None:
    """Execute a recorded sweep (the background thread); log how it ended; free the slot."""
    from workers.driver import resume_sweep

    try:
        outcome = resume_sweep(sweep_id, db_url=db_url, workers=workers)
        logger.info("sweep %d: %s", sweep_id, outcome.status)
    except Exception as exc:  # the sweep's row says interrupted; the log says why
        logger.error("sweep %d failed: %s", sweep_id, exc, exc_info=exc)
    finally:
        slot.release()


__all__ = ["STORE_NAME", "SweepRequest", "SweepSlot", "SweepStarted", "request_spec", "start_sweep", "store_name"]
