"""Same-process A/B of two kernel trees on a ReSTIR DI or PT frame: per-stage ratios.

Two ``Renderer``s on one scene, A built from the kernels in OLD_KERNELS (e.g. a copy of
an older commit's ``kernels/``: ``git archive e9ed962 kernels | tar -x -C /tmp/old``),
B from this tree's; their frames alternate (which one goes first alternates too), and
the medians of the per-frame ratios B / A of every stage's event time are printed, with
whether every frame's images were equal bit for bit. On a shared machine this is the
only timing that means much: a slow spell hits both renderers. Host code is this
tree's for both, so only kernel changes can be compared.

    python benchmarks/ab_frame.py /tmp/old/kernels cornell-box --frames 16
    python benchmarks/ab_frame.py /tmp/old/kernels cornell-many-lights --knob mis=\\"balance\\"
    python benchmarks/ab_frame.py /tmp/old/kernels door-ajar --integrator pt --max-depth 3
    python benchmarks/ab_frame.py /tmp/old/kernels door-ajar --integrator pt --max-depth 5 \\
        --orbit 1 --knob mutation_placement=\\"on-read\\" --frames 4 --resolution 128x128

``--integrator pt --max-depth D`` times ReSTIR PT (default reuse knobs, as
bench_frame.py's PT rows); ``--orbit DEG`` moves the camera (an orbit of DEG degrees per
frame about its target, so temporal reuse meets reprojected history); the default is
the scene file's camera path.
"""

from __future__ import annotations

import argparse
import ast
import os
import statistics
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as bench_frame.py

import numpy as np  # noqa: E402

from clrestir import program  # noqa: E402
from clrestir.pipeline import Renderer  # noqa: E402
from clrestir.scene import CameraPath, load_scene  # noqa: E402
from clrestir.scene.catalog import shipped_scenes  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("old_kernels", type=Path, help="the kernels/ folder of the A build")
    ap.add_argument("scene", help="a shipped scene's name")
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--resolution", default="512x512")
    ap.add_argument("--new-kernels", type=Path, default=None,
                    help="the kernels/ folder of the B build (default: this tree's)")
    ap.add_argument("--integrator", choices=("di", "pt"), default="di")
    ap.add_argument("--max-depth", type=int, default=None, help="PT only (Mitsuba's convention)")
    ap.add_argument("--orbit", type=float, default=None, metavar="DEG",
                    help="orbit the camera DEG degrees per frame about its target")
    ap.add_argument("--knob", action="append", default=[], help="NAME=VALUE (a Python literal), repeatable")
    a = ap.parse_args()
    for d in (a.old_kernels, a.new_kernels):
        if d is not None and not (d / "passes" / "gbuffer.cl").is_file():
            ap.error(f"{d}: not a kernels/ folder (no passes/gbuffer.cl)")
    knobs = {k: ast.literal_eval(v) for k, v in (kv.split("=", 1) for kv in a.knob)}
    paths = {s.name: s.path for s in shipped_scenes()}
    if a.scene not in paths:
        ap.error(f"unknown scene {a.scene!r} (one of {', '.join(sorted(paths))})")
    if a.max_depth is not None:
        if a.integrator != "pt":
            ap.error("--max-depth needs --integrator pt")
        knobs["max_depth"] = a.max_depth
    scene = load_scene(paths[a.scene])
    if a.orbit is not None:
        scene.camera_path = CameraPath("orbit", scene.camera, degrees_per_frame=a.orbit)
    settings = RenderSettings(resolution=tuple(int(x) for x in a.resolution.split("x")), integrator=a.integrator,
                              **knobs)
    new_dir = program.KERNEL_DIR
    rs = {}
    try:
        for tag, d in (("A", a.old_kernels.resolve()), ("B", (a.new_kernels or new_dir).resolve())):
            program.KERNEL_DIR = d  # read when the renderer builds its program
            rs[tag] = Renderer(scene, settings)
            for _ in range(2):  # warm-up: PoCL compiles each kernel at its first launch
                rs[tag].render_frame()
    finally:
        program.KERNEL_DIR = new_dir
    ratios, same = {}, True
    for i in range(a.frames):
        order = ("B", "A") if i % 2 else ("A", "B")
        res = {tag: rs[tag].render_frame() for tag in order}
        same &= bool(np.array_equal(res["A"].image, res["B"].image))
        for k, v in res["A"].stage_ms.items():
            ratios.setdefault(k, []).append(res["B"].stage_ms[k] / v)
        ratios.setdefault("sum", []).append(sum(res["B"].stage_ms.values()) / sum(res["A"].stage_ms.values()))
    what = f"{a.scene} {a.integrator}" + (f" depth {a.max_depth}" if a.max_depth is not None else "")
    what += (f" orbit {a.orbit}" if a.orbit is not None else "") + "".join(f" {kv}" for kv in a.knob)
    print(f"{what}: images {'bit-identical' if same else 'DIFFERENT'} in all {a.frames} frames")
    print("B / A, median of per-frame ratios: " + ", ".join(f"{k} {statistics.median(v):.3f}"
                                                           for k, v in ratios.items()))


if __name__ == "__main__":
    main()
