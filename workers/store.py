"""The gamut store: one Zarr v3 group per sweep, at a local path or an ``s3://`` URL (DESIGN section 7).

======================================  ====================================  ===========================
array                                   dimensions                            contents
======================================  ====================================  ===========================
``<family>``                            (axes..., wi or wi_aniso, wo)         bin-average BRDF [1/sr]
``<family>_stderr``                     same                                  its standard error [1/sr]
``m``, ``alpha``, ``A``, ...            (axis)                                axis values (units in attrs)
``wi_dir`` / ``wi_aniso_dir``           (wi, xyz) / (wi_aniso, xyz)           incident unit vectors
``theta_i_deg``, ``phi_i_deg``          (wi)                                  incidence angles [deg]
``theta_i_aniso_deg``, ``phi_i_aniso_deg``  (wi_aniso)                        incidence angles [deg]
``wo_dir``                              (wo, xyz)                             exit bin centres
``wo_solid_angle``                      (wo)                                  bin solid angles [sr]
``wo_projected_solid_angle``            (wo)                                  int_bin cos theta d omega [sr]
``reference/<family>`` (+ ``_stderr``)  as ``<family>``                       ideal printer, comparison only
======================================  ====================================  ===========================

Every top-level family array is printable (attribute ``printable = true``):
each of its tables is a setting the profile's printer can be given, simulated
with everything the printer does by itself (the DLP ground noise included).
The subgroup ``reference`` exists only for ``compare: {ideal_printer: true}``
and holds the same DLP families simulated without ground noise, with
coordinates of its own; arrays there carry ``printable = false`` and are
never read by the gamut reader, so they are never matched nor become recipes.

The BRDF arrays are float32 (a Monte Carlo table's relative error is 1e-3
or more, float32 resolves 1e-7), Blosc-zstd with byte shuffle and a CRC-32C
checksum per chunk (zarr's ``crc32c`` codec: a chunk whose bytes changed
fails to decode instead of reading as wrong numbers; the shard index has
one too), one table per chunk, ``shard`` tables per shard; tables not computed yet read as NaN
(the fill value), never as a black BRDF. Group attributes: ``format =
"gamut.gamut/1"``, the canonical spec and its hash, the code version.

A new store is claimed before anything else is written to it
(:func:`claim_store`): the group's ``zarr.json`` is created with
exclusive-create semantics (on a local folder written whole beside it and
hard-linked in, which fails where it exists; a conditional ``PUT`` with
``If-None-Match: *`` on S3), so of two sweeps started into one
new store exactly one claims it and the other is refused with
:class:`StoreClaimedError`; the group attribute ``claim`` keeps who made it.

The client creates every array before any task runs; tasks open their
array without consolidated metadata and write whole shards; the metadata is
consolidated once at the end. A local store's writes go through a
``*.partial`` file renamed into place (zarr's LocalStore), so a killed
writer can leave such files behind: :func:`remove_partials` deletes them
before a resume. Object stores replace whole objects and leave nothing.

Checking what was written: :func:`check_unit` reads a unit's block back
and says whether a shard object is missing, fails to decode (a checksum or
a damaged header) or holds NaN (a table never written); stores written
before the checksum codec was added detect only the latter two of these.

``s3://`` URLs go through fsspec (s3fs); the endpoint of an S3-compatible
store is ``GAMUT_S3_ENDPOINT_URL`` (credentials as usual for boto:
``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``).
"""

from __future__ import annotations

import itertools
import json
import os
import re
import socket
import threading
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from gamut import __version__
from gamut.errors import GamutError
from gamut.io.attrs import decode_attrs, encode_attrs
from workers.layout import (
    WI,
    WI_ANISO,
    array_shape,
    chunk_shape,
    incidence_angles,
    incidence_dirs,
    shard_shape,
    wi_dimension,
)
from workers.spec import BASE_ALBEDO, FAMILIES, REFERENCE_PREFIX, FamilySpec, SweepSpec

FORMAT = "gamut.gamut/1"
#: what the ``reference`` group holds (its ``description`` attribute)
IDEAL_PRINTER = ("the DLP families simulated on an ideal printer without its ground noise, for comparison only: no "
                 "printer makes these surfaces, so they are never matched and never become recipes")
#: the group attribute that names who claimed a store (:func:`claim_store`)
CLAIM = "claim"
_URL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*://")


