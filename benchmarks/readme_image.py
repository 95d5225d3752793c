"""The README's first image: the default scene (cornell-box) rendered with the default
settings (its scene.toml's resolution and frame count, every other knob at its
default; the same as ``clrestir render cornell-box``), last frame, tone-mapped by
clrestir.imageio.write_png (exposure 0, sRGB) into docs/img/default.png.
It also prints the frame's black-pixel report against a reference (``--reference-spp``,
0 to skip), the measure of benchmarks/black_pixels_report.py.

Usage: python benchmarks/readme_image.py [--reference-spp 64] [--out docs/img/default.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENE = "cornell-box"


def main(argv=None):
    from cli.main import load_scene_and_settings
    from clrestir import metrics
    from clrestir.imageio import write_png
    from clrestir.pipeline import Renderer

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "default.png"))
    ap.add_argument("--reference-spp", type=int, default=64)
    args = ap.parse_args(argv)
    _, sc, settings = load_scene_and_settings(SCENE, {})
    r = Renderer(sc, settings)
    last = r.render()
    write_png(args.out, last.image)
    if args.reference_spp > 0:
        ref, se = r.reference(args.reference_spp, seed=4321)
        rep = metrics.black_pixel_report(last.image, ref, se)
        w, h = settings.resolution
        print(f"{SCENE} {w}x{h}, {settings.frames} frames: black {100 * rep['black_fraction']:.2f} %, blotch "
              f"{100 * rep['blotch_fraction']:.2f} %, largest blotch {rep['largest_blotch']} px")


if __name__ == "__main__":
    main()
