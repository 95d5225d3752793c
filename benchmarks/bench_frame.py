"""Frame-time benchmark: per-stage milliseconds of the default ReSTIR DI configuration
(one mutation per pixel) and of ReSTIR PT (``--integrator pt``, default reuse knobs) at
max depth 3 and 5, with the share of its mutation pass and, in a second run, the cost of
on-read mutation (the spatial pass's extra time), start-up cold and warm, memory; with
an anchor measured in the same run.

Anchor: Embree (through ``embreex``, two Python threads) tracing the rays one of our
frames traces: the rays its kernels count in an untimed run of the same settings
(``counted_rays``: every primary, BSDF-candidate, path, replay, shadow and visibility
ray of every pass, the mutation's included, exactly), traced by Embree as rays of the
same kinds (``embree_counted_jobs``) — so ``frame / embree`` says how far the whole frame
is from pure traversal on a state-of-the-art CPU tracer. Before 2026-12-17 the DI anchor
was one primary, N_B BSDF and one shadow ray per pixel (it left out the visibility-aware
reuse's rays, two thirds of the frame's) and the PT anchor an estimate (``pt_rays``:
11.7 rays per pixel on cornell-box at depth 3 where the kernels counted 13.8 at dd40790, 13.5 on
door-ajar where they counted 10.7). Machines here are noisy
(±30 %); only the ratios, measured side by side, mean much: the timed frames run in
four batches, each followed by one Embree pass over the same rays, and the ratio printed
is the median of the four batch ratios (``paired_frames``). Until 2026-12-18 Embree ran
once after all frames, and its time for the same rays moved 165-246 ms between runs on
cornell-box at depth 3 while the frames did not. Issue 15's PT targets: at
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

# numpy's OpenBLAS threads spin for a while after any BLAS call and on two cores steal
# time from the kernels and from Embree (perf: blas_thread_server, 0.5-1.4 % of a DI
# frame's samples); nothing timed here needs a threaded BLAS (as bench_traversal.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from clrestir import layout, metrics, optional  # noqa: E402
from clrestir.pipeline import Renderer, frame_bytes  # noqa: E402
from clrestir.scene import load_scene  # noqa: E402
from clrestir.scene.catalog import shipped_scenes  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402


def _embree_scene(scene=None, tri=None):
    """An Embree scene of ``scene``'s triangles, or of the (N, 3, 3) triangles ``tri``."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    if tri is None:
        tri = scene.positions[scene.indices]
    tri = np.ascontiguousarray(tri, np.float32)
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


def counted_rays(scene, renderer: Renderer, frames: int) -> dict:
    """The traversal queries of one frame of ``renderer``, per pixel, counted exactly by
    the kernels (``Renderer(count_rays=True)``: scene/bvh.h's CLR_COUNT_RAYS build, a
    separate, untimed renderer with the same settings on the same device scene data,
    run through the same warm-up and ``frames`` frames as the timed one; the median of
    each counter over those frames):
    ``primary`` (the G-buffer's one per pixel), ``closest`` (the other closest-hit rays
    against the scene: PT's path and replay bounces), ``emitter`` (closest-hit rays
    against the emitter-only tree: DI's BSDF candidates), ``occluded`` (shadow and
    visibility rays of every pass)."""
    r = Renderer(scene, renderer.settings, renderer.device, count_rays=True, data=renderer.data)
    for _ in range(2):
        r.render_frame()
    rays = [r.render_frame().rays for _ in range(frames)]
    med = {k: statistics.median(x[k] for x in rays) / r.pixels for k in rays[0]}
    return {"primary": 1.0, "closest": med["CLOSEST"] - med["EMITTER"] - 1.0, "emitter": med["EMITTER"],
            "occluded": med["OCCLUDED"]}


