"""Regenerate docs/speed-accuracy.md's tables and plots: a sweep of the shipped
scenes in SCENES at 128x128 (``clrestir.sweep.run_sweep``), results under
out/speed-accuracy/, plots copied to docs/img/sweep-<scene>-{pareto,stages}.png, and the
block between the RESULTS markers of docs/speed-accuracy.md rewritten with the Pareto
tables; then the block between the EQUAL-TIME markers with the equal-time summary:
per scene the load and BVH build times, the ratio (independent sampling's relMSE at
equal ms per frame / ReSTIR DI's) at the default knobs and at the sweep's best
configuration against the issue-18 targets, the same at 512x512 for one scene
(``--large-scene``), and light-sampler diagnostics (``light_sampler_diagnostics``:
how well the power-proportional light pmf matches the contribution, and how much of
the visibility-free target is visible).

Usage: python benchmarks/sweep_report.py [--resolution 128] [--frames 8] [--seeds 2]
       [--only SCENE ...]   rerun only these scenes; the others' rows are read back from
                            out/speed-accuracy/<scene>/results.csv of an earlier run
       [--large-scene lamp-hall] [--large-resolution 512] [--large-reference-spp 512]
       [--no-large] [--scenes SCENE ...]   (a subset: printed, the doc is left alone)
       [--equal-time-only]   only the EQUAL-TIME block: the scenes with a target, each
                             with its scene file's knobs as the defaults and EQ_GRID
                             varied over them
       [--pt-only] [--pt-depth 3] [--pt-reference-spp 4096] [--pt-frames 8,32]
       [--pt-filters box,centre]
                             only the PT-EQUAL-TIME block: ReSTIR PT (``--integrator pt``, the
                             scene file's other knobs) on PT_SCENES with PT_GRID against the
                             path reference at the same depth and pixel filter, and its
                             equal-time ratio against the issue-15 target, for sequences of
                             each --pt-frames length (the last frame is scored; temporal reuse
                             reaches its confidence cap of 20 only after 20), per filter
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from clrestir import sweep  # noqa: E402
from clrestir.atomic import copy_file  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402

SCENES = ("cornell-box", "cornell-many-lights", "city-lights", "lamp-hall", "city-block")
# Issue 18's equal-time targets for ReSTIR DI against independent sampling: >= 3x on
# the scenes with >= 1000 emitters, >= 1.5x on city-lights (a visibility-dominated
# scene); scenes with fewer emitters have none.
MANY_LIGHTS = 1000
TARGETS = {"city-lights": 1.5}
# The many-light scenes are slow to render on a CPU: their grid keeps the knobs that
# matter there (constant MIS, biased where supports differ, never won a ratio above).
MANY_GRID = {"initial_light_candidates": [4, 8, 32], "spatial_neighbors": [0, 4], "mutations": [0, 1],
             "mis": ["pairwise"]}
# --equal-time-only sweeps each scene over its own scene file's knobs (what `clrestir
# render NAME` renders: light sampler, candidate visibility, spatial rounds, ...), the
# knobs below varied around them; the defaults row is the scene file's knobs unchanged.
EQ_GRID = {"initial_light_candidates": [4, 8, 32], "spatial_neighbors": [4, 16], "mutations": [0, 1]}
SCENE_GRIDS = {"lamp-hall": MANY_GRID, "city-block": MANY_GRID}
# On the scenes with a target, also the one visibility knob there is: a shadow ray on
# the initial pick (``visibility_reuse``), which is biased (the reuse weights ignore
# it), so it is reported apart and never counted as meeting a target.
VISIBILITY_GRID = {"visibility_reuse": [True], "initial_light_candidates": [8, 32], "spatial_neighbors": [0, 4]}
GRID = {
    "initial_light_candidates": [4, 16, 32],
    "spatial_neighbors": [0, 3, 5],
    "mutations": [0, 1, 4],
    "mis": ["constant", "pairwise"],
}


# ReSTIR PT (issue 15): equal time against the path reference (``PathReference``, NEE +
# BSDF sampling, MIS at every vertex, the same depth) on the indirect-dominated scene;
# target >= 3x lower relMSE. The grid is what PT reads (sweep.PT_KNOBS): reuse on/off.
PT_SCENES = ("door-ajar",)
PT_TARGET = 3.0
PT_GRID = {"temporal": [False, True], "spatial_neighbors": [0, 4, 8]}

DOC = ROOT / "docs" / "speed-accuracy.md"
BEGIN, END = "<!-- RESULTS:BEGIN (benchmarks/sweep_report.py) -->", "<!-- RESULTS:END -->"
EQ_BEGIN, EQ_END = "<!-- EQUAL-TIME:BEGIN (benchmarks/sweep_report.py) -->", "<!-- EQUAL-TIME:END -->"
PT_BEGIN, PT_END = "<!-- PT-EQUAL-TIME:BEGIN (benchmarks/sweep_report.py --pt-only) -->", "<!-- PT-EQUAL-TIME:END -->"


def results_markdown(name: str, rows: list[dict]) -> str:
    """The Pareto-optimal rows of one scene's sweep, with the ratio summary."""
    head = ("| config | N_L | neighbours | mutations | MIS | ms/frame | relMSE | relMSE (OIDN) | FLIP | "
            "mean abs corr (d=1..r) | equal-time spp | x lower error than independent |")
    lines = [f"### {name}", "", f"Pareto-optimal configurations (of {len(rows)}; full table: "
             f"`out/speed-accuracy/{name}/results.md`):", "", head, "|" + "---|" * 12]
    for r in rows:
        if r["pareto"]:
            lines.append(
                f"| {r['config']} | {r['initial_light_candidates']} | {r['spatial_neighbors']} | {r['mutations']} | "
                f"{r.get('mis', 'scene')} | {r['ms_per_frame']:.1f} | {r['relmse']:.4g} | {r['relmse_denoised']:.4g} | "
                f"{r['flip']:.3f} | {r.get('corr', float('nan')):.3f} | {r['spp_equal']:.1f} | {r['error_ratio']:.2f} |")
    best = max(rows, key=lambda r: r["efficiency"])
    ratios = sorted(r["error_ratio"] for r in rows)
    lines += ["", f"Most efficient (1/(relMSE x s)): {best['config']} ({best['label']}). Equal-time error ratio "
              f"over all {len(rows)} configurations: min {ratios[0]:.2f}, median {ratios[len(ratios) // 2]:.2f}, "
              f"max {ratios[-1]:.2f}.", "",
              f"![{name} error vs time](img/sweep-{name}-pareto.png)",
              f"![{name} stage times](img/sweep-{name}-stages.png)", ""]
    return "\n".join(lines)


