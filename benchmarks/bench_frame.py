"""Frame-time benchmark: per-stage milliseconds of the default ReSTIR DI configuration
(one mutation per pixel) and of ReSTIR PT (``--integrator pt``, default reuse knobs) at
max depth 3 and 5, with the share of its mutation pass and, in a second run, the cost of
on-read mutation (the spatial pass's extra time), start-up cold and warm, memory; with
an anchor measured in the same run.

Anchor: Embree (through ``embreex``, two Python threads) tracing the rays one of our
frames traces — for DI the rays its kernels count in an untimed run of the same settings
(``counted_rays``: every primary, BSDF-candidate, shadow and visibility ray of every
pass, exactly; before 2026-12-17 the anchor was one primary, N_B BSDF and one shadow ray
per pixel, which left out the visibility-aware reuse's rays); for PT the rays ``pt_rays`` counts (a primary ray, the initial path's NEE and BSDF rays, the
shifts' replay and visibility rays) — so ``frame / embree`` says how far the whole frame
is from pure traversal on a state-of-the-art CPU tracer. Machines here are noisy
(±30 %); only the ratios, measured side by side, mean much. Issue 15's PT targets: at
512x512 and depth 3, at most 1.5 s per frame and at most 2.5x Embree.

    python benchmarks/bench_frame.py                      # 512x512, DI: cornell-box + cornell-many-lights,
                                                          # PT: cornell-box + door-ajar at depths 3 and 5
    python benchmarks/bench_frame.py --quick              # 256x256, fewer frames, no start-up/memory runs
    python benchmarks/bench_frame.py --no-di --no-startup # the PT rows only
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


def _embree_scene(scene):
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    tri = scene.positions[scene.indices].astype(np.float32)
    es = rtcs.EmbreeScene()
    TriangleMesh(es, tri)
    return es


def _embree_time_ms(es, jobs, repeats: int) -> float:
    """Median ms for Embree to trace ``jobs`` ((origins, directions, distances or None,
    query) each), every job split over two threads."""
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


def counted_rays(scene, settings: RenderSettings, frames: int) -> dict:
    """The traversal queries of one frame, per pixel, counted exactly by the kernels
    (``Renderer(count_rays=True)``: scene/bvh.h's CLR_COUNT_RAYS build, a separate,
    untimed renderer with the same settings, run through the same warm-up and
    ``frames`` frames as the timed one; the median of each counter over those frames):
    ``primary`` (the G-buffer's one per pixel), ``closest`` (the other closest-hit rays
    against the scene: PT's path and replay bounces), ``emitter`` (closest-hit rays
    against the emitter-only tree: DI's BSDF candidates), ``occluded`` (shadow and
    visibility rays of every pass)."""
    r = Renderer(scene, settings, count_rays=True)
    for _ in range(2):
        r.render_frame()
    rays = [r.render_frame().rays for _ in range(frames)]
    med = {k: statistics.median(x[k] for x in rays) / r.pixels for k in rays[0]}
    return {"primary": 1.0, "closest": med["CLOSEST"] - med["EMITTER"] - 1.0, "emitter": med["EMITTER"],
            "occluded": med["OCCLUDED"]}


def embree_counted_ms(scene, renderer: Renderer, counts: dict, repeats: int = 3) -> float | None:
    """Median ms for Embree to trace the rays ``counts`` (``counted_rays``, per pixel)
    gives for one frame of ``renderer``: one primary ray per pixel from the camera; the
    other closest-hit rays as cosine bounces from random primary hits; the emitter rays
    the same against an Embree scene of the emitting triangles only (DI's BSDF
    candidates trace the emitter tree, not the scene); the shadow rays as segments from
    random primary hits to random emitter vertices. The counts are exact; where the rays
    go is a stand-in of the same kinds (a frame's visibility rays also end at
    reconnection vertices and neighbours' light samples)."""
    if not optional.probe_embree().ok:  # probed in a child: a broken Embree cannot crash this run
        return None
    es = _embree_scene(scene)
    g = renderer.gbuffer(0)
    n_px = g.size
    gh = g.reshape(-1)
    hit = gh["triangle"] >= 0
    p = gh["position"][hit, :3].astype(np.float64)
    cam = renderer.scene.camera_at(0)
    org = np.asarray(cam.origin, np.float64) + renderer.world_origin
    d = gh["position"][:, :3].astype(np.float64) - org  # misses too: every pixel traces its primary ray
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    jobs = [(np.broadcast_to(org, d.shape).astype(np.float32), d.astype(np.float32), None, "INTERSECT")]
    n = gh["geo_normal"][hit, :3].astype(np.float64)
    to_eye = org - p
    n = np.where(((n * to_eye).sum(1) < 0)[:, None], -n, n)  # facing the eye (two-sided surfaces)
    rng = np.random.default_rng(1)
    if not len(p):
        return _embree_time_ms(es, jobs, repeats)

    def bounces(count):
        idx = rng.integers(0, len(p), count)
        return _offset(p[idx], n[idx]), _cosine_dirs(n[idx], rng)

    n_closest, n_emit, n_occ = (int(round(counts[k] * n_px)) for k in ("closest", "emitter", "occluded"))
    if n_closest > 0:
        jobs.append((*bounces(n_closest), None, "INTERSECT"))
    emit_jobs = []
    lights = renderer.data.lights_host
    if n_emit > 0 and (lights["kind"] == layout.CONSTANTS["CLR_LIGHT_TRIANGLE"]).any():
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        tris = lights[lights["kind"] == layout.CONSTANTS["CLR_LIGHT_TRIANGLE"]]
        tri = (np.stack([tris[f"p{i}"][:, :3] for i in range(3)], 1) + renderer.world_origin).astype(np.float32)
        ees = rtcs.EmbreeScene()
        TriangleMesh(ees, tri)
        emit_jobs = [(*bounces(n_emit), None, "INTERSECT")]
    if n_occ > 0:
        idx = rng.integers(0, len(p), n_occ)
        lp = (lights["p0"][rng.integers(0, len(lights), n_occ), :3].astype(np.float64) + renderer.world_origin
              if len(lights) else p[idx] + n[idx])
        o = _offset(p[idx], n[idx]).astype(np.float64)
        e = lp - o
        dist = np.linalg.norm(e, axis=1)
        ok = dist > 1e-3
        jobs.append((o[ok].astype(np.float32), (e[ok] / dist[ok, None]).astype(np.float32),
                     (dist[ok] * 0.999).astype(np.float32), "OCCLUDED"))
    ms = _embree_time_ms(es, jobs, repeats)
    if emit_jobs:
        ms += _embree_time_ms(ees, emit_jobs, repeats)
    return ms


def _cosine_dirs(n, rng):
    """Directions about the unit normals ``n`` (N, 3), cosine-weighted: the Lambert BSDF's
    sampling, which is what PT's bounces are on these scenes' walls."""
    d = rng.normal(size=n.shape)
    d = n + d / np.linalg.norm(d, axis=1, keepdims=True)
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def _offset(p, n):
    return (p + 1e-3 * n).astype(np.float32)


def shift_rays(reservoirs) -> tuple[np.ndarray, np.ndarray]:
    """Per path reservoir (layout.PATH_RESERVOIR), the rays one hybrid shift of its
    sample traces (kernels/restir/pt/shift.h pt_shift), as (replay, final): a sample of
    length n with reconnection index k replays k - 2 bounces (one intersection ray each)
    and traces one visibility ray to x_k; with k = 0 it replays the whole path, n - 2
    bounces ending in NEE (then one NEE shadow ray) or n - 1 ending in a BSDF hit; an
    empty reservoir (pt_has_sample false) shifts nothing. A shift that fails early
    (a non-invertible vertex, a zero BSDF) traces fewer: these are upper bounds."""
    r = np.asarray(reservoirs).ravel()
    flags = r["flags"].astype(np.int64)
    n, k = flags & 15, (flags >> 4) & 15
    nee = (flags & layout.CONSTANTS["CLR_PT_NEE"]) != 0
    has = (n >= 2) & (r["ucw"] > 0)
    last = np.where(k > 0, k - 1, np.where(nee, n - 1, n))
    replay = np.where(has, np.maximum(last - 1, 0), 0)
    final = np.where(has, np.where(k > 0, 1, nee.astype(np.int64)), 0)
    return replay, final


def _spatial_acceptance(g, settings, rng, draws: int = 4) -> float:
    """Fraction of (pixel, neighbour) pairs that spatial reuse would combine: the
    neighbour a uniform point of the disk of radius spatial_radius px (the kernel's Vogel
    spiral with a per-pixel random rotation is uniform over it), inside the image, and
    pt_similar (kernels/restir/pt/reuse.h: both hit, normals within normal_threshold,
    depths within depth_threshold)."""
    h, w = g.shape
    ys, xs = np.mgrid[0:h, 0:w]
    ok = []
    for _ in range(draws):
        rad = settings.spatial_radius * np.sqrt(rng.random((h, w)))
        ang = 2 * np.pi * rng.random((h, w))
        qx = np.floor(xs + 0.5 + rad * np.cos(ang)).astype(int)
        qy = np.floor(ys + 0.5 + rad * np.sin(ang)).astype(int)
        inside = (qx >= 0) & (qy >= 0) & (qx < w) & (qy < h) & ((qx != xs) | (qy != ys))
        q = g[np.clip(qy, 0, h - 1), np.clip(qx, 0, w - 1)]
        na, nb = g["shading_normal"][..., :3], q["shading_normal"][..., :3]
        sim = ((g["triangle"] >= 0) & (q["triangle"] >= 0) & ((na * nb).sum(-1) >= settings.normal_threshold)
               & (np.abs(g["depth"] - q["depth"]) <= settings.depth_threshold * g["depth"]))
        ok.append(inside & sim)
    return float(np.mean(ok))


def pt_rays(scene, renderer: Renderer, rng) -> tuple[list, dict]:
    """The rays one ReSTIR PT frame traces, per pixel, as Embree jobs ((origins,
    directions, distances or None, query) each) and the counts per pixel.

    How they are counted (kernels/passes/pt/, kernels/restir/pt/):
      - primary: one per pixel (the G-buffer pass), as for DI;
      - initial path (pt_sample_path): at each of the vertices x_1 .. x_(D-1) an NEE
        shadow ray (when the light point is above the surface) and one BSDF ray, the
        walk ending when a ray leaves the scene. Embree walks the same structure itself
        (cosine-sampled bounces from the G-buffer's hits, a shadow ray to a random
        light's vertex at each), so these rays are both traced and counted by it;
      - reuse: a combine over k inputs traces two shifts per input (pt_combine: the
        canonical sample to the input's pixel, the input's sample here), temporal reuse
        k = 1 where the pixel has a primary hit (the cameras here are static, so the
        history is the same surface), spatial reuse k = spatial_neighbors times the
        fraction of neighbours it accepts (``_spatial_acceptance``), each shift costing
        ``shift_rays`` of the frame's reservoirs after temporal reuse (their mean over
        pixels, empty ones 0). Replays are traced as cosine bounces from the primary
        hits, visibility rays as segments from the primary hits to the walk's x_2 of
        random pixels (reconnection edges). Upper bounds (failed shifts stop early).
    The mutation pass's rays (a direction move's trace and NEE, a small step's replay)
    are not counted: the anchor is the reuse pipeline's rays, and frame / Embree errs
    high by their cost.
    """
    s = renderer.settings
    g = renderer.gbuffer(0)
    n_px = g.size
    gh = g.reshape(-1)
    hit = gh["triangle"] >= 0
    p = gh["position"][hit, :3].astype(np.float64)
    cam = renderer.scene.camera_at(0)
    org = np.broadcast_to(np.asarray(cam.origin, np.float64) + renderer.world_origin, p.shape)
    prim_dir = (p - org) / np.linalg.norm(p - org, axis=1, keepdims=True)
    n = gh["geo_normal"][hit, :3].astype(np.float64)
    n = np.where(((n * prim_dir).sum(1) > 0)[:, None], -n, n)  # facing the eye (two-sided surfaces)
    jobs = [(org.astype(np.float32), prim_dir.astype(np.float32), None, "INTERSECT")]
    es = _embree_scene(scene)
    lights = renderer.data.lights_host
    lp_all = lights["p0"][:, :3].astype(np.float64) + renderer.world_origin
    walk = 0
    x2 = None
    v_p, v_n, v_in = p, n, prim_dir
    for i in range(1, s.max_depth):
        lp = lp_all[rng.integers(0, max(len(lp_all), 1), len(v_p))]
        sd = lp - v_p
        dist = np.linalg.norm(sd, axis=1)
        sd = sd / dist[:, None]
        up = (sd * v_n).sum(1) > 0  # NEE traces no ray to a light point below the surface
        jobs.append((_offset(v_p[up], v_n[up]), sd[up].astype(np.float32), (dist[up] * 0.999).astype(np.float32),
                     "OCCLUDED"))
        d = _cosine_dirs(v_n, rng)
        o = _offset(v_p, v_n)
        jobs.append((o, d, None, "INTERSECT"))
        walk += int(up.sum()) + len(v_p)
        out = es.run(o, d, output=1)
        ok = out["primID"] >= 0
        v_p = o[ok].astype(np.float64) + out["tfar"][ok, None] * d[ok]
        ng = out["Ng"][ok].astype(np.float64)
        ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-30)
        v_n = np.where(((ng * d[ok]).sum(1) > 0)[:, None], -ng, ng)
        if x2 is None:
            x2 = v_p
        if not len(v_p):
            break
    replay, final = shift_rays(renderer.reservoirs(final=False))
    inputs = (1.0 * hit.mean() if s.temporal else 0.0) + s.spatial_neighbors * _spatial_acceptance(
        g, s, rng)
    per_px_replay, per_px_final = 2 * inputs * replay.mean(), 2 * inputs * final.mean()
    n_replay, n_final = int(round(per_px_replay * n_px)), int(round(per_px_final * n_px))
    src = rng.integers(0, len(p), max(n_replay, n_final, 1))
    if n_replay:
        idx = src[:n_replay]
        jobs.append((_offset(p[idx], n[idx]), _cosine_dirs(n[idx], rng), None, "INTERSECT"))
    if n_final and x2 is not None and len(x2):
        a = src[:n_final]
        b = x2[rng.integers(0, len(x2), n_final)]
        e = b - p[a]
        dist = np.linalg.norm(e, axis=1)
        good = dist > 1e-3
        a, e, dist = a[good], e[good], dist[good]
        jobs.append((_offset(p[a], n[a]), (e / dist[:, None]).astype(np.float32), (dist * 0.999).astype(np.float32),
                     "OCCLUDED"))
    counts = {"primary": hit.sum() / n_px, "initial": walk / n_px, "reuse_replay": per_px_replay,
              "reuse_visibility": per_px_final, "reuse_inputs": inputs}
    counts["total"] = counts["primary"] + counts["initial"] + per_px_replay + per_px_final
    return jobs, counts


