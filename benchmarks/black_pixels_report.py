"""Black pixels and blotches of the default renders, per shipped scene and candidate
setting, written into docs/speed-accuracy.md between the BLACK-PIXELS markers.

For every shipped scene at its own default resolution and frame count (its scene.toml
``[render]``), each configuration of ``CONFIGS`` renders the sequence with seed 0 and
the last frame is compared with the reference estimator (independent light + BSDF MIS,
``--reference-spp`` spp, cached under ``--out``) by ``clrestir.metrics.black_pixel_report``:
the fraction of pixels the reference lights (above its noise, metrics.LIT_Z) that the
frame shows below metrics.BLACK_FRACTION (2 %) of the reference, the fraction in
8-connected black groups of >= metrics.BLOTCH_MIN_PIXELS, and the largest group. The
frame time is the median wall time of the sequence's frames after the first (kernels
warm), shown as a ratio to the first configuration measured in the same run, scene by
scene; the configurations' sequences are rendered interleaved frame by frame, so the
ratios are measured side by side (absolute times on a shared machine are noise). Each row also states clrestir.knobs.bias_status.

Usage: python benchmarks/black_pixels_report.py [--scenes a,b] [--configs a,b]
       [--reference-spp 64] [--frames N] [--scale S] [--no-doc] [--reuse-results]
       python benchmarks/black_pixels_report.py --filter-check cornell-many-lights
       python benchmarks/black_pixels_report.py --candidate-visibility [SCENES] [--scale 0.5]
           [--reference-spp 256]   (candidate_visibility off vs on, fixed references)
       python benchmarks/black_pixels_report.py --sampler-and-reuse [SCENES]   (default: large at its
           own size; light_sampler power/bvh x spatial neighbours and rounds, fixed bvh reference)
       python benchmarks/black_pixels_report.py --candidates [SCENES]   (default: city-block at its own
           size; N_L 4, 8, 16)
       python benchmarks/black_pixels_report.py --disocclusion [SCENES]   (default: city-block at its own
           size; 0, 16, 32 light candidates where the history is missing, and N_L 8)
(``--scale 0.5`` halves each side, for a quick look; the doc table is only written at
scale 1 with the scenes' own frame counts.)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clrestir import knobs, metrics  # noqa: E402
from clrestir.pipeline import Renderer  # noqa: E402

# Each configuration states every visibility/mutation knob it depends on, so that the
# table means the same thing whatever the defaults are.
NO_VIS = dict(visibility_reuse=False, temporal_visibility=False, spatial_visibility=False)
CONFIGS = {
    "no visibility (defaults before 2026-12-17)": dict(NO_VIS, mutation_visibility=False),
    "visibility_reuse (biased fast)": dict(NO_VIS, visibility_reuse=True, mutation_visibility=False),
    "temporal + spatial visibility, mutation_visibility (defaults)": dict(NO_VIS, temporal_visibility=True,
                                                                          spatial_visibility=True,
                                                                          mutation_visibility=True),
    "temporal + spatial visibility, no mutations": dict(NO_VIS, temporal_visibility=True, spatial_visibility=True,
                                                        mutations=0),
    "temporal + spatial visibility, mutation_visibility, N_L 16": dict(NO_VIS, temporal_visibility=True,
                                                                       spatial_visibility=True,
                                                                       mutation_visibility=True,
                                                                       initial_light_candidates=16),
    # visibility_reuse on top of temporal + spatial visibility gives the same image
    # (the canonical's V_q(x_0) is traced either way: kernels/restir/di/gris.h)
}

#: measured on every scene: the defaults before and after visibility-aware reuse
PRIMARY = ("no visibility (defaults before 2026-12-17)", "temporal + spatial visibility, mutation_visibility (defaults)")
assert all(c in CONFIGS for c in PRIMARY)

DOC = ROOT / "docs" / "speed-accuracy.md"
BEGIN = "<!-- BLACK-PIXELS:BEGIN (benchmarks/black_pixels_report.py) -->"
END = "<!-- BLACK-PIXELS:END -->"


def scene_and_settings(name: str):
    from cli.main import load_scene_and_settings

    _, sc, settings = load_scene_and_settings(name, {})
    return sc, settings


def reference(r: Renderer, name: str, spp: int, out: Path, frame: int, at_frame_hits: bool = False):
    """Per-pixel reference mean and standard error at the camera of ``frame`` (the
    last frame's: most scenes have a camera path), cached by scene, size, frame, spp;
    ``at_frame_hits``: at the primary hits frame ``frame`` of ``r``'s render traces
    (``Renderer.reference``; the render's seed is part of ``name`` for the cache)."""
    w, h = r.settings.resolution
    f = out / f"{name}-{w}x{h}-frame{frame}-{spp}spp{'-frame-hits' if at_frame_hits else ''}.npz"
    if f.exists():
        d = np.load(f)
        return d["mean"], d["se"]
    mean, se = r.reference(spp, seed=4321, frame=frame, at_frame_hits=at_frame_hits)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, mean=mean, se=se)
    return mean, se


def measure_scene(sc, base, configs: list[str], frames: int, ref, ref_se) -> dict:
    """Render every configuration's sequence interleaved frame by frame (one Renderer
    each, the order rotated every frame), so that their frame times are measured side
    by side under the same machine load; then the last frames' black-pixel reports."""
    rs = {c: Renderer(sc, base.replace(**CONFIGS[c]).validate()) for c in configs}
    times = {c: [] for c in configs}
    last = {}
    for f in range(frames):
        for c in configs[f % len(configs):] + configs[:f % len(configs)]:
            last[c] = rs[c].render_frame()
            times[c].append(last[c].wall_ms)
    rows = {}
    for c in configs:
        rep = metrics.black_pixel_report(last[c].image, ref, ref_se)
        rep["largest_blotch"] = int(rep["largest_blotch"])
        t = times[c][1:] if frames > 1 else times[c]
        rep["ms"] = float(np.median(t))
        rep["relmse"] = metrics.relmse(last[c].image, ref)
        rep["bias"] = knobs.bias_status(rs[c].settings)
        rows[c] = rep
    return rows


def table(results: dict, configs: list[str]) -> str:
    lines = ["| scene (resolution, frames) | configuration | black % | blotch % | largest blotch [px] | "
             "relMSE | frame time / first row | unbiased? |", "|" + "---|" * 8]
    for scene, (res, frames, rows) in results.items():
        t0 = rows[configs[0]]["ms"]
        for c in configs:
            if c not in rows:
                continue
            x = rows[c]
            lines.append(f"| {scene} ({res[0]}x{res[1]}, {frames}) | {c} | {100 * x['black_fraction']:.2f} | "
                         f"{100 * x['blotch_fraction']:.2f} | {x['largest_blotch']} | {x['relmse']:.4g} | "
                         f"{x['ms'] / t0:.2f} | {'yes' if x['bias'] is None else 'no: ' + x['bias']} |")
    return "\n".join(lines)


def write_doc(body: str, begin: str = BEGIN, end: str = END) -> None:
    from clrestir.atomic import write_text

    text = DOC.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{DOC}: markers {begin} ... {end} missing")
    a, b = text.index(begin) + len(begin), text.index(end)
    write_text(DOC, text[:a] + "\n" + body + "\n" + text[b:])


FILTER_BEGIN = "<!-- PIXEL-FILTER:BEGIN (benchmarks/black_pixels_report.py --filter-check) -->"
FILTER_END = "<!-- PIXEL-FILTER:END -->"


def filter_check(names: list[str], spp: int, out: Path) -> str:
    """The default settings with the box and the centre pixel filter, each against the
    reference of its own filter: how many black pixels come from one jittered primary
    ray per frame (a pixel straddling a lit and an unlit surface shows either) rather
    than from reuse. The box rows are also scored against the reference at the last
    frame's own primary hits (``Renderer.reference(at_frame_hits=True)``): the black
    pixels left there are the lighting estimator's, with the image the user gets."""
    lines = ["| scene (resolution, frames) | pixel filter | black % | black %, against the frame's own hits | "
             "blotch % | largest blotch [px] |", "|" + "---|" * 6]
    for name in names:
        sc, base = scene_and_settings(name)
        for pf in ("box", "centre"):
            s = base.replace(seed=0, pixel_filter=pf)
            r = Renderer(sc, s)
            ref, se = reference(r, f"{name}-{pf}", spp, out, s.frames - 1)
            img = r.render().image.copy()
            rep = metrics.black_pixel_report(img, ref, se)
            own = "same (the centre's hits)"
            if pf == "box":
                hit_ref, hit_se = reference(r, f"{name}-{pf}-seed0", spp, out, s.frames - 1, at_frame_hits=True)
                own = f"{100 * metrics.black_pixel_fraction(img, hit_ref, hit_se):.2f}"
            row = (f"| {name} ({s.resolution[0]}x{s.resolution[1]}, {s.frames}) | {pf} | "
                   f"{100 * rep['black_fraction']:.2f} | {own} | {100 * rep['blotch_fraction']:.2f} | "
                   f"{int(rep['largest_blotch'])} |")
            print(row, flush=True)
            lines.append(row)
    return "\n".join(lines)


CV_BEGIN = "<!-- CANDIDATE-VISIBILITY:BEGIN (benchmarks/black_pixels_report.py --candidate-visibility) -->"
CV_END = "<!-- CANDIDATE-VISIBILITY:END -->"
CV_SCENES = "city-lights,lamp-hall,city-block,cornell-many-lights,cornell-box,veach-mis"
#: (label, knobs over the scene's own settings: every other knob as its scene.toml sets it)
CV_CONFIGS = (("off", dict(candidate_visibility=False)), ("on", dict(candidate_visibility=True)))


def cv_reference(r: Renderer, name: str, spp: int, out: Path, frame: int):
    """The fixed reference of the candidate-visibility table: ``spp`` of the DI
    reference estimator (independent light + BSDF MIS, the scene's own light_sampler)
    at the last frame's camera, seed sweep.REFERENCE_SEED, cached by scene, size,
    frame, sampler and spp."""
    from clrestir import sweep

    w, h = r.settings.resolution
    f = out / f"cv-{name}-{w}x{h}-frame{frame}-{r.settings.light_sampler}-{spp}spp.npz"
    if f.exists():
        d = np.load(f)
        return d["mean"], d["se"]
    mean, se = r.reference(spp, seed=sweep.REFERENCE_SEED, frame=frame)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, mean=mean, se=se)
    return mean, se