def replace_block(text: str, begin: str, end: str, body: str) -> str:
    """``text`` with what lies between the markers ``begin`` and ``end`` replaced."""
    if begin not in text or end not in text:
        raise SystemExit(f"{DOC}: markers {begin!r} / {end!r} missing")
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + body + text[b:]


def write_doc(blocks: list[str], equal_time: str, command: str, seconds: float) -> None:
    from clrestir.atomic import write_text

    head = f"\nGenerated by `{command}` in {seconds:.0f} s.\n\n"
    text = replace_block(DOC.read_text(), BEGIN, END, head + "\n".join(blocks))
    write_text(DOC, replace_block(text, EQ_BEGIN, EQ_END, head + equal_time))


def read_rows(path: Path) -> list[dict]:
    """Rows of an earlier run's results.csv (``clrestir.sweep.rows_to_csv``), typed back:
    numbers as float (grid integers as int), ``pareto`` as bool."""
    import csv

    rows = []
    with open(path, newline="") as f:
        for raw in csv.DictReader(f):
            row = {}
            for k, v in raw.items():
                if k == "pareto":
                    row[k] = v == "True"
                    continue
                try:
                    x = float(v)
                    row[k] = int(x) if k in GRID and x.is_integer() else x
                except (TypeError, ValueError):
                    row[k] = v
            rows.append(row)
    if not rows:
        raise SystemExit(f"{path}: no rows; rerun without --only")
    return rows


