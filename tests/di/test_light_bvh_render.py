"""light_sampler = bvh in the renderer: the DI reference with the light-bounds BVH
estimates the same image as with the power alias table, and ReSTIR DI with it is
unbiased against the reference.

Scene: a glossy floor, a box casting shadows, 48 small one-sided emitters of random
orientation (some facing away from the floor, some double-sided), a point and a spot
light: the BVH's pmf varies strongly over the image and differs from the power pmf,
so an MIS weight or Hastings ratio that mixes the two samplers' pdfs is biased
(negative control CLR_TEST_BVH_POWER_PDF, rejected by the same tests).

Statistics: 2x2-pixel blocks of luminance (tests/di/test_restir_unbiased.py says why
blocks); the reference comparison is a z-test of the difference of two independent
means, ReSTIR's a t-test over seeds (df = S - 1), each Sidak-corrected over the
blocks at family-wise alpha = 0.01.
"""

import numpy as np
import pytest
from scipy import stats

import toy_scenes
from stat_tools import block_means, block_se, block_t_test, seed_block_stats
from clrestir import layout
from clrestir.errors import ClrestirError
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material, PunctualLight
from clrestir.settings import RenderSettings

ALPHA = 0.01
BLOCK = 2
RES = 24
SEEDS = 96
FRAMES = 4
LUM = LUMINANCE_WEIGHTS
C = layout.CONSTANTS


def many_light_scene():
    rng = np.random.default_rng(40)
    mats = [Material("floor", (0.6, 0.6, 0.6), metallic=0.0, roughness=0.3), Material("box", (0.5, 0.5, 0.5)),
            Material("lamp", (0, 0, 0), emission=(12.0, 9.0, 6.0)),
            Material("lamp2", (0, 0, 0), emission=(3.0, 6.0, 12.0), double_sided=True)]
    parts = [(*shapes.quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)), 0),
             (*shapes.box((-0.35, 0.0, -0.35), (0.35, 0.6, 0.35)), 1)]
    for i in range(48):
        c = np.array([rng.uniform(-1.8, 1.8), rng.uniform(0.8, 2.2), rng.uniform(-1.8, 1.8)])
        d = rng.normal(size=3)
        d[1] = -abs(d[1]) if i % 6 else abs(d[1])  # every 6th faces away from the floor
        d /= np.linalg.norm(d)
        a = np.cross(d, [0.3, 0.9, 0.1])
        a /= np.linalg.norm(a)
        b = np.cross(a, d)  # (a, b) spans the quad, a x b = -d: the quad's normal (b x a) is d
        s = rng.uniform(0.05, 0.2)
        parts.append((*shapes.quad(tuple(c), tuple(b * s), tuple(a * s)), 3 if i % 8 == 0 else 2))
    scene = toy_scenes.build(parts, mats, Camera((0.0, 4.0, 3.0), (0.2, 0.0, 0.0), (0.0, 1.0, 0.0), 50.0),
                             "many_light_scene")
    scene.lights = [PunctualLight("point", (1.2, 1.0, -0.8), (0.6, 0.6, 0.6)),
                    PunctualLight("spot", (-1.0, 2.0, 0.5), (4.0, 3.0, 2.0), (0.3, -1.0, -0.2), 0.3, 0.5)]
    return scene


@pytest.fixture(scope="module")
def setup(device):
    scene = many_light_scene()
    base = RenderSettings(resolution=(RES, RES), mutations=0, spatial_radius=6.0, spatial_neighbors=4,
                          temporal_visibility=False, spatial_visibility=False, mutation_visibility=False)
    r = Renderer(scene, base, device)
    assert r.data.light_count >= 96 + 2
    ref, ref_se = r.reference(8192, seed=1234)
    return r, base, ref @ LUM, ref_se @ LUM


def _reference(r, base, seed, test_flags=0, **knobs):
    r.set_settings(base.replace(**knobs))
    r.test_flags = test_flags
    try:
        m, se = r.reference(8192, seed=seed)
    finally:
        r.test_flags = 0
    return block_means(m @ LUM, BLOCK), block_se(se @ LUM, BLOCK)


def _z_rejects(a, a_se, b, b_se):
    z = (a - b) / np.sqrt(a_se**2 + b_se**2 + 1e-300)
    p = 2 * stats.norm.sf(np.abs(z))
    live = (a_se > 0) | (b_se > 0)
    n = int(np.count_nonzero(live))
    per = 1.0 - (1.0 - ALPHA) ** (1.0 / n)
    return int(np.count_nonzero(live & (p < per))), float(p[live].min())


