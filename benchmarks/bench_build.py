"""Host BVH build time and SAH cost of clrestir.accel.build_bvh ("sah") and of the
yardstick builds of bvh_yardsticks.py ("sah-full", "median").

Inputs: the displaced UV sphere of ``bench_traversal.py`` and a random triangle
soup (centres uniform in the unit cube, vertices jittered by ~n^(-1/3)), at
100 k and 1 M triangles. Prints build seconds (best of ``--repeats``) and SAH cost.

    python benchmarks/bench_build.py                          # sah and sah-full, 100 k and 1 M
    python benchmarks/bench_build.py --methods sah --sizes 100000
    python benchmarks/bench_build.py --methods sah --threads 1   # the large builds' parts on one thread
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[1])]

from bvh_yardsticks import METHODS, build_yardstick  # noqa: E402
from clrestir.accel import build as B  # noqa: E402
from clrestir.scene.benchmark_meshes import displaced_sphere, random_soup  # noqa: E402


MESHES = {"sphere": displaced_sphere, "soup": random_soup}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[100_000, 1_000_000])
    ap.add_argument("--methods", nargs="*", default=["sah", "sah-full"], choices=("sah",) + METHODS)
    ap.add_argument("--meshes", nargs="*", default=list(MESHES))
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--threads", type=int, default=B.BUILD_THREADS, help="accel.build.BUILD_THREADS (the tree is the same)")
    args = ap.parse_args(argv)
    B.BUILD_THREADS = args.threads
    print(f"{'mesh':>7} {'tris':>8} {'method':>9} {'build [s]':>10} {'SAH':>8} {'depth':>6}")
    for mesh in args.meshes:
        for size in args.sizes:
            v = MESHES[mesh](size)
            for method in args.methods:
                best, bvh = np.inf, None
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    bvh = B.build_bvh(*v) if method == "sah" else build_yardstick(*v, method=method)
                    best = min(best, time.perf_counter() - t0)
                print(f"{mesh:>7} {len(v[0]):>8} {method:>9} {best:>10.3f} {bvh.sah_cost:>8.2f} {bvh.depth:>6}", flush=True)


if __name__ == "__main__":
    main()
