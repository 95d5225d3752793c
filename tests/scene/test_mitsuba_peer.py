"""Mitsuba 3 as an independent peer for our BSDFs (benchmarks/bench_vs_mitsuba.py's
mapping: Lambert -> ``diffuse``, metallic-roughness -> ``principled``).

Our reference estimator and Mitsuba's ``direct`` integrator estimate the same
reflected direct light. Mitsuba averages each pixel over its area, we shoot through
pixel centres: our image is rendered at 8x the resolution and box-filtered down (an
8 x 8 midpoint rule over the pixel), and only interior pixels (one surface over the
3x3 neighbourhood, bench.interior_mask) are compared. Both estimates come with
standard errors measured in the test (ours from the reference's per-pixel variance,
Mitsuba's from K independent renders), and every 4x4-pixel block of each BSDF kind
(Lambert walls, the metal block) is z-tested per channel: two-sided, alpha = 0.01
Sidak over all blocks, channels and regions.

Expected differences. Lambert: none (both albedo / pi). The metal (metallic 1,
roughness 0.2): the Smith term, separable G1(wo) G1(wi) in Mitsuba, height-correlated
here, makes ours brighter by 1 + L(wo) L(wi) / (1 + L(wo) + L(wi)) (bench.smith_ratio):
< 0.02 % below 80 deg at roughness 0.2, far below this test's resolution (~1 % per
block), while at roughness 0.7 it reaches +2.7 % (wo 80, wi 45 deg) — a scene with
such a material would need that factor in the comparison.

Negative controls the same test must reject: the old behaviour (our walls through
the metallic-roughness model at metallic 0, roughness 1, as every material was once
any was glossy) against Mitsuba's ``diffuse``; and a mapping error on the metal (GGX
alpha passed as principled's roughness: roughness 0.04 instead of 0.2).
"""

import copy
import importlib.util

import numpy as np
import pytest

from clrestir import sweep
from clrestir.pipeline import Renderer
from clrestir.settings import RenderSettings
from conftest import ROOT
from stat_tools import sidak_z

ALPHA = 0.01
RES = (32, 32)
SUPER = 8  # our sub-pixel grid per axis
OUR_SPP = 64  # per sub-pixel: 4096 per pixel
MI_SPP, MI_RUNS = 128, 16  # Mitsuba: independent renders for the standard error
BLOCK = 4
MIN_PIXELS = 4  # a block is tested when it has this many interior pixels of the region


