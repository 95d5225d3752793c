"""Where ReSTIR PT's error comes from on a scene (issue 15, door-ajar): the numbers behind
docs/speed-accuracy.md's "Equal time with ReSTIR PT" reading.

    python benchmarks/pt_error_sources.py door-ajar
    python benchmarks/pt_error_sources.py door-ajar --spatial-radius 20 --frames 8,32

Prints, at the scene file's knobs (or the ones given) and --max-depth, for the box and
the centre pixel filter, each against its own path reference:

1. per checkpoint frame of one sequence per seed (median over seeds): the last frame's
   relMSE, the share of it carried by the worst 0.1 % and 1 % of the pixels
   (metrics.relmse_map), the fraction of lit pixels (reference luminance > 1e-3) whose
   final reservoir holds a path, and its mean confidence (the history length reached:
   temporal reuse caps the history at temporal_cap x the current confidence), the
   fractions of those paths with a reconnection vertex (k >= 2: hybrid shift =
   random replay to x_(k-1), then reconnection) and without one (k = 0: pure random
   replay);
2. the path reference's relMSE (mean over 16 renders) at 1 spp and the spp a frame's time buys (its ms per
   spp timed right after the frames, as clrestir sweep does);
3. the hybrid shift's success rate against the pixel distance it is asked to bridge:
   every lit pixel's initial path (no reuse) shifted to the pixel at offset d (8
   directions per radius), and (d = 0) to the same pixel's primary hit of the previous
   frame, which differs from this frame's only by the box filter's offsets (the
   temporal shift of a static camera: with pixel_jitter fixed, identical hits), through
   the probe kernel of tests/kernels/pt_shift_probe.cl
   (the same pt_shift as the reuse passes). A failed shift (occluded reconnection
   edge, a replayed vertex that would have reconnected, a zero BSDF) leaves the
   canonical sample its whole pairwise MIS share: spatial reuse then shares nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clrestir import metrics, sweep  # noqa: E402
from clrestir.pipeline import Renderer  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402

PROBE = ROOT / "tests" / "kernels" / "pt_shift_probe.cl"
LIT = 1e-3


def top_shares(img, ref) -> tuple[float, float]:
    """Shares of relMSE carried by the worst 0.1 % and 1 % of the pixels."""
    d = np.sort(metrics.relmse_map(img, ref).ravel())[::-1]
    s = max(d.sum(), 1e-30)
    return d[: max(1, d.size // 1000)].sum() / s, d[: max(1, d.size // 100)].sum() / s


def reservoir_stats(res, lit) -> dict:
    has = res["ucw"] > 0
    k = (res["flags"] >> 4) & 15
    h = has[lit]
    return {"has": float(h.mean()), "conf": float(res["confidence"][lit].mean()),
            "rc": float((has & (k >= 2))[lit].sum() / max(h.sum(), 1)),
            "replay": float((has & (k == 0))[lit].sum() / max(h.sum(), 1))}


def sequence(scene, st, ref, checkpoints, seeds) -> dict:
    """Checkpoint -> per-seed rows (module docstring, 1.), plus the median ms per frame."""
    r = Renderer(scene, st)
    lit = ref.mean(-1) > LIT
    rows = {c: [] for c in checkpoints}
    ms = []
    for seed in range(seeds):
        r.set_settings(st.replace(seed=seed))
        r.reset()
        for f in range(1, max(checkpoints) + 1):
            fr = r.render_frame()
            ms.append((f, fr.wall_ms))
            if f in rows:
                t1, t2 = top_shares(fr.image, ref)
                rows[f].append({"relmse": metrics.relmse(fr.image, ref), "top01": t1, "top1": t2,
                                **reservoir_stats(r.integrator.reservoirs(), lit)})
    return r, {c: {k: float(np.median([row[k] for row in v])) for k in v[0]} for c, v in rows.items()}, \
        float(np.median([t for f, t in ms if f > 1] or [t for _, t in ms]))  # frame 1 has no temporal pass


def path_baseline(scene, st, r, ref, ms_frame, renders: int = 16) -> dict:
    """The path reference's relMSE at 1 spp and at the spp of one frame's time (mean
    over `renders` renders each)."""
    from clrestir.integrators.path import PathReference

    pr = PathReference(scene, st, r.device, data=r.data)
    pr.reference(1, seed=999)  # warm-up (kernel build)
    t0 = time.perf_counter()
    n_t = 4
    for s in range(n_t):
        pr.reference(1, seed=1000 + s)
    ms_spp = (time.perf_counter() - t0) * 1e3 / n_t
    spp = max(1, int(round(ms_frame / ms_spp)))
    # the mean over renders: a firefly-dominated relMSE is heavy-tailed, its median too low
    e1 = [metrics.relmse(pr.reference(1, seed=2000 + s)[0], ref) for s in range(renders)]
    en = [metrics.relmse(pr.reference(spp, seed=3000 + s)[0], ref) for s in range(renders)]
    return {"ms_spp": ms_spp, "spp": spp, "relmse_1": float(np.mean(e1)), "relmse_eq": float(np.mean(en))}


def shift_success(scene, st, radii, seeds) -> dict:
    """Radius -> (fraction of initial paths whose shift to the pixel at that offset
    succeeds, fraction of them reconnecting), over 8 directions and `seeds` frames."""
    import pyopencl as cl

    from clrestir import program

    mf = cl.mem_flags
    s0 = st.replace(temporal=False, spatial_neighbors=0, mutations=0)
    r = Renderer(scene, s0)
    dev = r.device
    prog = program.build(dev, [PROBE], r.data.features)
    n = r.pixels
    scene_bufs = r.data.buffers
    names = ["nodes", "blocks", "tris", "shading", "materials",
             *(["texels", "tex_info"] if "texels" in scene_bufs else []), "lights", "alias"]
    out = np.zeros((n, 4), np.float32)
    kn = np.zeros((n, 2), np.int32)
    f4 = [cl.Buffer(dev.context, mf.WRITE_ONLY, out.nbytes) for _ in range(4)]
    bkn = cl.Buffer(dev.context, mf.WRITE_ONLY, kn.nbytes)
    ok = {rad: [0, 0, 0] for rad in (0, *radii)}  # tries, successes, successes with k >= 2
    for seed in range(seeds):
        r.set_settings(s0.replace(seed=seed))
        r.reset()
        r.render_frame()
        r.render_frame()  # frame 1's paths in `work`, on G-buffer 1; G-buffer 0 holds frame 0's primary hits
        res = r.integrator
        for rad in (0, *radii):
            for a in range(8 if rad else 1):
                dx = int(round(rad * np.cos(a * np.pi / 4)))
                dy = int(round(rad * np.sin(a * np.pi / 4)))
                # d = 0: into the same pixel's primary hit of the previous frame (the
                # temporal shift of a static camera; identical hits unless the box
                # filter's offsets move between frames); else into this frame's pixel at d
                target = r.surfaces[0] if rad == 0 else r.surfaces[1]
                r._write_params(1, res._pt_values(1))
                prog.kernel("pt_shift_roundtrip")(dev.queue, (n,), None, *[scene_bufs[k] for k in names],
                                                  target, res.work, *f4, bkn, np.int32(dx), np.int32(dy),
                                                  r._params["pt_params"], r._errors, r._params["params"])
                cl.enqueue_copy(dev.queue, out, f4[0])
                cl.enqueue_copy(dev.queue, kn, bkn)
                rv = res.reservoirs().ravel()
                x = np.arange(n) % r.width + dx
                y = np.arange(n) // r.width + dy
                inside = (x >= 0) & (y >= 0) & (x < r.width) & (y < r.height)
                tried = (rv["ucw"] > 0) & inside
                ok[rad][0] += int(tried.sum())
                ok[rad][1] += int((out[:, 0] > 0)[tried].sum())
                ok[rad][2] += int(((out[:, 0] > 0) & (kn[:, 0] >= 2))[tried].sum())
    return {rad: (v[1] / max(v[0], 1), v[2] / max(v[1], 1), v[0]) for rad, v in ok.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--max-depth", type=int, default=3)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--frames", default="1,2,4,8,16,32", help="checkpoint frame counts")
    ap.add_argument("--reference-spp", type=int, default=4096)
    ap.add_argument("--filters", default="box,centre")
    ap.add_argument("--spatial-radius", type=float, default=None, help="default: the scene file's, else the knob's")
    ap.add_argument("--spatial-neighbors", type=int, default=None)
    ap.add_argument("--temporal-cap", type=float, default=None)
    ap.add_argument("--pixel-jitter", choices=("frame", "fixed"), default=None)
    ap.add_argument("--radii", default="1,2,4,8,16")
    a = ap.parse_args(argv)
    checkpoints = tuple(int(x) for x in a.frames.split(","))
    scene = sweep.load_sweep_scene(a.scene)
    scene.camera = scene.camera_at(0)
    scene.camera_path = None
    knobs = {k: v for k, v in (scene.render_settings or {}).items() if k not in ("resolution", "frames")}
    knobs.update(integrator="pt", max_depth=a.max_depth)
    for k in ("spatial_radius", "spatial_neighbors", "temporal_cap", "pixel_jitter"):
        if getattr(a, k) is not None:
            knobs[k] = getattr(a, k)
    res = (a.resolution, a.resolution)
    base = RenderSettings().replace(**knobs, resolution=res)
    print(f"{a.scene}, pt depth {a.max_depth}, {res[0]}x{res[1]}, temporal {base.temporal}, "
          f"{base.spatial_neighbors} neighbours in {base.spatial_radius:g} px, temporal cap {base.temporal_cap:g}, "
          f"pixel jitter {base.pixel_jitter}, "
          f"{a.seeds} seeds, reference {a.reference_spp} spp (medians over seeds)")
    for filt in a.filters.split(","):
        st = base.replace(pixel_filter=filt)
        ref = sweep.load_or_compute_reference(a.scene, scene, res, 0, a.reference_spp, sweep.default_cache_dir(),
                                              pixel_filter=filt, integrator="pt", max_depth=a.max_depth)[0]["mean"]
        r, rows, ms = sequence(scene, st, ref, checkpoints, a.seeds)
        pb = path_baseline(scene, st, r, ref, ms)
        print(f"\n{filt} filter: ReSTIR PT {ms:.1f} ms/frame; path reference {pb['ms_spp']:.1f} ms/spp, relMSE "
              f"{pb['relmse_1']:.3g} at 1 spp, {pb['relmse_eq']:.3g} at {pb['spp']} spp (one frame's time)")
        print("| frames | relMSE | worst 0.1 % px | worst 1 % px | lit px with a path | mean confidence "
              "| reconnecting (k >= 2) | pure replay (k = 0) | path ref. relMSE / this |")
        print("|---|---|---|---|---|---|---|---|---|")
        for c, v in rows.items():
            print(f"| {c} | {v['relmse']:.3g} | {v['top01']:.2f} | {v['top1']:.2f} | {v['has']:.3f} | "
                  f"{v['conf']:.1f} | {v['rc']:.3f} | {v['replay']:.3f} | {pb['relmse_eq'] / v['relmse']:.2f} |",
                  flush=True)
    radii = tuple(int(x) for x in a.radii.split(","))
    for jit in ("frame", "fixed"):
        print(f"\nhybrid shift of frame 1's initial paths to the pixel at distance d (8 directions; box filter, "
              f"pixel_jitter {jit}; d = 0: the same pixel's primary hit of frame 0)")
        print("| d [px] | shifts tried | succeeded | of those reconnecting |")
        print("|---|---|---|---|")
        st = base.replace(pixel_filter="box", pixel_jitter=jit)
        for rad, (succ, rc, tried) in shift_success(scene, st, radii if jit == "frame" else (), a.seeds).items():
            print(f"| {rad} | {tried} | {succ:.3f} | {rc:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
