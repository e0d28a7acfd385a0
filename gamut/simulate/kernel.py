"""The path-tracing kernel: one vectorised Dr.Jit computation per batch (DESIGN section 6).

Each path starts at a uniform point over the periodic cell ``[0, Lx) x [0, Ly)``
just above the tile's highest point, heading along ``-wi``. One iteration of
the symbolic loop casts one segment with Mitsuba's
``scene.ray_intersect_preliminary``, limited to the cell: if the segment hits
a face, the face's material (a per-face index into a table of
:data:`gamut.simulate.materials.PARAMETERS` vectors) is sampled right there as
Dr.Jit arithmetic and the path bounces; if it leaves through a side wall it
is wrapped to the opposite wall (the surface is periodic, so the neighbours
are seen exactly, with no replicated tiles); if it rises above the top plane
it has left the surface, and its direction and weight are returned. The whole
loop compiles to one kernel (symbolic loop); kernels are cached by Dr.Jit
across batches and incidences because every scalar is passed opaque.

Material sampling (the mixture of DESIGN section 6): a part is chosen in
proportion to its albedo estimate, ``mirror``, ``kd``, ``ks_l``, the coat's
Fresnel reflectance ``F(cos theta_i)`` and its diffuse albedo; delta parts
reflect with weight ``C`` (the sum of the estimates), the others draw
``wo`` from the cosine lobe or from the Blinn-Phong half-vector density
``(m + 1) / (2 pi) (n.h)^m`` and are weighted by ``f cos / pdf`` of the
mixture of all non-delta parts (``"schlick"`` lobes: chosen in proportion to
``ks_l`` times their Fresnel factor at ``cos theta_i``, same half vectors).
A clear interface is hit from either side: a path that hits a face from
behind is inside its clear body (``wi.z < 0`` locally); it is reflected with
the Fresnel probability (1 under total internal reflection) or refracted by
Snell's law, with weight 1, so no path state besides its position and
direction is needed.

Self-intersection is avoided by offsetting each bounce along the face
normal by ``2^-16 (1 + |p|_inf)`` tile units (about 500 float32 ulps), to
the side the new direction leaves to (below the face for a refracted path).

Splitting (``splits = K > 1``, :meth:`SceneKernel.trace`): the loop records
each path's first scattering event (point, normal, local ``wi``, material,
and whether it hit at all); afterwards ``K - 1`` more directions are sampled
there and each gets a visibility ray (:func:`_escapes`: the same walk
through the periodic cell with ``scene.ray_test``, an any-hit query, from
the same offset origin as the path's next segment). A sample is binned with
``w_k / K`` where its ray reaches the top plane, with 0 otherwise (below the
face's horizon, into a body, counts as occluded); a path that itself
escapes right after its first event is binned with ``w / K``. A direction
that rises more steeply than any face of a height-field tile
(:func:`escape_slope`) surely escapes and casts no ray: on the benchmark's
dome lattice (m = 100) 14 rays in 15 are saved, on a Lambertian height field
1 in 2, with the same answers. The estimator and its unbiasedness are in
:mod:`gamut.simulate.gonio`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gamut.simulate.backend import load_mitsuba
from gamut.simulate.geometry import Tile
from gamut.simulate.materials import N_PARAMETERS

mi = load_mitsuba()
import drjit as dr  # noqa: E402  (after the variant is set)

INV_PI = 1.0 / math.pi
OFFSET = 2.0**-16


def _fresnel(cos: Any, eta: Any) -> Any:
    """Unpolarised Fresnel reflectance at incidence ``cos`` (>= 0) of an interface of relative index ``eta``.

    ``eta`` is the index on the far side over the index on the near side
    (``< 1`` seen from inside a body); 1 under total internal reflection.
    """
    sin_t2 = (1.0 - cos * cos) / (eta * eta)
    cos_t = dr.safe_sqrt(1.0 - sin_t2)
    rs = (cos - eta * cos_t) / (cos + eta * cos_t)
    rp = (eta * cos - cos_t) / (eta * cos + cos_t)
    return dr.select(sin_t2 >= 1.0, 1.0, 0.5 * (rs * rs + rp * rp))


def _lobe_fresnel(P: list[Any], cos_d: Any) -> tuple[Any, Any]:
    """Return ``(F_1(c), F_2(c))`` of the glossy lobes at ``c = wi.h`` (``ks_l`` for ``"none"``).

    For ``"schlick"``: ``F_l(c) = ks_l + (ks_l / S) (1 - R_m - kd - S) (1 - c)^5``,
    ``S = ks_1 + ks_2`` (:mod:`gamut.simulate.materials` notes).
    """
    r_m, kd, ks1, _m1, ks2, _m2, _eta, _rho, _f_int, _clear, lobe_fresnel = P
    s = ks1 + ks2
    x = 1.0 - dr.clip(cos_d, 0.0, 1.0)
    x2 = x * x
    rise = dr.maximum(1.0 - r_m - kd - s, 0.0) * (x2 * x2 * x) / dr.maximum(s, 1e-30)
    schlick = lobe_fresnel > 0.5
    return dr.select(schlick, ks1 + ks1 * rise, ks1), dr.select(schlick, ks2 + ks2 * rise, ks2)


def _weights(P: list[Any], cos_i: Any) -> tuple[Any, Any, Any, Any, Any]:
    """Albedo estimates of the parts at incidence ``cos_i``: (delta, cosine-lobe, coat Fresnel F_i, lobe 1, lobe 2)."""
    r_m, kd, _ks1, _m1, _ks2, _m2, eta, rho, f_int, _clear, _lf = P
    coated = eta > 1.0
    f_i = dr.select(coated, _fresnel(cos_i, eta), 0.0)
    c_cd = dr.select(coated, (1.0 - f_i) * rho * (1.0 - f_int) / (1.0 - rho * f_int), 0.0)
    c1, c2 = _lobe_fresnel(P, cos_i)
    return r_m + f_i, kd + c_cd, f_i, c1, c2


def eval_material(P: list[Any], wi: Any, wo: Any) -> tuple[Any, Any]:
    """Non-delta BRDF [1/sr] of ``P`` and its sampling density [1/sr] at local ``wi``, ``wo``.

    The density is that of :func:`sample_material` restricted to its non-delta
    parts (it integrates to the non-delta share of the mixture).
    """
    _r_m, kd, ks1, m1, ks2, m2, eta, rho, f_int, _clear, lobe_fresnel = P
    c_delta, c_cos, f_i, c1, c2 = _weights(P, wi.z)
    total = c_delta + c_cos + c1 + c2
    cos_o = wo.z
    hv = dr.normalize(wi + wo)
    ch = dr.maximum(hv.z, 0.0)
    oh = dr.maximum(dr.dot(wo, hv), 1e-12)
    d1 = dr.power(ch, m1)
    d2 = dr.power(ch, m2)
    pdf = c_cos * cos_o * INV_PI + c1 * (m1 + 1.0) * d1 / (8.0 * math.pi * oh) + c2 * (m2 + 1.0) * d2 / (8.0 * math.pi * oh)
    coat = (1.0 - f_i) * (1.0 - _fresnel(cos_o, eta)) * rho * INV_PI / (eta * eta * (1.0 - rho * f_int))
    f_coat = dr.select(eta > 1.0, coat, 0.0)
    # "schlick" lobes: the Ashikhmin-Shirley microfacet form with the Fresnel factor (materials module notes)
    schlick = lobe_fresnel > 0.5
    f1, f2 = _lobe_fresnel(P, oh)
    scale = 1.0 / (oh * dr.maximum(dr.maximum(wi.z, cos_o), 1e-12))
    lobe1 = dr.select(schlick, f1 * (m1 + 1.0) / (8.0 * math.pi) * d1 * scale, ks1 * (m1 + 8.0) / (8.0 * math.pi) * d1)
    lobe2 = dr.select(schlick, f2 * (m2 + 1.0) / (8.0 * math.pi) * d2 * scale, ks2 * (m2 + 8.0) / (8.0 * math.pi) * d2)
    f = kd * INV_PI + lobe1 + lobe2 + f_coat
    ok = (wi.z > 0.0) & (cos_o > 0.0) & (total > 0.0)
    return dr.select(ok, f, 0.0), dr.select(ok, pdf / dr.maximum(total, 1e-30), 0.0)


def sample_material(P: list[Any], wi: Any, u0: Any, u1: Any, u2: Any) -> tuple[Any, Any, Any]:
    """Sample the parametric material ``P`` (gathered parameters) for local ``wi``: (wo, weight, delta?).

    ``weight`` is ``f cos / pdf`` of the mixture (``C`` for the delta parts).
    A clear interface (``clear``) is sampled from either side (``wi.z < 0``:
    the path arrives from inside the body): Fresnel reflection with
    probability ``F``, else Snell transmission (a direction below the local
    horizon from outside, above it from inside), weight 1 either way (the
    power splits exactly as ``F : 1 - F``); total internal reflection has ``F = 1``.
    """
    _r_m, _kd, _ks1, m1, _ks2, m2, eta, _rho, _f_int, clear, _lf = P
    c_delta, c_cos, _, c1, c2 = _weights(P, wi.z)
    total = c_delta + c_cos + c1 + c2
    x = u0 * total
    pick_delta = x < c_delta
    pick_cos = ~pick_delta & (x < c_delta + c_cos)
    pick_l1 = ~pick_delta & ~pick_cos & (x < c_delta + c_cos + c1)
    mirror_dir = mi.Vector3f(-wi.x, -wi.y, wi.z)
    cos_dir = mi.warp.square_to_cosine_hemisphere(mi.Point2f(u1, u2))
    m = dr.select(pick_l1, m1, m2)
    cos_h = dr.power(u1, 1.0 / (m + 1.0))
    sin_h = dr.safe_sqrt(1.0 - cos_h * cos_h)
    sp, cp = dr.sincos(2.0 * math.pi * u2)
    h = mi.Vector3f(sin_h * cp, sin_h * sp, cos_h)
    lobe_dir = 2.0 * dr.dot(wi, h) * h - wi
    wo = dr.select(pick_delta, mirror_dir, dr.select(pick_cos, cos_dir, lobe_dir))
    f, pdf = eval_material(P, wi, wo)
    weight = dr.select(pick_delta, total, f * wo.z / dr.maximum(pdf, 1e-30))
    ok = (wi.z > 0.0) & (wo.z > 0.0) & (total > 0.0)
    # a clear interface: reflect or refract (Snell), from outside (eta) or from inside (1 / eta)
    is_clear = clear > 0.5
    inside = wi.z < 0.0
    eta_rel = dr.select(inside, 1.0 / eta, eta)
    ci = dr.abs(wi.z)
    reflect = u0 < _fresnel(ci, eta_rel)
    cos_t = dr.safe_sqrt(1.0 - (1.0 - ci * ci) / (eta_rel * eta_rel))
    refracted = mi.Vector3f(-wi.x / eta_rel, -wi.y / eta_rel, dr.select(inside, cos_t, -cos_t))
    wo = dr.select(is_clear, dr.select(reflect, mirror_dir, refracted), wo)
    weight = dr.select(is_clear, dr.select(ci > 0.0, 1.0, 0.0), dr.select(ok, weight, 0.0))
    return wo, weight, pick_delta | is_clear


def _bin_index(d: Any, n: Any) -> Any:
    """Exit bin of unit directions ``d`` on the ``n x n`` grid; the Dr.Jit twin of :meth:`HemisphereGrid.bin_index`."""
    q = math.pi / 4.0
    s = dr.rsqrt(1.0 + dr.clip(d.z, 0.0, 1.0))
    px, py = d.x * s, d.y * s
    r = dr.sqrt(px * px + py * py)
    phi = dr.atan2(py, px)
    phi = dr.select(phi < -q, phi + 2.0 * math.pi, phi)
    s1 = phi < q
    s2 = ~s1 & (phi < 3.0 * q)
    s3 = ~s1 & ~s2 & (phi < 5.0 * q)
    a = dr.select(s1, r, dr.select(s2, r * (2.0 * q - phi) / q, dr.select(s3, -r, -r * (6.0 * q - phi) / q)))
    b = dr.select(s1, r * phi / q, dr.select(s2, r, dr.select(s3, -r * (phi - 4.0 * q) / q, -r)))
    nf = mi.Float(n)
    col = mi.UInt32(dr.clip(dr.floor((a + 1.0) * 0.5 * nf), 0.0, nf - 1.0))
    row = mi.UInt32(dr.clip(dr.floor((b + 1.0) * 0.5 * nf), 0.0, nf - 1.0))
    return row * n + col


def _compact_bits(x: Any) -> Any:
    """Every second bit of ``x`` (the x or y coordinate of a Morton code)."""
    x = x & 0x55555555
    x = (x | (x >> 1)) & 0x33333333
    x = (x | (x >> 2)) & 0x0F0F0F0F
    x = (x | (x >> 4)) & 0x00FF00FF
    return (x | (x >> 8)) & 0x0000FFFF


def _origins(rng: Any, idx: Any, strata: Any, level: Any, size: list[Any]) -> Any:
    """Path origins on the top plane: stratified along a Morton curve, uniform for the remainder.

    Paths ``idx < strata_blocks * 4^level`` (``strata`` of them) fall in the
    Morton-ordered ``2^level x 2^level`` strata of the cell, one path per
    stratum per block of ``4^level`` consecutive paths, jittered uniformly
    inside the stratum: each complete block is an unbiased stratified sample,
    and neighbouring lanes start close together, which keeps the BVH
    traversal coherent. The remaining paths start uniformly at random.
    """
    lx, ly, ztop = size
    ux, uy = rng.next_float32(), rng.next_float32()
    code = mi.UInt32(idx & ((mi.UInt64(1) << mi.UInt64(2 * level)) - 1))
    res = mi.Float(mi.UInt32(1) << level)
    sx = (mi.Float(_compact_bits(code)) + ux) / res
    sy = (mi.Float(_compact_bits(code >> 1)) + uy) / res
    stratified = idx < strata
    return mi.Point3f(dr.select(stratified, sx, ux) * lx, dr.select(stratified, sy, uy) * ly, ztop)


def _gather_material(table: Any, index: Any) -> list[Any]:
    """Gather the :data:`~gamut.simulate.materials.PARAMETERS` vector of material ``index`` from the flat ``table``."""
    base = index * N_PARAMETERS
    return [dr.gather(mi.Float, table, base + k) for k in range(N_PARAMETERS)]


def _cell_limits(o: Any, d: Any, lx: Any, ly: Any, ztop: Any) -> tuple[Any, Any, Any, Any, Any]:
    """Distances along ``d`` from ``o`` to the cell's side walls (x, y), its top plane, the nearer wall and the segment's end."""
    inf = mi.Float(math.inf)
    tx = dr.select(d.x > 0, (lx - o.x) / d.x, dr.select(d.x < 0, -o.x / d.x, inf))
    ty = dr.select(d.y > 0, (ly - o.y) / d.y, dr.select(d.y < 0, -o.y / d.y, inf))
    tz = dr.select(d.z > 0, (ztop - o.z) / d.z, inf)
    twall = dr.minimum(tx, ty)
    return tx, ty, tz, twall, dr.maximum(dr.minimum(twall, tz), 0.0)


def _wrap(p: Any, d: Any, tx: Any, ty: Any, lx: Any, ly: Any) -> Any:
    """Move the point ``p`` on a side wall to the opposite wall (the surface is periodic)."""
    wrap_x = tx <= ty
    wrap_y = ty <= tx
    px = dr.select(wrap_x, dr.select(d.x > 0, 0.0, lx), dr.clip(p.x, 0.0, lx))
    py = dr.select(wrap_y, dr.select(d.y > 0, 0.0, ly), dr.clip(p.y, 0.0, ly))
    return mi.Point3f(px, py, p.z)


@dr.syntax
def _trace(
    scene: Any, normals: Any, face_material: Any, table: Any, size: Any, wi: Any,
    seed: Any, offset: Any, n: int, strata: Any, level: Any, max_bounces: Any, max_segments: Any,
) -> tuple[Any, ...]:
    lx, ly, ztop = size
    idx = dr.arange(mi.UInt64, n) + offset
    # lane i of a PCG32 array uses (initstate + i, initseq + i): path p = offset + i gets (seed + p, p) whatever the batch
    rng = mi.PCG32(size=n, initstate=seed + offset, initseq=offset)
    o = _origins(rng, idx, strata, level, size)
    d = mi.Vector3f(-wi)
    w = mi.Float(1.0)
    active = mi.Bool(True)
    escaped = mi.Bool(False)
    bounces = mi.UInt32(0)
    segments = mi.UInt32(0)
    # the first scattering event, kept for the splitting estimator (see SceneKernel.trace)
    first_n = mi.Vector3f(0.0, 0.0, 1.0)
    first_wi = mi.Vector3f(0.0, 0.0, 1.0)
    first_wo = mi.Vector3f(0.0, 0.0, -1.0)
    first_p = mi.Point3f(0.0, 0.0, 0.0)
    first_mat = mi.UInt32(0)
    first_hit = mi.Bool(False)
    while active:
        tx, ty, tz, twall, tmax = _cell_limits(o, d, lx, ly, ztop)
        ray = mi.Ray3f(o, d, tmax, 0.0, [])
        pi = scene.ray_intersect_preliminary(ray, coherent=False, active=active)
        segments += 1
        if pi.is_valid():
            p = ray(pi.t)
            nrm = mi.Vector3f(dr.gather(mi.Vector3f, normals, pi.prim_index))
            frame = mi.Frame3f(nrm)
            mat = dr.gather(mi.UInt32, face_material, pi.prim_index)
            wi_local = frame.to_local(-d)
            wo, weight, _ = sample_material(
                _gather_material(table, mat), wi_local, rng.next_float32(), rng.next_float32(), rng.next_float32(),
            )
            first = bounces == 0
            first_n = dr.select(first, nrm, first_n)
            first_wi = dr.select(first, wi_local, first_wi)
            first_wo = dr.select(first, frame.to_world(wo), first_wo)
            first_p = dr.select(first, p, first_p)
            first_mat = dr.select(first, mat, first_mat)
            first_hit |= first
            # a path that has made its max_bounces bounces and hits the surface again stops here, truncated
            over = bounces >= max_bounces
            d = dr.select(over, d, frame.to_world(wo))
            w = dr.select(over, w, w * weight)
            bounces += dr.select(over, 0, 1)
            eps = OFFSET * (1.0 + dr.max(dr.abs(p)))
            # leave on the side the new direction points to (transmitted: into the body; inside: back in)
            o = mi.Point3f(p + nrm * dr.select(wo.z < 0.0, -eps, eps))
            active &= ~over & (weight > 0.0)
        else:
            if (d.z > 0) & (tz <= twall):
                escaped = mi.Bool(True)
                active = mi.Bool(False)
            else:
                o = _wrap(ray(twall), d, tx, ty, lx, ly)
        active &= segments < max_segments
    return d, w, escaped, segments, bounces, first_n, first_wi, first_wo, first_p, first_mat, first_hit


@dr.syntax
def _escapes(scene: Any, size: Any, o: Any, d: Any, active: Any, max_segments: Any) -> tuple[Any, Any]:
    """Visibility of the sky from ``o`` along ``d``: (escaped, segments cast).

    The ray walks the periodic cell exactly as a path's segment does in
    :func:`_trace` (limited to the cell, wrapped through the side walls) and
    escapes when it rises through the top plane without hitting a face
    (``scene.ray_test``, an any-hit query). A ray still inside after
    ``max_segments`` segments counts as occluded, as a path stopped by that
    limit counts as truncated. Lanes not ``active`` cast nothing and do not escape.
    """
    lx, ly, ztop = size
    escaped = mi.Bool(False)
    segments = mi.UInt32(0)
    active = mi.Bool(active)
    while active:
        tx, ty, tz, twall, tmax = _cell_limits(o, d, lx, ly, ztop)
        ray = mi.Ray3f(o, d, tmax, 0.0, [])
        hit = scene.ray_test(ray, active)
        segments += 1
        if hit:
            active = mi.Bool(False)
        else:
            if (d.z > 0) & (tz <= twall):
                escaped = mi.Bool(True)
                active = mi.Bool(False)
            else:
                o = _wrap(ray(twall), d, tx, ty, lx, ly)
        active &= segments < max_segments
    return escaped, segments


#: extra first-event samples evaluated in one kernel: fusing 8 takes about 25 % less CPU than one kernel each, and
#: compiles in about 1.5 s (once: Dr.Jit caches kernels on disk); all 63 of splits = 64 in one kernel took 18 s
FUSED_SAMPLES = 8
#: tile kinds (``Tile.description["kind"]``) that are height fields over their cell, for :func:`escape_slope`
HEIGHT_FIELDS = frozenset({"flat", "slab", "heightfield", "dome_lattice"})


def escape_slope(normals: np.ndarray) -> float:
    """Rise over run above which a ray from the surface surely escapes: the steepest face's slope (inf if any is vertical).

    For a tile that is a height field over its cell (:data:`HEIGHT_FIELDS`;
    a clear dome's footprint lies under its dome, the base under the domes),
    the upper envelope ``E`` rises by at most ``s = max_f |n_xy| / |n_z|``
    per unit of horizontal distance, so a ray leaving a point of ``E`` with
    ``d_z / |d_xy| > s`` stays above it: it reaches the sky, and needs no
    visibility ray. A first hit is on ``E`` (the incident ray comes from
    above). The bound is widened by ``1e-3`` (relative and absolute) for the
    mesh's float32 rounding. Not valid for a surface with overhangs.
    """
    n = np.asarray(normals, float)
    n = n[np.linalg.norm(n, axis=1) > 0.5]  # degenerate faces have no normal
    if len(n) == 0:
        return math.inf
    with np.errstate(divide="ignore"):
        slope = float(np.max(np.hypot(n[:, 0], n[:, 1]) / np.abs(n[:, 2])))
    return slope * (1.0 + 1e-3) + 1e-3 if math.isfinite(slope) else math.inf


MAX_LEVEL = 10


def stratification(total: int) -> tuple[int, int]:
    """(level, stratified paths) for ``total`` paths: ``4^level <= total`` strata (level <= 10), whole blocks only."""
    level = 0
    while level < MAX_LEVEL and 4 ** (level + 1) <= total:
        level += 1
    block = 4**level
    return level, (total // block) * block


@dataclass(frozen=True)
class Batch:
    """One batch of traced paths (numpy, float64).

    Attributes
    ----------
    bin : (n,) int
        Exit bin on the hemisphere grid (meaningful where ``escaped``).
    key : (n,) int
        ``(path mod groups) * bins^2 + bin`` of the exit (the splitting estimator's accumulator index).
    value : (n,) float
        The exit's contribution to the estimator (>= 0): ``weight``, or
        ``weight / K`` where the path left right after its first scattering
        event (see :meth:`SceneKernel.trace`); 0 where it did not escape.
    split_key : list of K - 1 (n,) int arrays
        The accumulator index of the first scattering event's extra samples
        (see :meth:`SceneKernel.trace`); empty without splitting.
    split_value : list of K - 1 (n,) float32 arrays
        Their contributions, ``w_k / K`` where the sample's direction sees
        the sky, else 0 (always >= 0).
    weight : (n,) float
        Path throughput at exit; 0 for absorbed paths.
    escaped : (n,) bool
        The path left the surface (False: absorbed, or truncated with its weight in ``weight``).
    segments : int
        Ray segments cast (intersection queries, the throughput unit), the
        visibility rays' included.
    visibility_segments : int
        Of ``segments``, those of the extra samples' visibility rays (any-hit queries).
    """

    bin: np.ndarray
    weight: np.ndarray
    key: np.ndarray
    value: np.ndarray
    split_key: list[np.ndarray]
    split_value: list[np.ndarray]
    escaped: np.ndarray
    segments: int
    visibility_segments: int = 0


class SceneKernel:
    """A tile loaded into Mitsuba with its per-face normals and materials, ready to trace.

    Parameters
    ----------
    tile : Tile
        The mesh (front faces up, tile units), its per-face material indices,
        materials, period and top plane.
    """

    def __init__(self, tile: Tile) -> None:
        v = np.ascontiguousarray(tile.vertices, dtype=np.float32)
        f = np.ascontiguousarray(tile.faces, dtype=np.uint32)
        mesh = mi.Mesh("tile", len(v), len(f), has_vertex_normals=False, has_vertex_texcoords=False)
        params = mi.traverse(mesh)
        params["vertex_positions"] = mi.Float(v.ravel())
        params["faces"] = mi.UInt32(f.ravel())
        params.update()
        self.scene = mi.load_dict({"type": "scene", "tile": mesh})
        nrm = tile.face_normals()
        self.normals = mi.Vector3f(*[mi.Float(np.ascontiguousarray(nrm[:, k], dtype=np.float32)) for k in range(3)])
        # the shortcut of escape_slope holds for height fields: the tiles the builders of gamut.simulate.geometry make
        self.escape_slope = escape_slope(nrm) if tile.description.get("kind") in HEIGHT_FIELDS else math.inf
        self.face_material = mi.UInt32(np.ascontiguousarray(tile.face_material, dtype=np.uint32))
        materials = np.stack([m.parameter_vector() for m in tile.materials])
        self.table = mi.Float(np.ascontiguousarray(materials, dtype=np.float32).ravel())
        self.size = [dr.opaque(mi.Float, float(v)) for v in (*tile.period, tile.z_top)]
        self.n_faces = len(f)

    def trace(self, wi: np.ndarray, n: int, seed: int, offset: int, total: int, bins: int = 64, max_bounces: int = 100,
              max_segments: int = 4096, splits: int = 1, groups: int = 1) -> Batch:
        """Trace paths ``offset .. offset + n`` of ``total`` in the stream ``seed`` for incidence ``wi`` (unit, z > 0).

        Exit directions are binned on the ``bins x bins`` hemisphere grid
        inside the kernel. With ``splits = K > 1`` the first scattering event
        of each path is sampled ``K - 1`` more times (the material alone,
        from an independent stream) and each extra direction gets a
        visibility ray (:func:`_escapes`); those that see the sky are binned
        with ``w_k / K`` (``split_key``, ``split_value``), and a path that
        itself leaves right after its first event is binned with ``w / K``
        instead of ``w`` (``value``): the estimator of
        :func:`gamut.simulate.gonio.simulate_brdf`, every term >= 0. A
        direction below the face's local horizon (into the body) is
        occluded, not escaped.
        """
        level, strata = stratification(total)
        wi_dr = mi.Vector3f(*[dr.opaque(mi.Float, float(c)) for c in wi])
        nb = dr.opaque(mi.UInt32, bins)
        d, w, esc, seg, bounces, fn, fwi, fwo, fp, fmat, fhit = _trace(
            self.scene, self.normals, self.face_material, self.table, self.size, wi_dr,
            dr.opaque(mi.UInt64, seed), dr.opaque(mi.UInt64, offset), n, dr.opaque(mi.UInt64, strata),
            dr.opaque(mi.UInt32, level), dr.opaque(mi.UInt32, max_bounces), dr.opaque(mi.UInt32, max_segments),
        )
        k = _bin_index(d, nb)
        group = mi.UInt32((dr.arange(mi.UInt64, n) + dr.opaque(mi.UInt64, offset)) % dr.opaque(mi.UInt64, groups))
        base = group * nb * nb
        key = base + k
        # the path saw the sky from its first event: its first sample escaped (V_0 = 1)
        direct = esc & (bounces == 1) & fhit & (dr.dot(fwo, fn) > 0.0)
        value = dr.select(esc, dr.select(direct, w * (1.0 / splits), w), 0.0)
        dr.eval(k, key, w, esc, seg, value, fn, fwi, fp, fmat, fhit)
        split_keys, split_values = [], []
        vis_segments = 0
        if splits > 1:
            # an independent stream for the extra samples: (seed', p) for path p, seed' = seed xor a constant
            rng = mi.PCG32(size=n, initstate=dr.opaque(mi.UInt64, seed ^ 0x5DEECE66D) + dr.opaque(mi.UInt64, offset),
                           initseq=dr.opaque(mi.UInt64, offset))
            frame = mi.Frame3f(fn)
            params = _gather_material(self.table, fmat)
            # the visibility ray leaves the first hit where the path's next segment does (kernel _trace's offset)
            origin = mi.Point3f(fp + fn * (OFFSET * (1.0 + dr.max(dr.abs(fp)))))
            limit = dr.opaque(mi.UInt32, max_segments)
            slope2 = dr.opaque(mi.Float, min(self.escape_slope, 1e18) ** 2)
            inv_k = 1.0 / splits
            dr_keys, dr_values, dr_segments = [], [], []
            for _ in range(splits - 1):
                wo, weight, *_ = sample_material(params, fwi, rng.next_float32(), rng.next_float32(), rng.next_float32())
                wo_world = frame.to_world(wo)
                candidate = fhit & (wo.z > 0.0) & (weight > 0.0)
                # steeper than any face: it clears the surface (escape_slope), no ray needed
                sure = candidate & (wo_world.z > 0.0) & (wo_world.z * wo_world.z > slope2 * (wo_world.x**2 + wo_world.y**2))
                sees, vseg = _escapes(self.scene, self.size, origin, wo_world, candidate & ~sure, limit)
                split_key = base + _bin_index(wo_world, nb)
                split_value = dr.select(sees | sure, weight * inv_k, 0.0)
                dr_keys.append(split_key)
                dr_values.append(split_value)
                dr_segments.append(vseg)
                if len(dr_keys) % FUSED_SAMPLES == 0:
                    dr.eval(dr_keys[-FUSED_SAMPLES:], dr_values[-FUSED_SAMPLES:], dr_segments[-FUSED_SAMPLES:], rng.state)
            dr.eval(dr_keys, dr_values, dr_segments)
            split_keys = [np.asarray(x, dtype=np.int64) for x in dr_keys]
            split_values = [np.asarray(x) for x in dr_values]
            vis_segments = sum(int(np.asarray(x, dtype=np.int64).sum()) for x in dr_segments)
        return Batch(
            bin=np.asarray(k, dtype=np.int64), weight=np.asarray(w, dtype=np.float64), escaped=np.asarray(esc, dtype=bool),
            key=np.asarray(key, dtype=np.int64), value=np.asarray(value, dtype=np.float64),
            split_key=split_keys, split_value=split_values,
            segments=int(np.asarray(seg, dtype=np.int64).sum()) + vis_segments, visibility_segments=vis_segments,
        )

    def raycast_ceiling(self, wi: np.ndarray, n: int, seed: int = 0, full: bool = False) -> float:
        """Seconds to intersect ``n`` rays of the incident beam with the tile, intersection alone.

        The rays are the paths' first segments: uniform origins over the cell
        on the top plane, direction ``-wi``, limited to the cell. ``full``
        uses ``scene.ray_intersect`` (a full surface interaction) instead of
        ``ray_intersect_preliminary`` (what the kernel calls). This is the
        ceiling the kernel's segment rate is compared with.
        """
        import time

        lx, ly, _ = self.size
        idx = dr.arange(mi.UInt64, n)
        rng = mi.PCG32(size=n, initstate=dr.opaque(mi.UInt64, seed), initseq=dr.opaque(mi.UInt64, 0))
        level, strata = stratification(n)
        o = _origins(rng, idx, dr.opaque(mi.UInt64, strata), dr.opaque(mi.UInt32, level), self.size)
        d = mi.Vector3f(*[dr.opaque(mi.Float, -float(c)) for c in wi])
        tx = dr.select(d.x > 0, (lx - o.x) / d.x, dr.select(d.x < 0, -o.x / d.x, math.inf))
        ty = dr.select(d.y > 0, (ly - o.y) / d.y, dr.select(d.y < 0, -o.y / d.y, math.inf))
        ray = mi.Ray3f(o, d, dr.minimum(tx, ty), 0.0, [])
        dr.eval(ray)
        dr.sync_thread()
        t0 = time.perf_counter()
        if full:
            si = self.scene.ray_intersect(ray)
            dr.eval(si.t, si.p, si.n, si.prim_index)
        else:
            pi = self.scene.ray_intersect_preliminary(ray, coherent=False)
            dr.eval(pi.t, pi.prim_index)
        dr.sync_thread()
        return time.perf_counter() - t0
