"""Visibility-aware reuse (temporal_visibility, spatial_visibility; kernels/restir/di/gris.h)
against the reference estimator, by the block t-test of tests/test_restir_unbiased.py.

For every 4x4-pixel block the mean over S = 256 independent seeds of ReSTIR's
frame-averaged estimate (4 frames) is compared with the reference (independent light +
BSDF MIS, 8192 spp) by a t-test (df = S - 1) on luminance, Šidák-corrected over the
36 blocks at family-wise α = 0.01 (per block α = 2.8e-4, |t| > 3.7). The detectable
effect is t_crit standard errors of a block's mean: ``test_detectable_effect``
measures it (median over lit blocks 1.9 %, 90th percentile 2.8 % of the block's
value here).
Why 4x4 blocks and 256 seeds where test_restir_unbiased.py uses 2x2 and 128: with
visibility in the targets a penumbra pixel's weight sits on its few visible samples,
so its estimates are more skewed; one 2x2 block beside the hard shadow then sits at
t = -4.2 with 128 seeds (Šidák level 4.0), though the visibility-free estimator shows
the same deficit there (-7 % at 512 seeds, -4.7 % at 2048 seeds, t = -2.75: a
deficit that shrinks as rare bright samples appear, i.e. skew of the sample mean, not
a bias). 16-pixel blocks restore the normal approximation (min p 0.03 at 256 seeds)
and every biased variant below is still rejected at 1 to 12 of the 36 blocks.

The scene (tests/toy_scenes.shadow_edge_scene) has a hard shadow from a small light
and a one-sided emitter whose support ends inside the image: where visibility differs
between neighbouring pixels, a combine whose MIS weights ignore the visibility of
samples its inputs dropped loses mass there. So the same test must reject
  * the biased fast variant, visibility_reuse with visibility-free weights;
  * the negative control CLR_TEST_VIS_TARGET_ONLY: V in the receiver's target but not
    in the MIS weights;
  * visibility-aware reuse followed by a mutation chain without visibility (it leaks
    samples out of the visibility-restricted support);
and must accept the visibility-aware combinations that clrestir.knobs.bias_status
calls unbiased.
"""

import numpy as np
import pytest
from scipy import stats

import toy_scenes
from stat_tools import block_means, block_se, seed_block_stats, sidak
from clrestir import knobs, layout
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.settings import RenderSettings

ALPHA = 0.01
SEEDS = 256
BLOCK = 4
FRAMES = 4
RES = 24
LUM = np.asarray(LUMINANCE_WEIGHTS)

# stated explicitly: the base settings below take every other knob from the defaults
VIS = dict(temporal_visibility=True, spatial_visibility=True, visibility_reuse=False)


@pytest.fixture(scope="module")
def setup(device):
    scene = toy_scenes.shadow_edge_scene()
    base = RenderSettings(resolution=(RES, RES), mutations=0, spatial_radius=6.0, spatial_neighbors=4,
                          temporal_visibility=False, spatial_visibility=False, visibility_reuse=False)
    r = Renderer(scene, base, device)
    ref, ref_se = r.reference(8192, seed=1234)
    yield r, base, ref @ LUM, ref_se @ LUM
    r.test_flags = 0


def _t(r, base, ref, ref_se, flags=0, **kn):
    r.test_flags = flags
    try:
        mean, se = seed_block_stats(r, base, SEEDS, FRAMES, BLOCK, LUM, **kn)
    finally:
        r.test_flags = 0
    ref_b, ref_bse = block_means(ref, BLOCK), block_se(ref_se, BLOCK)
    tot_se = np.sqrt(se**2 + ref_bse**2 + 1e-30)
    t = (mean - ref_b) / tot_se
    p = 2 * stats.t.sf(np.abs(t), df=SEEDS - 1)
    return p, tot_se, ref_b