def bench_pt_scene(name: str, path, resolution, frames: int, depth: int, repeats: int = 3, anchor: bool = True,
                   **knobs) -> dict:
    """ReSTIR PT at the default reuse knobs (changed by ``knobs``) and max depth
    ``depth``: median wall and stage ms of ``frames`` frames after warm-up, and Embree's
    time for the rays ``pt_rays`` counts (None without Embree or ``anchor``)."""
    scene = load_scene(path)
    r = Renderer(scene, RenderSettings(resolution=resolution, integrator="pt", max_depth=depth, **knobs))
    for _ in range(2):  # warm-up: PoCL compiles each kernel at its first launch
        r.render_frame()
    results = [r.render_frame() for _ in range(frames)]
    stages = {k: statistics.median(res.stage_ms.get(k, 0.0) for res in results) for k in results[0].stage_ms}
    wall = statistics.median(res.wall_ms for res in results)
    emb, counts = None, None
    if anchor and optional.probe_embree().ok:
        jobs, counts = pt_rays(scene, r, np.random.default_rng(1))
        emb = _embree_time_ms(_embree_scene(scene), jobs, repeats)
    return {"scene": name, "depth": depth, "wall_ms": wall, "stages": stages, "embree_ms": emb, "rays": counts,
            "anomalies": sum(sum(res.errors.values()) for res in results)}


