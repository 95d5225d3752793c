"""Frame-time benchmark: per-stage milliseconds of the default ReSTIR DI configuration
(one mutation per pixel), start-up cold and warm, memory; with an anchor measured in
the same run.

Anchor: Embree (through ``embreex``, two Python threads) tracing the rays one of our
frames traces — one primary ray, N_B BSDF rays and one shadow ray per pixel — so
``frame / embree`` says how far the whole frame is from pure traversal on a
state-of-the-art CPU tracer. Machines here are noisy (±30 %); only the ratios,
measured side by side, mean much.

    python benchmarks/bench_frame.py                      # 512x512, cornell-box + cornell-many-lights
    python benchmarks/bench_frame.py --quick              # 256x256, fewer frames, no start-up/memory runs
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from clrestir import layout, metrics, optional
from clrestir.pipeline import Renderer, frame_bytes
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings


def embree_frame_ms(scene, renderer: Renderer, repeats: int = 3) -> float | None:
    """Median ms for Embree to trace a frame's rays (primary + N_B bounce + shadow)."""
    if not optional.probe_embree().ok:  # probed in a child: a broken Embree cannot crash this run
        return None
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    tri = scene.positions[scene.indices].astype(np.float32)
    es = rtcs.EmbreeScene()
    TriangleMesh(es, tri)
    g = renderer.gbuffer(0)
    hit = g["triangle"].reshape(-1) >= 0
    p = g["position"].reshape(-1, 4)[hit, :3].astype(np.float32)
    n = g["geo_normal"].reshape(-1, 4)[hit, :3].astype(np.float32)
    cam = renderer.scene.camera_at(0)
    org = np.broadcast_to(np.asarray(cam.origin, np.float32), (len(p), 3)).copy()
    prim_dir = (p - org) / np.linalg.norm(p - org, axis=1, keepdims=True)
    rng = np.random.default_rng(1)
    # bounce rays: cosine-ish directions around the normal; shadow rays: towards a light point
    d = rng.normal(size=p.shape).astype(np.float32)
    d = n + d / np.linalg.norm(d, axis=1, keepdims=True)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lights = renderer.data.lights_host
    lp = lights["p0"][rng.integers(0, max(len(lights), 1), len(p)), :3] if len(lights) else p + n
    sdir = lp - p
    sdist = np.linalg.norm(sdir, axis=1)
    sdir = (sdir / sdist[:, None]).astype(np.float32)
    off = p + 1e-3 * n
    nb = renderer.settings.initial_bsdf_candidates
    jobs = [(org, prim_dir, None, "INTERSECT")]
    jobs += [(off, d, None, "INTERSECT")] * nb
    jobs += [(off, sdir, (sdist * 0.999).astype(np.float32), "OCCLUDED")]

    def run(job, half):
        o, dd, dist, q = job
        sl = slice(0, len(o) // 2) if half == 0 else slice(len(o) // 2, None)
        kw = {"dists": dist[sl]} if dist is not None else {}
        return es.run(np.ascontiguousarray(o[sl]), np.ascontiguousarray(dd[sl]), query=q, **kw)

    times = []
    with ThreadPoolExecutor(2) as pool:  # embreex releases the GIL: two threads use both cores
        for _ in range(repeats):
            t0 = time.perf_counter()
            for job in jobs:
                list(pool.map(lambda h: run(job, h), (0, 1)))
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def bench_scene(name: str, path, resolution, frames: int, quality_spp: int = 0) -> dict:
    scene = load_scene(path)
    r = Renderer(scene, RenderSettings(resolution=resolution))
    for _ in range(2):  # warm-up: PoCL compiles each kernel at its first launch
        r.render_frame()
    results = [r.render_frame() for _ in range(frames)]
    stages = {k: statistics.median(res.stage_ms.get(k, 0.0) for res in results) for k in results[0].stage_ms}
    wall = statistics.median(res.wall_ms for res in results)
    emb = embree_frame_ms(scene, r)
    quality = None
    if quality_spp:
        # the last frame against the reference estimator for its camera (not timed)
        ref, ref_se = r.reference(quality_spp, frame=results[-1].frame)
        quality = {"relmse": metrics.relmse(results[-1].image, ref),
                   **metrics.black_pixel_report(results[-1].image, ref, ref_se)}
    return {"scene": name, "wall_ms": wall, "stages": stages, "embree_ms": emb,
            "acceptance": results[-1].acceptance_rate, "quality": quality}


STARTUP = textwrap.dedent(
    """
    import time, resource, sys
    t0 = time.perf_counter()
    from clrestir.scene import load_scene
    from clrestir.pipeline import Renderer
    from clrestir.settings import RenderSettings
    scene = load_scene(sys.argv[1])
    t1 = time.perf_counter()
    r = Renderer(scene, RenderSettings(resolution=(int(sys.argv[2]), int(sys.argv[3]))))
    t2 = time.perf_counter()
    r.render_frame()
    t3 = time.perf_counter()
    print(f"{t1 - t0:.3f} {r.build_s:.3f} {r.data.bvh_build_s:.3f} {t3 - t2:.3f} {t3 - t0:.3f} "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f}")
    """
)


def startup(path, resolution, cache_dir) -> dict:
    env = dict(os.environ, POCL_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", STARTUP, str(path), str(resolution[0]), str(resolution[1])],
                         env=env, capture_output=True, text=True, check=True).stdout.split()
    load, build, bvh, first, total, rss = (float(x) for x in out)
    return {"load_s": load, "build_s": build, "bvh_s": bvh, "first_frame_s": first, "total_s": total,
            "peak_rss_mib": rss}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolution", default="512x512")
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--scenes", default="cornell-box,cornell-many-lights")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--quality-spp", type=int, default=64,
                    help="reference spp for the quality line (relMSE, black pixels) of the last frame; 0: none")
    a = ap.parse_args()
    if a.quick:
        a.resolution, a.frames = "256x256", 4
    res = tuple(int(x) for x in a.resolution.split("x"))
    paths = {s.name: s.path for s in shipped_scenes()}

    print(f"frame time at {res[0]}x{res[1]}, default settings ({RenderSettings().initial_light_candidates} light + "
          f"{RenderSettings().initial_bsdf_candidates} BSDF candidates, temporal, {RenderSettings().spatial_neighbors} "
          f"spatial neighbours, {RenderSettings().mutations} mutation), median of {a.frames} frames after warm-up")
    for name in a.scenes.split(","):
        b = bench_scene(name, paths[name], res, a.frames, a.quality_spp)
        st = b["stages"]
        mut = st.get("mutation", 0.0)
        print(f"\n{name}: {b['wall_ms']:.1f} ms/frame (sum of stages {sum(st.values()):.1f} ms); "
              f"mutation {mut:.1f} ms = {100 * mut / max(b['wall_ms'], 1e-9):.1f} % of the frame; "
              f"acceptance {b['acceptance']:.2f}")
        for k, v in st.items():
            print(f"  {k:10s} {v:8.1f} ms")
        if b["embree_ms"] is not None:
            print(f"  anchor: Embree traces the frame's rays in {b['embree_ms']:.1f} ms -> "
                  f"frame / embree = {b['wall_ms'] / b['embree_ms']:.2f}x")
        else:
            print(f"  anchor: {optional.probe_embree().reason} — no ratio")
        if b["quality"] is not None:
            q = b["quality"]
            print(f"  quality: last frame vs a {a.quality_spp}-spp reference: relMSE {q['relmse']:.4f}, "
                  f"black pixels {100 * q['black_fraction']:.2f} % of the lit ones, "
                  f"{100 * q['blotch_fraction']:.2f} % in blotches (largest {q['largest_blotch']} px)")

    print(f"\nmemory: reservoir {layout.RESERVOIR.dtype.itemsize} bytes per pixel per sample (float32 fields); "
          f"per-pixel device buffers {frame_bytes(RenderSettings(resolution=res)) / 2**20:.1f} MiB at "
          f"{res[0]}x{res[1]}")
    if a.quick:
        return
    with tempfile.TemporaryDirectory() as cache:
        cold = startup(paths["cornell-box"], res, cache)
        warm = startup(paths["cornell-box"], res, cache)
    for label, s in (("cold", cold), ("warm", warm)):
        print(f"start-up {label}: kernel build {s['build_s']:.2f} s, first frame {s['first_frame_s']:.2f} s "
              f"(import+load {s['load_s']:.2f} s, total {s['total_s']:.2f} s)")
    with tempfile.TemporaryDirectory() as cache:
        big = startup(paths["large"], res, cache)
    print(f"large scene (~1 M triangles) at {res[0]}x{res[1]}: BVH build {big['bvh_s']:.2f} s, "
          f"peak host memory {big['peak_rss_mib']:.0f} MiB, first frame {big['first_frame_s']:.2f} s")


if __name__ == "__main__":
    main()
