"""Host-side timings that used to be wall-clock asserts in the test suite.

Timing asserts on shared CPUs fail by load, not by regression, so the tests check
only results and this script measures (best of ``--repeats``):

  alias     clrestir.lights.alias_table_f64 on 250 k heavy-tailed weights
            (tests/scene/test_lights.py::test_alias_table_exact; the old bound was 2 s)
  spheres   loading MetalRoughSpheresNoTextures.gltf from ../shared/scenes
            (tests/scene/test_scene_loading.py; old bound 10 s)
  large     loading the shipped ~1 M-triangle "large" scene
            (tests/scene/test_scenes_shipped.py; old bound 10 s)

    python benchmarks/bench_host_timings.py [--repeats 3] [--only alias]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]

from clrestir.lights import alias_table_f64  # noqa: E402
from clrestir.scene import load_scene  # noqa: E402
from clrestir.scene.catalog import shipped_scenes  # noqa: E402

SPHERES = Path(__file__).resolve().parents[2] / "shared/scenes/gltf/MetalRoughSpheresNoTextures/glTF/MetalRoughSpheresNoTextures.gltf"


def _alias():
    rng = np.random.default_rng(21)
    w = np.concatenate([rng.pareto(1.0, 200_000), np.zeros(100), [1e7], rng.random(50_000) * 1e-9])
    rng.shuffle(w)
    return lambda: alias_table_f64(w)


def _load(path):
    def run():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load_scene(path)
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", choices=["alias", "spheres", "large"])
    a = ap.parse_args(argv)
    jobs = {"alias": _alias, "spheres": lambda: _load(SPHERES), "large": lambda: _load({s.name: s.path for s in shipped_scenes()}["large"])}
    for name, make in jobs.items():
        if a.only and name != a.only:
            continue
        if name == "spheres" and not SPHERES.is_file():
            print(f"{name:8s} skipped: {SPHERES} not found")
            continue
        fn = make()
        best = min(_timed(fn) for _ in range(a.repeats))
        print(f"{name:8s} {best:8.3f} s (best of {a.repeats})")
    return 0


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