#: the light-sampler table: each scene's settings with either sampler; its reference and
#: its independent estimator use the bvh sampler (the lower-variance estimator of the
#: same integral), so both rows are scored against the same images
LS_BEGIN = "<!-- SAMPLER-BLACK-PIXELS:BEGIN (benchmarks/black_pixels_report.py --light-sampler) -->"
LS_END = "<!-- SAMPLER-BLACK-PIXELS:END -->"
LS_SCENES = "city-block"
LS_CONFIGS = tuple((f"{ls}, N_L {nl}, {sn} neighbours", dict(light_sampler=ls, initial_light_candidates=nl,
                                                             spatial_neighbors=sn))
                   for ls, nl, sn in (("power", 8, 4), ("bvh", 8, 4), ("bvh", 4, 16), ("bvh", 8, 16)))
LS_REFERENCE = LS_CONFIGS[1][0]

#: the spatial-reuse table: each scene's settings (bvh sampler, candidate visibility)
#: with more spatial neighbours and rounds; reference and independent estimator with
#: the scene's own sampler
RS_BEGIN = "<!-- REUSE-BLACK-PIXELS:BEGIN (benchmarks/black_pixels_report.py --spatial-reuse) -->"
RS_END = "<!-- REUSE-BLACK-PIXELS:END -->"
RS_SCENES = "city-lights,lamp-hall,city-block"
RS_CONFIGS = tuple((f"{sn} neighbours, {k} round{'s' if k > 1 else ''}", dict(spatial_neighbors=sn, spatial_rounds=k))
                   for sn, k in ((4, 1), (16, 1), (16, 2)))