def scene_timings(name: str, resolution: int) -> dict:
    """Triangle and emitter counts, ``load_scene`` time and the BVH build time
    (``SceneData.bvh_build_s``: BVH2, BVH8 collapse, leaf blocks) of a shipped scene,
    and a Renderer at ``resolution`` squared for the diagnostics."""
    from clrestir.pipeline import Renderer

    t0 = time.perf_counter()
    scene = sweep.load_sweep_scene(name)
    load_s = time.perf_counter() - t0
    r = Renderer(scene, RenderSettings(resolution=(resolution, resolution), frames=1))
    return {"triangles": scene.triangle_count, "emitters": r.data.light_count, "load_s": load_s,
            "bvh_s": r.data.bvh_build_s, "upload_s": r.upload_s, "renderer": r, "knobs": scene_knobs(scene)}


def light_sampler_diagnostics(renderer, pixels: int = 512, samples: int = 256, seed: int = 1) -> dict:
    """How well the light pmf (``clrestir.lights``: proportional to emitted power) fits
    what each emitter contributes, at ``pixels`` random primary hits of frame 0.

    At a shading point x with normal n, one light sample picks emitter k with the
    alias table's pmf P_k and a uniform point y on it (area density 1/A_k). Its
    unshadowed contribution to the irradiance-like integrand is
        c = Y(L_k) max(0, n.w) max(0, -n_k.w) / |y - x|^2,   w = (y - x)/|y - x|,
    (|n_k.w| for a double-sided emitter), so W = c A_k / P_k estimates the
    visibility-free irradiance E_u(x) = sum_k int c dA, and V W (V: a shadow ray)
    the true one, E(x). Returned, pooled or as medians over the pixels:
      zero_fraction     share of samples with c = 0 (emitter faces away or below the
                        horizon): candidates no resampling can use;
      relvar_unshadowed median Var[W] / E[W]^2: the mismatch of the power pmf and
                        the visibility-free target (0 for a pmf proportional to c);
      relvar_shadowed   median Var[V W] / E[V W]^2 (what light sampling alone faces);
      visible_share     median E[V W] / E[W] = E / E_u: the share of the visibility-free
                        target's mass that is visible. ReSTIR DI's target ignores V,
                        so its resampled sample is occluded with probability about
                        1 - visible_share, which adds about (1 - v) / v to its relative
                        variance however many candidates it resamples;
      ris_black_<M>     for M = 8 and 32: the share of initial RIS picks (M of these
                        samples, one picked with probability proportional to W) that
                        are black: no candidate with c > 0, or the pick occluded. It
                        is what the initial pass alone would show (the Lambert proxy c
                        stands in for the device target), over the pixels with E_u > 0.
    Shadow rays use ``clrestir.accel.occluded`` on the renderer's own tree."""
    from clrestir import accel, layout, metrics

    rng = np.random.default_rng(seed)
    g = renderer.gbuffer(0).reshape(-1)
    emissive = (g["emission"][:, :3] @ metrics.LUMINANCE_WEIGHTS) > 0
    idx = np.nonzero((g["triangle"] >= 0) & ~emissive)[0]
    idx = rng.choice(idx, min(pixels, len(idx)), replace=False)
    x = g["position"][idx, :3].astype(np.float64)
    n = g["geo_normal"][idx, :3].astype(np.float64)
    L = renderer.data.lights_host
    pmf = renderer.data.alias_host["pmf"].astype(np.float64)
    tri = L["kind"] == layout.CONSTANTS["CLR_LIGHT_TRIANGLE"]
    if not tri.all():
        raise SystemExit("light_sampler_diagnostics: triangle emitters only")
    k = rng.choice(len(pmf), size=(len(idx), samples), p=pmf / pmf.sum())
    u, v = rng.random((2, len(idx), samples))
    su = np.sqrt(u)  # uniform on the triangle: (1 - sqrt u) p0 + sqrt u (1 - v) p1 + sqrt u v p2
    p0, p1, p2 = (L[f][k][..., :3].astype(np.float64) for f in ("p0", "p1", "p2"))
    y = (1 - su)[..., None] * p0 + (su * (1 - v))[..., None] * p1 + (su * v)[..., None] * p2
    nk = np.stack([L["p0"][k][..., 3], L["p1"][k][..., 3], L["p2"][k][..., 3]], -1).astype(np.float64)
    d = y - x[:, None]
    dist2 = (d**2).sum(-1)
    w = d / np.sqrt(dist2)[..., None]
    cos_s = np.maximum(0.0, (n[:, None] * w).sum(-1))
    cos_l = -(nk * w).sum(-1)
    double = (L["flags"][k] & layout.CONSTANTS["CLR_LIGHT_DOUBLE_SIDED"]) != 0
    cos_l = np.where(double, np.abs(cos_l), np.maximum(0.0, cos_l))
    lum = L["emission"][k][..., :3].astype(np.float64) @ metrics.LUMINANCE_WEIGHTS
    W = lum * cos_s * cos_l / dist2 * L["area"][k] / pmf[k]
    live = W > 0
    vis = np.zeros_like(W)
    if live.any():
        # Shadow rays from x (offset along n by 1e-4 of the scene's size) to y, stopping
        # short of the emitter by 1e-4 of the distance.
        lo, hi = renderer.scene.bounds()
        eps = 1e-4 * float(np.linalg.norm(hi - lo))
        org = (x[:, None] + eps * n[:, None]) + 0 * d
        tree = accel.DeviceBvh8(renderer.device, accel.build_bvh8(*(renderer.scene.positions[renderer.scene.indices]
                                                                     .astype(np.float32).transpose(1, 0, 2))),
                                *(renderer.scene.positions[renderer.scene.indices].astype(np.float32).transpose(1, 0, 2)))
        occ = accel.occluded(renderer.device, tree, org[live], (y - org)[live], 1.0 - 1e-4)
        vis[live] = ~occ
    VW = vis * W

    def relvar(a):
        m = a.mean(1)
        ok = m > 0
        return float(np.median(a[ok].var(1) / m[ok] ** 2)) if ok.any() else float("nan")

    mu = W.mean(1)
    ok = mu > 0  # pixels some light reaches directly (ceilings above down-facing lamps: none)

    def ris_black(m):
        # groups of m samples; pick j with probability W_j / sum W (resampled importance sampling)
        w = W.reshape(len(idx), -1, m)
        vv = vis.reshape(len(idx), -1, m)
        tot = w.sum(-1)
        cdf = np.cumsum(w, -1) / np.where(tot > 0, tot, 1)[..., None]
        j = np.minimum((cdf < rng.random(tot.shape)[..., None]).sum(-1), m - 1)
        picked = np.take_along_axis(vv, j[..., None], -1)[..., 0]
        return float(np.mean(((tot <= 0) | (picked == 0))[ok]))

    return {"pixels": len(idx), "samples": samples, "zero_fraction": float(1 - live.mean()),
            "relvar_unshadowed": relvar(W), "relvar_shadowed": relvar(VW),
            "visible_share": float(np.median(VW.mean(1)[ok] / mu[ok])),
            "ris_black_8": ris_black(8), "ris_black_32": ris_black(32)}


