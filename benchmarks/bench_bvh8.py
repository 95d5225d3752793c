"""BVH2 vs BVH8 (clrestir/accel) vs Embree traversal throughput.

Same meshes and ray sets as bench_traversal.py (imported from it): a displaced UV
sphere of ~100 k and ~1 M triangles; primary, random, one-bounce and occlusion rays.
Per set, the tracers run interleaved ``--repeats`` times in one process and the
median time of each is kept (end to end: ray upload, kernel, read-back); prints rays/s
and the ratios BVH8/BVH2, BVH2/Embree and BVH8/Embree, and checks that BVH2 and BVH8
report the same hits. The render passes traverse the BVH8 (``scene_data.SceneData``:
``bvh8.collapse8`` with its defaults). (Until the BVH4 was retired this was
bench_bvh4.py, with a BVH4 column.)

    python benchmarks/bench_bvh8.py              # 100 k and 1 M triangles
    python benchmarks/bench_bvh8.py --quick      # 100 k, 256^2 rays
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_traversal import Embree, ray_sets  # noqa: E402
from clrestir.scene.benchmark_meshes import displaced_sphere  # noqa: E402

from clrestir import accel, optional  # noqa: E402
from clrestir.accel import build as B  # noqa: E402
from clrestir.device import get_device  # noqa: E402


def _timed(fn):
    t0 = time.perf_counter()
    res = fn()
    return time.perf_counter() - t0, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="100 k triangles only, 256^2 rays")
    ap.add_argument("--sizes", type=int, nargs="*", help="triangle counts (default 100000 1000000)")
    ap.add_argument("--res", type=int, help="camera resolution; every set has res^2 rays (default 512)")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved timed repeats, median kept (default 5)")
    ap.add_argument("--sets", nargs="*", help="ray sets to run (default all)")
    args = ap.parse_args(argv)
    sizes = args.sizes or ([100_000] if args.quick else [100_000, 1_000_000])
    res = args.res or (256 if args.quick else 512)
    try:  # probed in a child first: a broken Embree is a message, not a crash mid-run
        optional.import_embree()
    except optional.Unavailable as e:
        print(f"bench_bvh8: {e}", file=sys.stderr)
        return 1

    device = get_device()
    rows = []
    rng = np.random.default_rng(1)
    for size in sizes:
        v0, v1, v2 = displaced_sphere(size)
        tag = f"{len(v0) / 1e3:.0f}k"
        bvh = B.build_bvh(v0, v1, v2)
        t_col8, b8 = _timed(lambda: accel.collapse8(bvh))
        d2 = accel.DeviceBvh(device, bvh, v0, v1, v2)
        d8 = accel.DeviceBvh8(device, b8, v0, v1, v2)
        emb = Embree(v0, v1, v2)
        print(f"{tag}: BVH2 {len(bvh.nodes)} nodes depth {bvh.depth} SAH {bvh.sah_cost:.1f}; "
              f"BVH8 {len(b8.nodes)} nodes depth {b8.depth}, {len(b8.leaf_first)} leaf blocks; collapse {t_col8:.3f} s",
              flush=True)
        sets = ray_sets(rng, v0, v1, v2, res, device, d2)
        for name, (o, d, tmax, kind) in sets.items():
            if args.sets and name not in args.sets:
                continue
            if kind == "closest":
                f2 = lambda: accel.trace(device, d2, o, d, tmax)
                f8 = lambda: accel.trace(device, d8, o, d, tmax)
            else:
                f2 = lambda: accel.occluded(device, d2, o, d, tmax)
                f8 = lambda: accel.occluded(device, d8, o, d, tmax)
            fe = lambda: emb.run(o, d, tmax, kind)
            r2, r8 = f2(), f8()  # warm-up (program builds) and hit check
            if kind == "closest":
                same8 = np.mean((r2[1] == r8[1]) | (r2[0] == r8[0]))
                hit = r2[1] >= 0
            else:
                same8 = np.mean(r2 == r8)
                hit = r2
            fe()
            times = {"bvh2": [], "bvh8": [], "embree": []}
            for _ in range(args.repeats):
                for key, fn in (("bvh2", f2), ("bvh8", f8), ("embree", fe)):
                    times[key].append(_timed(fn)[0])
            rate = {k: len(o) / np.median(v) / 1e6 for k, v in times.items()}
            rows.append((tag, name, rate["bvh2"], rate["bvh8"], rate["embree"],
                         f"{len(o)} rays, hit {hit.mean():.2f}, bvh2==bvh8 {same8:.5f}"))
            print(f"  {name:<11} BVH2 {rate['bvh2']:.3f}  BVH8 {rate['bvh8']:.3f}  "
                  f"Embree {rate['embree']:.3f} Mrays/s", flush=True)

    print(f"\n{'mesh':>6} {'rays':<11} {'BVH2':>8} {'BVH8':>8} {'Embree':>8} {'8/2':>6} {'2/E':>6} "
          f"{'8/E':>6}  notes   (Mrays/s, medians)")
    for tag, name, r2, r8, re, note in rows:
        print(f"{tag:>6} {name:<11} {r2:>8.3f} {r8:>8.3f} {re:>8.3f} {r8 / r2:>6.2f} {r2 / re:>6.2f} "
              f"{r8 / re:>6.2f}  {note}")


if __name__ == "__main__":
    sys.exit(main())