#: the light sampler and spatial reuse together, on the ~1 M-triangle scene: the power
#: sampler with 4 neighbours (its scene file's knobs before 2026-12-18), the light BVH,
#: and more neighbours and rounds; reference and independent estimator with the bvh
#: sampler, so every row is scored against the same images
SR_BEGIN = "<!-- SAMPLER-REUSE-BLACK-PIXELS:BEGIN (benchmarks/black_pixels_report.py --sampler-and-reuse) -->"
SR_END = "<!-- SAMPLER-REUSE-BLACK-PIXELS:END -->"
SR_SCENES = "large"
SR_CONFIGS = tuple((f"{ls}, {sn} neighbours, {k} round{'s' if k > 1 else ''}",
                    dict(light_sampler=ls, spatial_neighbors=sn, spatial_rounds=k))
                   for ls, sn, k in (("power", 4, 1), ("bvh", 4, 1), ("bvh", 16, 1), ("bvh", 16, 2)))

#: more initial light candidates on city-block, its file's other knobs (bvh, candidate
#: visibility, 16 neighbours in 2 rounds); reference and independent estimator with the
#: scene's bvh sampler
NL_BEGIN = "<!-- CANDIDATES-BLACK-PIXELS:BEGIN (benchmarks/black_pixels_report.py --candidates) -->"
NL_END = "<!-- CANDIDATES-BLACK-PIXELS:END -->"
NL_SCENES = "city-block"
NL_CONFIGS = tuple((f"N_L {n}", dict(initial_light_candidates=n)) for n in (4, 8, 16))