def sweep_base(args) -> RenderSettings | None:
    """The settings under the grid: the scene file's knobs (None: run_sweep's default)
    with --equal-time-only, else RenderSettings() (the RESULTS block's sweep)."""
    return None if args.equal_time_only else RenderSettings()


def scene_knobs(scene) -> dict:
    """A loaded scene's [render] knobs from its scene file, less resolution and frames
    (sweep arguments): what `clrestir render NAME` sets over RenderSettings()."""
    return {k: v for k, v in (scene.render_settings or {}).items() if k not in ("resolution", "frames")}


def equal_time_out(args, stem: str) -> Path:
    """The output folder of a sweep that ``sweep_base`` feeds: --equal-time-only's runs
    (over the scene files' knobs) never reuse the RenderSettings() runs' folders."""
    return Path(args.out) / (stem + ("-scene" if args.equal_time_only else ""))


def default_row(name: str, args, res: int, reference_spp: int) -> dict:
    """The default knobs (the scene file's with --equal-time-only, else RenderSettings())
    as one sweep configuration, same scoring."""
    out = equal_time_out(args, f"{name}-defaults-{res}")
    return sweep.run_sweep(name, {}, frames=args.frames, seeds=args.seeds, resolution=(res, res), out_dir=out,
                           base=sweep_base(args), reference_spp=reference_spp, workers=args.workers)[0]


