"""relMSE of a sequence's last frame against the frame count, box against centre filter.

Each frame of a sequence traces one primary ray per pixel. With the ``box`` filter and
``pixel_jitter = "frame"`` every pixel's ray moves to a new sub-pixel point each frame
(the frame's Halton point rotated per pixel, clrestir.pipeline.halton_point), so
temporal reuse of a static camera shifts between two different primary hits; where
such shifts fail (a reconnection edge occluded from the moved hit) the new path keeps
its whole MIS weight and the history carries that firefly for about temporal_cap
frames: a handful of pixels carry most of the relMSE and it jumps from frame to frame
(docs/speed-accuracy.md, "Where the error came from"). ``pixel_jitter = "fixed"`` keeps
each pixel's offset (--pixel-jitter). The ``centre`` filter (one ray through the pixel
centre, against a centre reference) leaves the lighting estimator alone. This script
shows the two filters side by side, so that an equal-time comparison that cuts
sequences at different frame counts can be read (benchmarks/pt_error_sources.py has
the finer split for ReSTIR PT).

    python benchmarks/relmse_by_frame.py cornell-box-glossy --integrator pt --max-depth 3
    python benchmarks/relmse_by_frame.py door-ajar --integrator pt --pixel-jitter frame
    python benchmarks/relmse_by_frame.py lamp-hall --resolution 96 --seeds 4

Prints, per filter, the median over seeds of the relMSE after each checkpoint frame
count, and the share of it carried by the 10 worst pixels.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clrestir import metrics, sweep  # noqa: E402
from clrestir.pipeline import Renderer  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402


def relmse_by_frame(name: str, resolution: int, seeds: int, checkpoints, ref_spp: int, filt: str, **knobs) -> dict:
    """{frames: (median relMSE over seeds, median share of the 10 worst pixels)} of the
    last frame of sequences of each checkpoint length (static camera of frame 0)."""
    scene = sweep.load_sweep_scene(name)
    scene.camera = scene.camera_at(0)
    scene.camera_path = None
    scene_knobs = {k: v for k, v in (scene.render_settings or {}).items() if k not in ("resolution", "frames")}
    st = RenderSettings().replace(**{**scene_knobs, **knobs}, resolution=(resolution, resolution), pixel_filter=filt)
    r = Renderer(scene, st)
    if st.integrator == "pt":
        from clrestir.integrators.path import PathReference

        ref, _ = PathReference(scene, st, r.device, data=r.data).reference(ref_spp, seed=sweep.REFERENCE_SEED)
    else:
        ref, _ = r.reference(ref_spp, seed=sweep.REFERENCE_SEED)
    errs = {c: [] for c in checkpoints}
    tops = {c: [] for c in checkpoints}
    for seed in range(seeds):
        r.set_settings(st.replace(seed=seed))
        r.reset()
        for f in range(1, max(checkpoints) + 1):
            img = r.render_frame().image
            if f in errs:
                d = metrics.relmse_map(img, ref).ravel()
                errs[f].append(metrics.relmse(img, ref))
                tops[f].append(np.sort(d)[-10:].sum() / max(d.sum(), 1e-30))
    return {c: (float(np.median(errs[c])), float(np.median(tops[c]))) for c in checkpoints}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--integrator", choices=("di", "pt"), default="di")
    ap.add_argument("--max-depth", type=int, default=3)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--frames", default="1,2,4,8,16,32", help="checkpoint frame counts")
    ap.add_argument("--reference-spp", type=int, default=4096)
    ap.add_argument("--pixel-jitter", choices=("frame", "fixed"), default=None,
                    help="default: the scene file's, else frame")
    a = ap.parse_args(argv)
    checkpoints = tuple(int(x) for x in a.frames.split(","))
    knobs = {"integrator": a.integrator}
    if a.pixel_jitter is not None:
        knobs["pixel_jitter"] = a.pixel_jitter
    if a.integrator == "pt":
        knobs["max_depth"] = a.max_depth
    print(f"{a.scene}, {a.integrator}{f' depth {a.max_depth}' if a.integrator == 'pt' else ''}, "
          f"{a.resolution}x{a.resolution}, {a.seeds} seeds, reference {a.reference_spp} spp: median relMSE of the "
          "last frame (share of the 10 worst pixels)")
    print("| filter | " + " | ".join(f"{c} frames" for c in checkpoints) + " |")
    print("|---|" + "---|" * len(checkpoints))
    for filt in ("box", "centre"):
        row = relmse_by_frame(a.scene, a.resolution, a.seeds, checkpoints, a.reference_spp, filt, **knobs)
        print(f"| {filt} | " + " | ".join(f"{e:.3g} ({t:.2f})" for e, t in row.values()) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
