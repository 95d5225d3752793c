"""light_sampler power vs bvh (kernels/scene/light_bvh.h) on the many-light scenes:
candidate cost, equal-time error against independent sampling, black pixels.

For each scene, in one process and interleaved configuration by configuration (so
that the ratios are measured side by side on a shared machine), ReSTIR DI with the
defaults and ``light_sampler`` power or bvh (bvh also with fewer light candidates)
renders ``--frames`` frames per seed at ``--resolution``; reported per configuration:
the median wall ms per frame and the initial-candidates pass's ms (PoCL profiling
events, clrestir's FrameResult.stage_ms) over the frames after the first, the relMSE
of the last frame against the cached reference (``clrestir.sweep``'s cache, the same
entries as ``clrestir sweep``), the equal-time ratios (sweep's column: relMSE of the
independent estimator, DI's reference estimator, at the spp that fits the same wall
time per frame, divided by ReSTIR's; against the independent estimator with the power
sampler, as docs/speed-accuracy.md measures it, and with the bvh sampler), and the
black-pixel fraction of the last frame (``clrestir.metrics.black_pixel_report``).

    python benchmarks/light_sampler_report.py                  # 128^2, 3 scenes, printed
    python benchmarks/light_sampler_report.py --doc            # and the LIGHT-SAMPLER block of docs/speed-accuracy.md
    python benchmarks/light_sampler_report.py --black-scene city-lights --black-scale 0.5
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
from clrestir.settings import RenderSettings  # noqa: E402

SCENES = ("cornell-many-lights", "lamp-hall", "city-lights")
#: (label, knobs over the defaults)
CONFIGS = (
    ("power, N_L 8 (default)", dict(light_sampler="power")),
    ("bvh, N_L 8", dict(light_sampler="bvh")),
    ("bvh, N_L 4", dict(light_sampler="bvh", initial_light_candidates=4)),
    ("bvh, N_L 2", dict(light_sampler="bvh", initial_light_candidates=2)),
)
DOC = ROOT / "docs" / "speed-accuracy.md"
BEGIN = "<!-- LIGHT-SAMPLER:BEGIN (benchmarks/light_sampler_report.py) -->"
END = "<!-- LIGHT-SAMPLER:END -->"


def run_scene(name, res, frames, seeds, ref_spp, cache):
    r, info = sweep.get_renderer(name, res)
    scene = sweep.load_sweep_scene(name)
    ref, _, _ = sweep.load_or_compute_reference(name, scene, res, frames - 1, ref_spp, cache)
    base = RenderSettings(resolution=tuple(res), frames=frames)
    # the independent estimator's ms per spp, per sampler, measured now (same load)
    ms_spp = {}
    for ls in ("power", "bvh"):
        r.set_settings(base.replace(light_sampler=ls))
        r.reference(2, seed=sweep.INDEPENDENT_SEED - 1)
        ms_spp[ls] = sweep.measure_ms_per_spp(r)
    rows = {label: dict(wall=[], initial=[], relmse=[], indep={"power": [], "bvh": []}, black=[])
            for label, _ in CONFIGS}
    for seed in range(seeds):
        for label, kn in CONFIGS:  # interleaved: every configuration sees the same load
            row = rows[label]
            r.set_settings(base.replace(seed=seed, **kn))
            steps = []
            last = r.render(frames, on_frame=lambda f: steps.append((f.wall_ms, f.stage_ms.get("initial", 0.0),
                                                                     dict(f.errors))))
            assert not any(v for *_, e in steps for v in e.values()), steps[-1][2]
            steady = steps[1:] if len(steps) > 1 else steps
            wall = float(np.median([w for w, *_ in steady]))
            row["wall"].append(wall)
            row["initial"].append(float(np.median([i for _, i, _ in steady])))
            row["relmse"].append(metrics.relmse(last.image, ref["mean"]))
            row["black"].append(metrics.black_pixel_report(last.image, ref["mean"], ref["stderr"])["black_fraction"])
            for ls in ("power", "bvh"):
                spp_eq = wall / ms_spp[ls]
                n = max(1, int(round(spp_eq)))
                r.set_settings(base.replace(light_sampler=ls))
                ind, _ = r.reference(n, seed=sweep.INDEPENDENT_SEED + seed, frame=frames - 1)
                row["indep"][ls].append(metrics.relmse(ind, ref["mean"]) * n / spp_eq)
    out = []
    for label, _ in CONFIGS:
        row = rows[label]
        rel = float(np.mean(row["relmse"]))
        out.append({"scene": name, "config": label, "lights": r.data.light_count,
                    "ms_frame": float(np.median(row["wall"])), "ms_initial": float(np.median(row["initial"])),
                    "relmse": rel, "x_power": float(np.mean(row["indep"]["power"])) / rel,
                    "x_bvh": float(np.mean(row["indep"]["bvh"])) / rel, "black": float(np.mean(row["black"])),
                    "ms_spp_power": ms_spp["power"], "ms_spp_bvh": ms_spp["bvh"]})
    return out


def black_run(name, scale, spp, frames=None):
    """Black-pixel fraction of the last frame at the scene's default resolution times
    ``scale`` and its default frame count, power vs bvh, against a reference of
    ``spp`` (power, independent light + BSDF MIS)."""
    from cli.main import load_scene_and_settings
    from clrestir.pipeline import Renderer

    _, sc, settings = load_scene_and_settings(name, {})
    w, h = settings.resolution
    res = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    frames = frames or settings.frames
    base = settings.replace(resolution=res, frames=frames)
    r = Renderer(sc, base)
    ref, ref_se = r.reference(spp, seed=sweep.REFERENCE_SEED, frame=frames - 1)
    out = []
    for ls in ("power", "bvh"):
        r.set_settings(base.replace(light_sampler=ls))
        t0 = time.perf_counter()
        last = r.render(frames)
        rep = metrics.black_pixel_report(last.image, ref, ref_se)
        out.append({"scene": name, "resolution": res, "frames": frames, "sampler": ls,
                    "s_total": time.perf_counter() - t0, **rep})
    return out


def table(rows, res, frames, seeds, ref_spp) -> str:
    lines = [f"ReSTIR DI defaults with `light_sampler` power or bvh, {res[0]}x{res[1]}, {frames} frames, "
             f"{seeds} seeds (relMSE: mean over seeds), reference {ref_spp} spp; equal time: the independent "
             "estimator (DI's reference estimator) at the spp of the same wall time per frame, with the power and "
             "the bvh sampler. Times side by side in one process (`python benchmarks/light_sampler_report.py`).",
             "",
             "| scene | lights | configuration | ms/frame | initial ms | relMSE | x vs indep. (power) | "
             "x vs indep. (bvh) | black px |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['lights']} | {r['config']} | {r['ms_frame']:.0f} | {r['ms_initial']:.0f} | "
                     f"{r['relmse']:.4g} | {r['x_power']:.2f} | {r['x_bvh']:.2f} | {100 * r['black']:.2f} % |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--frames", type=int, default=sweep.DEFAULT_FRAMES)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--cache", default=None, help="reference cache (default: clrestir sweep's)")
    ap.add_argument("--black-scene", default=None, help="also the black-pixel run of this scene")
    ap.add_argument("--black-scale", type=float, default=0.5)
    ap.add_argument("--black-spp", type=int, default=64)
    ap.add_argument("--no-table", action="store_true", help="only the black-pixel run")
    ap.add_argument("--doc", action="store_true", help="write the table into docs/speed-accuracy.md")
    a = ap.parse_args(argv)
    res = (a.resolution, a.resolution)
    cache = Path(a.cache) if a.cache else sweep.default_cache_dir()
    text = ""
    if not a.no_table:
        rows = []
        for name in a.scenes.split(","):
            rows += run_scene(name, res, a.frames, a.seeds, a.reference_spp, cache)
        text = table(rows, res, a.frames, a.seeds, a.reference_spp)
        print(text)
    if a.black_scene:
        b = black_run(a.black_scene, a.black_scale, a.black_spp)
        lines = ["", f"Black pixels, {b[0]['scene']} at {b[0]['resolution'][0]}x{b[0]['resolution'][1]} "
                 f"({a.black_scale:g} x its default resolution), {b[0]['frames']} frames, defaults, seed 0, "
                 f"reference {a.black_spp} spp:", "", "| sampler | black px | in blotches | largest blotch | s total |",
                 "|---|---|---|---|---|"]
        for r in b:
            lines.append(f"| {r['sampler']} | {100 * r['black_fraction']:.2f} % | {100 * r['blotch_fraction']:.2f} % | "
                         f"{r['largest_blotch']} | {r['s_total']:.0f} |")
        print("\n".join(lines))
        text += "\n" + "\n".join(lines)
    if a.doc and text:
        doc = DOC.read_text()
        block = f"{BEGIN}\n{text.strip()}\n{END}"
        if BEGIN in doc:
            doc = doc[:doc.index(BEGIN)] + block + doc[doc.index(END) + len(END):]
        else:
            doc = doc.rstrip() + "\n\n## Light sampler: power alias table vs light-bounds BVH\n\n" + block + "\n"
        DOC.write_text(doc)


if __name__ == "__main__":
    main()
