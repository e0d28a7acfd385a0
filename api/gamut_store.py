"""Read a gamut store (DESIGN section 7) into the in-memory :class:`~gamut.match.gamut.Gamut` the matcher searches.

The store is the Zarr v3 group a sweep writes (:mod:`workers.store`):
group attributes ``format = "gamut.gamut/1"`` and ``bins`` (the grid side);
per family an array ``<family>[axes..., wi or wi_aniso, wo]`` of float32
bin-average BRDF values [1/sr] (NaN where not computed yet) with attributes
``printer`` and ``profile``, its ``<family>_stderr``, a coordinate array per
sweep axis named like its dimension, and ``<wi dimension>_dir`` (wi, xyz)
with the incident unit vectors. The axes and the incidence dimension are
read from each array's ``dimension_names``, so a family keeps its own
incidence set.

Only printable tables are read. A sweep's comparison arrays (an ideal
printer without ground noise, the subgroup ``reference``) are never read,
so the matcher never offers them and no recipe is issued for them. A store
written before ground noise became part of the dlp profile has a boolean
``ground`` axis in ``dlp_noise``: the reader keeps its realisable slice
(``ground = true``, what the printer makes), drops the axis and logs a
warning saying how to re-sweep; a store holding only ``ground = false``
tables is refused.

A damaged shard does not stop the reader. A family's array is read whole;
if that fails to decode (a chunk whose CRC-32C checksum no longer matches
its bytes, a damaged chunk header or shard index), it is read again shard
by shard, every shard that fails is left NaN -- so the matcher never offers
its tables, and the rest of the gamut is served -- and each is logged as an
error naming the array, the shard's axis ranges and the error, with the
command that repairs it (``gamut sweep verify ID --repair``).

Reading loads every table into memory (float32, as stored: a 64 x 64 grid
with 16 incidences is 256 KiB a table; the `default` mix is 1.8 GiB at 10^4 tables), unless a
``table_cache`` folder is given for a local store: each family is then
decoded once, shard by shard, into a ``.npy`` file there and memory-mapped
read-only, so the service's worker processes share one copy through the
page cache, and a gamut larger than the memory is read from disk on demand
(the matcher reads raw tables only for the few settings it evaluates
exactly). The file is named after the store's absolute path and a
fingerprint of the family's files (relative paths, sizes, modification
times): a store that a sweep has written to since gets a new one, and the
store's older ones are removed. One process decodes a family while the
others wait on a lock file and then map the same file (two copies would
not be shared); it writes under a temporary name and renames, so a reader
sees the whole file or none. A family with a shard that fails to read is
not kept (the next start reads the store again). The folder must belong to
the service's user and not be writable by others (a shared temporary folder
is refused, with a message naming ``GAMUT_TABLE_CACHE``). Consolidated
metadata (written at the end of a sweep) is used where present, so an
object store answers with one request for the whole hierarchy.
"""

from __future__ import annotations

import hashlib
import itertools
import logging
import os
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gamut.io.attrs import decode_attrs
from gamut.match.gamut import FamilyTables, Gamut
from gamut.simulate.bins import HemisphereGrid
from workers.spec import FAMILIES
from workers.store import FORMAT, StoreError, is_url, local_path, open_store

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows: the table cache is off there
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)
#: the model switch old stores swept as an axis, and the value a printer makes
LEGACY_GROUND = "ground"


class GamutStoreError(StoreError):
    """A location is not a readable ``gamut.gamut/1`` store, or the store is inconsistent."""


def _open(location: str, storage_options: dict[str, Any] | None) -> Any:
    if storage_options is not None and is_url(location):
        from zarr.storage import FsspecStore

        try:
            return FsspecStore.from_url(location, storage_options=storage_options, read_only=True)
        except (ImportError, ValueError) as exc:
            raise GamutStoreError(f"cannot open {location}: {exc} (s3:// needs pip install 'gamut[s3]')") from exc
    try:
        return open_store(location, read_only=True)
    except StoreError as exc:
        raise GamutStoreError(str(exc)) from exc


def _read(group: Any, name: str, location: str) -> np.ndarray:
    if name not in group:
        raise GamutStoreError(f"{location}: the gamut store has no array {name!r}; it was not written by a complete "
                              "gamut sweep (recreate it with gamut sweep run)")
    return np.asarray(group[name][...])


