"""Acceptance rate of each mutation proposal on its own, per scene (docs/covariance.md,
"Several spatial rounds and the adaptive walk").

The mutation stats buffer counts all moves together, so each proposal is measured
alone: the walk with independence probability 0 (fixed scale `--mutation-step`, or
adaptive), the independence move with probability 1. One mutation per sample, the
mutation pass after temporal reuse (the default placement) or on-read, the scene's
other knobs as shipped; the rate is the mean over the last 4 of 8 frames of seed 0.
Acceptance alone does not say how far a step moves: a tiny walk is almost always
accepted and decorrelates nothing (see the table of correlations).

    python benchmarks/mutation_acceptance.py [--resolution 64x64] [--scenes a,b,...]
"""

from __future__ import annotations

import argparse

import numpy as np

from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.settings import RenderSettings
from clrestir.cli.main import resolve_scene_path

PROPOSALS = {  # name: knobs
    "walk fixed 0.05": dict(mutation_independent_prob=0.0, mutation_step_mode="fixed", mutation_step=0.05),
    "walk adaptive 0.1": dict(mutation_independent_prob=0.0, mutation_step_mode="adaptive", mutation_adaptive_step=0.1),
    "walk adaptive 0.5": dict(mutation_independent_prob=0.0, mutation_step_mode="adaptive", mutation_adaptive_step=0.5),
    "independence": dict(mutation_independent_prob=1.0),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="cornell-box,cornell-many-lights,veach-mis,cornell-box-glossy,glossy-sweep")
    ap.add_argument("--resolution", default="64x64")
    ap.add_argument("--placement", default="after-temporal")
    a = ap.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    print("| scene | " + " | ".join(PROPOSALS) + " |")
    print("|---|" + "---|" * len(PROPOSALS))
    for name in a.scenes.split(","):
        scene = load_scene(resolve_scene_path(name))
        shipped = dict(getattr(scene, "render_settings", None) or {})
        base = RenderSettings(**{**shipped, "resolution": (w, h), "mutations": 1, "mutation_placement": a.placement})
        r = Renderer(scene, base)
        cells = []
        for knobs in PROPOSALS.values():
            r.set_settings(base.replace(**knobs))
            r.reset()
            acc = [r.render_frame().acceptance_rate for _ in range(8)][4:]
            cells.append(f"{np.mean(acc):.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
