r"""The matcher service: the gamut read once, targets built from requests and uploaded files, matches answered.

:class:`MatchService` reads the gamut store (:func:`api.gamut_store.load_gamut`)
at the first request that needs it, keeps one
:class:`~gamut.match.gamut.Matcher` per metric, and holds the uploaded
targets. :func:`to_target` turns a request's target (:mod:`api.schemas`) into
a target of :mod:`gamut.match.targets`.

Uploaded files (``POST /v1/targets``) are told apart by content: an RGL
``.bsdf`` starts with the tensor-file magic ``tensor_file\0``; a MERL
``.binary`` with the int32 dimensions (90, 90, 180). Either becomes a
:class:`~gamut.match.targets.FunctionTarget` over the file's luminance BRDF
[1/sr] (Rec. 709 weights). Missing MERL data (negative values in the file,
NaN after reading: mostly configurations the gonioreflectometer could not
reach, at large theta_d) is filled before matching: a missing cell takes the
value of the nearest measured cell at smaller theta_d with the same theta_h
and phi_d (the same half vector, a less grazing difference angle), and 0
where no such cell exists; the fraction filled is answered as
``missing_fraction``. At most :data:`MAX_UPLOADS` targets are kept, the
oldest dropped first; where the service has a folder (the app's recipes
folder, ``targets/``) the files are also kept there, the last
:data:`MAX_STORED_UPLOADS`, so that every worker process of ``gamut serve
--workers N`` resolves every ``target_id``.
"""

from __future__ import annotations

import logging
import tempfile
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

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
from gamut.errors import GamutError, InvalidParameterError
from gamut.match.gamut import Gamut, Match, Matcher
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

#: uploaded targets kept in memory (a MERL file is 35 MB as float64)
MAX_UPLOADS = 16
#: uploaded files kept on disk, where the service has a folder (what every worker process can read back)
MAX_STORED_UPLOADS = 256
#: bytes of JSON answers kept by :class:`AnswerCache` (a 5-match answer on a 64 x 64 grid at 6 incidences is ~3 MB)
ANSWER_CACHE_BYTES = 128 * 1024 * 1024
#: CPU time of an analytic match up to which :meth:`MatchService.on_loop` lets the event loop match [s]: the
#: longest the loop is kept from other connections (well above a small gamut's 2-6 ms, so that load cannot tip it)
LOOP_BUDGET_S = 0.02
#: weight of the newest match in that moving average
COST_SMOOTHING = 0.1
#: the targets matched on the event loop when they are cheap (the app builds them from the request alone)
ANALYTIC = (AshikhminShirleyTarget, BlinnPhongTarget, MicrofacetTarget)
#: the RGL tensor file's magic
RGL_MAGIC = b"tensor_file\0"
#: the MERL header, int32 (90, 90, 180) little-endian
MERL_HEADER = np.array([90, 90, 180], dtype="<i4").tobytes()


def to_target(spec: TargetSpec, uploaded: Callable[[str], Target]) -> Target:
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
            return BlinnPhongTarget(spec.kd, spec.ks, spec.m)
        if isinstance(spec, AshikhminShirleySpec):
            return AshikhminShirleyTarget(spec.kd, spec.ks, spec.nu, spec.nv)
        if isinstance(spec, MicrofacetSpec):
            if spec.alpha is not None and spec.alpha_u is None and spec.alpha_v is None:
                return MicrofacetTarget.isotropic(spec.model, spec.kd, spec.ks, spec.alpha)
            if spec.alpha is None and spec.alpha_u is not None and spec.alpha_v is not None:
                return MicrofacetTarget(spec.model, spec.kd, spec.ks, spec.alpha_u, spec.alpha_v)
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


def fill_missing_merl(table: np.ndarray) -> np.ndarray:
    """Fill NaN cells of a MERL table (3, 90, 90, 180) from the nearest measured cell at smaller theta_d, else 0."""
    ok = ~np.isnan(table)
    idx = np.where(ok, np.arange(table.shape[2])[None, None, :, None], 0)
    np.maximum.accumulate(idx, axis=2, out=idx)
    filled = np.take_along_axis(table, idx, axis=2)
    return np.asarray(np.nan_to_num(filled, nan=0.0))


@dataclass(frozen=True)
class Upload:
    """An uploaded target and what was read from its file."""

    target_id: str
    format: str
    name: str
    missing_fraction: float
    target: FunctionTarget