def _rejected(r, base, ref, ref_se, flags=0, **kn):
    p, _, _ = _t(r, base, ref, ref_se, flags, **kn)
    return int((p < sidak(ALPHA, p.size)).sum()), float(p.min())


DEFAULTS = RenderSettings()
UNBIASED = {
    # the shipped defaults' reuse and mutation knobs (mis, visibility, mutations)
    "defaults": {k: getattr(DEFAULTS, k) for k in ("mis", "visibility_reuse", "temporal_visibility",
                                                  "spatial_visibility", "mutations", "mutation_visibility",
                                                  "mutation_placement", "initial_light_candidates")},
    "pairwise": dict(mis="pairwise", **VIS),
    "defensive-pairwise": dict(mis="defensive-pairwise", **VIS),
    "balance": dict(mis="balance", **VIS),
    "pairwise+visibility-reuse+mutations": dict(VIS, mis="pairwise", visibility_reuse=True, mutations=1,
                                                 mutation_visibility=True),
    "spatial-only": dict(mis="pairwise", temporal=False, spatial_visibility=True),
}


@pytest.mark.parametrize("name", list(UNBIASED))
def test_visibility_aware_reuse_is_unbiased(setup, name):
    r, base, ref, ref_se = setup
    kn = UNBIASED[name]
    assert knobs.bias_status(base.replace(**kn)) is None
    rejected, pmin = _rejected(r, base, ref, ref_se, **kn)
    assert rejected == 0, f"{name}: {rejected} blocks reject (min p {pmin:.2e})"


BIASED = {
    # the fast variant: initial picks dropped when occluded, weights without V
    "visibility-reuse": dict(mis="pairwise", visibility_reuse=True, temporal_visibility=False,
                             spatial_visibility=False),
    # history re-validated, but spatial reuse weights the restricted reservoirs without V
    "temporal-visibility-only": dict(mis="pairwise", temporal_visibility=True, spatial_visibility=False),
    # V-restricted reservoirs, then a chain on p-hat alone
    # (independence moves leave the visible region most often: the leak is largest)
    "vis+mutation-without-visibility": dict(mis="pairwise", mutations=2, mutation_visibility=False,
                                            mutation_independent_prob=1.0, **VIS),
}


@pytest.mark.parametrize("name", list(BIASED))
def test_biased_variants_are_rejected(setup, name):
    r, base, ref, ref_se = setup
    kn = BIASED[name]
    assert knobs.bias_status(base.replace(**kn)) is not None
    rejected, pmin = _rejected(r, base, ref, ref_se, **kn)
    assert rejected > 0, f"{name} should be detected as biased (min p {pmin:.2e})"


def test_visibility_in_target_but_not_in_mis_weights_is_rejected(setup):
    """Negative control: the receiver's target includes V (occluded reused samples get
    weight 0) but the MIS weights use visibility-free neighbour targets."""
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected(r, base, ref, ref_se, flags=layout.CONSTANTS["CLR_TEST_VIS_TARGET_ONLY"],
                               mis="pairwise", **VIS)
    assert rejected > 0, f"min p {pmin:.2e}"


def test_detectable_effect(setup):
    """The test's power, measured: the smallest bias a block rejects is t_crit standard
    errors; over the lit blocks its median must be a small fraction of the value (a
    test that could only see 50 % errors would prove little)."""
    r, base, ref, ref_se = setup
    p, tot_se, ref_b = _t(r, base, ref, ref_se, mis="pairwise", **VIS)
    t_crit = stats.t.isf(sidak(ALPHA, p.size) / 2, df=SEEDS - 1)
    lit = ref_b > 10 * block_se(ref_se, BLOCK)
    rel = t_crit * tot_se[lit] / ref_b[lit]
    print(f"t_crit {t_crit:.2f}; detectable relative bias per block: median {np.median(rel):.3f}, "
          f"90th percentile {np.quantile(rel, 0.9):.3f}")
    assert lit.sum() > p.size // 2
    assert np.median(rel) < 0.1