def best_config(rows: list[dict]) -> dict:
    return max(rows, key=lambda r: r["error_ratio"])


def knobs_of(row: dict) -> dict:
    return {k: row[k] for k in GRID if k in row}


def equal_time_markdown(summary: list[dict], large: dict | None, args) -> str:
    """The equal-time section: timings, ratios against the targets, diagnostics."""
    lines = [f"{args.resolution}x{args.resolution}, {args.frames} frames, {args.seeds} seeds, reference "
             f"{args.reference_spp} spp; all ratios from this one run, each configuration's independent "
             "estimator timed right after its frames, under its settings (compare ratios, not "
             "milliseconds, across runs).", "",
             "| scene | triangles | emitters | load [s] | BVH build [s] | defaults: ms/frame | defaults: x lower error "
             "| best config | best: ms/frame | best: x lower error | target |",
             "|" + "---|" * 11]
    for s in summary:
        d, b = s["defaults"], s["best"]
        target = s["target"]
        if d is None:  # not swept (--equal-time-only: no target)
            lines.append(f"| {s['name']} | {s['triangles']:,} | {s['emitters']:,} | {s['load_s']:.2f} | "
                         f"{s['bvh_s']:.2f} | | | not swept (no target) | | | — |")
            continue
        verdict = "—" if target is None else f"{target:g}x: " + ("met" if b["error_ratio"] >= target else "**not met**")
        lines.append(f"| {s['name']} | {s['triangles']:,} | {s['emitters']:,} | {s['load_s']:.2f} | {s['bvh_s']:.2f} | "
                     f"{d['ms_per_frame']:.1f} | {d['error_ratio']:.2f} | {b['config']} ({b['label']}) | "
                     f"{b['ms_per_frame']:.1f} | {b['error_ratio']:.2f} | {verdict} |")
    grids = {json.dumps(s["grid"]): s["name"] for s in summary if s.get("grid")}
    if args.equal_time_only:
        defaults = ("Defaults: each scene file's knobs over `RenderSettings()`, what `clrestir render NAME` "
                    "renders (" + "; ".join(f"{s['name']}: " + (", ".join(f"{k} = {v}" for k, v in s["knobs"].items())
                                                          or "none")
                                             for s in summary if s["defaults"] is not None) + "); the grid varies "
                    "the knobs it names over them, the independent estimator and the reference use the scene's "
                    "light sampler.")
    else:
        defaults = ("Defaults: `RenderSettings()` (N_L = 8, 1 BSDF candidate, temporal, 4 spatial neighbours, "
                    "pairwise MIS, 1 mutation).")
    lines += ["", defaults + " Best: the configuration of the scene's grid with the highest ratio "
              "(grids: " + "; ".join(f"{', '.join(x['name'] for x in summary if json.dumps(x.get('grid')) == g)}: "
                                    f"{len(list(itertools.product(*json.loads(g).values())))} configurations of "
                                    + ", ".join(f"{k} = {'/'.join(map(str, v))}" for k, v in json.loads(g).items())
                                    for g in grids) + ").", ""]
    vis = [s for s in summary if s.get("visibility")]
    if vis:
        lines += ["With `visibility_reuse` (a shadow ray on the initial pick; **biased**, so it meets no target), "
                  "best of N_L = 8, 32 x 0, 4 spatial neighbours:", "",
                  "| scene | configuration | ms/frame | relMSE | x lower error |", "|---|---|---|---|---|"]
        for s in vis:
            r = s["visibility"]
            lines.append(f"| {s['name']} | {r['label']} | {r['ms_per_frame']:.1f} | {r['relmse']:.4g} | "
                         f"{r['error_ratio']:.2f} |")
        lines.append("")
    if large:
        lines += [f"At {large['res']}x{large['res']} on {large['name']} (reference {large['reference_spp']} spp, "
                  f"{args.frames} frames, {args.seeds} seeds, same run):", "",
                  "| configuration | ms/frame | relMSE | equal-time spp | x lower error |", "|---|---|---|---|---|"]
        for label, r in large["rows"]:
            lines.append(f"| {label} | {r['ms_per_frame']:.1f} | {r['relmse']:.4g} | {r['spp_equal']:.1f} | "
                         f"{r['error_ratio']:.2f} |")
        lines.append("")
    lines += ["Light-sampler diagnostics (`light_sampler_diagnostics` in benchmarks/sweep_report.py: "
              "512 random primary hits of frame 0, 256 power-pmf light samples each, a shadow ray per sample):", "",
              "| scene | emitters | zero-contribution samples | relVar, visibility-free | relVar, with visibility "
              "| visible share of the visibility-free target | black initial picks, 8 / 32 candidates |",
              "|---|---|---|---|---|---|---|"]
    for s in summary:
        g = s["diagnostics"]
        lines.append(f"| {s['name']} | {s['emitters']:,} | {g['zero_fraction']:.0%} | {g['relvar_unshadowed']:.3g} | "
                     f"{g['relvar_shadowed']:.3g} | {g['visible_share']:.0%} | {g['ris_black_8']:.0%} / {g['ris_black_32']:.0%} |")
    return "\n".join(lines) + "\n"