class StoreError(GamutError):
    """The gamut store cannot be opened, or holds something else."""


class StoreClaimedError(StoreError):
    """Another sweep claimed the store first (:func:`claim_store`)."""


def is_url(location: str) -> bool:
    """Whether ``location`` is a URL (``s3://...``) rather than a local path (``file://`` counts as local)."""
    return bool(_URL.match(location)) and not location.startswith("file://")


def local_path(location: str) -> Path:
    """Return the folder of a local store."""
    return Path(location.removeprefix("file://"))


def absolute_location(location: str) -> str:
    """Return ``location`` as the catalog records it: a URL unchanged, a local path made absolute.

    A relative path would name another folder for a command run elsewhere (``gamut sweep status`` from
    another directory would report the store gone).
    """
    return location if is_url(location) else str(local_path(location).expanduser().resolve())


def storage_options() -> dict[str, Any]:
    """Return the fsspec options for object stores: the S3 endpoint from ``GAMUT_S3_ENDPOINT_URL``."""
    endpoint = os.environ.get("GAMUT_S3_ENDPOINT_URL")
    return {"client_kwargs": {"endpoint_url": endpoint}} if endpoint else {}


def open_store(location: str, *, read_only: bool = False) -> Any:
    """Return the zarr store for a local path or a URL."""
    from zarr.storage import FsspecStore, LocalStore

    if is_url(location):
        try:
            return FsspecStore.from_url(location, storage_options=storage_options(), read_only=read_only)
        except (ImportError, ValueError) as exc:
            raise StoreError(f"cannot open {location}: {exc} (s3:// needs pip install 'gamut[s3]')") from exc
    path = local_path(location)
    if not read_only:
        path.mkdir(parents=True, exist_ok=True)
    return LocalStore(path, read_only=read_only)


def store_attrs(location: str) -> dict[str, Any] | None:
    """Return the group attributes of the store at ``location``, or None where there is no Zarr group."""
    import zarr

    if not is_url(location):
        path = local_path(location)
        if not (path / "zarr.json").is_file():
            return None
    try:
        group = zarr.open_group(open_store(location, read_only=True), mode="r", use_consolidated=False)
    except (FileNotFoundError, KeyError, ValueError):
        return None
    return decode_attrs(dict(group.attrs))


def check_new_store(location: str) -> None:
    """Refuse a location that holds anything (a store is never overwritten: that would lose data).

    Raises
    ------
    StoreError
        Naming what is there and what to do.
    """
    attrs = store_attrs(location)
    if attrs is not None and CLAIM in attrs and "sweep_id" not in attrs:
        raise StoreClaimedError(f"{location} was claimed by {_claimant(attrs[CLAIM])}, which recorded no sweep in it "
                                "(yet); choose another --store, or delete the folder if that sweep is gone")
    if attrs is not None:
        sweep = attrs.get("sweep_id")
        hint = f"; resume it with gamut sweep resume {sweep}" if attrs.get("format") == FORMAT and sweep else ""
        raise StoreError(f"{location} already holds a Zarr group{hint}; choose another --store")
    if not is_url(location):
        path = local_path(location)
        if path.is_dir() and [p.name for p in path.iterdir()] == ["zarr.json"]:  # a claim being written elsewhere
            raise StoreClaimedError(f"{location} was claimed by {_claimant(None)} (or its zarr.json is unreadable); "
                                    "choose another --store")
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise StoreError(f"{location} exists and is not empty; choose another --store")
        parent = path.parent if str(path.parent) else Path(".")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot create folder {parent}: {exc.strerror or exc}") from exc
        if not os.access(parent, os.W_OK):
            raise StoreError(f"folder {parent} is not writable")


def _claim_text(spec: SweepSpec) -> bytes:
    """Return the metadata of a claimed store's group: empty, its attribute :data:`CLAIM` naming the claimant."""
    claim = {"name": spec.name, "spec_hash": spec.spec_hash, "driver": f"{socket.gethostname()}:{os.getpid()}",
             "claimed_at": datetime.now(UTC).isoformat(timespec="seconds")}
    return json.dumps({"zarr_format": 3, "node_type": "group", "attributes": encode_attrs({CLAIM: claim})}).encode()


def _claimant(claim: Any) -> str:
    if not isinstance(claim, dict) or not claim:
        return "a sweep whose claim is being written"
    return f"sweep {claim.get('name')!r} of {claim.get('driver')} at {claim.get('claimed_at')}"


