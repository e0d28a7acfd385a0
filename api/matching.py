r"""The matcher service: the gamut read once, targets built from requests and uploaded files, matches answered.

:class:`MatchService` reads the gamut store (:func:`api.gamut_store.load_gamut`)
at the first request that needs it, keeps one
:class:`~gamut.match.gamut.Matcher` per metric, and holds the uploaded
targets. :func:`to_target` turns a request's target (:mod:`api.schemas`) into
a target of :mod:`gamut.match.targets`.

Every match runs in a worker thread (:meth:`MatchService.run`), one at a
time per process (:data:`MATCH_THREADS`); further requests wait their turn
in arrival order without holding a thread (``anyio.CapacityLimiter``), so the
event loop only reads and writes sockets; beyond :data:`MATCH_QUEUE` waiting,
a request is answered 503 with ``Retry-After`` at once (load shedding: an
offered load above what the cores can match is refused in milliseconds, and
the requests taken are answered within about ``MATCH_QUEUE + 1`` match
times). A match is CPU-bound Python and numpy that holds the GIL for most of
its time, so a second match thread in the same process only takes turns on
it, at a cost: ``gamut serve --workers N`` adds processes instead; each
serves with one BLAS thread (:data:`BLAS_THREADS`). Uploads (seconds of
work each) run on a thread of their own (:meth:`MatchService.run_upload`),
and so does reading back a target another worker took
(:meth:`MatchService.load_upload`), so that neither holds the match thread.
Answers to repeated requests are kept (:class:`AnswerCache`); a small
request body that comes again byte for byte is answered from there on the
event loop, without waiting in the queue.

Uploaded files (``POST /v1/targets``) are read by
:func:`gamut.io.read_brdf` (MERL ``.binary`` or RGL ``.bsdf``, the format told
by content; missing MERL cells filled, the fraction answered as
``missing_fraction``) into a :class:`~gamut.match.targets.FunctionTarget` over
the file's luminance BRDF [1/sr], evaluated on the gamut and reduced once
at upload (:meth:`MatchService.prepare`). A process keeps the last
:data:`MAX_UPLOADS` in memory; the files themselves are kept in the app's
recipes folder (``targets/``), the last :data:`MAX_STORED_UPLOADS`, so that
every worker process of ``gamut serve --workers N`` resolves every
``target_id``.
"""

from __future__ import annotations

import logging
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import anyio.to_thread
import numpy as np
from anyio import CapacityLimiter

from api.errors import ApiError
from api.gamut_store import GamutStoreError, load_gamut
from api.schemas import (
    AshikhminShirleySpec,
    BlinnPhongSpec,
    MicrofacetSpec,
    TabulatedSpec,
    TargetSpec,
    UploadedSpec,
)
from gamut.errors import InvalidParameterError
from gamut.match.gamut import Gamut, Match, Matcher, PreparedTarget
from gamut.match.targets import (
    AshikhminShirleyTarget,
    BlinnPhongTarget,
    FunctionTarget,
    MicrofacetTarget,
    TabulatedTarget,
    Target,
)
from workers.store import StoreError, store_attrs

logger = logging.getLogger(__name__)

T = TypeVar("T")