def bench_scene(name: str, path, resolution, frames: int, quality_spp: int = 0) -> dict:
    scene = load_scene(path)
    r = Renderer(scene, RenderSettings(resolution=resolution))
    for _ in range(2):  # warm-up: PoCL compiles each kernel at its first launch
        r.render_frame()
    results = [r.render_frame() for _ in range(frames)]
    stages = {k: statistics.median(res.stage_ms.get(k, 0.0) for res in results) for k in results[0].stage_ms}
    wall = statistics.median(res.wall_ms for res in results)
    counts = counted_rays(scene, r.settings, frames)
    emb = embree_counted_ms(scene, r, counts)
    quality = None
    if quality_spp:
        # the last frame against the reference estimator for its camera (not timed)
        ref, ref_se = r.reference(quality_spp, frame=results[-1].frame)
        quality = {"relmse": metrics.relmse(results[-1].image, ref),
                   **metrics.black_pixel_report(results[-1].image, ref, ref_se)}
    return {"scene": name, "wall_ms": wall, "stages": stages, "embree_ms": emb, "rays": counts,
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
    ap.add_argument("--pt-scenes", default="cornell-box,door-ajar")
    ap.add_argument("--pt-depths", default="3,5")
    ap.add_argument("--no-di", action="store_true", help="skip the DI rows")
    ap.add_argument("--no-pt", action="store_true", help="skip the PT rows")
    ap.add_argument("--no-startup", action="store_true", help="skip the start-up and large-scene runs")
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
    for name in ([] if a.no_di else a.scenes.split(",")):
        b = bench_scene(name, paths[name], res, a.frames, a.quality_spp)
        st = b["stages"]
        mut = st.get("mutation", 0.0)
        print(f"\n{name}: {b['wall_ms']:.1f} ms/frame (sum of stages {sum(st.values()):.1f} ms); "
              f"mutation {mut:.1f} ms = {100 * mut / max(b['wall_ms'], 1e-9):.1f} % of the frame; "
              f"acceptance {b['acceptance']:.2f}")
        for k, v in st.items():
            print(f"  {k:10s} {v:8.1f} ms")
        c = b["rays"]
        print(f"  rays per pixel (counted): {c['primary']:.2f} primary + {c['emitter']:.2f} emitter (BSDF "
              f"candidates) + {c['closest']:.2f} other closest-hit + {c['occluded']:.2f} shadow/visibility = "
              f"{sum(c.values()):.2f}")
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

    if not a.no_di:
        print(f"\nmemory: reservoir {layout.RESERVOIR.dtype.itemsize} bytes per pixel per sample (float32 fields); "
              f"per-pixel device buffers {frame_bytes(RenderSettings(resolution=res)) / 2**20:.1f} MiB at "
              f"{res[0]}x{res[1]}")
    if not a.no_pt:
        pt_rows(a, res, paths)
    if a.quick or a.no_startup:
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


def pt_rows(a, res, paths) -> None:
    """The ReSTIR PT rows: per scene and depth, frame and stage ms, rays per pixel, the
    Embree anchor and issue 15's targets (depth 3: <= 1.5 s per frame, <= 2.5x Embree)."""
    from clrestir.integrators.pt import pt_frame_bytes

    s = RenderSettings(integrator="pt")
    print(f"\nReSTIR PT at {res[0]}x{res[1]}, default reuse knobs (temporal, {s.spatial_neighbors} spatial "
          f"neighbours, radius {s.spatial_radius:g} px, {s.mis} MIS), median of {a.frames} frames after warm-up")
    for name in a.pt_scenes.split(","):
        for depth in (int(d) for d in a.pt_depths.split(",")):
            b = bench_pt_scene(name, paths[name], res, a.frames, depth)
            st = b["stages"]
            print(f"\n{name}, max depth {depth}: {b['wall_ms']:.1f} ms/frame (sum of stages {sum(st.values()):.1f} ms)"
                  + (f"; {b['anomalies']} device anomalies" if b["anomalies"] else ""))
            for k, v in st.items():
                print(f"  {k:10s} {v:8.1f} ms")
            mut = st.get("mutation", 0.0)
            print(f"  {s.mutations} mutation ({s.mutation_placement}): {100 * mut / max(b['wall_ms'], 1e-9):.1f} % "
                  "of the frame")
            # on-read: no mutation pass; the chains run inside spatial reuse, whose extra time is their cost
            o = bench_pt_scene(name, paths[name], res, a.frames, depth, anchor=False, mutation_placement="on-read")
            extra = o["stages"]["spatial"] - st["spatial"]
            print(f"  {s.mutations} mutation on-read: {o['wall_ms']:.1f} ms/frame, spatial "
                  f"{o['stages']['spatial']:.1f} ms (+{extra:.1f} ms = {100 * extra / max(o['wall_ms'], 1e-9):.1f} % "
                  "of the frame)"
                  + (f"; {o['anomalies']} device anomalies" if o["anomalies"] else ""))
            if b["embree_ms"] is None:
                print(f"  anchor: {optional.probe_embree().reason} — no ratio")
                continue
            c = b["rays"]
            ratio = b["wall_ms"] / b["embree_ms"]
            print(f"  rays per pixel: {c['primary']:.2f} primary + {c['initial']:.2f} initial path + "
                  f"{c['reuse_replay']:.2f} shift replay + {c['reuse_visibility']:.2f} shift visibility "
                  f"({c['reuse_inputs']:.2f} reuse inputs per pixel) = {c['total']:.2f}")
            print(f"  anchor: Embree traces them in {b['embree_ms']:.1f} ms -> frame / embree = {ratio:.2f}x")
            if depth == 3 and res == (512, 512):
                print(f"  issue 15 targets at 512x512, depth 3: frame {b['wall_ms'] / 1e3:.2f} s (<= 1.5 s: "
                      f"{'met' if b['wall_ms'] <= 1500 else 'not met'}), {ratio:.2f}x Embree (<= 2.5x: "
                      f"{'met' if ratio <= 2.5 else 'not met'})")
    print(f"\nmemory: path reservoir {layout.PATH_RESERVOIR.dtype.itemsize} bytes per pixel (target <= 96); "
          f"per-pixel device buffers {pt_frame_bytes(s.replace(resolution=res)) / 2**20:.1f} MiB at "
          f"{res[0]}x{res[1]}")


if __name__ == "__main__":
    main()