def pt_markdown(per_scene: list[tuple[str, int, list[dict]]], args) -> str:
    """The PT equal-time block: every configuration of PT_GRID per scene and sequence
    length, its ratio, the best one against PT_TARGET, and the CLI command that gives
    the same rows."""
    grid_args = " ".join(f"--grid {k}={','.join(str(v).lower() for v in vals)}" for k, vals in PT_GRID.items())
    lines = [f"ReSTIR PT (`--integrator pt --max-depth {args.pt_depth}`, the other knobs the scene file's) "
             "against the path reference at the same depth and pixel filter: "
             f"{args.resolution}x{args.resolution}, {args.seeds} seeds, reference {args.pt_reference_spp} "
             "spp, the last frame of sequences of F frames scored; the equal-time baseline is the path "
             "reference's own estimator at the spp that fits ReSTIR PT's ms per frame, its ms per spp timed right "
             "after each configuration's frames (median over seeds). All ratios from this one run (shared "
             "machine: compare ratios, not milliseconds, across runs). The box filter averages the pixel's "
             "area (one jittered primary ray per frame), the centre filter takes its centre (the lighting "
             "estimator alone). The same rows:", "",
             f"    clrestir sweep SCENE --integrator pt --max-depth {args.pt_depth} --resolution "
             f"{args.resolution}x{args.resolution} --frames F --seeds {args.seeds} --reference-spp "
             f"{args.pt_reference_spp} --pixel-filter FILTER {grid_args}", ""]
    for name, frames, filt, rows in per_scene:
        best = best_config(rows)
        verdict = f"{PT_TARGET:g}x: " + ("met" if best["error_ratio"] >= PT_TARGET else "**not met**")
        lines += [f"{name}, {filt} filter, F = {frames} frames:", "",
                  "| config | temporal | neighbours | ms/frame | relMSE | relMSE (OIDN) | path ref. ms/spp | "
                  "equal-time spp | path ref. relMSE at equal time | x lower error |", "|" + "---|" * 10]
        for r in rows:
            lines.append(f"| {r['config']} | {r['temporal']} | {r['spatial_neighbors']} | {r['ms_per_frame']:.1f} | "
                         f"{r['relmse']:.4g} | {r['relmse_denoised']:.4g} | {r['ms_per_spp']:.1f} | {r['spp_equal']:.1f} | "
                         f"{r['relmse_independent']:.4g} | {r['error_ratio']:.2f} |")
        lines += ["", f"Best: {best['config']} ({best['label']}), {best['error_ratio']:.2f}x; target {verdict}.", ""]
    return "\n".join(lines)


