"""Traversal and build throughput of clrestir's BVH (PoCL CPU) against Embree.

Takes a procedural closed mesh (a displaced UV sphere, ~100 k and ~1 M triangles)
and four ray sets: primary (coherent pinhole camera rays), random (uniform origins in
the bounds, uniform directions), one-bounce (cosine rays from the primary hits) and
occlusion (shadow segments from the primary hits to points on an area light).
Prints, per mesh, rays/s of clrestir (all device cores; ``--tree`` picks the tracer:
``bvh8``, the render passes' tree, the default and fastest, or ``bvh2``, both
through ``clrestir.accel.trace``/``occluded``) and of
Embree through ``embreex`` driven from two Python threads, with the ratio clrestir /
Embree, plus the build times (BVH2 build, plus the collapse for bvh8). Both
sides see the same float32 rays in the same process run.

    python benchmarks/bench_traversal.py            # 100 k and 1 M triangles
    python benchmarks/bench_traversal.py --quick    # 100 k only, fewer rays
    python benchmarks/bench_traversal.py --tree bvh2
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time

# numpy's OpenBLAS threads spin for a while after any BLAS call, and on two cores
# they then steal time from whichever tracer runs next (seen in perf as
# blas_thread_server); nothing timed here uses BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bvh_yardsticks import METHODS, build_yardstick
from clrestir import accel, optional
from clrestir.accel import build as B
from clrestir.device import get_device
from clrestir.scene.benchmark_meshes import displaced_sphere


def camera_rays(res: int):
    eye = np.array([0.4, -3.0, 1.2])
    fwd = -eye / np.linalg.norm(eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    s = np.tan(np.radians(22.0))
    u, v = np.meshgrid((np.arange(res) + 0.5) / res * 2 - 1, (np.arange(res) + 0.5) / res * 2 - 1)
    d = fwd + s * (u.reshape(-1, 1) * right + v.reshape(-1, 1) * up)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(eye, d.shape).astype(np.float32), d.astype(np.float32)


def ray_sets(rng, v0, v1, v2, res, device, dbvh):
    """The four ray sets as {name: (origins, dirs, tmax, kind)}."""
    n = res * res
    o_cam, d_cam = camera_rays(res)
    lo, hi = np.minimum(v0.min(0), v2.min(0)), np.maximum(v0.max(0), v2.max(0))
    o_rand = rng.uniform(lo, hi, (n, 3)).astype(np.float32)
    d_rand = rng.standard_normal((n, 3)).astype(np.float32)
    # primary hits -> hit points and geometric normals facing the camera
    t, tri, _, _ = accel.trace(device, dbvh, o_cam, d_cam, np.inf)
    hit = tri >= 0
    p = (o_cam[hit] + t[hit, None] * d_cam[hit]).astype(np.float64)
    order = dbvh.bvh.order[tri[hit]]
    ng = np.cross(v1[order] - v0[order], v2[order] - v0[order]).astype(np.float64)
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    ng *= -np.sign(np.sum(ng * d_cam[hit], 1, keepdims=True))
    origin = (p + 1e-4 * ng).astype(np.float32)
    # cosine-weighted directions about ng (Malley: disk sample lifted to the hemisphere)
    m = len(p)
    a = rng.standard_normal((m, 3))
    tx = np.cross(ng, a)
    tx /= np.linalg.norm(tx, axis=1, keepdims=True)
    ty = np.cross(ng, tx)
    r, phi = np.sqrt(rng.random(m)), 2 * np.pi * rng.random(m)
    d_b = (r * np.cos(phi))[:, None] * tx + (r * np.sin(phi))[:, None] * ty + np.sqrt(1 - r * r)[:, None] * ng
    # shadow segments to an area light (square above the mesh); t in (0, 1 - 1e-4)
    light = np.c_[rng.uniform(-0.5, 0.5, (m, 2)), np.full(m, 2.5)] + [0.8, -0.8, 0.0]
    return {
        "primary": (o_cam, d_cam, np.inf, "closest"),
        "random": (o_rand, d_rand, np.inf, "closest"),
        "one-bounce": (origin, d_b.astype(np.float32), np.inf, "closest"),
        "occlusion": (origin, (light - origin).astype(np.float32), 1.0 - 1e-4, "any"),
    }


class Embree:
    """Embree scene via embreex; queries split over ``threads`` Python threads."""

    def __init__(self, v0, v1, v2, threads=2):
        from embreex import mesh_construction, rtcore_scene

        t0 = time.perf_counter()
        self.scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self.scene, np.stack([v0, v1, v2], 1).astype(np.float32))
        self.scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))  # commits (builds)
        self.build_s = time.perf_counter() - t0
        self.threads = threads

    def run(self, o, d, tmax, kind):
        n = len(o)
        out = np.empty(n, np.int32)
        query = "INTERSECT" if kind == "closest" else "OCCLUDED"
        dist = np.full(n, 1e37 if np.isinf(tmax) else tmax, np.float32)
        cuts = np.linspace(0, n, self.threads + 1).astype(int)

        def work(a, b):
            out[a:b] = self.scene.run(o[a:b], d[a:b], dists=dist[a:b].copy(), query=query, output=0)

        th = [threading.Thread(target=work, args=(cuts[i], cuts[i + 1])) for i in range(self.threads)]
        for x in th:
            x.start()
        for x in th:
            x.join()
        # INTERSECT: primID or -1; OCCLUDED (embreex 4): 0 occluded, -1 free
        return out >= 0


def best_of_pair(fa, fb, repeats):
    """Best times of fa and fb over ``repeats`` rounds, run alternately (a, b, a, b,
    ...) so that a slow spell of this noisy machine hits both sides, not one."""
    ta, tb, ra, rb = np.inf, np.inf, None, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        ra = fa()
        t1 = time.perf_counter()
        rb = fb()
        t2 = time.perf_counter()
        ta, tb = min(ta, t1 - t0), min(tb, t2 - t1)
    return (ta, ra), (tb, rb)


def best_of(fn, repeats):
    best, res = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        best = min(best, time.perf_counter() - t0)
    return best, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="100 k triangles only, 256^2 rays per set, one repeat")
    ap.add_argument("--sizes", type=int, nargs="*", help="triangle counts (default 100000 1000000)")
    ap.add_argument("--res", type=int, help="camera resolution; every set has res^2 rays (default 512)")
    ap.add_argument("--repeats", type=int, help="timed rounds per measurement, clrestir and Embree alternately, "
                    "best kept (default 5)")
    ap.add_argument("--method", default="sah", choices=("sah",) + METHODS,
                    help="BVH2 build: sah (clrestir.accel.build_bvh) or a yardstick of bvh_yardsticks.py")
    ap.add_argument("--tree", default="bvh8", choices=("bvh8", "bvh2"), help="clrestir tracer (default bvh8)")
    args = ap.parse_args(argv)
    sizes = args.sizes or ([100_000] if args.quick else [100_000, 1_000_000])
    res = args.res or (256 if args.quick else 512)
    repeats = args.repeats or (1 if args.quick else 5)

    try:  # probed in a child first: a broken Embree is a message, not a crash mid-run
        embreex = optional.import_embree()
    except optional.Unavailable as e:
        print(f"bench_traversal: {e}", file=sys.stderr)
        return 1
    from importlib.metadata import version

    device = get_device()
    print(f"clrestir ({args.tree}) on {device.device.name.strip() if hasattr(device, 'device') else device}; "
          f"Embree via embreex {version('embreex')} ({embreex.__name__}), 2 Python threads")
    rows = []
    rng = np.random.default_rng(1)
    for size in sizes:
        v0, v1, v2 = displaced_sphere(size)
        n_tri = len(v0)
        t_build, bvh = best_of(lambda: B.build_bvh(v0, v1, v2) if args.method == "sah"
                               else build_yardstick(v0, v1, v2, method=args.method), 1)
        dbvh = accel.DeviceBvh(device, bvh, v0, v1, v2)
        trace, occluded, dtree = accel.trace, accel.occluded, dbvh
        if args.tree == "bvh8":
            t_col, tree = best_of(lambda: accel.collapse8(bvh), 1)
            dtree = accel.DeviceBvh8(device, tree, v0, v1, v2)
        else:
            t_col = 0.0
        emb = Embree(v0, v1, v2)
        rows.append((f"{n_tri / 1e3:.0f}k", "build [s]", t_build + t_col, emb.build_s,
                     f"SAH {bvh.sah_cost:.1f}" + (f", collapse {t_col:.3f} s" if args.tree != "bvh2" else "")))
        sets = ray_sets(rng, v0, v1, v2, res, device, dbvh)
        for name, (o, d, tmax, kind) in sets.items():
            if kind == "closest":
                fn = lambda: trace(device, dtree, o, d, tmax)[1] >= 0
            else:
                fn = lambda: occluded(device, dtree, o, d, tmax)
            fn()  # warm-up: program build
            (t_ours, hit_ours), (t_emb, hit_emb) = best_of_pair(fn, lambda: emb.run(o, d, tmax, kind), repeats)
            agree = np.mean(hit_ours == hit_emb)
            rows.append((f"{n_tri / 1e3:.0f}k", f"{name} [Mrays/s]", len(o) / t_ours / 1e6, len(o) / t_emb / 1e6,
                         f"{len(o)} rays, hit {hit_ours.mean():.2f}, agree {agree:.4f}"))

    print(f"\n{'mesh':>6} {'measure':<22} {'clrestir':>10} {'Embree':>10} {'ratio':>7}  notes")
    for mesh, what, ours, emb, note in rows:
        # ratio: clrestir / Embree in throughput (>1 = clrestir faster); for build
        # times Embree / clrestir, so that > 1 also means clrestir faster.
        ratio = emb / ours if what.startswith("build") else ours / emb
        print(f"{mesh:>6} {what:<22} {ours:>10.3f} {emb:>10.3f} {ratio:>7.3f}  {note}")


if __name__ == "__main__":
    sys.exit(main())
