"""Frame cost of di's mutation defaults: the fixed walk with independence probability
0.1 (the defaults until 2026-12-17) against the adaptive walk with 0.1, 0.5 and 0.9 (0.9
is the default since), one renderer per configuration, frames interleaved in one
process so that a loaded machine slows all of them alike. Prints, per scene, each
configuration's median frame time (sum of the passes' PoCL event times) and mutation
pass time, and the frame time relative to the old defaults; docs/speed-accuracy.md
("Mutation defaults") quotes it.

    python benchmarks/bench_mutation_defaults.py --scenes cornell-box,cornell-many-lights,glossy-sweep
"""

from __future__ import annotations

import argparse

import numpy as np

from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings

ADAPTIVE = dict(mutation_step_mode="adaptive", mutation_adaptive_step=0.5)
CONFIGS = {
    "fixed 0.05, indep. 0.1 (old defaults)": dict(mutation_step_mode="fixed", mutation_step=0.05,
                                                  mutation_independent_prob=0.1),
    "adaptive 0.5, indep. 0.1": dict(ADAPTIVE, mutation_independent_prob=0.1),
    "adaptive 0.5, indep. 0.5": dict(ADAPTIVE, mutation_independent_prob=0.5),
    "adaptive 0.5, indep. 0.9 (defaults)": dict(ADAPTIVE, mutation_independent_prob=0.9),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="cornell-box,cornell-many-lights,glossy-sweep")
    ap.add_argument("--resolution", default="512x512")
    ap.add_argument("--rounds", type=int, default=4, help="interleaved rounds of --frames frames per renderer")
    ap.add_argument("--frames", type=int, default=4)
    a = ap.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    paths = {s.name: s.path for s in shipped_scenes()}
    print("| scene | configuration | frame [ms] | mutation pass [ms] | frame / old defaults |")
    print("|---|---|---|---|---|")
    for name in a.scenes.split(","):
        scene = load_scene(paths[name])
        base = RenderSettings(resolution=(w, h), frames=a.frames)
        cfgs = {k: base.replace(**v).validate() for k, v in CONFIGS.items()}
        rs = {k: Renderer(scene, s) for k, s in cfgs.items()}
        for r in rs.values():
            r.render()  # builds and warms every renderer before timing
        frame = {k: [] for k in rs}
        mut = {k: [] for k in rs}
        for i in range(a.rounds):
            for k, r in rs.items():
                r.set_settings(cfgs[k].replace(seed=i + 1))
                for _ in range(a.frames):
                    res = r.render_frame()
                    frame[k].append(sum(res.stage_ms.values()))
                    mut[k].append(res.stage_ms.get("mutation", 0.0))
        t0 = float(np.median(frame[next(iter(rs))]))
        for k in rs:
            t = float(np.median(frame[k]))
            print(f"| {name} | {k} | {t:.0f} | {np.median(mut[k]):.1f} | {t / t0:.2f} |")


if __name__ == "__main__":
    main()