#: the disocclusion boost on city-block (kernels/passes/di/initial.cl): its file's knobs
#: with 0, 16 or 32 light candidates where temporal reuse finds no history, and, for
#: comparison, 8 candidates everywhere; reference and independent estimator with the
#: scene's bvh sampler
DB_BEGIN = "<!-- DISOCCLUSION-BLACK-PIXELS:BEGIN (benchmarks/black_pixels_report.py --disocclusion) -->"
DB_END = "<!-- DISOCCLUSION-BLACK-PIXELS:END -->"
DB_SCENES = "city-block"
DB_CONFIGS = (("N_L 4, no boost", dict(initial_light_candidates=4, disocclusion_light_candidates=0)),
              ("N_L 4, boost 16", dict(initial_light_candidates=4, disocclusion_light_candidates=16)),
              ("N_L 4, boost 32", dict(initial_light_candidates=4, disocclusion_light_candidates=32)),
              ("N_L 8, no boost", dict(initial_light_candidates=8, disocclusion_light_candidates=0)))


@dataclass(frozen=True)
class Mode:
    """One single-question run of candidate_visibility_check: its flag, the scenes it runs
    without a list, its configurations (``ref_config`` is the one whose settings make the
    own-hit reference), the table's column name and doc block, whether the reference and
    the independent estimator use the bvh sampler for every row (else each scene's own),
    the default --scale and, for the help, what the configurations vary."""

    flag: str
    scenes: str
    configs: tuple
    ref_config: str
    column: str
    begin: str
    end: str
    bvh_reference: bool
    scale: float
    varies: str

    @property
    def dest(self) -> str:
        return self.flag[2:].replace("-", "_")

    @property
    def help(self) -> str:
        return (f"instead: each scene's settings with {self.varies}, at --scale (default here {self.scale:g}), "
                f"against a fixed --reference-spp {'bvh ' if self.bvh_reference else ''}reference (default here 256)")

    @property
    def ref_text(self) -> str:
        return "the bvh light sampler (for every row)" if self.bvh_reference else "the scene's light sampler"


MODES = (
    Mode("--candidate-visibility", CV_SCENES, CV_CONFIGS, "off", "candidate_visibility", CV_BEGIN, CV_END, False,
         0.5, "candidate_visibility off and on"),
    Mode("--light-sampler", LS_SCENES, LS_CONFIGS, LS_REFERENCE, "light_sampler", LS_BEGIN, LS_END, True, 0.5,
         "light_sampler power and bvh"),
    Mode("--spatial-reuse", RS_SCENES, RS_CONFIGS, RS_CONFIGS[0][0], "spatial reuse", RS_BEGIN, RS_END, False, 0.5,
         "4 or 16 spatial neighbours and 1 or 2 rounds"),
    Mode("--sampler-and-reuse", SR_SCENES, SR_CONFIGS, SR_CONFIGS[1][0], "light sampler, spatial reuse", SR_BEGIN,
         SR_END, True, 1.0, "light_sampler power or bvh and 4 or 16 spatial neighbours in 1 or 2 rounds"),
    Mode("--candidates", NL_SCENES, NL_CONFIGS, NL_CONFIGS[0][0], "initial light candidates", NL_BEGIN, NL_END,
         False, 1.0, "4, 8 or 16 initial light candidates"),
    Mode("--disocclusion", DB_SCENES, DB_CONFIGS, DB_CONFIGS[0][0], "light candidates", DB_BEGIN, DB_END, False,
         1.0, "0, 16 or 32 light candidates where temporal reuse finds no history, and 8 everywhere"),
)