def claim_store(location: str, spec: SweepSpec) -> None:
    """Claim a new store for a sweep of ``spec``: create its group's ``zarr.json`` unless it exists, atomically.

    Call it after :func:`check_new_store` and before any other write. The group's attribute :data:`CLAIM`
    names the spec, the driver (``host:pid``) and the time; :func:`create_gamut` then fills the group.

    Raises
    ------
    StoreClaimedError
        If the store is claimed already (another sweep won the race), naming the claimant.
    StoreError
        If the claim cannot be written.
    """
    data = _claim_text(spec)
    if is_url(location):
        try:
            import fsspec

            fs, root = fsspec.core.url_to_fs(location, **storage_options())
            fs.pipe_file(f"{root.rstrip('/')}/zarr.json", data, mode="create")  # S3: PUT with If-None-Match: *
        except FileExistsError:
            raise _claimed(location) from None
        except OSError as exc:
            if "PreconditionFailed" in str(exc) or "412" in str(exc):
                raise _claimed(location) from None
            raise StoreError(f"cannot claim {location}: {exc}") from exc
        except (ImportError, ValueError, TypeError) as exc:
            raise StoreError(f"cannot claim {location}: {exc} (s3:// needs pip install 'gamut[s3]')") from exc
        return
    path = local_path(location)
    # written whole beside the store, then linked in: the link fails where zarr.json exists, and no reader ever sees
    # a claim created but not yet written
    staged = path.parent / f".{path.name}.claim-{os.getpid()}-{threading.get_ident()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
        staged.write_bytes(data)
        os.link(staged, path / "zarr.json")
    except FileExistsError:
        raise _claimed(location) from None
    except OSError as exc:
        raise StoreError(f"cannot claim {location}: {exc.strerror or exc}") from exc
    finally:
        staged.unlink(missing_ok=True)


def _claimed(location: str) -> StoreClaimedError:
    attrs = _try_attrs(location) or {}
    return StoreClaimedError(f"{location} was claimed by another sweep first ({_claimant(attrs.get(CLAIM))}); nothing "
                             "of this sweep was written or recorded; choose another --store")


def _try_attrs(location: str) -> dict[str, Any] | None:
    try:
        return store_attrs(location)
    except (OSError, StoreError, ValueError):  # being written right now
        return None


def release_claim(location: str) -> None:
    """Remove the claim of a store in which nothing else was written (its sweep could not be recorded)."""
    if is_url(location):
        import fsspec

        fs, root = fsspec.core.url_to_fs(location, **storage_options())
        fs.rm_file(f"{root.rstrip('/')}/zarr.json")
        return
    (local_path(location) / "zarr.json").unlink(missing_ok=True)


def _coord(group: Any, name: str, values: np.ndarray, dims: list[str], attrs: dict[str, Any]) -> None:
    a = group.create_array(name, shape=values.shape, dtype=values.dtype, chunks=values.shape, dimension_names=dims,
                           overwrite=True)
    a[...] = values
    a.attrs.update(encode_attrs(attrs))


def _coordinates(group: Any, spec: SweepSpec, families: tuple[FamilySpec, ...]) -> None:
    """Write the incidence, exit-grid and axis coordinates that ``families`` use into ``group``."""
    from gamut.simulate.bins import HemisphereGrid

    grid = HemisphereGrid(spec.bins)
    dims_used = {wi_dimension(f) for f in families}
    for dim in (WI, WI_ANISO):
        if dim not in dims_used:
            continue
        theta, phi = incidence_angles(spec, dim)
        suffix = "" if dim == WI else "_aniso"
        _coord(group, f"{dim}_dir", incidence_dirs(spec, dim), [dim, "xyz"],
               {"units": "1", "long_name": "incident direction (toward the light), local frame"})
        _coord(group, f"theta_i{suffix}_deg", theta, [dim], {"units": "degree"})
        _coord(group, f"phi_i{suffix}_deg", phi, [dim], {"units": "degree"})
    _coord(group, "wo_dir", grid.centres, ["wo", "xyz"], {"units": "1", "long_name": "exit bin centre, local frame"})
    _coord(group, "wo_solid_angle", np.full(grid.size, grid.solid_angle), ["wo"], {"units": "sr"})
    _coord(group, "wo_projected_solid_angle", grid.projected_solid_angle, ["wo"], {"units": "sr"})
    units = {a.name: a.unit for f in FAMILIES.values() for a in f.axes} | {BASE_ALBEDO.name: BASE_ALBEDO.unit}
    for fam in families:
        for axis, values in fam.axes:
            if axis not in group:
                _coord(group, axis, np.asarray(values, dtype=np.float64), [axis], {"units": units[axis]})


