"""Peer benchmark: clrestir ReSTIR DI against Mitsuba 3's ``direct`` integrator.

Takes shipped scenes (default: cornell-box and cornell-many-lights, static camera of
frame 0) and renders each with Mitsuba 3 at several spp, timed in this process after
a warm-up render (JIT). For each Mitsuba spp it renders a clrestir ReSTIR sequence
for the same wall time (k = max(1, round(t / ms per frame)) frames) and prints both
relMSEs and their ratio. It also checks that Mitsuba's converged image and our
reference estimator agree (mean relative difference on pixels away from geometric
edges; both average over the pixel's area: Mitsuba's ``box`` rfilter, our
``pixel_filter="box"``).

Material mapping (``Scene`` -> Mitsuba 3), by each material's own ``bsdf``:
  - ``lambert``            -> ``diffuse`` reflectance = base_color (identical BSDFs:
    albedo / pi);
  - ``metallic-roughness`` -> ``principled`` with base_color, metallic, roughness and
    specular 0.5 (F0 = 0.08 * 0.5 = 0.04, ours). At metallic 1 both are a GGX lobe
    with Schlick Fresnel on F0 = base_color, alpha = roughness^2; the one difference
    is the Smith term: Mitsuba's is separable, G1(wo) G1(wi), ours height-correlated,
    1 / (1 + L(wo) + L(wi)), so ours / Mitsuba's = 1 + L(wo) L(wi) / (1 + L(wo) + L(wi))
    >= 1: +2.7 % at roughness 0.7 for wo at 80 deg and wi at 45 deg, < 0.02 % at
    roughness 0.2 below 80 deg (``smith_ratio``). Below metallic 1 it is approximate:
    principled's diffuse is Disney's (retro-reflection), ours Lambert weighted by the
    Fresnel transmittance, and it mixes a dielectric Fresnel in.
  - every BSDF is wrapped in ``twosided``; an emissive material adds an ``area``
    emitter with radiance = emission (one-sided along the triangle's geometric
    normal v0->v1 x v0->v2, as ours; double-sided emitters get a flipped copy);
  - point lights -> ``point`` (intensity W/sr); spot lights are not mapped (our
    smooth KHR falloff differs from Mitsuba's ``spot``) and raise.
Camera: ``perspective`` with the same origin/target/up, vertical fov, resolution,
``box`` pixel filter, ``independent`` sampler. Integrator ``direct`` (1 emitter + 1
BSDF sample per spp, MIS), which estimates the same emitted + direct radiance.

Usage: python benchmarks/bench_vs_mitsuba.py [--resolution 128] [--scenes a,b]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clrestir import metrics, optional  # noqa: E402
from clrestir.errors import ClrestirError  # noqa: E402
from clrestir.settings import RenderSettings  # noqa: E402


def set_variant() -> str:
    """Set and return llvm_ad_rgb (needs libLLVM >= 16, Debian: libllvm19), else
    scalar_rgb; each probed first in a child process (clrestir.optional), so a JIT
    crash is a message, not an abort. Raises optional.Unavailable naming the fix."""
    mi = optional.import_mitsuba()
    return mi.variant()


def _write_ply(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    face_rec = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
    face_rec["n"] = 3
    face_rec["i"] = faces
    with open(path, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(verts, "<f4").tobytes())
        f.write(face_rec.tobytes())


def _bsdf(m) -> dict:
    if m.bsdf == "lambert":
        inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(m.base_color)}}
    elif m.bsdf == "metallic-roughness":
        inner = {"type": "principled", "base_color": {"type": "rgb", "value": list(m.base_color)},
                 "metallic": float(m.metallic), "roughness": float(m.roughness), "specular": 0.5}
    else:
        raise ClrestirError(f"material {m.name!r}: bsdf {m.bsdf!r} is not mapped to Mitsuba")
    return {"type": "twosided", "bsdf": inner}


def smith_ratio(roughness: float, theta_o_deg: float, theta_i_deg: float) -> float:
    """Our height-correlated Smith G2 over Mitsuba's separable G1(wo) G1(wi) for GGX
    (alpha = roughness^2): 1 + L(wo) L(wi) / (1 + L(wo) + L(wi)), L the Smith Lambda."""
    a2 = roughness**4

    def lam(theta):
        t = np.tan(np.radians(theta))
        return 0.5 * (np.sqrt(1.0 + a2 * t * t) - 1.0)

    lo, li = lam(theta_o_deg), lam(theta_i_deg)
    return float(1.0 + lo * li / (1.0 + lo + li))


def mitsuba_scene_dict(scene, resolution, spp: int, folder: Path, frame: int = 0, hide_emitters=False) -> dict:
    """A Mitsuba 3 scene dict for our ``Scene`` (mapping in the module docstring);
    meshes are written as PLY files (one per material) into ``folder``."""
    import mitsuba as mi

    cam = scene.camera_at(frame)
    w, h = resolution
    d = {
        "type": "scene",
        "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 1, "hide_emitters": hide_emitters},
        "sensor": {
            "type": "perspective", "fov": float(cam.fov), "fov_axis": "y", "near_clip": 1e-3, "far_clip": 1e4,
            "to_world": mi.ScalarTransform4f().look_at(origin=list(cam.origin), target=list(cam.target),
                                                       up=list(cam.up)),
            "sampler": {"type": "independent", "sample_count": spp},
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        },
    }
    tri = scene.positions[scene.indices]  # (T, 3, 3)
    for mid, m in enumerate(scene.materials):
        sel = np.nonzero(scene.material_ids == mid)[0]
        if not len(sel):
            continue
        verts = tri[sel].reshape(-1, 3)
        faces = np.arange(len(verts), dtype=np.int32).reshape(-1, 3)
        copies = [faces]
        if m.is_emissive and m.double_sided:
            copies.append(faces[:, ::-1])
        for c, fc in enumerate(copies):
            path = folder / f"m{mid}_{c}.ply"
            _write_ply(path, verts, fc)
            shape = {"type": "ply", "filename": str(path), "face_normals": True, "bsdf": _bsdf(m)}
            if m.is_emissive:
                shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": list(m.emission)}}
            d[f"mesh_{mid}_{c}"] = shape
    for i, pl in enumerate(scene.lights):
        if pl.kind != "point":
            raise ClrestirError(f"lights[{i}]: {pl.kind} lights are not mapped to Mitsuba (see the docstring)")
        d[f"point_{i}"] = {"type": "point", "position": list(pl.position),
                           "intensity": {"type": "rgb", "value": list(pl.intensity)}}
    return d


def mitsuba_render(scene_dict, spp: int, seed: int = 0) -> tuple[np.ndarray, float]:
    """Render (H, W, 3) float64 and its wall ms (evaluation forced)."""
    import mitsuba as mi

    sc = mi.load_dict(scene_dict)
    t0 = time.perf_counter()
    img = np.array(mi.render(sc, spp=spp, seed=seed), dtype=np.float64)
    return img[..., :3], (time.perf_counter() - t0) * 1e3


def centre_aovs(r) -> dict:
    """Frame 0's AOVs from the pixel-centre G-buffer, whatever ``r``'s pixel filter. Masks
    are judged on pixel centres: a box-filtered pixel's area lies inside the span of its
    3x3 neighbours' centres, so where those show one surface, so does the whole pixel
    (the jittered G-buffer of the box filter would wrongly drop pixels beside edges)."""
    s = r.settings
    r.set_settings(s.replace(pixel_filter="centre"))
    try:
        return r.aovs(0)
    finally:
        r.set_settings(s)


def interior_mask(aovs: dict) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood shows one surface (same normal, albedo and emission)."""
    keys = [aovs["geo_normal"], aovs["albedo"], aovs["emission"]]
    feat = np.concatenate(keys, axis=-1)
    h, w, _ = feat.shape
    ok = np.zeros((h, w), bool)
    c = feat[1:-1, 1:-1]
    inner = np.ones((h - 2, w - 2), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            nb = feat[1 + dy:h - 1 + dy, 1 + dx:w - 1 + dx]
            inner &= np.all(np.abs(nb - c) < 1e-4, axis=-1)
    ok[1:-1, 1:-1] = inner
    return ok & (aovs["depth"][..., 0] > 0) & np.all(np.isfinite(aovs["depth"]), axis=-1)


def agreement(ours: np.ndarray, theirs: np.ndarray, mask: np.ndarray) -> dict:
    """Mean relative difference of luminance on ``mask``: sum|d| / sum(ref), and the
    mean per-pixel relative difference over pixels brighter than 1 % of the mean."""
    a, b = metrics.luminance(ours)[mask], metrics.luminance(theirs)[mask]
    bright = a > 0.01 * a.mean()
    return {"mean_abs_rel": float(np.abs(b - a).sum() / a.sum()),
            "mean_pixel_rel": float(np.mean(np.abs(b[bright] - a[bright]) / a[bright])),
            "signed_rel": float((b - a).sum() / a.sum()), "pixels": int(mask.sum())}


def prune_unused_materials(scene):
    """Drop materials no triangle uses (in place), remapping material ids, so that
    the Mitsuba scene holds only what is rendered (the shipped Cornell box lists an
    unused ``metal`` material)."""
    used = np.unique(scene.material_ids)
    remap = np.full(len(scene.materials), -1, np.int64)
    remap[used] = np.arange(len(used))
    scene.materials = [scene.materials[i] for i in used]
    scene.material_ids = remap[scene.material_ids].astype(scene.material_ids.dtype)
    return scene


def bench_scene(name: str, resolution=(128, 128), spps=(1, 2, 4, 8, 16), converged_spp=1024,
                ref_spp=1024, settings: RenderSettings | None = None, repeats: int = 3, out=print) -> dict:
    """Run the comparison on one scene; returns the measured rows and the agreement."""
    from clrestir import sweep
    from clrestir.pipeline import Renderer

    variant = set_variant()  # before any work: a missing Mitsuba fails in a second, not after the ReSTIR runs
    scene = prune_unused_materials(sweep.load_sweep_scene(name))
    scene.camera = scene.camera_at(0)  # static camera: both renderers see frame 0
    scene.camera_path = None
    # box with box: the Mitsuba film below uses the box rfilter
    settings = (settings or RenderSettings()).replace(resolution=tuple(resolution), pixel_filter="box")
    r = Renderer(scene, settings)
    r.render(2)  # warm-up: lazy kernel compilation
    ref, _ = r.reference(ref_spp, seed=sweep.REFERENCE_SEED)
    aovs = centre_aovs(r)
    mask = interior_mask(aovs)

    # ReSTIR: error of frame k of a sequence started at t = 0, and the frame time.
    n_max = 64
    frames_err, frame_ms = [], []
    r.reset()
    for k in range(n_max):
        fr = r.render_frame()
        frames_err.append(metrics.relmse(fr.image, ref))
        frame_ms.append(fr.wall_ms)
    ms_frame = float(np.median(frame_ms[1:]))

    with tempfile.TemporaryDirectory() as tmp:
        d = mitsuba_scene_dict(scene, resolution, converged_spp, Path(tmp))
        conv, conv_ms = mitsuba_render(d, converged_spp, seed=12345)
        # Both images box-filter the pixel, so directly seen emitters (even ones smaller
        # than a pixel) are compared too, not only reflected light.
        agree = agreement(ref, conv, mask)
        rows = []
        for spp in spps:
            mitsuba_render(d, spp, seed=0)  # warm-up (JIT for this spp)
            runs = [mitsuba_render(d, spp, seed=1 + i) for i in range(repeats)]
            t = float(np.median([ms for _, ms in runs]))
            mi_err = float(np.mean([metrics.relmse(img, conv) for img, _ in runs]))
            k = max(1, min(n_max, int(round(t / ms_frame))))
            rows.append({"spp": spp, "mitsuba_ms": t, "mitsuba_relmse": mi_err, "restir_frames": k,
                         "restir_ms": k * ms_frame, "restir_relmse": frames_err[k - 1],
                         "ratio": mi_err / frames_err[k - 1]})
    out(f"\n## {name} {resolution[0]}x{resolution[1]} (Mitsuba {variant}, converged {converged_spp} spp in "
        f"{conv_ms / 1e3:.1f} s; clrestir reference {ref_spp} spp; ReSTIR {ms_frame:.1f} ms/frame)")
    out(f"agreement (Mitsuba converged vs clrestir reference, {agree['pixels']} interior pixels): "
        f"mean |rel diff| {agree['mean_abs_rel'] * 100:.2f} %, signed {agree['signed_rel'] * 100:+.2f} %, "
        f"per-pixel {agree['mean_pixel_rel'] * 100:.2f} %")
    out("| Mitsuba spp | Mitsuba ms | Mitsuba relMSE | ReSTIR frames | ReSTIR ms | ReSTIR relMSE | ratio (Mitsuba/ReSTIR) |")
    out("|---|---|---|---|---|---|---|")
    for row in rows:
        out(f"| {row['spp']} | {row['mitsuba_ms']:.1f} | {row['mitsuba_relmse']:.4g} | {row['restir_frames']} | "
            f"{row['restir_ms']:.1f} | {row['restir_relmse']:.4g} | {row['ratio']:.2f} |")
    return {"rows": rows, "agreement": agree, "ms_per_frame": ms_frame, "variant": variant}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="cornell-box,cornell-many-lights")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--spp", default="1,2,4,8,16")
    ap.add_argument("--converged-spp", type=int, default=1024)
    args = ap.parse_args(argv)
    try:
        variant, skipped = optional.mitsuba_variant()
    except optional.Unavailable as e:
        print(f"bench_vs_mitsuba: {e}", file=sys.stderr)
        return 1
    if skipped:  # the fallback is slower: say why it was taken, since the timings depend on it
        print(f"bench_vs_mitsuba: using Mitsuba {variant} ({skipped})", file=sys.stderr)
    for name in args.scenes.split(","):
        bench_scene(name, (args.resolution, args.resolution), tuple(int(s) for s in args.spp.split(",")),
                    args.converged_spp, args.converged_spp)


if __name__ == "__main__":
    sys.exit(main())