def candidate_visibility_check(names: list[str], scale: float, spp: int, out: Path, frames_override=None,
                               seeds: int = 1, configs=CV_CONFIGS, ref_config: str = "off",
                               column: str = "candidate_visibility"):
    """Each scene's own settings with each of ``configs`` (default: candidate_visibility
    off and on) at ``scale`` times its resolution and its frame count, seeds 0 ..
    seeds - 1: the sequences interleaved frame by frame in one process (frame times
    side by side), the last frame against the fixed reference (``cv_reference``, with
    the settings of ``ref_config``). Equal time (sweep's column): the independent
    estimator (the reference estimator, ``ref_config``'s light sampler) at the spp of
    the same wall ms per frame, relMSE_indep(n) * n / spp_eq divided by ReSTIR's; its
    ms per spp is measured just before and just after every seed's frames (the median
    of those), so that a change of machine load between the two measurements moves
    the ratio less. ``own hits``: the black fraction against the reference at the last
    frame's own primary hits (``Renderer.reference(at_frame_hits=True)``, ``spp``
    samples, ``ref_config``'s settings; one per seed, since the seed rotates the pixel
    offsets and every configuration with that seed traces the same hits): the black
    pixels the lighting estimator leaves, the box filter's coverage taken out."""
    from cli.main import load_scene_and_settings
    from clrestir import sweep

    rows = []
    for name in names:
        t_scene = time.perf_counter()
        _, sc, settings = load_scene_and_settings(name, {})
        w, h = settings.resolution
        res = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
        frames = frames_override or settings.frames
        base = settings.replace(resolution=res, frames=frames, seed=0)
        rs = {label: Renderer(sc, base.replace(**kn).validate()) for label, kn in configs}
        ref_r = rs[ref_config]
        ref, ref_se = cv_reference(ref_r, name, spp, out, frames - 1)
        ms_spp = []  # the independent estimator's ms per spp, measured around every seed's frames
        labels = [label for label, _ in configs]
        acc = {c: dict(ms=[], black=[], own=[], blotch=[], largest=[], relmse=[], indep=[]) for c in labels}
        ref_kn = dict(configs)[ref_config]
        for seed in range(seeds):
            times = {c: [] for c in labels}
            last = {}
            ms_spp.append(sweep.measure_ms_per_spp(ref_r, repeats=2))
            for c, (_, kn) in zip(labels, configs):
                rs[c].set_settings(base.replace(seed=seed, **kn))
                rs[c].reset()
            for f in range(frames):
                k = f % len(labels)
                for c in labels[k:] + labels[:k]:
                    last[c] = rs[c].render_frame()
                    assert not any(last[c].errors.values()), (name, c, last[c].errors)
                    times[c].append(last[c].wall_ms)
            ms_spp.append(sweep.measure_ms_per_spp(ref_r, repeats=2))
            images = {c: last[c].image.copy() for c in labels}
            ref_r.set_settings(base.replace(seed=seed, **ref_kn))
            hit_ref, hit_se = ref_r.reference(spp, seed=sweep.REFERENCE_SEED, frame=frames - 1, at_frame_hits=True)
            for c in labels:
                a = acc[c]
                a["own"].append(metrics.black_pixel_fraction(images[c], hit_ref, hit_se))
                rep = metrics.black_pixel_report(images[c], ref, ref_se)
                a["ms"] += times[c][1:] if frames > 1 else times[c]
                a["black"].append(rep["black_fraction"])
                a["blotch"].append(rep["blotch_fraction"])
                a["largest"].append(int(rep["largest_blotch"]))
                a["relmse"].append(metrics.relmse(images[c], ref))
        ms_per_spp = float(np.median(ms_spp))
        for c in labels:
            a = acc[c]
            ms = float(np.median(a["ms"]))
            spp_eq = ms / ms_per_spp
            n = max(1, int(round(spp_eq)))
            for seed in range(seeds):  # relMSE_indep(n) * n / spp_eq: the independent estimator at equal time
                ind, _ = ref_r.reference(n, seed=sweep.INDEPENDENT_SEED + seed, frame=frames - 1)
                a["indep"].append(metrics.relmse(ind, ref) * n / spp_eq)
            rel = float(np.mean(a["relmse"]))
            rows.append({"scene": name, "res": res, "frames": frames, "config": c, "ref_spp": spp,
                         "sampler": ref_r.settings.light_sampler, "black": float(np.mean(a["black"])),
                         "own": float(np.mean(a["own"])),
                         "blotch": float(np.mean(a["blotch"])), "largest": max(a["largest"]), "relmse": rel,
                         "relmse_se": float(np.std(a["relmse"], ddof=1) / np.sqrt(seeds)) if seeds > 1 else None,
                         "ms": ms, "x_indep": float(np.mean(a["indep"])) / rel, "spp_eq": spp_eq,
                         "bias": knobs.bias_status(rs[c].settings)})
            x = rows[-1]
            print(f"{name:20s} {c:22s} black {100 * x['black']:6.2f} % (own hits {100 * x['own']:.2f} %)  "
                  f"blotch {100 * x['blotch']:6.2f} %  "
                  f"relMSE {rel:.4g}  {ms:7.1f} ms  x indep {x['x_indep']:.2f}", flush=True)
        print(f"{name}: {time.perf_counter() - t_scene:.0f} s", flush=True)
    lines = [f"| scene (resolution, frames) | reference | {column} | black % | black %, own hits | blotch % | "
             f"largest blotch [px] | relMSE (± s.e. over seeds) | ms/frame | frame time / {configs[0][0]} | "
             "x vs indep. (equal time) | unbiased? |", "|" + "---|" * 12]
    t0 = {}
    for x in rows:
        t0.setdefault(x["scene"], x["ms"])
        se = "" if x["relmse_se"] is None else f" ± {x['relmse_se']:.2g}"
        lines.append(f"| {x['scene']} ({x['res'][0]}x{x['res'][1]}, {x['frames']}) | {x['ref_spp']} spp, "
                     f"{x['sampler']} | {x['config']} | {100 * x['black']:.2f} | {100 * x['own']:.2f} | "
                     f"{100 * x['blotch']:.2f} | "
                     f"{x['largest']} | {x['relmse']:.4g}{se} | "
                     f"{x['ms']:.0f} | {x['ms'] / t0[x['scene']]:.2f} | "
                     f"{x['x_indep']:.2f} | {'yes' if x['bias'] is None else 'no: ' + x['bias']} |")
    return "\n".join(lines), rows


