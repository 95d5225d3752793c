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

Path peer (``--integrator path``): our path reference (clrestir.integrators.path) against
Mitsuba 3's ``path`` integrator with the same ``max_depth`` (Mitsuba's convention is
ours), ``rr_depth`` beyond the maximum (no Russian roulette on either side), both box-
filtering the pixel, the emitters seen directly hidden on both sides (``hide_emitters``:
their pixels' area coverage only adds noise). Where a scene's materials do not map
exactly it is compared in a variant that does (``EXACT_VARIANTS``: veach-mis with its
dielectric plates made metallic, since principled's diffuse is Disney's). Agreement is
a two-sided z-test per 4 x 4 block and channel with standard errors measured on both
sides (ours from the per-pixel sample variance, Mitsuba's from independent renders),
alpha = 0.01 Sidak over all blocks and channels (``path_peer``).

Usage: python benchmarks/bench_vs_mitsuba.py [--resolution 128] [--scenes a,b]
       python benchmarks/bench_vs_mitsuba.py --integrator path --max-depth 4 --scenes cornell-box,veach-mis
       python benchmarks/bench_vs_mitsuba.py --integrator pt --max-depth 3 --scenes door-ajar --resolution 128 \
           --spp 1,2,4,8,16,32,64 --restir-seeds 4
"""

from __future__ import annotations

import argparse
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


#: ReSTIR frames scored in the per-frame convention (bench_scene).
PER_FRAME_AT = (8, 16, 32, 64)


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


def path_integrator(max_depth: int, hide_emitters: bool = False) -> dict:
    """Mitsuba's ``path`` with our max_depth (the same convention: 1 = emitters seen
    directly, 2 = direct light, ...) and rr_depth beyond it, so Russian roulette never
    applies (checked 2026-12-17: rr_depth 5 and 1000 give identical images at max_depth 4
    for one seed)."""
    return {"type": "path", "max_depth": int(max_depth), "rr_depth": int(max_depth) + 1,
            "hide_emitters": bool(hide_emitters)}


def mitsuba_scene_dict(scene, resolution, spp: int, folder: Path, frame: int = 0, hide_emitters=False,
                       integrator: dict | None = None) -> dict:
    """A Mitsuba 3 scene dict for our ``Scene`` (mapping in the module docstring);
    meshes are written as PLY files (one per material) into ``folder``. ``integrator``
    replaces the default ``direct`` (e.g. ``path_integrator``)."""
    import mitsuba as mi

    cam = scene.camera_at(frame)
    w, h = resolution
    d = {
        "type": "scene",
        "integrator": integrator or {"type": "direct", "emitter_samples": 1, "bsdf_samples": 1,
                                     "hide_emitters": hide_emitters},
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


def _metal_plates(scene):
    """veach-mis with each plate metallic 1 (base colour and roughness kept): at metallic
    1 principled and ours are the same GGX lobe with Schlick Fresnel (module docstring;
    Smith term within 0.5 % below 80 deg at the roughest plate, 0.316)."""
    for m in scene.materials:
        if m.name.startswith("plate"):
            m.metallic = 1.0
    return scene


def _lambert_dielectrics(scene):
    """Every metallic-roughness material below metallic 1 made Lambert with its base
    colour (lamp-hall's floor, city-lights' asphalt and glass): principled's diffuse is
    Disney's and it mixes in a dielectric Fresnel, so only Lambert (and metallic 1) map
    exactly (module docstring)."""
    for m in scene.materials:
        if m.bsdf == "metallic-roughness" and m.metallic < 1.0:
            m.bsdf, m.metallic, m.roughness = "lambert", 0.0, 1.0
    return scene


def _metal_floor(scene):
    """door-ajar with its glossy dielectric floor made metallic 1 (base colour and
    roughness 0.25 kept): still a glossy GGX lobe, now one that maps exactly."""
    for m in scene.materials:
        if m.bsdf == "metallic-roughness" and m.metallic < 1.0:
            m.metallic = 1.0
    return scene


#: Scenes whose materials do not map exactly to Mitsuba, and the variant compared instead.
EXACT_VARIANTS = {"veach-mis": _metal_plates, "lamp-hall": _lambert_dielectrics, "city-lights": _lambert_dielectrics,
                  "door-ajar": _metal_floor}
BLOCK = 4


def peer_scene(name: str):
    """Shipped scene ``name`` as both renderers see it: unused materials dropped, frame 0's
    static camera, and its exact-material variant where it has one (EXACT_VARIANTS)."""
    from clrestir import sweep

    scene = prune_unused_materials(sweep.load_sweep_scene(name))
    scene.camera = scene.camera_at(0)
    scene.camera_path = None
    return EXACT_VARIANTS.get(name, lambda s: s)(scene)


def block_z(ours, theirs, block: int = BLOCK) -> np.ndarray:
    """z of (ours - theirs) per block x block tile and channel (flat array): tile means
    of (mean, stderr) pairs (H, W, 3), standard errors from the per-pixel ones (pixels
    are independent in both renders). A tile without variance on either side gives 0 if
    the means are equal, else inf."""
    (a, sa), (b, sb) = ours, theirs
    h, w, c = a.shape

    def tiles(x):
        return x[:h - h % block, :w - w % block].reshape(h // block, block, w // block, block, c).mean(axis=(1, 3))

    diff = tiles(a) - tiles(b)
    se = np.sqrt(tiles(sa**2) / block**2 + tiles(sb**2) / block**2)
    return np.where(se > 0, diff / np.where(se > 0, se, 1.0), np.where(diff == 0, 0.0, np.inf)).ravel()


def z_critical(tests: int, alpha: float = 0.01) -> float:
    """Two-sided normal quantile at family-wise ``alpha`` over ``tests`` (Sidak)."""
    from scipy import stats

    return float(stats.norm.isf((1.0 - (1.0 - alpha) ** (1.0 / tests)) / 2))


def mitsuba_mean_se(d: dict, spp: int, runs: int, seed: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error per pixel over ``runs`` independent renders of ``spp``."""
    imgs = np.array([mitsuba_render(d, spp, seed=seed + k)[0] for k in range(runs)])
    return imgs.mean(axis=0), imgs.std(axis=0, ddof=1) / np.sqrt(runs)


def path_peer(name: str, max_depth: int, resolution=(32, 32), our_spp: int = 1024, mi_spp: int = 64,
              mi_runs: int = 16, folder: Path | None = None, device=None, test_flags: int = 0, theirs=None,
              seed: int = 7) -> dict:
    """Our path reference against Mitsuba's ``path`` on ``peer_scene(name)``: both means
    with standard errors, the block z statistics (``block_z``) and the critical value at
    alpha = 0.01 (Sidak over every block and channel). ``theirs`` reuses a Mitsuba
    (mean, se) pair; ``test_flags`` renders a deliberately wrong kernel variant
    (negative controls)."""
    from clrestir.integrators.path import PathReference

    if theirs is None:
        set_variant()  # before any work: a missing Mitsuba fails in a second
    scene = peer_scene(name)
    st = RenderSettings(resolution=tuple(resolution), pixel_filter="box", max_depth=max_depth)
    ref = PathReference(scene, st, device)
    ref.test_flags = test_flags
    t0 = time.perf_counter()
    ours = ref.reference(our_spp, seed=seed)
    ours_s = time.perf_counter() - t0
    mi_s = 0.0
    if theirs is None:
        with tempfile.TemporaryDirectory() as tmp:
            d = mitsuba_scene_dict(scene, resolution, mi_spp, Path(folder or tmp),
                                   integrator=path_integrator(max_depth))
            t0 = time.perf_counter()
            theirs = mitsuba_mean_se(d, mi_spp, mi_runs)
            mi_s = time.perf_counter() - t0
    z = block_z(ours, theirs)
    ratio = float(metrics.luminance(ours[0]).sum() / metrics.luminance(theirs[0]).sum())
    return {"ours": ours, "theirs": theirs, "z": z, "crit": z_critical(z.size), "ratio": ratio,
            "errors": dict(ref.error_totals), "ours_s": ours_s, "mitsuba_s": mi_s}


def bench_scene(name: str, resolution=(128, 128), spps=(1, 2, 4, 8, 16), converged_spp=1024,
                ref_spp=1024, settings: RenderSettings | None = None, repeats: int = 3, out=print,
                max_depth: int | None = None, restir_seeds: int = 1) -> dict:
    """Run the comparison on one scene; returns the measured rows and the agreement.

    ``max_depth`` None: ReSTIR DI against Mitsuba's ``direct``, scored against our DI
    reference. An integer D: ReSTIR PT (``--integrator pt --max-depth D``) against
    Mitsuba's ``path`` at the same depth (``path_integrator``), scored against our path
    reference (``PathReference``, ``ref_spp``) — issue 15's equal time against Mitsuba.

    Two conventions, both printed. Equal *total* time (the first table): for Mitsuba
    at each spp, the ReSTIR sequence of the same wall time, scored on its last frame.
    Equal time *per frame* (the second, issue 15's wording): Mitsuba at the spp one
    ReSTIR frame's time buys, against ReSTIR's frame F (PER_FRAME_AT) of a sequence,
    i.e. after its history has built up, as a real-time renderer shows it."""
    from clrestir import sweep
    from clrestir.pipeline import Renderer

    variant = set_variant()  # before any work: a missing Mitsuba fails in a second, not after the ReSTIR runs
    # static camera (both renderers see frame 0), and the exact-material variant where the
    # shipped materials do not map (EXACT_VARIANTS), so that the agreement line tests the
    # renderer and not the mapping
    scene = peer_scene(name)
    # the knobs a user of `clrestir render NAME` gets: the scene file's [render] table
    # (lamp-hall and city-lights: light_sampler bvh) over the defaults
    if settings is None:
        knobs = {k: v for k, v in (scene.render_settings or {}).items() if k not in ("resolution", "frames")}
        settings = RenderSettings().replace(**knobs)
    # box with box: the Mitsuba film below uses the box rfilter
    settings = settings.replace(resolution=tuple(resolution), pixel_filter="box")
    if max_depth is not None:
        settings = settings.replace(integrator="pt", max_depth=max_depth, light_sampler="power")
    r = Renderer(scene, settings)
    r.render(2)  # warm-up: lazy kernel compilation
    if max_depth is None:
        ref, _ = r.reference(ref_spp, seed=sweep.REFERENCE_SEED)
    else:
        from clrestir.integrators.path import PathReference

        path_ref = PathReference(scene, settings, r.device, data=r.data)
        ref, _ = path_ref.reference(ref_spp, seed=sweep.REFERENCE_SEED)
    aovs = centre_aovs(r)
    mask = interior_mask(aovs)

    # ReSTIR: error of frame k of a sequence started at t = 0 (the mean over
    # `restir_seeds` sequences: a firefly-dominated relMSE is heavy-tailed), and the
    # frame time.
    n_max = 64
    errs, frame_ms = [], []
    for seed in range(restir_seeds):
        r.set_settings(settings.replace(seed=seed))
        r.reset()
        errs.append([])
        for k in range(n_max):
            fr = r.render_frame()
            errs[-1].append(metrics.relmse(fr.image, ref))
            frame_ms.append(fr.wall_ms)
    frames_err = list(np.mean(errs, axis=0))
    ms_frame = float(np.median([ms for i, ms in enumerate(frame_ms) if i % n_max]))

    with tempfile.TemporaryDirectory() as tmp:
        d = mitsuba_scene_dict(scene, resolution, converged_spp, Path(tmp),
                               integrator=None if max_depth is None else path_integrator(max_depth))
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
        # Per frame (issue 15's "equal wall time per frame"): Mitsuba at the spp that one
        # ReSTIR frame's time buys (from its ms per spp at the largest spp above),
        # against ReSTIR's frame F of a sequence, once its history has built up.
        ms_spp = rows[-1]["mitsuba_ms"] / rows[-1]["spp"] if rows else float("nan")
        spp_pf = max(1, int(round(ms_frame / ms_spp)))
        mitsuba_render(d, spp_pf, seed=0)
        runs = [mitsuba_render(d, spp_pf, seed=1 + i) for i in range(repeats)]
        pf_ms = float(np.median([ms for _, ms in runs]))
        pf_err = float(np.mean([metrics.relmse(img, conv) for img, _ in runs]))
        ours_ms_spp = float("nan")
        if max_depth is not None:  # our path tracer's ms per spp in the same run, for the speed comparison
            t0 = time.perf_counter()
            path_ref.reference(4 * spp_pf, seed=7)
            ours_ms_spp = (time.perf_counter() - t0) * 1e3 / (4 * spp_pf)
        per_frame = [{"frame": f, "restir_relmse": frames_err[f - 1], "ratio": pf_err / frames_err[f - 1]}
                     for f in PER_FRAME_AT if f <= n_max]
    out(f"\n## {name}{' (exact variant)' if name in EXACT_VARIANTS else ''} {resolution[0]}x{resolution[1]} (Mitsuba {variant}, converged {converged_spp} spp in "
        f"{conv_ms / 1e3:.1f} s; clrestir reference {ref_spp} spp; ReSTIR {ms_frame:.1f} ms/frame, "
        f"light sampler {settings.light_sampler}"
        + (")" if max_depth is None else f"; ReSTIR PT against Mitsuba path, max depth {max_depth})"))
    out(f"agreement (Mitsuba converged vs clrestir reference, {agree['pixels']} interior pixels): "
        f"mean |rel diff| {agree['mean_abs_rel'] * 100:.2f} %, signed {agree['signed_rel'] * 100:+.2f} %, "
        f"per-pixel {agree['mean_pixel_rel'] * 100:.2f} %")
    out("| Mitsuba spp | Mitsuba ms | Mitsuba relMSE | ReSTIR frames | ReSTIR ms | ReSTIR relMSE | ratio (Mitsuba/ReSTIR) |")
    out("|---|---|---|---|---|---|---|")
    for row in rows:
        out(f"| {row['spp']} | {row['mitsuba_ms']:.1f} | {row['mitsuba_relmse']:.4g} | {row['restir_frames']} | "
            f"{row['restir_ms']:.1f} | {row['restir_relmse']:.4g} | {row['ratio']:.2f} |")
    out(f"\nper frame: Mitsuba at {spp_pf} spp ({pf_ms:.1f} ms, the time of one ReSTIR frame, {ms_frame:.1f} ms), "
        f"relMSE {pf_err:.4g}, against ReSTIR's frame F of a sequence ({restir_seeds} sequences)"
        + (f"; Mitsuba {ms_spp:.1f} ms/spp, our path reference {ours_ms_spp:.1f} ms/spp" if max_depth is not None
           else ""))
    out("| ReSTIR frame F | ReSTIR relMSE | ratio (Mitsuba/ReSTIR) |")
    out("|---|---|---|")
    for row in per_frame:
        out(f"| {row['frame']} | {row['restir_relmse']:.4g} | {row['ratio']:.2f} |")
    return {"rows": rows, "per_frame": per_frame, "per_frame_spp": spp_pf, "per_frame_ms": pf_ms,
            "mitsuba_ms_per_spp": ms_spp, "ours_ms_per_spp": ours_ms_spp,
            "per_frame_mitsuba_relmse": pf_err, "agreement": agree, "ms_per_frame": ms_frame, "variant": variant}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="cornell-box,cornell-many-lights")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--spp", default="1,2,4,8,16")
    ap.add_argument("--converged-spp", type=int, default=1024)
    ap.add_argument("--integrator", choices=("direct", "path", "pt"), default="direct",
                    help="path: the path reference against Mitsuba's path (agreement only, no timings); "
                         "pt: ReSTIR PT against Mitsuba's path at equal time, same --max-depth")
    ap.add_argument("--max-depth", type=int, default=4)
    ap.add_argument("--restir-seeds", type=int, default=1,
                    help="ReSTIR sequences per scene; each frame's relMSE is the mean over them")
    ap.add_argument("--our-spp", type=int, default=1024, help="path: our samples per pixel")
    ap.add_argument("--mitsuba-spp", type=int, default=64, help="path: Mitsuba's spp per independent render")
    ap.add_argument("--mitsuba-runs", type=int, default=16, help="path: independent Mitsuba renders")
    args = ap.parse_args(argv)
    try:
        variant, skipped = optional.mitsuba_variant()
    except optional.Unavailable as e:
        print(f"bench_vs_mitsuba: {e}", file=sys.stderr)
        return 1
    if skipped:  # the fallback is slower: say why it was taken, since the timings depend on it
        print(f"bench_vs_mitsuba: using Mitsuba {variant} ({skipped})", file=sys.stderr)
    if args.integrator == "path":
        res = (args.resolution, args.resolution)
        print("| scene | max depth | blocks x channels | max abs z | z crit (alpha 0.01 Sidak) | ours/Mitsuba "
              "(luminance) | agree |\n|---|---|---|---|---|---|---|")
        for name in args.scenes.split(","):
            r = path_peer(name, args.max_depth, res, args.our_spp, args.mitsuba_spp, args.mitsuba_runs)
            zmax = float(np.abs(r["z"]).max())
            print(f"| {name}{' (exact variant)' if name in EXACT_VARIANTS else ''} | {args.max_depth} | "
                  f"{r['z'].size} | {zmax:.2f} | {r['crit']:.2f} | {r['ratio']:.4f} | "
                  f"{'yes' if zmax < r['crit'] else 'NO'} |", flush=True)
        return 0
    for name in args.scenes.split(","):
        bench_scene(name, (args.resolution, args.resolution), tuple(int(s) for s in args.spp.split(",")),
                    args.converged_spp, args.converged_spp,
                    max_depth=args.max_depth if args.integrator == "pt" else None, restir_seeds=args.restir_seeds)


if __name__ == "__main__":
    sys.exit(main())