def load_gamut(location: str, storage_options: dict[str, Any] | None = None, *, families: Sequence[str] | None = None,
               with_stderr: bool = False, table_cache: str | os.PathLike[str] | None = None) -> Gamut:
    """Read the gamut store at ``location`` into a :class:`~gamut.match.gamut.Gamut`.

    Parameters
    ----------
    location : str
        A local folder (or ``file://`` URL) or an ``s3://`` URL.
    storage_options : dict, optional
        fsspec options for a URL (default: :func:`workers.store.storage_options`, the endpoint from
        ``GAMUT_S3_ENDPOINT_URL``).
    families : sequence of str, optional
        Read only these families (default all in the store).
    with_stderr : bool
        Also read the standard errors ``<family>_stderr`` (doubles the memory; always in memory).
    table_cache : path, optional
        A folder for memory-mapped copies of the tables (module notes); used for a local store (a path, not a
        URL). Default: the tables are read into memory.

    Returns
    -------
    Gamut
        Families in the store's order of :data:`workers.spec.FAMILIES`; tables float32 with NaN where not computed
        (read-only memory maps with ``table_cache``).

    Raises
    ------
    GamutStoreError
        For a location without a Zarr group, a group that is not ``gamut.gamut/1``, a family asked for that the
        store lacks, or arrays that disagree in shape.
    """
    import zarr

    store = _open(location, storage_options)
    try:
        group: Any = zarr.open_group(store, mode="r")
    except (FileNotFoundError, KeyError, ValueError, zarr.errors.GroupNotFoundError, zarr.errors.NodeTypeValidationError) as exc:
        raise GamutStoreError(f"{location} holds no Zarr group ({type(exc).__name__}); give the --store of a gamut "
                              "sweep") from exc
    attrs = decode_attrs(dict(group.attrs))
    if attrs.get("format") != FORMAT:
        raise GamutStoreError(f"{location} is not a gamut store: its format is {attrs.get('format')!r}, expected {FORMAT!r} "
                              "(a single table, gamut.brdf/1, is read with gamut.io.brdf_zarr)")
    bins = attrs.get("bins")
    if not isinstance(bins, int) or isinstance(bins, bool):
        raise GamutStoreError(f"{location}: the group attribute 'bins' is {bins!r}, expected the grid side (an integer)")
    grid = HemisphereGrid(bins)
    present = [name for name in FAMILIES if name in group]
    if families is not None:
        missing = [f for f in families if f not in present]
        if missing:
            raise GamutStoreError(f"{location} has no family {', '.join(map(repr, missing))}; it has "
                                  f"{', '.join(present) or 'none'}")
        present = [name for name in present if name in families]
    if not present:
        raise GamutStoreError(f"{location} holds no family array (known families: {', '.join(FAMILIES)})")
    out = []
    for name in present:
        arr: Any = group[name]
        if not isinstance(arr, zarr.Array):
            raise GamutStoreError(f"{location}: {name!r} is a group, expected the family's array")
        dims = list(getattr(arr.metadata, "dimension_names", None) or ())
        if len(dims) != arr.ndim or len(dims) < 2 or dims[-1] != "wo":
            raise GamutStoreError(f"{location}: array {name!r} has dimensions {dims}, expected (axes..., wi, wo)")
        axis_names, wi_dim = dims[:-2], dims[-2]
        axes = tuple((axis, _read(group, axis, location)) for axis in axis_names)
        wi_dir = _read(group, f"{wi_dim}_dir", location)
        fattrs = decode_attrs(dict(arr.attrs))
        printer, profile = fattrs.get("printer"), fattrs.get("profile")
        if not isinstance(printer, str) or not isinstance(profile, str):
            raise GamutStoreError(f"{location}: array {name!r} lacks its 'printer' and 'profile' attributes")
        if arr.shape[-1] != grid.size or arr.shape[-2] != len(wi_dir) or arr.shape[:-2] != tuple(len(v) for _, v in axes):
            raise GamutStoreError(f"{location}: array {name!r} of shape {arr.shape} disagrees with its coordinates "
                                  f"(axes {[len(v) for _, v in axes]}, {wi_dim} {len(wi_dir)}, wo {grid.size} = {bins}^2)")
        tables = (cached_array(arr, location, attrs.get("sweep_id"), Path(table_cache))
                  if table_cache is not None and not is_url(location) else read_array(arr, location, attrs.get("sweep_id")))
        stderr = (read_array(group[f"{name}_stderr"], location, attrs.get("sweep_id"))
                  if with_stderr and f"{name}_stderr" in group else None)
        if LEGACY_GROUND in axis_names:
            axes, tables, stderr = _printable_slice(location, name, axes, tables, stderr)
        out.append(FamilyTables(name, printer, profile, axes, tables, wi_dir, stderr))
    return Gamut(tuple(out), grid)


