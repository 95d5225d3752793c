"""Frame cost of on-read mutation, side by side with the other placements.

One renderer per placement on the same scene (default knobs unless given); the
frames are interleaved round-robin (one frame of each placement in turn, after a
warm-up), so load from other processes hits every placement alike. Prints the median
frame wall time and the median of the stages that differ (mutation pass, spatial
reuse), and each placement's frame time relative to k = 0 and to after-temporal.
On a shared machine only these ratios mean anything.

    python benchmarks/bench_on_read.py                       # cornell-box, 512x512
    python benchmarks/bench_on_read.py --scene cornell-box --resolution 256x256 --frames 6
"""

from __future__ import annotations

import argparse
import statistics

from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings

PLACEMENTS = ("k=0", "after-temporal", "on-read", "on-read-receiver")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="cornell-box")
    ap.add_argument("--resolution", default="512x512")
    ap.add_argument("--frames", type=int, default=8, help="timed frames per placement")
    ap.add_argument("--aggressive", action="store_true",
                    help="constant MIS, history cap 100, 8 neighbours in r = 6 px (issue 16's regime)")
    a = ap.parse_args()
    res = tuple(int(x) for x in a.resolution.split("x"))
    paths = {s.name: s.path for s in shipped_scenes()}
    scene = load_scene(paths[a.scene])
    base = RenderSettings(resolution=res)
    if a.aggressive:
        base = base.replace(mis="constant", temporal_cap=100.0, spatial_neighbors=8, spatial_radius=6.0)
    renderers = {}
    for p in PLACEMENTS:
        s = base.replace(mutations=0) if p == "k=0" else base.replace(mutation_placement=p)
        renderers[p] = Renderer(scene, s)
        renderers[p].render(2)  # warm-up: kernel compilation, first-touch of the buffers
    wall = {p: [] for p in PLACEMENTS}
    stage = {p: {"mutation": [], "spatial": []} for p in PLACEMENTS}
    for _ in range(a.frames):
        for p in PLACEMENTS:
            fr = renderers[p].render_frame()
            wall[p].append(fr.wall_ms)
            for k in ("mutation", "spatial"):
                stage[p][k].append(fr.stage_ms.get(k, 0.0))
    med = {p: statistics.median(wall[p]) for p in PLACEMENTS}
    print(f"{a.scene} {res[0]}x{res[1]}, {'aggressive' if a.aggressive else 'default'} knobs, k = {base.mutations}, "
          f"median of {a.frames} interleaved frames")
    print(f"{'placement':18s} {'frame ms':>9s} {'mutation':>9s} {'spatial':>9s} {'vs k=0':>7s} {'vs after-temporal':>18s}")
    for p in PLACEMENTS:
        print(f"{p:18s} {med[p]:9.1f} {statistics.median(stage[p]['mutation']):9.1f} "
              f"{statistics.median(stage[p]['spatial']):9.1f} {med[p] / med['k=0']:7.3f} "
              f"{med[p] / med['after-temporal']:18.3f}")


if __name__ == "__main__":
    main()