#: matches run at once per process (the rest wait in arrival order, holding no thread). One: a match holds the GIL
#: for most of its time, so a second thread in the same process adds no speed and costs CPU (two threads answering
#: fresh targets on the 10^4-table benchmark gamut: 10.0 ms of wall time a match against 10.1 ms for one, and
#: 13.1 ms of CPU against 10.1 ms), CPU that the other worker processes of ``gamut serve --workers N`` could use
MATCH_THREADS = 1
#: uploads prepared at once per process (:meth:`MatchService.run_upload`: seconds each, beside the match thread)
UPLOAD_THREADS = 1
#: uploads that may wait for the upload thread at once per process; more are answered 503 with ``Retry-After``
UPLOAD_QUEUE = 4
#: BLAS threads per serving process (the app's lifespan sets it with threadpoolctl). A match makes many small BLAS
#: calls (its projections and scores); OpenBLAS's default of one thread per core made each fresh match cost 57 ms of
#: CPU for 29 ms of wall time on the 10^4-table benchmark gamut, its extra thread spinning between calls, and with one
#: thread 29 ms of both: the cores go to the requests (``gamut serve --workers N`` uses them all)
BLAS_THREADS = 1
#: matches that may wait for a thread at once per process; more are answered 503 with ``Retry-After`` at once, so
#: that an overload is refused in milliseconds instead of queueing without bound (a new 64 x 64 target: 20-45 ms)
MATCH_QUEUE = 8
#: uploaded targets kept in memory per process (a MERL file is 35 MB as float64)
MAX_UPLOADS = 16
#: uploaded files kept on disk, where the service has a folder (what every worker process can read back)
MAX_STORED_UPLOADS = 256
#: what an uploaded target's id looks like
TARGET_ID_PREFIX = "t_"
#: bytes of answers kept by :class:`AnswerCache` (a 5-match answer on a 64 x 64 grid at 6 incidences is about 3 MB)
ANSWER_CACHE_BYTES = 128 * 1024 * 1024


def to_target(spec: TargetSpec, uploaded: Callable[[str], Target | PreparedTarget]) -> Target | PreparedTarget:
    """Return the library target of a request's target; 422 naming ``target.<field>`` for a value the library refuses.

    Parameters
    ----------
    spec : TargetSpec
        The validated request target.
    uploaded : callable
        ``uploaded(target_id)`` returns an uploaded target (404 when unknown).
    """
    try:
        if isinstance(spec, BlinnPhongSpec):
            return BlinnPhongTarget(spec.kd, spec.ks, spec.m, spec.fresnel)
        if isinstance(spec, AshikhminShirleySpec):
            return AshikhminShirleyTarget(spec.kd, spec.ks, spec.nu, spec.nv, spec.fresnel)
        if isinstance(spec, MicrofacetSpec):
            if spec.alpha is not None and spec.alpha_u is None and spec.alpha_v is None:
                return MicrofacetTarget.isotropic(spec.model, spec.kd, spec.ks, spec.alpha, spec.fresnel)
            if spec.alpha is None and spec.alpha_u is not None and spec.alpha_v is not None:
                return MicrofacetTarget(spec.model, spec.kd, spec.ks, spec.alpha_u, spec.alpha_v, spec.fresnel)
            raise InvalidParameterError("alpha", "give alpha (isotropic), or both alpha_u and alpha_v, not both forms")
        if isinstance(spec, TabulatedSpec):
            wi = _rescaled(np.array([s.wi for s in spec.samples], float))
            wo = _rescaled(np.array([s.wo for s in spec.samples], float))
            value = np.array([s.value for s in spec.samples], float)
            try:
                return TabulatedTarget(wi, wo, value, wi_tolerance_deg=spec.wi_tolerance_deg, isotropic=spec.isotropic)
            except InvalidParameterError as exc:
                field = exc.name if exc.name == "wi_tolerance_deg" else "samples"
                raise InvalidParameterError(field, f"{exc.name}: {exc.message}") from exc
    except InvalidParameterError as exc:
        raise ApiError(422, f"target.{exc.name}: {exc.message}", code="invalid_parameter", field=f"target.{exc.name}") from exc
    if isinstance(spec, UploadedSpec):
        return uploaded(spec.target_id)
    raise ApiError(422, "unknown target", field="target")  # pragma: no cover - the union is exhaustive


def _rescaled(directions: np.ndarray) -> np.ndarray:
    """Divide each direction (n, 3) by its largest absolute component, so that normalising it cannot overflow.

    A direction's length carries no meaning; any finite components are accepted (``[1e300, 0, 1e300]`` is 45 degrees),
    and a zero vector stays zero (the library refuses it, naming the field).
    """
    scale = np.max(np.abs(directions), axis=1, keepdims=True)
    return np.asarray(directions / np.where(scale > 0.0, scale, 1.0))