def _family_arrays(group: Any, spec: SweepSpec, fam: FamilySpec, attrs: dict[str, Any]) -> None:
    """Create the (empty) arrays ``<family>`` and ``<family>_stderr`` in ``group``."""
    from zarr.codecs import BloscCodec, Crc32cCodec

    compressors = [BloscCodec(cname="zstd", clevel=5, shuffle="shuffle", typesize=4), Crc32cCodec()]
    dim = wi_dimension(fam)
    suffix = "" if dim == WI else "_aniso"
    dims = [a for a, _ in fam.axes] + [dim, "wo"]
    for name, long in ((fam.name, "cosine-weighted bin-average BRDF"), (f"{fam.name}_stderr", "standard error")):
        a = group.create_array(name, shape=array_shape(spec, fam), dtype="float32", chunks=chunk_shape(spec, fam),
                               shards=shard_shape(spec, fam), compressors=compressors, fill_value=np.nan,
                               dimension_names=dims, overwrite=True)
        a.attrs.update(encode_attrs({"units": "1/sr", "long_name": long, "printer": fam.definition.printer,
                                     "profile": spec.profiles[fam.definition.printer],
                                     "coordinates": f"theta_i{suffix}_deg phi_i{suffix}_deg", **attrs}))


def create_gamut(location: str, spec: SweepSpec, sweep_id: int) -> None:
    """Create the group, its coordinates and the (empty) family arrays; nothing is consolidated yet.

    With ``compare: {ideal_printer: true}`` the comparison arrays go into the subgroup ``reference`` with
    coordinates of their own (so ``xarray.open_zarr(store, group="reference")`` labels them too); the gamut
    reader (:func:`api.gamut_store.load_gamut`) reads only the families at the top level.
    """
    import zarr

    group = zarr.open_group(open_store(location), mode="a", zarr_format=3, use_consolidated=False)
    _coordinates(group, spec, spec.families)
    for fam in spec.families:
        _family_arrays(group, spec, fam, {"printable": True})
    if spec.reference_families:
        ref = group.require_group(REFERENCE_PREFIX.rstrip("/"))
        ref.attrs.update(encode_attrs({"comparison": "ideal printer", "printable": False, "description": IDEAL_PRINTER}))
        _coordinates(ref, spec, spec.reference_families)
        for fam in spec.reference_families:
            _family_arrays(ref, spec, fam, {"printable": False, "comparison": "ideal printer", "ground_noise": False})
    # attributes netCDF can hold (strings, numbers): nested ones (the spec, the claim) as JSON text, listed in
    # json_attrs, so that xarray.open_zarr(store).to_netcdf(...) works; store_attrs() decodes them
    attrs = decode_attrs(dict(group.attrs)) | {
        "format": FORMAT, "name": spec.name, "sweep_id": sweep_id, "spec": spec.to_dict(), "spec_hash": spec.spec_hash,
        "code_version": __version__, "bins": spec.bins,
        "bin_average": "cosine-weighted (power through the bin / projected solid angle)"}
    group.attrs.update(encode_attrs(attrs))


def write_block(location: str, family: str, start: tuple[int, ...], stop: tuple[int, ...], brdf: np.ndarray,
                stderr: np.ndarray) -> int:
    """Write a block of whole shards of ``family``'s arrays; return the bytes the block holds uncompressed."""
    import zarr

    region = tuple(slice(a, b) for a, b in zip(start, stop, strict=True))
    store = open_store(location)
    for name, values in ((family, brdf), (f"{family}_stderr", stderr)):
        arr = zarr.open_array(store, path=name, mode="r+")
        arr[region] = np.asarray(values, dtype=np.float32)
    return int(brdf.size * 4 * 2)


def _unit_arrays(location: str, family: str) -> list[tuple[str, Any]]:
    import zarr

    store = open_store(location, read_only=True)
    return [(name, zarr.open_array(store, path=name, mode="r")) for name in (family, f"{family}_stderr")]