def read_target_file(data: bytes, filename: str = "") -> tuple[str, str, float, FunctionTarget]:
    """Read an uploaded BRDF file (format by content); return ``(format, name, missing_fraction, target)``.

    Raises
    ------
    ApiError
        422 with the reader's message for a file that is neither format or that its reader refuses.
    """
    from gamut.io.merl import MerlBRDF, read_merl
    from gamut.io.rgl import read_rgl_bsdf

    if data.startswith(RGL_MAGIC):
        fmt, suffix = "rgl", ".bsdf"
    elif data[:12] == MERL_HEADER:
        fmt, suffix = "merl", ".binary"
    else:
        raise ApiError(422, f"{filename or 'the file'} is neither an RGL .bsdf (magic 'tensor_file\\0') nor a MERL .binary "
                            f"(int32 dimensions 90, 90, 180 first); its first bytes are {data[:12]!r}",
                       code="invalid_parameter", field="file")
    stem = Path(filename).stem if filename else "upload"
    with tempfile.TemporaryDirectory(prefix="gamut-upload-") as tmp:
        path = Path(tmp) / f"{stem or 'upload'}{suffix}"
        path.write_bytes(data)
        try:
            if fmt == "merl":
                merl = read_merl(path)
                missing = merl.missing_fraction
                brdf: Any = MerlBRDF(fill_missing_merl(merl.table), merl.name) if missing > 0 else merl
                name = merl.name
            else:
                brdf = read_rgl_bsdf(path)
                missing = 0.0
                name = (brdf.description or stem).strip()[:200]
        except GamutError as exc:
            message = str(exc).replace(str(path), filename or path.name)
            raise ApiError(422, message, code="invalid_parameter", field="file") from exc
    luminance = brdf.luminance

    def function(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        shape = np.broadcast_shapes(np.shape(wi), np.shape(wo))[:-1]
        a = np.broadcast_to(wi, (*shape, 3)).reshape(-1, 3)
        b = np.broadcast_to(wo, (*shape, 3)).reshape(-1, 3)
        return np.asarray(np.nan_to_num(luminance(a, b), nan=0.0)).reshape(shape)

    return fmt, name, missing, FunctionTarget(function)


class FifoLock:
    """A lock granted in the order it was asked for.

    ``threading.Lock`` wakes an arbitrary waiter, which lets one request wait behind many that came later: a long
    latency tail.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._next = 0  # the next ticket handed out
        self._serving = 0  # the ticket that holds the lock

    def __enter__(self) -> None:
        with self._cond:
            ticket = self._next
            self._next += 1
            while ticket != self._serving:
                self._cond.wait()

    def __exit__(self, *_: object) -> None:
        with self._cond:
            self._serving += 1
            self._cond.notify_all()


class AnswerCache:
    """The last answers of ``POST /v1/match`` as JSON bytes, keyed by (target, printer, k, metric).

    The least recently used are dropped first once they hold more than ``max_bytes``.

    A match depends only on the request and the gamut, which a service reads once, so a repeated query is answered
    from here. Keys hold the library target: analytic targets compare by value (the same parameters hit), uploaded
    ones by identity (the same ``target_id`` hits), tabulated ones never repeat (each request builds its own).
    """

    def __init__(self, max_bytes: int = ANSWER_CACHE_BYTES) -> None:
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._answers: OrderedDict[Any, bytes] = OrderedDict()
        self._bytes = 0
        self.hits = 0
        self.misses = 0

    def get(self, key: Any) -> bytes | None:
        """Return the answer stored for ``key`` (and mark it recently used), or ``None``."""
        with self._lock:
            body = self._answers.get(key)
            if body is None:
                self.misses += 1
                return None
            self._answers.move_to_end(key)
            self.hits += 1
            return body

    def put(self, key: Any, body: bytes) -> None:
        """Store ``body`` for ``key``; an answer larger than the whole cache is not kept."""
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
    """

    def __init__(self, store: str | None, uploads_dir: Callable[[], Path] | None = None) -> None:
        self.store = store
        self._uploads_dir = uploads_dir
        self._lock = threading.Lock()
        self._turn = FifoLock()  # one match at a time, in arrival order (MatchService.match)
        self._gamut: Gamut | None = None
        self._spec: dict[str, Any] | None = None
        self._matchers: dict[str, Matcher] = {}
        self._cost: dict[str, float] = {}  # per metric: moving average of an analytic match's CPU time [s]
        self._uploads: OrderedDict[str, Upload] = OrderedDict()
        self.answers = AnswerCache()

    def preload(self) -> None:
        """Read the gamut and build the default (log) matcher now rather than at the first request; no-op without a store."""
        if self.store is not None:
            self.matcher("log")

    def gamut(self) -> Gamut:
        """Return the gamut, read at the first call (again after a failure); 503 when it cannot be read."""
        with self._lock:
            if self._gamut is None:
                if self.store is None:
                    raise ApiError(503, "no gamut store configured: set GAMUT_STORE to a sweep's store", code="unavailable")
                try:
                    gamut = load_gamut(self.store)
                    attrs = store_attrs(self.store) or {}
                except (GamutStoreError, StoreError) as exc:
                    logger.warning("gamut store: %s", exc)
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

    def on_loop(self, metric: str) -> bool:
        """Whether a new analytic target may be matched on the event loop (:meth:`match_here`).

        Once the matcher for ``metric`` is built and its analytic matches have cost at most :data:`LOOP_BUDGET_S` of
        CPU (a moving average): on a small gamut (the 16 x 16 grid of the benchmarks: 2-3 ms, up to 6 ms on a loaded
        machine) the loop is then spared the thread hand-off and the waits for the GIL; on a large one (64 x 64 bins
        at 18 incidences: about 100 ms) matches stay in the request threads, so that the loop keeps answering other
        connections meanwhile.
        """
        with self._lock:
            cost = self._cost.get(metric)
            return metric in self._matchers and cost is not None and cost <= LOOP_BUDGET_S

    def _timed(self, target: Target, metric: str, run: Callable[[], list[Match]]) -> list[Match]:
        """Run a match, keeping the moving average of what analytic ones cost (thread CPU time [s], :meth:`on_loop`)."""
        if not isinstance(target, ANALYTIC):
            return run()
        start = time.thread_time()
        found = run()
        spent = time.thread_time() - start
        with self._lock:
            old = self._cost.get(metric)
            self._cost[metric] = spent if old is None else old + COST_SMOOTHING * (spent - old)
        return found

    def match_here(self, target: Target, printer: str, k: int, metric: str) -> list[Match]:
        """:meth:`match` on the calling thread without taking a turn: for the event loop, which must never wait.

        For analytic targets when :meth:`on_loop` allows it. A match in a request thread may run alongside; the
        matcher is thread-safe.
        """
        matcher = self.matcher(metric)
        return self._timed(target, metric, lambda: matcher.match(target, printer=printer, k=k))

    def match(self, target: Target, printer: str, k: int, metric: str) -> list[Match]:
        """Return the ``k`` best matches (:meth:`gamut.match.gamut.Matcher.match`), one request thread at a time.

        Matching is CPU-bound Python and numpy on small arrays, which holds the GIL: queries run side by side in the
        request threads only contend for it (and starve the event loop that reads and writes the sockets), so they
        take turns here, in arrival order; a process's throughput is one core's, and ``gamut serve --workers N`` adds
        processes. The app answers analytic targets on the event loop instead (:meth:`match_here`).
        """
        matcher = self.matcher(metric)
        with self._turn:
            return self._timed(target, metric, lambda: matcher.match(target, printer=printer, k=k))

    def upload(self, data: bytes, filename: str = "") -> Upload:
        """Read an uploaded file into a target and keep it (in memory, and on disk for the other workers); return it."""
        fmt, name, missing, target = read_target_file(data, filename)
        up = Upload(f"t_{uuid.uuid4().hex}", fmt, name, missing, target)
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

    def uploaded(self, target_id: str) -> Target:
        """Return the uploaded target ``target_id`` (read back from disk if another worker took it); 404 when unknown."""
        with self._lock:
            up = self._uploads.get(target_id)
        if up is None and self._uploads_dir is not None and target_id.startswith("t_") and target_id[2:].isalnum():
            path = self._uploads_dir() / f"{target_id}.upload"
            if path.is_file():
                raw = path.read_bytes()
                size = int.from_bytes(raw[:4], "little")
                filename = raw[4:4 + size].decode()
                fmt, name, missing, target = read_target_file(raw[4 + size:], filename)
                up = Upload(target_id, fmt, name, missing, target)
                self._remember(up)
        if up is None:
            kept = MAX_STORED_UPLOADS if self._uploads_dir is not None else MAX_UPLOADS
            raise ApiError(404, f"no uploaded target {target_id!r}: upload the file with POST /v1/targets (the service "
                                f"keeps the last {kept})", field="target.target_id")
        return up.target


def _prune(folder: Path, keep: int) -> None:
    """Delete all but the ``keep`` newest uploads in ``folder`` (another worker may be deleting them too)."""
    files = sorted(folder.glob("*.upload"), key=lambda p: p.stat().st_mtime if p.exists() else 0.0)
    for old in files[:-keep]:
        old.unlink(missing_ok=True)


def upload_content(content_type: str, body: bytes) -> tuple[str, bytes]:
    """Return ``(filename, data)`` of an upload: the first file part of a ``multipart/form-data`` body, or a raw body.

    Parameters
    ----------
    content_type : str
        The request's ``Content-Type``; anything but ``multipart/form-data`` is taken as the file itself.
    body : bytes
        The request body (its size is bounded by :mod:`api.guards`).

    Raises
    ------
    ApiError
        422 for a multipart body without a boundary or without a file part.
    """
    from api import multipart

    if not multipart.is_multipart(content_type):
        return "", body
    bound = multipart.boundary(content_type)
    if not bound:
        raise ApiError(422, "multipart/form-data without a boundary; send the file as a form field named 'file'", field="file")
    for fields, data in multipart.parts(body, bound):
        if "filename" in fields or fields.get("name") == "file":
            return fields.get("filename", ""), data
    raise ApiError(422, "the multipart body has no file part: send the BRDF file as the form field 'file'", field="file")