@dataclass(frozen=True)
class Upload:
    """An uploaded target and what was read from its file."""

    target_id: str
    format: str
    name: str
    missing_fraction: float
    target: FunctionTarget | PreparedTarget


def read_target_file(data: bytes, filename: str = "") -> tuple[str, str, float, FunctionTarget]:
    """Read an uploaded BRDF file (:func:`gamut.io.read_brdf`); return ``(format, name, missing_fraction, target)``.

    Raises
    ------
    ApiError
        422 naming ``file`` with the reader's message for a file that is neither format or that its reader refuses.
    """
    from gamut.io import read_brdf

    try:
        brdf = read_brdf(data, name=filename)
    except InvalidParameterError as exc:
        raise ApiError(422, exc.message, code="invalid_parameter", field="file") from exc
    return brdf.format, brdf.name or "upload", brdf.missing_fraction, FunctionTarget(brdf.luminance)


class AnswerCache:
    """The last answers of ``POST /v1/match`` as JSON bytes, keyed by the validated request (least recently used go first).

    A match depends only on the request and the gamut, which a process reads once, and its recipes were recorded
    when the answer was made, so a repeated request (an analytic target with the same parameters, or the same
    ``target_id``) is answered from here. Tabulated targets are not kept (their requests are large and rarely repeat).
    """

    def __init__(self, max_bytes: int = ANSWER_CACHE_BYTES) -> None:
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._answers: OrderedDict[str | bytes, bytes] = OrderedDict()  # bytes: a small request body as it came
        self._bytes = 0
        self.hits = 0
        self.misses = 0

    def get(self, key: str | bytes) -> bytes | None:
        """Return the answer kept for ``key`` (now the most recently used), or ``None``."""
        with self._lock:
            body = self._answers.get(key)
            if body is None:
                self.misses += 1
                return None
            self._answers.move_to_end(key)
            self.hits += 1
            return body

    def put(self, key: str | bytes, body: bytes) -> None:
        """Keep ``body`` for ``key``, dropping the least recently used beyond ``max_bytes`` (a larger one is not kept)."""
        if len(body) > self.max_bytes:
            return
        with self._lock:
            old = self._answers.pop(key, None)
            self._bytes += len(body) - (len(old) if old is not None else 0)
            self._answers[key] = body
            while self._bytes > self.max_bytes:
                _, dropped = self._answers.popitem(last=False)
                self._bytes -= len(dropped)

    def __len__(self) -> int:
        return len(self._answers)


