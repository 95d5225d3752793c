"""Candidate visibility (candidate_visibility; kernels/passes/di/initial.cl): a shadow ray
per initial candidate, resampled with target p-hat V.

1. Unbiasedness, by the block t-test of tests/di/test_visibility_reuse.py (same scene,
   blocks, seeds and reasoning for 4x4 blocks and 256 seeds): for every 4x4-pixel block
   the mean over S = 256 seeds of ReSTIR's frame-averaged estimate (4 frames) is
   compared with the reference (independent light + BSDF MIS, 8192 spp) by a t-test
   (df = S - 1) on luminance, Sidak-corrected over the 36 blocks at family-wise
   alpha = 0.01. The scene (toy_scenes.shadow_edge_scene) has a hard shadow, where the
   visible set differs between neighbouring pixels. The same test must reject
     * candidate visibility with temporal and spatial visibility off (the canonical's
       support shrinks to supp p-hat V, the reuse's MIS weights assume supp p-hat:
       clrestir.knobs.bias_status calls it biased);
     * the negative control CLR_TEST_CANDVIS_SUM_WITHOUT_V: occluded candidates keep
       their p-hat / (M p_mix) in sum(w) (W with p-hat instead of p-hat V).
2. Black initial picks on an occluded toy scene (a large light behind slats), initial
   pass only, centre pixel filter (one fixed shading point per pixel), no BSDF
   candidates (N_L i.i.d. light candidates). With candidate visibility a pixel's pick
   is black exactly when none of its N_L candidates has p-hat V > 0, so with q the
   probability that one light candidate does, P(black | N_L) = (1 - q)^N_L. With
   N_L = 1 and no candidate visibility the pixel is black exactly when its one
   candidate is (probability 1 - q), so the product of N_L independent N_L = 1
   indicators is an unbiased estimate of (1 - q)^N_L: the test compares the two black
   fractions by a two-sample z-test (alpha = 0.01). The same test must reject
   the N_L-candidate black fraction without candidate visibility (a pick chosen by
   p-hat alone is occluded with probability ~ the occluded share of p-hat, far above
   (1 - q)^N_L). And with the same seed the candidates are the same, so every pixel
   black with candidate visibility must be black without it.
"""

import numpy as np

import toy_scenes
from stat_tools import block_means, block_se, block_t_test, seed_block_stats, z_test
from clrestir import knobs, layout
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings
from test_visibility_reuse import setup  # noqa: F401  (the same module fixture: scene, base settings, reference)

ALPHA = 0.01
SEEDS = 256
BLOCK = 4
FRAMES = 4
LUM = np.asarray(LUMINANCE_WEIGHTS)
DEFAULTS = RenderSettings()
# the shipped defaults' reuse and mutation knobs, with candidate visibility on
DEFAULT_REUSE = {k: getattr(DEFAULTS, k) for k in ("mis", "visibility_reuse", "temporal_visibility",
                                                  "spatial_visibility", "mutations", "mutation_visibility",
                                                  "mutation_placement", "initial_light_candidates")}
CV = dict(DEFAULT_REUSE, candidate_visibility=True)


def _rejected(setup, flags=0, **kn):
    r, base, ref, ref_se = setup
    r.test_flags = flags
    try:
        mean, se = seed_block_stats(r, base, SEEDS, FRAMES, BLOCK, LUM, **kn)
    finally:
        r.test_flags = 0
    rejected, pmin = block_t_test(mean, se, block_means(ref, BLOCK), block_se(ref_se, BLOCK), SEEDS - 1, ALPHA)
    print(f"{rejected} of {mean.size} blocks reject, min p {pmin:.2e}")
    return rejected, pmin


def test_candidate_visibility_with_visibility_aware_reuse_is_unbiased(setup):
    assert knobs.bias_status(setup[1].replace(**CV)) is None
    rejected, pmin = _rejected(setup, **CV)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_candidate_visibility_without_reuse_visibility_is_rejected(setup):
    kn = dict(CV, temporal_visibility=False, spatial_visibility=False, mutations=0)
    assert "BIASED" in knobs.BY_NAME["candidate_visibility"].help
    assert knobs.bias_status(setup[1].replace(**kn)) is not None
    rejected, pmin = _rejected(setup, **kn)
    assert rejected > 0, f"should be detected as biased (min p {pmin:.2e})"


