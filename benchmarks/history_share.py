"""Share of pixels whose temporal reuse accepts a history, per shipped scene and frame.

Renders each scene's camera path with its file's knobs but no spatial reuse and no
mutation, so that a reservoir's confidence exceeds 1 exactly when temporal reuse
combined a history into it (the initial reservoir has confidence 1 and an accepted
history adds its own, at least 1). Prints, for frames 1, F/2 and F - 1, the share of
the pixels with a primary hit whose history was accepted. The kernels' own test
(``temporal_history``, kernels/restir/di/gris.h) decides, not a replica of it.

    python benchmarks/history_share.py                       # every shipped scene, half size
    python benchmarks/history_share.py --scenes city-lights,lamp-hall --scale 1

Before b08a08a the test compared the previous surface's depth with the current frame's
depth, and a dolly lost most of its histories. Half size, 2026-12-18, this script at
21969d3 (kernels before the fix) and after it, frames 1 / F/2 / F-1:

    city-block   4.2 / 4.2 / 4.0 %   ->  95.5 / 95.9 / 95.9 %
    city-lights  3.2 / 2.9 / 0.3 %   ->  95.5 / 95.7 / 95.5 %
    lamp-hall   42.3 / 46.5 / 42.5 % ->  91.5 / 92.9 / 87.7 %

(cornell-box, cornell-many-lights and large unchanged at 98-99 %; docs/algorithm.md §2.3.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli.main import load_scene_and_settings  # noqa: E402
from clrestir.pipeline import Renderer  # noqa: E402
from clrestir.scene.catalog import shipped_scenes  # noqa: E402


def history_share(name: str, scale: float) -> list[tuple[int, float]]:
    """[(frame, share of hit pixels with an accepted history)] at frames 1, F/2, F-1."""
    _, scene, st = load_scene_and_settings(name, {})
    w, h = st.resolution
    st = st.replace(resolution=(max(1, round(w * scale)), max(1, round(h * scale))), spatial_neighbors=0,
                    spatial_rounds=1, mutations=0, integrator="di").validate()
    r = Renderer(scene, st)
    want = sorted({1, st.frames // 2, st.frames - 1} - {0}) if st.frames > 1 else []
    conf = {}
    for f in range(st.frames):
        r.render_frame()
        if f in want:
            conf[f] = r.reservoirs()["confidence"][0]
    out = []
    for f in want:  # after the sequence: gbuffer() restarts it
        hit = r.gbuffer(f)["triangle"] >= 0
        out.append((f, float((conf[f][hit] > 1.0).mean()) if hit.any() else float("nan")))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default=None, help="comma-separated shipped scene names (default: all)")
    ap.add_argument("--scale", type=float, default=0.5, help="resolution scale (default 0.5)")
    args = ap.parse_args(argv)
    names = args.scenes.split(",") if args.scenes else [s.name for s in shipped_scenes()]
    for name in names:
        shares = history_share(name, args.scale)
        print(f"{name:20s} " + "  ".join(f"frame {f}: {100 * s:.1f} %" for f, s in shares), flush=True)


if __name__ == "__main__":
    main()
