"""The disocclusion boost (disocclusion_light_candidates; kernels/passes/di/initial.cl):
N_L raised where temporal reuse finds no history, decided from the G-buffers alone.

1. Where it applies. With a static camera and the centre filter every hit pixel finds
   its history, so the boost changes no bit of any frame; after a cut (keyframes: frame
   0 looks away from the scene, frame 1 at it) no pixel of frame 1 has a history, so the
   boost draws other candidates in every lit pixel and changes most of them.
2. Unbiasedness, by the block t-test of tests/di/test_candidate_visibility.py: 4x4
   blocks, S = 256 seeds, frame 1 of the cut (every pixel boosted, then spatial reuse
   and a mutation, visibility-aware, with candidate visibility so that a pixel's
   candidates can all miss), compared with the reference of frame 1's camera (8192 spp)
   by a t-test (df = S - 1) on luminance, Sidak-corrected over the 36 blocks at
   family-wise alpha = 0.01. N_L = 1 and a boost to 4: in the penumbra the one light
   candidate is often occluded. The same test must reject the negative control
   CLR_TEST_BOOST_ON_EMPTY, the boost decided by the candidates (a second, boosted draw
   only where the first found nothing): its expectation is I (1 + P(empty)), bright by
   up to the probability that N_L + N_B candidates all miss.
"""

import numpy as np
import pytest

import toy_scenes
from stat_tools import block_means, block_se, block_t_test
from clrestir import layout
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.scene.camera_path import CameraPath
from clrestir.settings import RenderSettings

ALPHA = 0.01
SEEDS = 256
BLOCK = 4
RES = 24
LUM = np.asarray(LUMINANCE_WEIGHTS)
BOOST = dict(initial_light_candidates=1, disocclusion_light_candidates=4, candidate_visibility=True)


def _cut_scene():
    """The shadow-edge scene; frame 0 looks up, away from everything, frame 1 on at the scene."""
    scene = toy_scenes.shadow_edge_scene()
    cam = scene.camera
    away = {"frame": 0, "target": (cam.origin[0], cam.origin[1] + 5.0, cam.origin[2] + 5.0)}
    scene.camera_path = CameraPath("keyframes", cam, keys=[away, {"frame": 1, "target": cam.target}])
    return scene


def _frames(r, settings, n):
    r.set_settings(settings)
    r.reset()
    out = []
    for _ in range(n):
        res = r.render_frame()
        assert not any(res.errors.values()), res.errors
        out.append(res.image.copy())
    return out


def test_boost_changes_nothing_where_every_pixel_has_history(device):
    base = RenderSettings(resolution=(RES, RES), pixel_filter="centre", seed=3, **BOOST)
    r = Renderer(toy_scenes.shadow_edge_scene(), base, device)
    boosted = _frames(r, base, 4)
    plain = _frames(r, base.replace(disocclusion_light_candidates=0), 4)
    for a, b in zip(boosted, plain):
        assert np.array_equal(a, b)


def test_boost_draws_more_candidates_after_a_cut(device):
    base = RenderSettings(resolution=(RES, RES), seed=3, **BOOST)
    r = Renderer(_cut_scene(), base, device)
    assert (r.gbuffer(0)["triangle"] < 0).all() and (r.gbuffer(1)["triangle"] >= 0).mean() > 0.5
    boosted = _frames(r, base, 2)
    plain = _frames(r, base.replace(disocclusion_light_candidates=0), 2)
    lit = (plain[1] @ LUM > 0) | (boosted[1] @ LUM > 0)
    assert lit.mean() > 0.5
    assert ((boosted[1] != plain[1]).any(-1)[lit]).mean() > 0.8


def _rejected(r, base, ref, ref_se, flags=0):
    r.test_flags = flags
    try:
        est = []
        for s in range(SEEDS):
            img = _frames(r, base.replace(seed=s + 1), 2)[1]
            est.append(block_means(img @ LUM, BLOCK))
    finally:
        r.test_flags = 0
    est = np.array(est)
    mean, se = est.mean(0), est.std(0, ddof=1) / np.sqrt(SEEDS)
    rejected, pmin = block_t_test(mean, se, block_means(ref, BLOCK), block_se(ref_se, BLOCK), SEEDS - 1, ALPHA)
    print(f"{rejected} of {mean.size} blocks reject, min p {pmin:.2e}")
    return rejected, pmin


def test_boost_is_unbiased_and_the_candidate_decided_boost_is_not(device):
    base = RenderSettings(resolution=(RES, RES), spatial_radius=6.0, **BOOST)
    r = Renderer(_cut_scene(), base, device)
    ref, ref_se = r.reference(8192, seed=1234, frame=1)
    ref, ref_se = ref @ LUM, ref_se @ LUM
    rejected, pmin = _rejected(r, base, ref, ref_se)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"
    rejected, pmin = _rejected(r, base, ref, ref_se, flags=layout.CONSTANTS["CLR_TEST_BOOST_ON_EMPTY"])
    assert rejected > 0, f"the candidate-decided boost should be detected (min p {pmin:.2e})"


def test_pt_refuses_the_boost():
    from clrestir.errors import ClrestirError

    RenderSettings(disocclusion_light_candidates=16).validate()
    with pytest.raises(ClrestirError, match="disocclusion-light-candidates"):
        RenderSettings(integrator="pt", disocclusion_light_candidates=16).validate()