def test_reference_bvh_matches_power(setup):
    r, base, _, _ = setup
    m_p, se_p = _reference(r, base, 11, light_sampler="power")
    m_b, se_b = _reference(r, base, 12, light_sampler="bvh")
    rejected, pmin = _z_rejects(m_b, se_b, m_p, se_p)
    assert rejected == 0, f"{rejected} blocks differ (min p {pmin:.2e})"
    # the BVH samples better here: lower standard error on most lit blocks
    lit = se_p > 0
    assert np.median(se_b[lit] / se_p[lit]) < 1.0
    # negative control: the BSDF strategy's balance weight with the power pdf
    m_w, se_w = _reference(r, base, 13, test_flags=C["CLR_TEST_BVH_POWER_PDF"], light_sampler="bvh")
    rejected, pmin = _z_rejects(m_w, se_w, m_p, se_p)
    assert rejected > 0, f"the power pdf in the BVH's MIS weight was not detected (min p {pmin:.2e})"


def _restir_rejects(r, base, ref, ref_se, test_flags=0, **knobs):
    r.test_flags = test_flags
    try:
        mean, se = seed_block_stats(r, base, SEEDS, FRAMES, BLOCK, LUM, **knobs)
    finally:
        r.test_flags = 0
    return block_t_test(mean, se, block_means(ref, BLOCK), block_se(ref_se, BLOCK), SEEDS - 1, ALPHA)


@pytest.mark.parametrize("knobs", [dict(), dict(mutations=2, mutation_independent_prob=0.5),
                                   dict(mutations=2, mutation_independent_prob=0.5, mutation_placement="on-read")],
                         ids=["reuse", "mutation", "on-read"])
def test_restir_bvh_unbiased(setup, knobs):
    r, base, ref, ref_se = setup
    rejected, pmin = _restir_rejects(r, base, ref, ref_se, light_sampler="bvh", **knobs)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_restir_bvh_power_pdf_is_rejected(setup):
    """Negative control: the initial candidates' mixture pdf and the independence
    move's p_src(x) with the power pdf while the candidates come from the BVH."""
    r, base, ref, ref_se = setup
    rejected, pmin = _restir_rejects(r, base, ref, ref_se, test_flags=C["CLR_TEST_BVH_POWER_PDF"],
                                     light_sampler="bvh", mutations=2, mutation_independent_prob=0.5)
    assert rejected > 0, f"min p {pmin:.2e}"


def test_no_device_errors_with_bvh(setup):
    r, base, _, _ = setup
    r.set_settings(base.replace(light_sampler="bvh", mutations=2, mutation_independent_prob=0.5, frames=3,
                                temporal_visibility=True, spatial_visibility=True, mutation_visibility=True))
    res = r.render()
    assert not any(res.errors.values()), res.errors
    assert np.all(np.isfinite(res.image))


def test_pt_and_path_reference_refuse_bvh(setup, device):
    r, base, _, _ = setup
    with pytest.raises(ClrestirError, match="light-sampler"):
        base.replace(integrator="pt", light_sampler="bvh").validate()
    from clrestir.integrators.path import PathReference
    pr = PathReference(many_light_scene(), base.replace(light_sampler="bvh"), device)
    with pytest.raises(ClrestirError, match="light-sampler"):
        pr.reference(4)


def test_bvh_extremes_render(device):
    """Emitters coplanar with the floor (every floor point sees them edge-on: direct
    light 0, the pmf must still be finite) and a scene of one emitter: no device
    errors, finite images; the coplanar image is exactly the seen emission with both
    samplers."""
    rng = np.random.default_rng(41)
    mats = [Material("floor", (0.6, 0.6, 0.6)), Material("lamp", (0, 0, 0), emission=(5.0, 4.0, 3.0))]
    parts = [(*shapes.quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)), 0)]
    for _ in range(200):  # small quads in the plane y = 0 facing +y, coplanar with the floor
        c = (rng.uniform(-1.9, 1.8), 0.0, rng.uniform(-1.8, 1.9))
        parts.append((*shapes.quad(c, (0.1, 0, 0), (0, 0, -0.1)), 1))
    cam = Camera((0.0, 4.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 50.0)
    flat = toy_scenes.build(parts, mats, cam, "coplanar_lights")
    one = toy_scenes.build([parts[0], (*shapes.quad((-0.2, 1.5, -0.2), (0.4, 0, 0), (0, 0, 0.4)), 1)], mats, cam,
                           "one_light")
    base = RenderSettings(resolution=(16, 16), frames=3, mutations=2, mutation_independent_prob=0.5)
    images = {}
    for scene in (flat, one):
        r = Renderer(scene, base, device)
        for ls in ("power", "bvh"):
            r.set_settings(base.replace(light_sampler=ls))
            res = r.render()
            assert not any(res.errors.values()), (scene.source, ls, res.errors)
            assert np.all(np.isfinite(res.image))
            before = dict(r.error_totals)
            m, _ = r.reference(16, seed=3)
            assert np.all(np.isfinite(m)) and r.error_totals == before, r.error_totals
            images[scene.source, ls] = res.image
    seen = Renderer(flat, base, device).aovs(2)["emission"]
    np.testing.assert_array_equal(images["coplanar_lights", "bvh"], images["coplanar_lights", "power"])
    np.testing.assert_allclose(images["coplanar_lights", "bvh"], seen, rtol=1e-6)
    assert images["one_light", "bvh"].mean() > 0