def main(argv=None):
    from clrestir.scene.catalog import shipped_scenes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default=None, help="comma-separated shipped scene names (default: all)")
    ap.add_argument("--configs", default=None, help="comma-separated indices into CONFIGS (default: all)")
    ap.add_argument("--reference-spp", type=int, default=64)
    ap.add_argument("--frames", type=int, default=None, help="override every scene's frame count")
    ap.add_argument("--scale", type=float, default=1.0, help="resolution scale (doc written only at 1)")
    ap.add_argument("--out", default=str(ROOT / "out" / "black-pixels"))
    ap.add_argument("--full-scenes", default="cornell-box,veach-mis",
                    help="scenes that get every configuration; the others get PRIMARY only")
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--reuse-results", action="store_true",
                    help="take a scene's rows measured by an earlier run of the same code from --out")
    ap.add_argument("--filter-check", default=None, metavar="SCENES",
                    help="instead: the defaults with box and centre pixel filters on these scenes")
    for m in MODES:
        ap.add_argument(m.flag, default=None, metavar="SCENES", const=m.scenes, nargs="?", help=m.help)
    ap.add_argument("--seeds", type=int, default=1,
                    help=", ".join(m.flag for m in MODES) + ": seeds per configuration")
    args = ap.parse_args(argv)
    chosen = [m for m in MODES if getattr(args, m.dest)]
    if len(chosen) > 1:
        ap.error(", ".join(m.flag for m in MODES[:-1]) + f" and {MODES[-1].flag} are separate runs: give one")
    if chosen:
        import os
        import platform

        mode = chosen[0]
        flag, names = mode.flag, getattr(args, mode.dest)
        begin, end, ref_text = mode.begin, mode.end, mode.ref_text
        kw = dict(configs=mode.configs, ref_config=mode.ref_config, column=mode.column)
        scale = args.scale if args.scale != 1.0 else mode.scale
        spp = args.reference_spp if args.reference_spp != 64 else 256
        t_start = time.perf_counter()
        load0 = os.getloadavg()[0]
        md, _ = candidate_visibility_check(names.split(","), scale, spp, Path(args.out), args.frames, args.seeds, **kw)
        load1 = os.getloadavg()[0]
        print(md)
        if not args.no_doc and args.frames is None:
            cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                        if ln.startswith("model name")), platform.machine()) if Path("/proc/cpuinfo").exists() \
                else platform.machine()
            write_doc(f"Generated by `python benchmarks/black_pixels_report.py {flag} "
                      f"{names} --scale {scale:g} --reference-spp {spp} --seeds {args.seeds}` in "
                      f"{time.perf_counter() - t_start:.0f} s on {os.cpu_count()} cores ({cpu}; load average "
                      f"{load0:.1f} at the start, {load1:.1f} at the end, shared with other jobs: ms/frame are "
                      f"side by side within a scene, the configurations' frames interleaved). Reference: "
                      f"the DI reference estimator at the stated spp with {ref_text}, last "
                      f"frame's camera; black % and blotch % are counted against it. Last frame, seeds 0 .. "
                      f"{args.seeds - 1} (means over seeds); "
                      f"equal time: the independent estimator (the reference's sampler) at the spp of the same "
                      f"ms/frame.\n\n{md}\n", begin, end)
        return
    if args.filter_check:
        md = filter_check(args.filter_check.split(","), args.reference_spp, Path(args.out))
        if not args.no_doc:
            write_doc(f"Generated by `python benchmarks/black_pixels_report.py --filter-check {args.filter_check} "
                      f"--reference-spp {args.reference_spp}`.\n\n{md}\n", FILTER_BEGIN, FILTER_END)
        return
    names = args.scenes.split(",") if args.scenes else [s.name for s in shipped_scenes()]
    full = args.full_scenes.split(",")
    all_configs = list(CONFIGS)
    configs = [all_configs[int(i)] for i in args.configs.split(",")] if args.configs else all_configs
    t_start = time.perf_counter()
    results = {}
    for name in names:
        sc, base = scene_and_settings(name)
        w, h = base.resolution
        res = (max(1, int(w * args.scale)), max(1, int(h * args.scale)))
        frames = args.frames or base.frames
        base = base.replace(resolution=res, seed=0)
        ref, ref_se = reference(Renderer(sc, base), name, args.reference_spp, Path(args.out), frames - 1)
        todo = [c for c in configs if c in PRIMARY or name in full]
        key = hashlib.sha1(repr([sorted(CONFIGS[c].items()) for c in todo]).encode()).hexdigest()[:10]
        cache = Path(args.out) / f"{name}-{res[0]}x{res[1]}-{frames}f-{args.reference_spp}spp-{key}.json"
        if args.reuse_results and cache.exists():
            rows = json.loads(cache.read_text())
        else:
            rows = measure_scene(sc, base, todo, frames, ref, ref_se)
            cache.write_text(json.dumps(rows))
        for c, x in rows.items():
            print(f"{name:22s} {c:55s} black {100 * x['black_fraction']:6.2f} %  blotch "
                  f"{100 * x['blotch_fraction']:6.2f} %  largest {x['largest_blotch']:5d}  relMSE {x['relmse']:.4g}  "
                  f"{x['ms']:8.1f} ms", flush=True)
        results[name] = (res, frames, rows)
    seconds = time.perf_counter() - t_start
    md = table(results, configs)
    print(md)
    if not args.no_doc and args.scale == 1.0 and args.frames is None:
        cmd = "python benchmarks/black_pixels_report.py" + (f" --scenes {args.scenes}" if args.scenes else "") + (
            f" --configs {args.configs}" if args.configs else "") + f" --reference-spp {args.reference_spp}" + (
            " --reuse-results" if args.reuse_results else "")
        took = "from rows cached by earlier runs" if args.reuse_results else f"in {seconds:.0f} s"
        write_doc(f"Generated by `{cmd}` {took} on a shared 2-core machine (frame-time "
                  f"ratios are side by side within one scene; absolute times are not shown). Scenes other than "
                  f"{', '.join(full)} get the old and the new defaults only.\n\n{md}\n")


if __name__ == "__main__":
    main()