def _bench():
    spec = importlib.util.spec_from_file_location("bench_vs_mitsuba", ROOT / "benchmarks" / "bench_vs_mitsuba.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def _scene(bench, name):
    scene = bench.prune_unused_materials(sweep.load_sweep_scene(name))
    scene.camera = scene.camera_at(0)  # static camera: both renderers see frame 0
    scene.camera_path = None
    return scene


def _ours(scene, device):
    """Reflected light (emission subtracted) per pixel, pixel-area averaged, with its
    standard error; and the interior mask and per-pixel BSDF kind at RES."""
    w, h = RES
    r = Renderer(scene, RenderSettings(resolution=(w * SUPER, h * SUPER), mutations=0), device)
    mean, se = r.reference(OUR_SPP, seed=7, hide_emitters=True)  # reflected light, as Mitsuba's hide_emitters

    def down(a):
        return a.reshape(h, SUPER, w, SUPER, -1).mean(axis=(1, 3))

    r.set_settings(r.settings.replace(resolution=RES, pixel_filter="centre"))  # masks from pixel centres
    return down(mean), np.sqrt(down(se**2) / SUPER**2), r.aovs(0), r.gbuffer()["shading_normal"][..., 3]


def _mitsuba(bench, scene, tmp_path):
    d = bench.mitsuba_scene_dict(scene, RES, MI_SPP, tmp_path, hide_emitters=True)
    imgs = np.array([bench.mitsuba_render(d, MI_SPP, seed=100 + k)[0] for k in range(MI_RUNS)])
    return imgs.mean(axis=0), imgs.std(axis=0, ddof=1) / np.sqrt(MI_RUNS)


def _block_z(ours, theirs, regions):
    """z of (ours - theirs) for every 4x4 block and channel of each region (a boolean
    pixel mask): block means over the region's pixels, standard errors from the
    per-pixel ones (pixels are independent in both renders). Returns {region: z}."""
    (a, sa), (b, sb) = ours, theirs
    out = {}
    for name, sel in regions.items():
        zs = []
        for y in range(0, RES[1], BLOCK):
            for x in range(0, RES[0], BLOCK):
                s = sel[y:y + BLOCK, x:x + BLOCK]
                n = int(s.sum())
                if n < MIN_PIXELS:
                    continue
                pa, pb = a[y:y + BLOCK, x:x + BLOCK][s], b[y:y + BLOCK, x:x + BLOCK][s]
                va = (sa[y:y + BLOCK, x:x + BLOCK][s] ** 2).sum(axis=0) / n**2
                vb = (sb[y:y + BLOCK, x:x + BLOCK][s] ** 2).sum(axis=0) / n**2
                diff, v = pa.mean(axis=0) - pb.mean(axis=0), va + vb
                # no variance in either (a fully shadowed block): equal or infinitely apart
                zs.append(np.where(v > 0, diff / np.sqrt(np.where(v > 0, v, 1.0)), np.where(diff == 0, 0.0, np.inf)))
        out[name] = np.array(zs)
    return out


def _z_crit(zs):
    tests = sum(z.size for z in zs.values())
    return sidak_z(ALPHA, tests)


def _regions(aovs, kind):
    mask = _bench().interior_mask(aovs)
    return {"lambert": mask & (kind == 0), "metallic-roughness": mask & (kind == 1)}


@pytest.fixture(scope="module")
def glossy(device, mitsuba, tmp_path_factory):
    bench = _bench()
    scene = _scene(bench, "cornell-box-glossy")
    assert {m.bsdf for m in scene.materials} == {"lambert", "metallic-roughness"}
    mean, se, aovs, kind = _ours(scene, device)
    theirs = _mitsuba(bench, scene, tmp_path_factory.mktemp("mitsuba"))
    return bench, scene, (mean, se), theirs, _regions(aovs, kind)


def test_mitsuba_agrees_on_the_glossy_cornell_box(glossy):
    bench, scene, ours, theirs, regions = glossy
    metal = next(m for m in scene.materials if m.bsdf == "metallic-roughness")
    assert metal.metallic == 1.0 and bench.smith_ratio(metal.roughness, 80.0, 80.0) < 1.0002  # see the docstring
    assert regions["lambert"].sum() > 200 and regions["metallic-roughness"].sum() > 20
    zs = _block_z(ours, theirs, regions)
    crit = _z_crit(zs)
    for name, z in zs.items():
        sel = regions[name]
        ratio = ours[0][sel].sum() / theirs[0][sel].sum()
        assert len(z) > 0 and np.abs(z).max() < crit, (name, f"max |z| {np.abs(z).max():.2f} >= {crit:.2f}",
                                                       f"ours/Mitsuba {ratio:.4f}")


def test_mitsuba_agrees_on_the_diffuse_cornell_box(device, mitsuba, tmp_path):
    """A Lambert-only scene mapped to ``diffuse`` agrees within noise."""
    bench = _bench()
    scene = _scene(bench, "cornell-box")
    assert {m.bsdf for m in scene.materials} == {"lambert"}
    mean, se, aovs, kind = _ours(scene, device)
    regions = {"lambert": _regions(aovs, kind)["lambert"]}
    zs = _block_z((mean, se), _mitsuba(bench, scene, tmp_path), regions)
    assert np.abs(zs["lambert"]).max() < _z_crit(zs), np.abs(zs["lambert"]).max()


def test_negative_control_old_wall_bsdf_is_rejected(glossy, device):
    """Our walls through the metallic-roughness dielectric (metallic 0, roughness 1),
    the old behaviour beside a glossy object, against Mitsuba's ``diffuse``."""
    bench, scene, _, theirs, regions = glossy
    old = copy.deepcopy(scene)
    for m in old.materials:
        if m.bsdf == "lambert" and not m.is_emissive:
            m.bsdf, m.metallic, m.roughness = "metallic-roughness", 0.0, 1.0
    mean, se, _, _ = _ours(old, device)
    zs = _block_z((mean, se), theirs, {"lambert": regions["lambert"]})
    z = zs["lambert"]
    assert (np.abs(z) >= _z_crit(zs)).mean() > 0.5, np.abs(z)


def test_negative_control_metal_mapping_error_is_rejected(glossy, tmp_path):
    """Mitsuba's metal given GGX alpha (roughness^2 = 0.04) as principled's roughness."""
    bench, scene, ours, _, regions = glossy
    wrong = copy.deepcopy(scene)
    for m in wrong.materials:
        if m.bsdf == "metallic-roughness":
            m.roughness = m.roughness**2
    zs = _block_z(ours, _mitsuba(bench, wrong, tmp_path), {"metallic-roughness": regions["metallic-roughness"]})
    assert np.abs(zs["metallic-roughness"]).max() >= _z_crit(zs), np.abs(zs["metallic-roughness"])
