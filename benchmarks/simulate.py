"""Benchmark of the virtual gonioreflectometer (issue 3).

Prints, in one run on this machine:

1. path segments per second of the path kernel on two meshes (a Beckmann
   random-cosine height field, 528k triangles, mirror; a PolyJet dome lattice
   at alpha 0.7, 1000 facets, polyjet-black materials), and the raw
   intersection throughput on the same mesh with the same rays (the paths'
   first segments: Morton-stratified origins over the cell, direction -wi,
   limited to the cell), with ``ray_intersect_preliminary`` (what the kernel
   calls) and with ``ray_intersect`` (a full surface interaction): the
   ceiling, and the kernel's ratio to it;
2. the time to one full 64 x 64 BRDF table at a given noise level, against
   the paper's own method in the same run: an orthographic ``mi.render`` per
   view direction of a 5 x 5 replica of the tile under a directional light,
   the radiance summed over the central tile (Mitsuba's ``path`` integrator
   with next-event estimation). Both simulate the same Lambertian
   (albedo 0.8) rough height field, which both methods can do (a delta
   mirror cannot be rendered from the camera under a delta light). The
   per-view method's relative standard error is measured on views in the
   lobe from repeated renders with different seeds; its time to the
   gonioreflectometer's noise is scaled by (error ratio)^2 and multiplied by
   the 4096 views of a table. The gonioreflectometer runs with the plain
   binning estimator (splits=1), the default first-event splitting with
   visibility rays (splits=16) and splits=64; for each, the variance
   reduction against splits=1 at equal paths (the median over the lobe bins
   of the squared ratio of relative standard errors) and at equal time (that
   times the ratio of the table times).

Section 1 also runs the dome lattice at splits=16, where a path casts its
visibility rays (any-hit queries, counted as segments) besides its own
segments, and most of the time goes to sampling and binning the extra
first-event samples; it prints the paths a second against splits=1. On a
shared machine the CPU time of the process is the steadier measure of a
table's cost; section 2 prints it beside the wall-clock time.

Run: ``python benchmarks/simulate.py`` (about two minutes on 2 cores);
``--paths`` sets the paths of a table in section 2, ``--rays`` the rays of
section 1, ``--sections 1`` or ``--sections 2`` runs one section.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gamut.dome import build_dome
from gamut.ndf import make_ndf
from gamut.profiles import load_profile
from gamut.simulate import (
    HemisphereGrid,
    dome_lattice_tile,
    heightfield_tile,
    incidence_directions,
    lambert,
    mirror,
    simulate_brdf,
)
from gamut.simulate.kernel import SceneKernel, dr, mi
from gamut.simulate.mitsuba_bsdf import bsdf_dict
from gamut.simulate.reference import random_cosine_heightfield


def throughput(name, tile, wi, n=1 << 21, repeats=3, splits=1):
    k = SceneKernel(tile)
    k.trace(wi, 1 << 14, 1, 0, n, splits=splits)  # compile
    k.raycast_ceiling(wi, 1 << 14)
    k.raycast_ceiling(wi, 1 << 14, full=True)
    seg, pre, full = [], [], []
    for r in range(repeats):
        t0 = time.perf_counter()
        b = k.trace(wi, n, r, 0, n, splits=splits)
        seg.append(b.segments / (time.perf_counter() - t0))
        pre.append(n / k.raycast_ceiling(wi, n, seed=r))
        full.append(n / k.raycast_ceiling(wi, n, seed=r, full=True))
    s, p, f = max(seg), max(pre), max(full)
    segs_per_path = b.segments / n
    print(f"{name:<34} {tile.n_faces:>8,} {s / 1e6:>9.2f} {segs_per_path:>6.2f} {p / 1e6:>10.2f} {f / 1e6:>10.2f} "
          f"{s / p:>7.2f} {s / f:>7.2f}")
    return s / segs_per_path, getattr(b, "visibility_segments", 0) / n  # 0 for the estimator before visibility rays


def replicated_meshes(tile, copies):
    """The tile and its neighbours ((2 copies + 1)^2 tiles) as one PLY file per material, for the per-view renderer."""
    import os
    import tempfile

    lx, ly = tile.period
    folder = tempfile.mkdtemp(prefix="gamut-bench-")
    files = []
    for mat in range(len(tile.materials)):
        faces = tile.faces[tile.face_material == mat]
        used = np.unique(faces)
        remap = np.full(len(tile.vertices), -1)
        remap[used] = np.arange(len(used))
        v0, f0 = tile.vertices[used], remap[faces]
        v_all, f_all = [], []
        for i in range(-copies, copies + 1):
            for j in range(-copies, copies + 1):
                f_all.append(f0 + len(v0) * len(v_all))
                v_all.append(v0 + np.array([i * lx, j * ly, 0.0]))
        v = np.concatenate(v_all).astype(np.float32)
        f = np.concatenate(f_all).astype(np.uint32)
        mesh = mi.Mesh(f"m{mat}", len(v), len(f), has_vertex_normals=False)
        p = mi.traverse(mesh)
        p["vertex_positions"] = mi.Float(v.ravel())
        p["faces"] = mi.UInt32(f.ravel())
        p.update()
        path = os.path.join(folder, f"m{mat}.ply")
        mesh.write_ply(path)
        files.append(path)
    return files


class PerViewRenderer:
    """The paper's method: one orthographic render per view direction, radiance averaged over the central tile."""

    def __init__(self, tile, wi, res=32, spp=16, copies=2):
        lx, ly = tile.period
        self.centre = np.array([lx / 2, ly / 2, 0.0])
        self.size = max(lx, ly)
        self.res, self.spp = res, spp
        scene = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 16},
            "light": {"type": "directional", "direction": (-wi).tolist(), "irradiance": {"type": "rgb", "value": [1.0] * 3}},
            "sensor": {
                "type": "orthographic",
                "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 10], target=[0, 0, 0], up=[0, 1, 0]),
                "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                "sampler": {"type": "independent", "sample_count": spp},
            },
        }
        for k, (path, mat) in enumerate(zip(replicated_meshes(tile, copies), tile.materials, strict=True)):
            scene[f"shape{k}"] = {"type": "ply", "filename": path, "bsdf": bsdf_dict(mat)}
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self.wi = wi

    def brdf(self, wo, seed, spp=None, res=None):
        """f(wi, wo) [1/sr]: the mean radiance over the central tile / (E cos theta_i)."""
        half = 0.5 * self.size
        up = np.array([0.0, 1.0, 0.0]) if abs(wo[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        eye = self.centre + wo * 10.0 * self.size
        t = mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=self.centre.tolist(), up=up.tolist())
        self.params["sensor.to_world"] = t @ mi.ScalarTransform4f().scale([half, half, 1.0])
        self.params.update()
        img = np.asarray(mi.render(self.scene, self.params, seed=seed, spp=spp or self.spp))[..., 0]
        return float(img.mean()) / self.wi[2]


def time_to_noise(name, tile, paths):
    wi = incidence_directions([30.0])
    grid = HemisphereGrid(64)
    renderer = PerViewRenderer(tile, wi[0])
    print(f"\n   {name}")
    lobe = None
    plain = None
    for splits in (1, 16, 64):
        simulate_brdf(tile, wi, paths=10_000, grid=grid, splits=splits)  # compile
        t0, c0 = time.perf_counter(), time.process_time()
        table = simulate_brdf(tile, wi, paths=paths, grid=grid, seed=1, splits=splits)
        t_ours, c_ours = time.perf_counter() - t0, time.process_time() - c0
        if lobe is None:
            lobe = np.flatnonzero((grid.centres[:, 2] > 0.5) & (table.brdf[0] > 0))
            views = np.random.default_rng(0).choice(lobe, 6, replace=False)
            renderer.brdf(grid.centres[views[0]], 0)  # compile
            per_view, rel_base, agree = [], [], []
            for k in views:
                t1 = time.perf_counter()
                est = [renderer.brdf(grid.centres[k], seed) for seed in range(8)]
                per_view.append((time.perf_counter() - t1) / 8)
                rel_base.append(np.std(est, ddof=1) / np.mean(est))
                agree.append(np.mean(est) / table.brdf[0, k])
            t1 = time.perf_counter()
            for seed in range(8):
                renderer.brdf(grid.centres[views[0]], seed, spp=1)
            t_floor = (time.perf_counter() - t1) / 8  # one sample a pixel: the least a view can cost
            t_view = float(np.mean(per_view))
            r_base = float(np.sqrt(np.mean(np.square(rel_base))))
            print(f"   per-view mi.render: {renderer.res}x{renderer.res} px x {renderer.spp} spp: {t_view * 1e3:.1f} ms a view, "
                  f"relative stderr {r_base:.4f}; 1 spp: {t_floor * 1e3:.1f} ms (the floor of a view)")
            print(f"   check, per-view / gonioreflectometer on the sampled bins: {', '.join(f'{a:.3f}' for a in agree)}")
        rel_ours = float(np.median(table.brdf_stderr[0, lobe] / table.brdf[0, lobe]))
        rel_bins = table.brdf_stderr[0, lobe] / np.maximum(table.brdf[0, lobe], 1e-300)
        if plain is None:
            plain = (rel_bins, t_ours, c_ours)
        reduction = float(np.median((plain[0] / np.where(rel_bins > 0, rel_bins, np.inf)) ** 2))
        t_view_at_noise = max(t_view * (r_base / rel_ours) ** 2, t_floor)  # a view never costs less than a 1-spp render
        t_base = t_view_at_noise * grid.size
        t_ours_at_base = t_ours * (rel_ours / r_base) ** 2  # the gonioreflectometer at the per-view renders' own noise
        print(f"   gonioreflectometer, splits={splits}: {paths:,} paths, {t_ours:.2f} s for the table; median relative "
              f"stderr {rel_ours:.4f} over the {len(lobe)} lobe bins (cos theta_o > 0.5)")
        print(f"     at its noise {rel_ours:.4f}: per-view {t_view_at_noise * 1e3:.1f} ms a view x {grid.size} views = "
              f"{t_base:.1f} s -> speed-up {t_base / t_ours:.1f}x")
        print(f"     variance / splits=1's: {1 / reduction:.4f} at equal paths ({reduction:.1f}x less), "
              f"{reduction * plain[1] / t_ours:.2f}x less at equal time ({reduction * plain[2] / c_ours:.2f}x at equal "
              f"CPU time: {c_ours:.2f} s of CPU for the table)")
        print(f"     at the per-view noise {r_base:.4f}: per-view {t_view * grid.size:.1f} s, "
              f"gonioreflectometer {t_ours_at_base:.1f} s -> speed-up {t_view * grid.size / t_ours_at_base:.1f}x")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--paths", type=int, default=4_000_000, help="paths of a table in section 2 (default 4,000,000)")
    parser.add_argument("--rays", type=int, default=1 << 21, help="paths and rays a measurement in section 1 (default 2^21)")
    parser.add_argument("--sections", default="12", help="which sections to run: 1, 2 or 12 (default)")
    args = parser.parse_args()
    print(f"Mitsuba {mi.__version__}, variant {mi.variant()}, {dr.thread_count()} threads")
    wi = incidence_directions([30.0])[0]
    prof = load_profile("polyjet-black").materials()
    dome = build_dome(make_ndf("blinn-phong", m=100.0), 1000, 2.0)
    if "1" in args.sections:
        print("\n1. path segments per second vs the ray-cast ceiling on the same mesh and rays (theta_i = 30 deg)")
        print(f"{'mesh':<34} {'faces':>8} {'Mseg/s':>9} {'seg/p':>6} {'prelim M/s':>10} {'full M/s':>10} {'/prelim':>7} "
              f"{'/full':>7}")
        n = args.rays
        throughput("Beckmann height field 512^2, mirror",
                   heightfield_tile(random_cosine_heightfield(0.3, seed=1), 1.0, mirror()), wi, n)
        black = dome_lattice_tile(dome, 0.7, prof["dome"], prof["base"])
        plain_rate, _ = throughput("dome lattice a=0.7, polyjet-black", black, wi, n)
        split_rate, vis = throughput("  the same at splits=16", black, wi, n, splits=16)
        print(f"{'':<34}   (splits=16: {split_rate / plain_rate:.2f} of the paths a second of splits=1; 15 extra "
              f"first-event samples a path, {vis:.2f} of them needed a visibility ray)")
        throughput("dome lattice a=0.7, mirror domes", dome_lattice_tile(dome, 0.7, mirror(), lambert(0.5)), wi, n)
    if "2" in args.sections:
        print("\n2. one 64 x 64 table at equal noise, theta_i = 30 deg, against the per-view method on the same materials")
        time_to_noise("PolyJet dome lattice a=0.7, m=100, polyjet-black materials (glossy lobes m=3000 and 150 on a matte "
                      "base)", dome_lattice_tile(dome, 0.7, prof["dome"], prof["base"]), args.paths)
        time_to_noise("Lambertian (0.8) random-cosine height field, 33k triangles",
                      heightfield_tile(random_cosine_heightfield(0.3, n=128, k_min=4, k_max=10, seed=4), 1.0, lambert(0.8)),
                      args.paths)


if __name__ == "__main__":
    main()