def pt_main(args, argv) -> None:
    """--pt-only: the PT sweeps and the PT-EQUAL-TIME block of the doc."""
    t0 = time.perf_counter()
    per_scene = []
    for name in PT_SCENES:
        # the knobs a user of `clrestir render NAME --integrator pt` gets (the scene file's
        # [render] table, e.g. door-ajar's spatial radius), the depth given here
        knobs = scene_knobs(sweep.load_sweep_scene(name))
        for filt in args.pt_filters.split(","):
            for frames in (int(f) for f in args.pt_frames.split(",")):
                out = Path(args.out) / f"{name}-pt-depth{args.pt_depth}-{filt}-{frames}f"
                base = RenderSettings().replace(**{**knobs, "integrator": "pt", "max_depth": args.pt_depth,
                                                    "pixel_filter": filt})
                rows = sweep.run_sweep(name, PT_GRID, frames=frames, seeds=args.seeds,
                                       resolution=(args.resolution, args.resolution), out_dir=out, base=base,
                                       reference_spp=args.pt_reference_spp, workers=args.workers)
                print(f"\n### {name} (ReSTIR PT, max depth {args.pt_depth}, {filt} filter, {frames} frames)\n")
                print((out / "results.md").read_text())
                per_scene.append((name, frames, filt, rows))
    seconds = time.perf_counter() - t0
    cmd = "python benchmarks/sweep_report.py " + " ".join(argv if argv is not None else sys.argv[1:])
    from clrestir.atomic import write_text

    head = f"\nGenerated by `{cmd.strip()}` in {seconds:.0f} s.\n\n"
    write_text(DOC, replace_block(DOC.read_text(), PT_BEGIN, PT_END, head + pt_markdown(per_scene, args)))
    print(f"\nwrote the PT-EQUAL-TIME block of {DOC} ({seconds:.0f} s)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--reference-spp", type=int, default=2048)
    ap.add_argument("--out", default=str(ROOT / "out" / "speed-accuracy"))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--only", nargs="+", choices=SCENES, default=None,
                    help="rerun only these scenes; the others' rows come from an earlier run's results.csv")
    ap.add_argument("--large-scene", default="lamp-hall", choices=SCENES)
    ap.add_argument("--large-resolution", type=int, default=512)
    ap.add_argument("--large-reference-spp", type=int, default=512)
    ap.add_argument("--no-large", action="store_true", help="skip the 512x512 equal-time rows")
    ap.add_argument("--scenes", nargs="+", choices=SCENES, default=list(SCENES),
                    help="a subset, to try the script: printed only, the doc is not rewritten")
    ap.add_argument("--equal-time-only", action="store_true",
                    help="only the EQUAL-TIME block: the scenes with a target swept with EQ_GRID over their "
                         "scene files' knobs, the "
                         "diagnostics of every scene; the RESULTS block is left as it is")
    ap.add_argument("--pt-only", action="store_true",
                    help="only the PT-EQUAL-TIME block: ReSTIR PT on PT_SCENES against the path reference")
    ap.add_argument("--pt-depth", type=int, default=3, help="--pt-only: max depth (Mitsuba's convention)")
    ap.add_argument("--pt-reference-spp", type=int, default=4096, help="--pt-only: spp of the path reference")
    ap.add_argument("--pt-frames", default="8,32", help="--pt-only: sequence lengths, comma-separated")
    ap.add_argument("--pt-filters", default="box,centre", help="--pt-only: pixel filters, comma-separated")
    args = ap.parse_args(argv)
    if args.pt_only:
        return pt_main(args, argv)
    img = ROOT / "docs" / "img"
    img.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    blocks, summary = [], []
    for name in args.scenes:
        out = Path(args.out) / name
        timing = scene_timings(name, args.resolution)
        diag = light_sampler_diagnostics(timing.pop("renderer"))
        target = TARGETS.get(name, 3.0 if timing["emitters"] >= MANY_LIGHTS else None)
        grid = SCENE_GRIDS.get(name, GRID)
        if args.equal_time_only:
            if target is None:
                summary.append({"name": name, **timing, "defaults": None, "best": None, "target": None,
                                "diagnostics": diag, "visibility": None, "grid": None})
                print(f"{name}: load {timing['load_s']:.2f} s, BVH {timing['bvh_s']:.2f} s; diagnostics {diag}")
                continue
            grid = EQ_GRID
            out = Path(args.out) / f"{name}-equal-time-scene"
        if args.only is None or name in args.only:
            rows = sweep.run_sweep(name, grid, frames=args.frames, seeds=args.seeds,
                                   resolution=(args.resolution, args.resolution), out_dir=out, base=sweep_base(args),
                                   reference_spp=args.reference_spp, workers=args.workers)
            if not args.equal_time_only:
                for kind in ("pareto", "stages"):
                    copy_file(out / f"{kind}.png", img / f"sweep-{name}-{kind}.png")
            print(f"\n### {name}\n")
            print((out / "results.md").read_text())
        else:
            rows = read_rows(out / "results.csv")
        defaults = default_row(name, args, args.resolution, args.reference_spp)
        best = best_config(rows)
        eff = max(rows, key=lambda r: r["efficiency"])
        print(f"most efficient: {eff['config']} ({eff['label']}): {eff['ms_per_frame']:.1f} ms/frame, "
              f"relMSE {eff['relmse']:.4g}, {eff['error_ratio']:.2f}x lower than independent sampling at equal time")
        print(f"{name}: defaults {defaults['error_ratio']:.2f}x, best {best['config']} ({best['label']}) "
              f"{best['error_ratio']:.2f}x (target {target}); load {timing['load_s']:.2f} s, BVH {timing['bvh_s']:.2f} s; "
              f"diagnostics {diag}")
        blocks.append(results_markdown(name, rows))
        vis = None
        # the biased visibility_reuse grid over RenderSettings(); --equal-time-only's base is
        # the scene files', which are visibility-aware and unbiased (and one of them would
        # contradict visibility_reuse's), so it is left out there
        if target is not None and not args.equal_time_only:
            vis = best_config(sweep.run_sweep(name, VISIBILITY_GRID, frames=args.frames, seeds=args.seeds,
                                              resolution=(args.resolution, args.resolution),
                                              out_dir=Path(args.out) / f"{name}-visibility", base=RenderSettings(),
                                              reference_spp=args.reference_spp, workers=args.workers))
            print(f"{name}: visibility reuse (biased) best {vis['label']} {vis['error_ratio']:.2f}x")
        summary.append({"name": name, **timing, "defaults": defaults, "best": best, "target": target,
                        "diagnostics": diag, "visibility": vis, "grid": grid, "configs": len(rows)})
    large = None
    if not args.no_large:
        name, res = args.large_scene, args.large_resolution
        best = next((s["best"] for s in summary if s["name"] == name), None)
        if best is None:  # not swept (not among --scenes, or no target with --equal-time-only)
            raise SystemExit(f"--large-scene {name}: not among --scenes")
        rows = [("defaults", default_row(name, args, res, args.large_reference_spp))]
        rows.append((f"best at {args.resolution}x{args.resolution}: {best['label']}",
                     sweep.run_sweep(name, {k: [v] for k, v in knobs_of(best).items()}, frames=args.frames,
                                     seeds=args.seeds, resolution=(res, res),
                                     out_dir=equal_time_out(args, f"{name}-best-{res}"),
                                     base=sweep_base(args), reference_spp=args.large_reference_spp,
                                     workers=args.workers)[0]))
        large = {"name": name, "res": res, "reference_spp": args.large_reference_spp, "rows": rows}
        for label, r in rows:
            print(f"{name} {res}x{res} {label}: {r['ms_per_frame']:.1f} ms/frame, {r['error_ratio']:.2f}x")
    seconds = time.perf_counter() - t0
    cmd = "python benchmarks/sweep_report.py" + (" " + " ".join(argv if argv is not None else sys.argv[1:])).rstrip()
    equal_time = equal_time_markdown(summary, large, args)
    if set(args.scenes) == set(SCENES) and args.equal_time_only:
        from clrestir.atomic import write_text

        head = f"\nGenerated by `{cmd.strip()}` in {seconds:.0f} s.\n\n"
        write_text(DOC, replace_block(DOC.read_text(), EQ_BEGIN, EQ_END, head + equal_time))
    elif set(args.scenes) == set(SCENES):
        write_doc(blocks, equal_time, cmd.strip(), seconds)
    else:
        print(equal_time)
    print(f"\ntotal {seconds:.0f} s")


if __name__ == "__main__":
    main()