class MatchService:
    """The gamut, its matchers and the uploaded targets of one app (module docstring).

    Parameters
    ----------
    store : str or None
        The gamut store (path or URL); ``None``: no store, matching answers 503.
    uploads_dir : callable returning a path, optional
        Where uploaded files are kept for the other worker processes (made at the first upload).
    threads : int
        Matches that run at once (:data:`MATCH_THREADS`), >= 1.
    queue : int
        Matches that may wait for a thread (:data:`MATCH_QUEUE`), >= 0.
    table_cache : str, optional
        Folder of the memory-mapped tables (:func:`api.gamut_store.load_gamut`); ``None`` or ``"memory"``: in memory.
    """

    def __init__(self, store: str | None, uploads_dir: Callable[[], Path] | None = None,
                 threads: int = MATCH_THREADS, queue: int = MATCH_QUEUE, table_cache: str | None = None) -> None:
        self.store = store
        self.table_cache = None if table_cache in (None, "memory") else table_cache
        self._uploads_dir = uploads_dir
        self._lock = threading.Lock()
        self._gamut: Gamut | None = None
        self._spec: dict[str, Any] | None = None
        self._matchers: dict[str, Matcher] = {}
        self._uploads: OrderedDict[str, Upload] = OrderedDict()
        self.limiter = CapacityLimiter(threads)
        self.queue = queue
        self.upload_limiter = CapacityLimiter(UPLOAD_THREADS)
        self.refused = 0  # requests answered 503 by the queue bounds
        self.answers = AnswerCache()

    async def run(self, func: Callable[..., T], *args: Any) -> T:
        """Run ``func(*args)`` in a worker thread once the :attr:`limiter`'s token is free (arrival order).

        503 with ``Retry-After: 1`` when every thread is busy and :data:`MATCH_QUEUE` requests wait already.
        """
        return await self._run(self.limiter, self.queue, "the matcher", func, *args)

    async def run_upload(self, func: Callable[..., T], *args: Any) -> T:
        """Run ``func(*args)`` on the upload thread (:attr:`upload_limiter`), beside the match thread.

        503 with ``Retry-After: 1`` when :data:`UPLOAD_QUEUE` uploads wait already.
        """
        return await self._run(self.upload_limiter, UPLOAD_QUEUE, "the upload thread", func, *args)

    async def _run(self, limiter: CapacityLimiter, queue: int, what: str, func: Callable[..., T], *args: Any) -> T:
        if limiter.available_tokens < 1 and limiter.statistics().tasks_waiting >= queue:
            self.refused += 1
            raise ApiError(503, f"{what} is busy ({queue} requests are waiting); retry after 1 s",
                           code="unavailable", headers={"Retry-After": "1"})
        return await anyio.to_thread.run_sync(func, *args, limiter=limiter)

    async def load_upload(self, target_id: str) -> None:
        """Have the uploaded target ``target_id`` in this process's memory before a match needs it.

        A target another worker took is read back from disk and prepared (seconds for a measured file) on the upload
        thread (:meth:`run_upload`), not on the match thread, where every match queued behind it would wait. Unknown
        ids are left to the match, which answers them 404.
        """
        with self._lock:
            if target_id in self._uploads:
                return
        stored = self._stored(target_id)
        if stored is None or not stored.is_file():  # unknown: no thread, no wait
            return
        try:
            await self.run_upload(self.uploaded, target_id)
        except ApiError as exc:
            if exc.status != 404:
                raise

    def preload(self) -> None:
        """Read the gamut, build the default (log) matcher and each printer's reach now, not at the first request.

        The reach (:meth:`gamut.match.gamut.Matcher.reach`, every table's per-incidence statistics) is what a
        printer's first match would otherwise build: 3.5 s of CPU on a 10^4-table gamut of 64 x 64 bins, which that
        request and the ones queued behind it waited for. No-op without a store.
        """
        if self.store is not None:
            matcher = self.matcher("log")
            for printer in matcher.gamut.printers:
                matcher.reach(printer)

    def gamut(self) -> Gamut:
        """Return the gamut, read at the first call (again after a failure); 503 when it cannot be read."""
        with self._lock:
            if self._gamut is None:
                if self.store is None:
                    raise ApiError(503, "no gamut store configured: set GAMUT_STORE to a sweep's store", code="unavailable")
                try:
                    gamut = load_gamut(self.store, table_cache=self.table_cache)
                    attrs = store_attrs(self.store) or {}
                except (GamutStoreError, StoreError) as exc:
                    logger.warning("gamut store %s: %s", self.store, exc)
                    raise ApiError(503, f"the gamut store cannot be read: {exc}", code="unavailable") from exc
                self._gamut, self._spec = gamut, attrs.get("spec") if isinstance(attrs.get("spec"), dict) else None
            return self._gamut

    def spec(self) -> dict[str, Any] | None:
        """Return the sweep spec stored with the gamut (group attribute ``spec``), or ``None``."""
        self.gamut()
        return self._spec

    def matcher(self, metric: str) -> Matcher:
        """Return the matcher for ``metric``, built at its first use."""
        gamut = self.gamut()
        with self._lock:
            if metric not in self._matchers:
                self._matchers[metric] = Matcher(gamut, metric)
            return self._matchers[metric]

    def match(self, target: Target | PreparedTarget, printer: str, k: int, metric: str) -> list[Match]:
        """Return the ``k`` best matches (:meth:`gamut.match.gamut.Matcher.match`; the matcher is thread-safe).

        An uploaded target comes prepared for the log metric (:meth:`prepare`); for another metric it is matched as
        the target it holds.
        """
        if isinstance(target, PreparedTarget) and target.metric != metric:
            target = target.target
        return self.matcher(metric).match(target, printer=printer, k=k)

    def prepare(self, target: FunctionTarget) -> FunctionTarget | PreparedTarget:
        """Return ``target`` evaluated on the gamut and reduced once for the log metric (:meth:`Matcher.prepare`).

        A measured file is costly to evaluate (its tables on every incidence set); prepared at upload, every later
        match of it costs the search alone. Without a readable store the target is kept as it is.
        """
        if self.store is None:
            return target
        try:
            return self.matcher("log").prepare(target)
        except ApiError:  # the store cannot be read now: prepared at its first match instead
            return target

    def upload(self, data: bytes, filename: str = "") -> Upload:
        """Read an uploaded file into a target, prepare it and keep it (in memory, on disk for the other workers)."""
        fmt, name, missing, target = read_target_file(data, filename)
        up = Upload(f"{TARGET_ID_PREFIX}{uuid.uuid4().hex}", fmt, name, missing, self.prepare(target))
        self._remember(up)
        if self._uploads_dir is not None:
            folder = self._uploads_dir()
            folder.mkdir(parents=True, exist_ok=True)
            part = folder / f"{up.target_id}.partial"
            part.write_bytes(len(filename.encode()).to_bytes(4, "little") + filename.encode() + data)
            part.replace(folder / f"{up.target_id}.upload")  # whole or absent for a reader in another process
            _prune(folder, MAX_STORED_UPLOADS)
        logger.info("target %s: %s file %r, %.3g missing", up.target_id, fmt, name, missing)
        return up

    def _remember(self, up: Upload) -> None:
        with self._lock:
            self._uploads[up.target_id] = up
            while len(self._uploads) > MAX_UPLOADS:
                self._uploads.popitem(last=False)

    def _stored(self, target_id: str) -> Path | None:
        """Where an upload ``target_id`` is kept on disk (it may not be there); None without a folder or for a bad id."""
        well_formed = target_id.startswith(TARGET_ID_PREFIX) and target_id[len(TARGET_ID_PREFIX):].isalnum()
        return self._uploads_dir() / f"{target_id}.upload" if self._uploads_dir is not None and well_formed else None

    def uploaded(self, target_id: str) -> Target | PreparedTarget:
        """Return the uploaded target ``target_id`` (read back from disk if another worker took it); 404 when unknown."""
        with self._lock:
            up = self._uploads.get(target_id)
        path = self._stored(target_id)
        if up is None and path is not None and path.is_file():
            raw = path.read_bytes()
            size = int.from_bytes(raw[:4], "little")
            filename = raw[4:4 + size].decode()
            fmt, name, missing, target = read_target_file(raw[4 + size:], filename)
            up = Upload(target_id, fmt, name, missing, self.prepare(target))
            self._remember(up)
        if up is None:
            kept = MAX_STORED_UPLOADS if self._uploads_dir is not None else MAX_UPLOADS
            raise ApiError(404, f"no uploaded target {target_id!r}: upload the file with POST /v1/targets (the service "
                                f"keeps the last {kept})", field="target.target_id")
        return up.target


def _prune(folder: Path, keep: int) -> None:
    """Delete all but the ``keep`` newest uploads in ``folder`` (another worker may be deleting them too)."""
    def mtime(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except FileNotFoundError:
            return 0.0

    files = sorted(folder.glob("*.upload"), key=mtime)
    for old in files[:-keep]:
        old.unlink(missing_ok=True)