def read_array(arr: Any, location: str, sweep_id: object = None) -> np.ndarray:
    """Return a whole array; where it fails to decode, every shard that decodes and NaN for each one that does not.

    Each shard left out is logged as an error (module notes). ``sweep_id`` (the store's attribute) names the
    sweep in the repair command.
    """
    try:
        return np.asarray(arr[...])
    except Exception as exc:  # a decoding error somewhere in the array: find the shards it is in
        log.warning("%s: array %s fails to decode (%s: %s); reading it shard by shard", location, arr.path,
                    type(exc).__name__, exc)
    out = np.full(arr.shape, np.nan, dtype=arr.dtype)
    read_shards(arr, out, location, sweep_id)
    return out


def cached_array(arr: Any, location: str, sweep_id: object, cache: Path) -> np.ndarray:
    """Return a family's array as a read-only memory map of its copy in ``cache``, written first if absent (module notes).

    The copy is written a slab of shards at a time, so reading a gamut larger than the memory needs one slab of it
    at a time. An array with a damaged shard (or one that cannot be read now, e.g. a shard a sweep is writing) is
    not kept: its copy, NaN where a shard failed (as :func:`read_array` leaves it), is mapped by this process alone
    and unlinked, so the next start reads the store again. An array whose folder lists no files, and every array
    where the platform has no ``fcntl`` (the lock below), is read into memory by :func:`read_array`.
    """
    root = local_path(location).expanduser().resolve()
    files = sorted(p for p in (root / arr.path).rglob("*") if p.is_file())
    if fcntl is None or not files:
        return read_array(arr, location, sweep_id)
    digest = hashlib.sha256()
    for path in files:
        st = path.stat()
        digest.update(f"{path.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    folder = _private_folder(cache) / hashlib.sha256(str(root).encode()).hexdigest()[:16]  # this store's copies
    folder.mkdir(mode=0o700, exist_ok=True)
    name = arr.path.replace("/", "_")
    final = folder / f"{name}-{digest.hexdigest()[:16]}.npy"
    with open(folder / f"{name}.lock", "a+b") as lock:
        # one process decodes, the others wait and map its file: two copies of one inode are not shared
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not final.exists():
            for stale in folder.glob(f"{name}.*.partial"):  # left by a process that died while decoding
                stale.unlink(missing_ok=True)
            fd, part_name = tempfile.mkstemp(dir=folder, prefix=f"{name}.", suffix=".partial")
            os.close(fd)
            part = Path(part_name)
            out = np.lib.format.open_memmap(part, mode="w+", dtype=arr.dtype, shape=arr.shape)
            out[...] = np.nan
            bad = read_shards(arr, out, location, sweep_id)
            out.flush()
            del out
            if bad:  # mapped, then unlinked: this process's alone, gone when it exits, read again at the next start
                private = np.load(part, mmap_mode="r")
                part.unlink(missing_ok=True)
                log.warning("%s: %s is not cached while %d shard(s) fail to read", location, arr.path, bad)
                return private
            os.replace(part, final)
            log.info("%s: %s decoded into %s (%.2f GiB, memory-mapped)", location, arr.path, final,
                     final.stat().st_size / 2**30)
            for old in folder.glob(f"{name}-*.npy"):  # the family's copies from before the store's last write
                if old != final:
                    old.unlink(missing_ok=True)  # a process that maps it keeps reading it
        return np.load(final, mmap_mode="r")  # under the lock: no other process replaces it meanwhile


def _private_folder(cache: Path) -> Path:
    """Make ``cache`` (mode 0700) if absent; refuse one that is a link or belongs to another user (a shared /tmp)."""
    cache.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = os.lstat(cache)
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise GamutStoreError(f"the table cache {cache} is a link, belongs to another user or is writable by others; "
                              "set GAMUT_TABLE_CACHE to a folder of this user's (or 'memory')")
    return cache


#: bytes of an array read at once by :func:`read_shards` (whole shards along the first axis)
SLAB_BYTES = 1 << 28


def read_shards(arr: Any, out: np.ndarray, location: str, sweep_id: object = None) -> int:
    """Read ``arr`` into ``out`` (NaN-filled, the array's shape) a slab of whole shards at a time; return the bad shards.

    A slab is :data:`SLAB_BYTES` (or one shard's extent along the first axis, if larger); one that fails to decode is
    read again shard by shard, and a damaged shard stays NaN, logged.
    """
    step = arr.shards or arr.chunks
    dims = list(getattr(arr.metadata, "dimension_names", None) or [f"dim{k}" for k in range(arr.ndim)])
    repair = f"gamut sweep verify {sweep_id} --repair" if isinstance(sweep_id, int) else "gamut sweep verify ID --repair"
    bad = 0
    row_bytes = int(np.prod(arr.shape[1:], dtype=np.int64)) * arr.dtype.itemsize
    rows = max(step[0], SLAB_BYTES // max(row_bytes, 1) // step[0] * step[0])
    for start in range(0, arr.shape[0], rows):
        slab = slice(start, min(start + rows, arr.shape[0]))
        try:
            out[slab] = arr[slab]
            continue
        except Exception as exc:  # a damaged shard in the slab: found below, shard by shard
            log.debug("%s: %s[%d:%d] fails to decode (%s); reading its shards one by one", location, arr.path,
                      slab.start, slab.stop, exc)
        inner = (range(slab.start, slab.stop, step[0]), *(range(0, n, s) for n, s in zip(arr.shape[1:], step[1:], strict=True)))
        for corner in itertools.product(*inner):
            region = tuple(slice(a, min(a + s, n)) for a, s, n in zip(corner, step, arr.shape, strict=True))
            try:
                out[region] = arr[region]
            except Exception as exc:  # this shard is damaged: left out (NaN), named in the log
                bad += 1
                where = ", ".join(f"{d}[{r.start}:{r.stop}]" for d, r in zip(dims[:-2], region, strict=False))
                log.error("%s: shard %s of %s is damaged and left out of the gamut (%s: %s); %s rewrites it", location,
                          where or "0", arr.path, type(exc).__name__, exc, repair)
    if bad:
        log.error("%s: %d shard(s) of %s left out; the rest of it is served", location, bad, arr.path)
    return bad


def _printable_slice(location: str, name: str, axes: tuple[tuple[str, np.ndarray], ...], tables: np.ndarray,
                     stderr: np.ndarray | None) -> tuple[tuple[tuple[str, np.ndarray], ...], np.ndarray, np.ndarray | None]:
    """Keep the ``ground = true`` slice of an old store's family and drop the axis (module notes)."""
    k = [n for n, _ in axes].index(LEGACY_GROUND)
    values = np.asarray(axes[k][1])
    hits = np.flatnonzero(values.astype(bool)) if values.dtype == bool else np.flatnonzero(values == 1)
    hint = ("ground noise is now part of the dlp profile and no longer an axis; re-sweep with the current spec "
            "(remove the ground axis, then gamut sweep run SPEC.yaml, or gamut sweep run --preset small)")
    if len(hits) == 0:
        raise GamutStoreError(f"{location}: {name} holds only ideal-printer tables (ground = false), which no printer "
                              f"makes; {hint}")
    i = int(hits[0])
    log.warning("%s: %s was swept over ground %s; only ground = true (what the printer makes) is read, the ideal-printer "
                "half is left out; %s", location, name, values.tolist(), hint)
    kept = tuple(a for j, a in enumerate(axes) if j != k)
    return kept, np.take(tables, i, axis=k), None if stderr is None else np.take(stderr, i, axis=k)