def embree_counted_jobs(scene, renderer: Renderer, counts: dict) -> list | None:
    """Embree scenes and ray sets, built once, for the rays ``counts`` (``counted_rays``,
    per pixel) gives for one frame of ``renderer`` (None without Embree; time them with
    ``embree_jobs_ms``): one primary ray per pixel from the camera; the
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
        return [(es, jobs)]

    def bounces(count):
        idx = rng.integers(0, len(p), count)
        return _offset(p[idx], n[idx]), _cosine_dirs(n[idx], rng)

    n_closest, n_emit, n_occ = (int(round(counts[k] * n_px)) for k in ("closest", "emitter", "occluded"))
    if n_closest > 0:
        jobs.append((*bounces(n_closest), None, "INTERSECT"))
    emit_jobs = []
    lights = renderer.data.lights_host
    tris = lights[lights["kind"] == layout.CONSTANTS["CLR_LIGHT_TRIANGLE"]]
    if n_emit > 0 and len(tris):
        ees = _embree_scene(tri=np.stack([tris[f"p{i}"][:, :3] for i in range(3)], 1) + renderer.world_origin)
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
    return [(es, jobs)] + ([(ees, emit_jobs)] if emit_jobs else [])


def embree_jobs_ms(prepared: list, repeats: int = 1) -> float:
    """Embree's time for one frame's rays (``embree_counted_jobs``): the median of
    ``repeats`` passes over every job."""
    return sum(_embree_time_ms(es, jobs, repeats) for es, jobs in prepared)


def paired_frames(scene, renderer: Renderer, frames: int, rounds: int = 4, anchor: bool = True):
    """Two warm-up frames of ``renderer`` (PoCL compiles each kernel at its first
    launch), then ``frames`` timed frames in ``rounds`` batches, each batch followed by
    one Embree pass over the rays one frame traces (``counted_rays`` in an untimed run
    first, the Embree scenes and rays built before any timing: a build's worker threads
    must not run beside a frame, and its G-buffer read restarts the renderer's frame
    sequence, which the warm-up then begins as before). The machines
    here drift by 10-30 % over a minute, so frame and anchor are compared batch by
    batch: returns (results, counts, embree_ms, ratios), ``ratios`` the per-batch
    median frame / that batch's Embree time, ``embree_ms`` the median Embree time
    (counts, embree_ms and ratios None without Embree or ``anchor``)."""
    counts = prepared = None
    if anchor and optional.probe_embree().ok:  # probed in a child: a broken Embree cannot crash this run
        counts = counted_rays(scene, renderer, frames)
        prepared = embree_counted_jobs(scene, renderer, counts)
    for _ in range(2):
        renderer.render_frame()
    results, emb, ratios = [], [], []
    rounds = max(1, min(rounds, frames))
    for i in range(rounds):
        batch = [renderer.render_frame() for _ in range(frames // rounds + (i < frames % rounds))]
        results += batch
        if prepared is not None:
            e = embree_jobs_ms(prepared)
            emb.append(e)
            ratios.append(statistics.median(b.wall_ms for b in batch) / e)
    if prepared is None:
        return results, None, None, None
    return results, counts, statistics.median(emb), ratios


def _cosine_dirs(n, rng):
    """Directions about the unit normals ``n`` (N, 3), cosine-weighted: the Lambert BSDF's
    sampling, which is what PT's bounces are on these scenes' walls."""
    d = rng.normal(size=n.shape)
    d = n + d / np.linalg.norm(d, axis=1, keepdims=True)
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def _offset(p, n):
    return (p + 1e-3 * n).astype(np.float32)


def bench_pt_scene(name: str, path, resolution, frames: int, depth: int, anchor: bool = True, **knobs) -> dict:
    """ReSTIR PT at the default reuse knobs (changed by ``knobs``) and max depth
    ``depth``: median wall and stage ms of ``frames`` frames after warm-up, and Embree's
    time for the rays the frame traced with the per-batch ratios (``paired_frames``; None
    without Embree or ``anchor``)."""
    scene = load_scene(path)
    r = Renderer(scene, RenderSettings(resolution=resolution, integrator="pt", max_depth=depth, **knobs))
    results, counts, emb, ratios = paired_frames(scene, r, frames, anchor=anchor)
    stages = {k: statistics.median(res.stage_ms.get(k, 0.0) for res in results) for k in results[0].stage_ms}
    wall = statistics.median(res.wall_ms for res in results)
    return {"scene": name, "depth": depth, "wall_ms": wall, "stages": stages, "embree_ms": emb, "rays": counts,
            "ratios": ratios, "anomalies": sum(sum(res.errors.values()) for res in results), "device": r.device}


def _ratio_text(ratios) -> str:
    """The median of the per-batch frame / Embree ratios (``paired_frames``) and their range."""
    return (f"{statistics.median(ratios):.2f}x (median of {len(ratios)} batches, each against the Embree pass "
            f"after it; range {min(ratios):.2f}-{max(ratios):.2f})")


def bench_scene(name: str, path, resolution, frames: int, quality_spp: int = 0) -> dict:
    scene = load_scene(path)
    r = Renderer(scene, RenderSettings(resolution=resolution))
    results, counts, emb, ratios = paired_frames(scene, r, frames)
    stages = {k: statistics.median(res.stage_ms.get(k, 0.0) for res in results) for k in results[0].stage_ms}
    wall = statistics.median(res.wall_ms for res in results)
    quality = None
    if quality_spp:
        # the last frame against the reference estimator for its camera (not timed)
        ref, ref_se = r.reference(quality_spp, frame=results[-1].frame)
        quality = {"relmse": metrics.relmse(results[-1].image, ref),
                   **metrics.black_pixel_report(results[-1].image, ref, ref_se)}
        # and at the frame's own primary hits: what is left is reuse's, not coverage
        hit_ref, hit_se = r.reference(quality_spp, frame=results[-1].frame, at_frame_hits=True)
        quality["black_own_hits"] = metrics.black_pixel_fraction(results[-1].image, hit_ref, hit_se)
    return {"scene": name, "wall_ms": wall, "stages": stages, "embree_ms": emb, "rays": counts, "ratios": ratios,
            "acceptance": results[-1].acceptance_rate, "quality": quality, "device": r.device}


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
    ap.add_argument("--no-on-read", action="store_true", help="skip the PT rows' on-read mutation runs")
    ap.add_argument("--json", metavar="PATH",
                    help="also write the frame rows (scene, integrator, depth, ms, stages, Embree ms, batch "
                         "ratios, device) to PATH as JSON (benchmarks/readme_performance.py reads it)")
    a = ap.parse_args()
    rows = []
    if a.quick:
        a.resolution, a.frames = "256x256", 4
    res = tuple(int(x) for x in a.resolution.split("x"))
    paths = {s.name: s.path for s in shipped_scenes()}

    print(f"frame time at {res[0]}x{res[1]}, default settings ({RenderSettings().initial_light_candidates} light + "
          f"{RenderSettings().initial_bsdf_candidates} BSDF candidates, temporal, {RenderSettings().spatial_neighbors} "
          f"spatial neighbours, {RenderSettings().mutations} mutation), median of {a.frames} frames after warm-up")
    for name in ([] if a.no_di else a.scenes.split(",")):
        b = bench_scene(name, paths[name], res, a.frames, a.quality_spp)
        rows.append(_row(b, "di", None))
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
                  f"frame / embree = {_ratio_text(b['ratios'])}")
        else:
            print(f"  anchor: {optional.probe_embree().reason} — no ratio")
        if b["quality"] is not None:
            q = b["quality"]
            print(f"  quality: last frame vs a {a.quality_spp}-spp reference: relMSE {q['relmse']:.4f}, "
                  f"black pixels {100 * q['black_fraction']:.2f} % of the lit ones, "
                  f"{100 * q['blotch_fraction']:.2f} % in blotches (largest {q['largest_blotch']} px); "
                  f"against the reference at the frame's own primary hits {100 * q['black_own_hits']:.2f} % "
                  "black (the rest is the box filter's coverage)")

    if not a.no_di:
        print(f"\nmemory: reservoir {layout.RESERVOIR.dtype.itemsize} bytes per pixel per sample (float32 fields); "
              f"per-pixel device buffers {frame_bytes(RenderSettings(resolution=res)) / 2**20:.1f} MiB at "
              f"{res[0]}x{res[1]}")
    if not a.no_pt:
        rows += pt_rows(a, res, paths)
    if a.json:
        _write_json(a.json, res, rows)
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


def _row(b: dict, integrator: str, depth) -> dict:
    return {"scene": b["scene"], "integrator": integrator, "depth": depth, "wall_ms": b["wall_ms"],
            "stages": b["stages"], "embree_ms": b["embree_ms"], "ratios": b["ratios"], "rays": b["rays"],
            "platform": b["device"].platform.version, "device": b["device"].device.name}


def _write_json(path, res, rows) -> None:
    """The rows with the device they ran on (the renderers'); written whole, to a
    temporary name first."""
    import json

    doc = {"resolution": list(res), "platform": rows[0]["platform"] if rows else None,
           "device": rows[0]["device"] if rows else None, "rows": rows}
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1)
    os.replace(tmp, path)


def pt_rows(a, res, paths) -> list:
    """The ReSTIR PT rows: per scene and depth, frame and stage ms, rays per pixel, the
    Embree anchor and issue 15's targets (depth 3: <= 1.5 s per frame, <= 2.5x Embree).
    Returns the rows (``_row``)."""
    rows = []
    from clrestir.integrators.pt import pt_frame_bytes

    s = RenderSettings(integrator="pt")
    print(f"\nReSTIR PT at {res[0]}x{res[1]}, default reuse knobs (temporal, {s.spatial_neighbors} spatial "
          f"neighbours, radius {s.spatial_radius:g} px, {s.mis} MIS), median of {a.frames} frames after warm-up")
    for name in a.pt_scenes.split(","):
        for depth in (int(d) for d in a.pt_depths.split(",")):
            b = bench_pt_scene(name, paths[name], res, a.frames, depth)
            rows.append(_row(b, "pt", depth))
            st = b["stages"]
            print(f"\n{name}, max depth {depth}: {b['wall_ms']:.1f} ms/frame (sum of stages {sum(st.values()):.1f} ms)"
                  + (f"; {b['anomalies']} device anomalies" if b["anomalies"] else ""))
            for k, v in st.items():
                print(f"  {k:10s} {v:8.1f} ms")
            mut = st.get("mutation", 0.0)
            print(f"  {s.mutations} mutation ({s.mutation_placement}): {100 * mut / max(b['wall_ms'], 1e-9):.1f} % "
                  "of the frame")
            if not a.no_on_read:
                # on-read: no mutation pass; the chains run inside spatial reuse, whose extra time is their cost
                o = bench_pt_scene(name, paths[name], res, a.frames, depth, anchor=False,
                                   mutation_placement="on-read")
                extra = o["stages"]["spatial"] - st["spatial"]
                print(f"  {s.mutations} mutation on-read: {o['wall_ms']:.1f} ms/frame, spatial "
                      f"{o['stages']['spatial']:.1f} ms (+{extra:.1f} ms = "
                      f"{100 * extra / max(o['wall_ms'], 1e-9):.1f} % of the frame)"
                      + (f"; {o['anomalies']} device anomalies" if o["anomalies"] else ""))
            if b["embree_ms"] is None:
                print(f"  anchor: {optional.probe_embree().reason} — no ratio")
                continue
            c = b["rays"]
            ratio = statistics.median(b["ratios"])
            print(f"  rays per pixel (counted): {c['primary']:.2f} primary + {c['closest']:.2f} other closest-hit "
                  f"(path bounces, replays, direction moves) + {c['occluded']:.2f} shadow/visibility = "
                  f"{sum(c.values()):.2f}")
            print(f"  anchor: Embree traces them in {b['embree_ms']:.1f} ms -> frame / embree = "
                  f"{_ratio_text(b['ratios'])}")
            if depth == 3 and res == (512, 512):
                print(f"  issue 15 targets at 512x512, depth 3: frame {b['wall_ms'] / 1e3:.2f} s (<= 1.5 s: "
                      f"{'met' if b['wall_ms'] <= 1500 else 'not met'}), {ratio:.2f}x Embree (<= 2.5x: "
                      f"{'met' if ratio <= 2.5 else 'not met'})")
    print(f"\nmemory: path reservoir {layout.PATH_RESERVOIR.dtype.itemsize} bytes per pixel (target <= 96); "
          f"per-pixel device buffers {pt_frame_bytes(s.replace(resolution=res)) / 2**20:.1f} MiB at "
          f"{res[0]}x{res[1]}")
    return rows


if __name__ == "__main__":
    main()
