"""The extremes matrix: small scenes at the numerical edges, their checks, and a table.

Takes nothing but the package and the default OpenCL device; produces, for every
case, the rendered image's maximum, the device error counts and the outcome of the
exact relation that holds for that case. ``tests/extremes/test_extremes.py`` asserts on the
same outcomes; this module prints them:

    python -m tests.extremes_table            # the CI-sized cases
    python -m tests.extremes_table --all      # including the slow ones

Relations (each one can fail):
  linear       image(s * Le) / s == image(Le), same seed (rtol LINEAR_RTOL): every
               weight, target and pdf ratio is homogeneous in Le.
  translate    the scene and camera moved by 1e5 (every coordinate a multiple of
               1/128, so the float32 geometry is exactly the same triangles): the
               translated ReSTIR image over MEAN_SEEDS seeds matches the translated
               scene's reference (the mean test below). Hit points lose ~4e-3
               absolute precision at 1e5, so a same-seed comparison cannot be exact;
               that the reference keeps its mean is tested apart (test_extremes.py).
  scale        geometry and camera scaled by s: radiance is scale-free, so the image
               equals the unscaled one within LINEAR_RTOL (same seed); below s = 1
               (fixed-size ray offsets) the mean test against the unscaled reference.
  small-light  image / A is the same for two tiny lights (far-field limit, 1e-6 rel.).
  zero         every pixel exactly 0 (lights facing away, no emitters).
  emission     one emissive triangle alone: pixels show exactly Le or 0.
  reference    ReSTIR over SEEDS independent seeds matches the reference estimator
               per pixel: Welch t-test, Sidak-corrected over pixels at REF_ALPHA.

The mean test (every linear, scale, small-light and translate case, beside its exact
relation, which a bug that scales with emission would keep): the image mean and
each 4x4 block mean of ReSTIR's last frame over MEAN_SEEDS independent seeds
against the reference estimator's (MEAN_REF_SPP samples), Welch t-tests with
Satterthwaite degrees of freedom, family-wise MEAN_ALPHA over every decision of the
fast matrix (Sidak). The detail string reports the detectable relative bias of the
image test (power 1/2).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from dataclasses import dataclass, field

import numpy as np

from clrestir.pipeline import Renderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material, Scene
from stat_tools import sidak
from clrestir.settings import RenderSettings

RES = (12, 12)
FRAMES = 4
LINEAR_RTOL = 1e-4  # float32: ~1e-7 per operation, a few hundred operations per pixel
SEEDS = 24
REF_SPP = 4096
REF_ALPHA = 1e-3  # family-wise, per case
MEAN_SEEDS = 16
MEAN_REF_SPP = 1024
MEAN_ALPHA = 0.01  # family-wise over every mean-test decision of the fast matrix
MEAN_RELATIONS = ("linear", "scale", "small-light", "translate")
EXPECTED_ZERO_ERRORS = {"STACK_OVERFLOW": 0, "NAN_DROP": 0, "NEGATIVE_DROP": 0, "NAN_RADIANCE": 0, "BAD_LIGHT": 0}
CAMERA = dict(origin=(0.0, 0.75, 2.25), target=(0.0, 0.0, -0.25), up=(0.0, 1.0, 0.0), fov=50.0)


# ----------------------------------------------------------------------------- scenes
def _quad(corner, eu, ev):
    return shapes.make("quad", {"corner": list(corner), "edge_u": list(eu), "edge_v": list(ev)}, "<extremes>")


def build_scene(
    radiance: float = 5.0,
    light_area: float = 0.25,
    roughness: float = 0.5,
    metallic: float = 0.0,
    translate=(0.0, 0.0, 0.0),
    scale: float = 1.0,
    camera: dict | None = None,
    occluder: bool = True,
    light_facing: str = "down",
    all_emissive: bool = False,
    emitters: bool = True,
    single_triangle: bool = False,
) -> Scene:
    """Floor quad (2 x 2 at y = 0, facing +y), a square light of ``light_area`` at
    y = 1 facing ``light_facing``, and a small box casting a shadow edge. Every
    coordinate of the default scene is a multiple of 1/128 (exact under translation)."""
    cam = dict(CAMERA, **(camera or {}))
    if single_triangle:
        pos = np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.75, 0.0]], np.float32)
        parts = [(pos, np.array([[0, 1, 2]], np.int32), 0)]
        mats = [Material("tri", (0.8, 0.8, 0.8), 0.0, 1.0, (radiance,) * 3)]
        cam = dict(origin=(0.0, 0.375, 2.0), target=(0.0, 0.375, 0.0), up=(0.0, 1.0, 0.0), fov=40.0)
    else:
        floor_em = (radiance * 0.1,) * 3 if all_emissive else (0.0, 0.0, 0.0)
        mats = [
            Material("floor", (0.8, 0.8, 0.8), metallic, roughness, floor_em),
            Material("light", (0.0, 0.0, 0.0), 0.0, 1.0, (radiance,) * 3 if emitters else (0.0, 0.0, 0.0)),
            Material("box", (0.5, 0.6, 0.7), 0.0, 1.0, (radiance * 0.2,) * 3 if all_emissive else (0.0, 0.0, 0.0)),
        ]
        a = math.sqrt(light_area)
        c = (-a / 2, 1.0, -a / 2)
        light = _quad(c, (a, 0, 0), (0, 0, a)) if light_facing == "down" else _quad(c, (0, 0, a), (a, 0, 0))
        parts = [(*_quad((-1, 0, -1), (0, 0, 2), (2, 0, 0))[:2], 0), (*light[:2], 1)]
        if occluder:
            bp, bi, _ = shapes.make("box", {"min": [0.25, 0.0, 0.25], "max": [0.5, 0.25, 0.5]}, "<extremes>")
            parts.append((bp, bi, 2))
    positions, indices, mids, off = [], [], [], 0
    for p, i, m in parts:
        positions.append(p)
        indices.append(i + off)
        mids.append(np.full(len(i), m, np.int32))
        off += len(p)
    pos = np.concatenate(positions).astype(np.float64)
    t = np.asarray(translate, np.float64)
    pos = pos * scale + t
    camera_obj = Camera(
        tuple((np.asarray(cam["origin"]) * scale + t).tolist()),
        tuple((np.asarray(cam["target"]) * scale + t).tolist()),
        cam["up"],
        cam["fov"],
    )
    return Scene(
        positions=pos.astype(np.float32),
        indices=np.concatenate(indices).astype(np.int32),
        material_ids=np.concatenate(mids),
        materials=mats,
        camera=camera_obj,
        source="<extremes>",
    )


def light_area_of(scene: Scene) -> float:
    """Total emissive area from the float32 positions (what the device sees), float64."""
    em = np.array([m.is_emissive for m in scene.materials])[scene.material_ids]
    tri = scene.positions[scene.indices[em]].astype(np.float64)
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


# ----------------------------------------------------------------------------- cases
@dataclass
class Case:
    name: str
    scene: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    relation: str | None = None  # see the module docstring
    relation_args: dict = field(default_factory=dict)
    slow: bool = False
    needs_mutation: bool = False  # a mutation case (its settings already set mutations)
    warns: str | None = None  # substring of an expected warning


def _cases() -> list[Case]:
    out: list[Case] = []
    for s in (1e-8, 1e-4, 1e4, 1e8):
        out.append(Case(f"radiance {s:g}", {"radiance": 5.0 * s}, relation="linear", relation_args={"s": s}))
    for area in (1e-10, 1e-6):
        out.append(Case(f"light area {area:g}", {"light_area": area}, relation="small-light",
                        relation_args={"other": 1e-8}))
    for area in (1e-2, 1e2, 1e4):
        out.append(Case(f"light area {area:g}", {"light_area": area}, relation="linear",
                        relation_args={"s": 1e3}, slow=area == 1e2))
    for metallic in (0.0, 1.0):
        for rough in (0.0, 1e-4, 1e-2, 0.5, 1.0):
            rel = "reference" if rough in (0.5, 1.0) else "linear"
            out.append(Case(f"roughness {rough:g} metallic {metallic:g}", {"roughness": rough, "metallic": metallic},
                            relation=rel, relation_args={"s": 1e6},
                            slow=(rel == "reference" and not (rough == 0.5 and metallic == 0.0))))
    for h in (1e-3, 1e-2, 0.1):
        out.append(Case(f"grazing camera h={h:g} glossy floor",
                        {"roughness": 0.2, "metallic": 0.0,
                         "camera": dict(origin=(0.0, h, 1.0), target=(0.0, 0.0, -1.0), fov=30.0)},
                        relation="linear", relation_args={"s": 1e4}))
    out.append(Case("translated 1e5", {"translate": (1e5, 1e5, 1e5)}, relation="translate"))
    out.append(Case("translated -1e5 x", {"translate": (-1e5, 0.0, 0.0)}, relation="translate", slow=True))
    for s in (1e-3, 1e3):
        # Ray offsets follow the geometry's error bounds (kernels/scene/bvh.h
        # bvh_hit_point), with no fixed floor, so both scales match per pixel.
        out.append(Case(f"scaled {s:g}", {"scale": s}, relation="scale", relation_args={"per_pixel": True}))
    for cap in (1.0, 20.0, 1e3, 1e6):
        out.append(Case(f"temporal_cap {cap:g}", settings={"temporal_cap": cap, "frames": 8},
                        relation="linear", relation_args={"s": 1e8}))
    out.append(Case("temporal_cap 1e6 radiance 1e8 x 16 frames", {"radiance": 5e8},
                    settings={"temporal_cap": 1e6, "frames": 16}, relation="linear", relation_args={"s": 1e-8}))
    for res in ((1, 1), (1, 9), (9, 1), (13, 7), (17, 5)):
        out.append(Case(f"resolution {res[0]}x{res[1]}", settings={"resolution": res},
                        relation="linear", relation_args={"s": 1e3}))
    out.append(Case("no emitters", {"emitters": False}, relation="zero", warns="no emitters"))
    out.append(Case("one triangle", {"single_triangle": True}, relation="emission"))
    out.append(Case("every surface emissive", {"all_emissive": True}, relation="reference"))
    out.append(Case("lights facing away", {"light_facing": "up"}, relation="zero"))
    for mis in ("constant", "balance", "defensive-pairwise"):
        # constant MIS with visibility-free reuse, pinned (the defaults before 2026-12-17):
        # its edge bias is below the mean test's power on this scene only when the inputs'
        # supports are supp p-hat; with the default visibility-aware reuse they are
        # supp p-hat V and constant weights darken the image by ~0.8 % (measured)
        pin = dict(temporal_visibility=False, spatial_visibility=False) if mis == "constant" else {}
        out.append(Case(f"mis {mis}", settings={"mis": mis, **pin}, relation="linear", relation_args={"s": 1e5}))
    # Mutation cases: need kernels/passes/di/mutate.cl.
    for k in (1, 8, 1000):
        out.append(Case(f"mutations {k}", settings={"mutations": k}, relation="linear", relation_args={"s": 1e6},
                        needs_mutation=True, slow=k == 1000))
    out.append(Case("mutations 1 radiance 1e8 cap 1e6", {"radiance": 5e8},
                    settings={"mutations": 1, "temporal_cap": 1e6, "frames": 8}, relation="linear",
                    relation_args={"s": 1e-8}, needs_mutation=True))
    out.append(Case("mutations 1 light area 1e-10", {"light_area": 1e-10}, settings={"mutations": 1},
                    relation="small-light", relation_args={"other": 1e-8}, needs_mutation=True))
    out.append(Case("mutations 1 translated 1e5", {"translate": (1e5, 1e5, 1e5)}, settings={"mutations": 1},
                    relation="translate", needs_mutation=True))
    out.append(Case("mutations 1 reference", settings={"mutations": 1}, relation="reference", needs_mutation=True))
    out.append(Case("mutations 8 roughness 1e-2 metallic 1", {"roughness": 1e-2, "metallic": 1.0},
                    settings={"mutations": 8}, relation="linear", relation_args={"s": 1e4}, needs_mutation=True))
    # Cases without a mutation variant of their own get one with mutations = 1
    # (the pipeline's default) when the kernel exists.
    base = [c for c in out if not c.needs_mutation and "mutations" not in c.settings]
    for c in base:
        c.settings.setdefault("mutations", 0)
    out += [
        Case(c.name + " +mut", dict(c.scene), dict(c.settings, mutations=1), c.relation, dict(c.relation_args),
             slow=True, needs_mutation=True, warns=c.warns)
        for c in base if not c.slow and c.relation != "reference"
    ]
    return out


CASES = _cases()


# ----------------------------------------------------------------------------- running
@dataclass
class Outcome:
    case: Case
    image: np.ndarray
    errors: dict
    warnings: list
    relation_ok: bool | None = None
    relation_detail: str = ""
    mean_ok: bool | None = None  # the mean test (module docstring); None when not run
    mean_detail: str = ""

    @property
    def max_pixel(self) -> float:
        return float(np.max(self.image)) if self.image.size else 0.0

    @property
    def finite_nonneg(self) -> bool:
        return bool(np.all(np.isfinite(self.image)) and np.all(self.image >= 0.0))


def settings_for(case: Case, **over) -> RenderSettings:
    # spatial_radius 3 px: the default 20 px would put most neighbours outside 12x12.
    # Centre filter: the relations and the reference test's power assume rays through
    # fixed points (a 1x1 image's one ray sees the light; with the box filter its jitter
    # can miss it); the box filter's checks are in tests/di/test_pixel_filter.py.
    kw = dict(resolution=RES, frames=FRAMES, seed=7, mutations=0, spatial_radius=3.0, pixel_filter="centre")
    kw.update(case.settings)
    kw.update(over)
    return RenderSettings(**kw)


def render(scene: Scene, settings: RenderSettings, device=None):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = Renderer(scene, settings, device)
        res = r.render(settings.frames)
    return r, res, [str(x.message) for x in w]


def run_case(case: Case, device=None, check_relation: bool = True) -> Outcome:
    scene = build_scene(**case.scene)
    settings = settings_for(case)
    r, res, warns = render(scene, settings, device)
    out = Outcome(case, res.image, dict(r.error_totals), warns)
    if check_relation and case.relation:
        ok, detail = RELATIONS[case.relation](case, scene, settings, out, r, device)
        out.relation_ok, out.relation_detail = bool(ok), detail
        if case.relation in MEAN_RELATIONS and case.relation != "translate" and not (
                case.relation == "scale" and not case.relation_args["per_pixel"]):
            ok, detail, _ = mean_test(scene, settings, device)
            out.mean_ok, out.mean_detail = bool(ok), detail
    return out


def _n_mean_decisions() -> int:
    """Decisions of the mean test over the fast matrix: 2 per case (image, blocks)."""
    return 2 * sum(1 for c in CASES if not c.slow and c.relation in MEAN_RELATIONS)


def _welch(samples, ref, ref_se, ref_n):
    """Two-sided Welch t p-values of per-seed means samples (S, n) against reference
    means ref (n,) with standard errors ref_se from ref_n samples each; with the
    detectable relative bias (power 1/2) at level `level` computed by the caller."""
    from scipy import stats

    s = samples.shape[0]
    a = samples.var(axis=0, ddof=1) / s
    b = ref_se**2
    var = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (samples.mean(axis=0) - ref) / np.sqrt(var)
        dof = var**2 / (a**2 / (s - 1) + b**2 / (ref_n - 1))
    dof = np.where(np.isfinite(dof), np.maximum(dof, 1.0), s - 1)
    p = 2 * stats.t.sf(np.abs(t), dof)
    exact = var <= 0
    p[exact] = np.where(np.abs(samples.mean(axis=0) - ref)[exact] <= 1e-6 * max(float(np.max(ref)), 1e-30), 1.0, 0.0)
    return p, np.sqrt(var), dof


def _seed_images(r, settings, seeds, first_seed):
    """ReSTIR's last frame (channel mean, float64) after ``settings.frames`` frames, for
    seeds first_seed, first_seed + 1, ...: one row a seed."""
    imgs = []
    for k in range(seeds):
        r.set_settings(settings.replace(seed=first_seed + k))
        imgs.append(r.render(settings.frames).image.astype(np.float64).mean(axis=2))
    return np.array(imgs)


def mean_test(scene: Scene, settings: RenderSettings, device=None, reference_scene: Scene | None = None,
              scale_reference: float = 1.0, seeds: int = MEAN_SEEDS, alpha: float = MEAN_ALPHA,
              n_decisions: int | None = None):
    """Image mean and 4x4 block means of ReSTIR's last frame over ``seeds`` seeds
    against the reference estimator on ``reference_scene`` (default: the same scene).
    Each decision at Sidak(alpha, n_decisions) (default: MEAN_ALPHA over the mean-test
    decisions of the fast matrix); blocks Sidak-corrected over the blocks. Returns (passed, detail,
    detectable relative bias of the image test). Seeds are independent, so the t-tests
    hold however reuse correlates pixels within a seed; reference pixels are
    independent, so their standard errors add in quadrature."""
    from scipy import stats

    level = sidak(alpha, n_decisions or _n_mean_decisions())
    r = Renderer(scene, settings, device)
    imgs = _seed_images(r, settings, seeds, 2000)
    rr = r if reference_scene is None else Renderer(reference_scene, settings, device)
    ref, ref_se = rr.reference(MEAN_REF_SPP, seed=97, frame=settings.frames - 1)
    # grey scenes: the channel mean's standard error is at most the channels' mean one
    ref, ref_se = ref.mean(axis=2) * scale_reference, ref_se.mean(axis=2) * scale_reference
    h, w = ref.shape
    if ref.mean() <= 0:
        return False, "reference image black", np.inf
    tiles = (np.arange(h)[:, None] // 4) * ((w + 3) // 4) + np.arange(w)[None, :] // 4
    n = np.bincount(tiles.ravel())
    agg = lambda x: np.bincount(tiles.ravel(), x.ravel(), minlength=n.size) / n
    blk = np.array([agg(x) for x in imgs])
    blk_ref = agg(ref)
    blk_se = np.sqrt(np.bincount(tiles.ravel(), (ref_se**2).ravel(), minlength=n.size)) / n
    p_img, se_img, dof = _welch(imgs.mean(axis=(1, 2))[:, None], np.array([ref.mean()]),
                                np.array([np.sqrt(np.sum(ref_se**2)) / ref.size]), MEAN_REF_SPP)
    p_blk, _, _ = _welch(blk, blk_ref, blk_se, MEAN_REF_SPP)
    blk_level = sidak(level, n.size)
    mde = float(stats.t.isf(level / 2, dof[0]) * se_img[0] / ref.mean())
    ok = bool(p_img[0] >= level and p_blk.min() >= blk_level)
    rel = imgs.mean() / ref.mean() - 1
    return ok, (f"mean test: image {rel:+.2%} (p {p_img[0]:.1e}, level {level:.1e}, detectable {mde:.1%}), "
                f"blocks min p {p_blk.min():.1e} (level {blk_level:.1e})"), mde


def _max_rel(a, b):
    scale = max(float(np.max(np.abs(b))), 1e-30)
    return float(np.max(np.abs(a - b)) / scale)


def rel_linear(case, scene, settings, out, r, device):
    s = case.relation_args["s"]
    sc = dict(case.scene)
    sc["radiance"] = sc.get("radiance", 5.0) * s
    _, res2, _ = render(build_scene(**sc), settings, device)
    # out.image is at radiance Le; res2 at s*Le.
    a, b = res2.image.astype(np.float64) / s, out.image.astype(np.float64)
    err = np.abs(a - b)
    tol = LINEAR_RTOL * np.abs(b) + 1e-6 * max(float(np.max(np.abs(b))), 1e-30)
    ok = bool(np.all(err <= tol)) and bool(np.max(b) > 0)
    return ok, f"linear x{s:g}: max rel {_max_rel(a, b):.1e}" + ("" if np.max(b) > 0 else " (image black)")


def rel_translate(case, scene, settings, out, r, device):
    sc = dict(case.scene)
    sc.pop("translate")
    # against the translated scene's own reference: the reference itself moves by
    # +1.5 % at 1e5 (tests/extremes/test_extremes.py::test_translation_keeps_reference_mean)
    ok, detail, _ = mean_test(scene, settings, device)
    return ok, "translated, vs its reference: " + detail


def rel_scale(case, scene, settings, out, r, device):
    sc = dict(case.scene)
    sc.pop("scale")
    _, base, _ = render(build_scene(**sc), settings, device)
    a, b = out.image.astype(np.float64), base.image.astype(np.float64)
    if not case.relation_args["per_pixel"]:
        ok, detail, _ = mean_test(scene, settings, device, reference_scene=build_scene(**sc))
        return ok, "scaled vs unscaled reference: " + detail
    err = np.abs(a - b)
    tol = LINEAR_RTOL * np.abs(b) + 1e-6 * max(float(np.max(b)), 1e-30)
    frac = float(np.mean(err > tol))
    return frac == 0.0 and b.max() > 0, f"scale: max rel {_max_rel(a, b):.1e}, pixels off {frac:.1%}"


def rel_small_light(case, scene, settings, out, r, device):
    other = case.relation_args["other"]
    sc = dict(case.scene, light_area=other)
    s2 = build_scene(**sc)
    _, res2, _ = render(s2, settings, device)
    a = out.image.astype(np.float64) / light_area_of(scene)
    b = res2.image.astype(np.float64) / light_area_of(s2)
    # Far-field limit: p-hat is constant over the light to (side / distance)^2 ~ 1e-4,
    # and float32 rounding of the warp and targets ~1e-6.
    err = np.abs(a - b)
    ok = bool(np.all(err <= 1e-3 * np.abs(b) + 1e-6 * b.max())) and b.max() > 0
    return ok, f"image/area vs area {other:g}: max rel {_max_rel(a, b):.1e}"


def rel_zero(case, scene, settings, out, r, device):
    ok = bool(np.all(out.image == 0.0))
    if case.warns:
        ok = ok and any(case.warns in w for w in out.warnings)
    return ok, "image exactly 0" + (f", warning '{case.warns}'" if case.warns else "")


def rel_emission(case, scene, settings, out, r, device):
    le = scene.materials[0].emission[0]
    ok = bool(np.all((out.image == 0.0) | (out.image == np.float32(le)))) and bool(np.any(out.image > 0))
    return ok, f"pixels exactly Le={le:g} or 0"


def reference_test(scene: Scene, settings: RenderSettings, device=None, seeds: int = SEEDS,
                   alpha: float = REF_ALPHA, scale_reference: float = 1.0):
    """Per-pixel Welch t-test of ReSTIR's last frame over ``seeds`` seeds against the
    reference estimator (REF_SPP samples), Sidak-corrected over the tested pixels.
    Returns (passed, detail, min_p). ``scale_reference`` != 1 is the negative control."""
    from scipy import stats

    r = Renderer(scene, settings, device)
    imgs = _seed_images(r, settings, seeds, 1000)
    mean_r = imgs.mean(axis=0)
    var_r = imgs.var(axis=0, ddof=1) / seeds
    ref, ref_se = r.reference(REF_SPP, seed=99)
    ref = ref.mean(axis=2) * scale_reference
    ref_se = ref_se.mean(axis=2) * scale_reference  # channels are equal in these grey scenes
    var_f = ref_se**2
    var = var_r + var_f
    det = var <= 0
    if np.any(det & (np.abs(mean_r - ref) > 1e-6 * max(ref.max(), 1e-30))):
        return False, "zero-variance pixel differs from the reference", 0.0
    tested = ~det
    t = (mean_r[tested] - ref[tested]) / np.sqrt(var[tested])
    # Welch-Satterthwaite degrees of freedom
    dof = var[tested] ** 2 / (var_r[tested] ** 2 / (seeds - 1) + var_f[tested] ** 2 / (REF_SPP - 1) + 1e-300)
    p = 2 * stats.t.sf(np.abs(t), np.maximum(dof, 1.0))
    n = int(tested.sum())
    level = sidak(alpha, max(n, 1))
    pmin = float(p.min()) if n else 1.0
    ok = n > 0 and pmin >= level
    return ok, f"t-test over {seeds} seeds, {n} px: min p {pmin:.1e} vs Sidak level {level:.1e}", pmin


def rel_reference(case, scene, settings, out, r, device):
    ok, detail, _ = reference_test(scene, settings, device)
    return ok, detail


RELATIONS = {
    "linear": rel_linear,
    "translate": rel_translate,
    "scale": rel_scale,
    "small-light": rel_small_light,
    "zero": rel_zero,
    "emission": rel_emission,
    "reference": rel_reference,
}


def errors_explained(out: Outcome) -> tuple[bool, dict]:
    """Every case here is clean input: each device anomaly counter must be 0."""
    bad = {k: v for k, v in out.errors.items() if v != EXPECTED_ZERO_ERRORS.get(k, 0)}
    return not bad, bad


# ----------------------------------------------------------------------------- table
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.extremes_table", description=__doc__.split("\n")[0])
    ap.add_argument("--all", action="store_true", help="include the slow cases")
    ap.add_argument("--match", default="", help="only cases whose name contains this")
    args = ap.parse_args(argv)
    rows, failed = [], 0
    for case in CASES:
        if (case.slow and not args.all) or args.match not in case.name:
            continue
        out = run_case(case)
        ok_err, bad = errors_explained(out)
        good = out.finite_nonneg and ok_err and out.relation_ok is not False and out.mean_ok is not False
        failed += not good
        errs = ",".join(f"{k}={v}" for k, v in out.errors.items() if v) or "0"
        rel = f"{'ok' if out.relation_ok else 'FAIL'} {out.relation_detail}" if case.relation else "-"
        if out.mean_ok is not None:
            rel += f"; {'ok' if out.mean_ok else 'FAIL'} {out.mean_detail}"
        fin = "" if out.finite_nonneg else " NON-FINITE/NEG"
        rows.append((case.name, f"{out.max_pixel:.4g}{fin}", errs, rel))
        print(f"{rows[-1][0]:44s} {rows[-1][1]:>12s} {rows[-1][2]:>8s}  {rows[-1][3]}", file=sys.stderr, flush=True)
    w0 = max(len(r[0]) for r in rows)
    print(f"| {'case':{w0}s} | max pixel | error counts | relation checked |")
    print(f"|{'-' * (w0 + 2)}|-----------|--------------|------------------|")
    for r in rows:
        print(f"| {r[0]:{w0}s} | {r[1]} | {r[2]} | {r[3]} |")
    print(f"\n{len(rows)} cases, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