def test_weight_sum_without_visibility_is_rejected(setup):
    rejected, pmin = _rejected(setup, flags=layout.CONSTANTS["CLR_TEST_CANDVIS_SUM_WITHOUT_V"], **CV)
    assert rejected > 0, f"min p {pmin:.2e}"


# --- black initial picks ---------------------------------------------------------

N_L = 8
BLACK_SEEDS = 48
BLACK_RES = 32


def slat_scene():
    """A floor lit by a 2 x 2 ceiling light through slats (0.22 wide, 0.08 gaps) half
    way up, seen from below the slats: most of the light is hidden from most floor
    points, and what is visible varies along z."""
    mats = [Material("floor", (0.6, 0.6, 0.6)), Material("slat", (0.5, 0.5, 0.5)),
            Material("light", (0, 0, 0), emission=(5.0, 5.0, 5.0))]
    parts = [(*shapes.quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)), 0),
             (*shapes.quad((-1, 2, -1), (2, 0, 0), (0, 0, 2)), 2)]
    for z in np.arange(-1.6, 1.6, 0.3):
        parts.append((*shapes.box((-2.0, 1.0, z), (2.0, 1.05, z + 0.22)), 1))
    cam = Camera((0.0, 0.6, 2.5), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 60.0)
    return toy_scenes.build(parts, mats, cam, "slat_scene")


def _black(r, base, seed, **kn):
    """Pixels whose initial pick has p-hat V = 0: the frame (initial pass only) is 0."""
    r.set_settings(base.replace(seed=seed, **kn))
    r.reset()
    res = r.render_frame()
    assert not any(res.errors.values()), res.errors
    return (res.image @ LUM) == 0.0


def test_candidate_visibility_black_picks_follow_the_all_occluded_probability(device):
    base = RenderSettings(resolution=(BLACK_RES, BLACK_RES), temporal=False, spatial_neighbors=0, mutations=0,
                          initial_bsdf_candidates=0, pixel_filter="centre", temporal_visibility=False,
                          spatial_visibility=False, mutation_visibility=False, visibility_reuse=False)
    r = Renderer(slat_scene(), base, device)
    ref, ref_se = r.reference(256, seed=99)
    lit = (ref @ LUM) > 5 * (ref_se @ LUM)  # floor points that see some of the light
    assert lit.mean() > 0.3
    cv = np.array([_black(r, base, s + 1, initial_light_candidates=N_L, candidate_visibility=True)
                   for s in range(BLACK_SEEDS)])
    plain = np.array([_black(r, base, s + 1, initial_light_candidates=N_L) for s in range(BLACK_SEEDS)])
    one = np.array([_black(r, base, 1000 + s, initial_light_candidates=1) for s in range(BLACK_SEEDS * N_L)])
    # same seed, same candidates: black with candidate visibility implies black without
    assert not (cv & ~plain).any()
    # per seed (independent across seeds): the lit pixels' black fraction
    a = cv[:, lit].mean(1)
    b = one.reshape(BLACK_SEEDS, N_L, *lit.shape).all(1)[:, lit].mean(1)  # product of N_L indicators
    c = plain[:, lit].mean(1)
    se_ab = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    se_cb = np.sqrt(c.var(ddof=1) / c.size + b.var(ddof=1) / b.size)
    z_ab, p_ab = z_test(a.mean(), se_ab, b.mean())
    z_cb, p_cb = z_test(c.mean(), se_cb, b.mean())
    print(f"black initial picks over lit pixels: candidate visibility {a.mean():.4f}, predicted (1-q)^{N_L} "
          f"{b.mean():.4f} (z {z_ab:.2f}), without {c.mean():.4f} (z {z_cb:.2f}); 1-q {one[:, lit].mean():.3f}")
    assert p_ab > ALPHA, f"candidate visibility's black fraction is not (1-q)^N_L (z {z_ab:.2f})"
    assert p_cb < ALPHA and c.mean() > b.mean(), "the control (no candidate visibility) must be rejected"
    assert 0.05 < one[:, lit].mean() < 0.95  # the scene is occluded but not hopeless: the test has power