def unit_objects(location: str, family: str, start: tuple[int, ...], stop: tuple[int, ...]) -> list[str]:
    """Return the keys (paths in the store) of the shard objects that hold a block of ``family``'s two arrays."""
    keys = []
    for name, arr in _unit_arrays(location, family):
        shards = arr.shards or arr.chunks
        grid = [range(a // s, -(-b // s)) for a, b, s in zip(start, stop, shards, strict=False)]
        for coords in itertools.product(*grid):
            keys.append(f"{name}/{arr.metadata.encode_chunk_key((*coords, *([0] * (arr.ndim - len(coords)))))}")
    return keys


def stored_objects(location: str) -> set[str]:
    """Return the keys of every object in a store (one listing; empty for a store that is gone)."""
    if not is_url(location):
        root = local_path(location)
        return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()} if root.is_dir() else set()
    import fsspec

    fs, root = fsspec.core.url_to_fs(location, **storage_options())
    prefix = root.rstrip("/") + "/"
    try:
        return {k.removeprefix(prefix) for k in fs.find(prefix)}
    except FileNotFoundError:
        return set()


def missing_objects(location: str, family: str, start: tuple[int, ...], stop: tuple[int, ...],
                    present: set[str] | None = None) -> list[str]:
    """Return the shard objects of a block that the store lacks (deleted, or never written).

    ``present``: the store's keys (:func:`stored_objects`), listed once for many blocks.
    """
    present = stored_objects(location) if present is None else present
    return [k for k in unit_objects(location, family, start, stop) if k not in present]


def check_unit(location: str, family: str, start: tuple[int, ...], stop: tuple[int, ...],
               present: set[str] | None = None) -> str | None:
    """Read a block of ``family``'s two arrays back; return what is wrong with it, or None if it is whole.

    Returns
    -------
    str or None
        ``missing: <keys>`` (shard objects absent; ``present`` as for :func:`missing_objects`),
        ``damaged: <array>: <error>`` (a chunk or shard index
        fails to decode: its checksum, or a damaged header), ``incomplete: <array> holds N NaN values`` (a
        table never written); None when every value decodes and is finite.
    """
    try:
        missing = missing_objects(location, family, start, stop, present)
    except Exception as exc:  # the array's own metadata is gone or unreadable
        return f"missing: {family} cannot be opened ({type(exc).__name__}: {exc})"
    if missing:
        return f"missing: {', '.join(missing)}"
    region = tuple(slice(a, b) for a, b in zip(start, stop, strict=True))
    for name, arr in _unit_arrays(location, family):
        try:
            values = np.asarray(arr[region])
        except Exception as exc:  # any decoding error of this block is the finding (zarr and codecs raise several kinds)
            return f"damaged: {name}: {type(exc).__name__}: {exc}"
        bad = int(np.count_nonzero(~np.isfinite(values)))
        if bad:
            return f"incomplete: {name} holds {bad} NaN values"
    return None


def delete_unit(location: str, family: str, start: tuple[int, ...], stop: tuple[int, ...]) -> None:
    """Delete the shard objects of a block (before it is written again: a damaged shard index is not read)."""
    keys = unit_objects(location, family, start, stop)
    if not is_url(location):
        for key in keys:
            (local_path(location) / key).unlink(missing_ok=True)
        return
    import fsspec

    fs, root = fsspec.core.url_to_fs(location, **storage_options())
    for key in keys:
        try:
            fs.rm_file(f"{root.rstrip('/')}/{key}")
        except FileNotFoundError:
            pass


def consolidate_store(location: str) -> None:
    """Consolidate the group's metadata (what ``xarray.open_zarr`` reads first)."""
    from gamut.io.brdf_zarr import consolidate

    consolidate(open_store(location))


def remove_partials(location: str) -> int:
    """Delete the ``*.partial`` files a killed writer left in a local store; return how many."""
    if is_url(location):
        return 0
    n = 0
    for p in local_path(location).rglob("*.partial"):
        p.unlink(missing_ok=True)
        n += 1
    return n


def stored_bytes(location: str, family: str | None = None) -> int:
    """Bytes on disk of a local store (or of one family's two arrays); 0 for URLs."""
    if is_url(location):
        return 0
    root = local_path(location)
    paths = [root / family, root / f"{family}_stderr"] if family else [root]
    return sum(f.stat().st_size for p in paths for f in p.rglob("*") if f.is_file())
