"""Scene-level unbiasedness of ReSTIR DI against the reference estimator.

For every 2x2-pixel block, the mean over S independent seeds of ReSTIR's frame
estimates (mean of F frames of one sequence per seed) is compared with the
reference estimator's mean (independent light + BSDF MIS, many spp) by a t-test
(df = S - 1) on luminance, Šidák-corrected over blocks at family-wise α = 0.01.
Why blocks and not single pixels: a pixel's ReSTIR estimates are skewed and
heavy-tailed (rare bright samples), and at the Šidák level (~4.3 σ) a per-pixel
t-test then rejects far more often than its nominal rate; this happened with 128
seeds after an unrelated change of BVH build, at a pixel consistent with the
reference at 512 seeds. Averaging 4 neighbouring pixels restores the normal
approximation (min p ≥ 4e-3 in that case) while staying fine enough to localise a
shadow-edge bias. The scene has a hard shadow, a glossy floor and an emitter whose
support ends inside the image, so that constant MIS weights are biased there: the
negative control must be rejected (it is, at ~25 of 144 blocks).

Every test runs with both pixel filters, ReSTIR and the reference always with the
same one: ``box`` (the default; both estimate the box-filtered pixel integral, ReSTIR
through a per-frame jitter of its G-buffer, the reference by jittering each sample)
and ``centre`` (the radiance through the pixel centre). tests/di/test_pixel_filter.py
shows that the two integrals differ measurably.
"""

import numpy as np
import pytest

import toy_scenes
from stat_tools import block_means, block_se, block_t_test, seed_block_stats
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.settings import RenderSettings

ALPHA = 0.01
SEEDS = 128
BLOCK = 2  # block side in pixels (see the module docstring)
FRAMES = 4
RES = 24
LUM = LUMINANCE_WEIGHTS


@pytest.fixture(scope="module", params=["box", "centre"])
def setup(device, request):
    scene = toy_scenes.shadow_edge_scene()
    # visibility-free reuse pinned (the defaults before 2026-12-17); the default
    # visibility-aware reuse is tested in tests/test_visibility_reuse.py, with 4x4 blocks:
    # its penumbra estimates are too skewed for this module's 2x2 blocks (see there)
    base = RenderSettings(resolution=(RES, RES), mutations=0, spatial_radius=6.0, spatial_neighbors=4,
                          pixel_filter=request.param, temporal_visibility=False, spatial_visibility=False)
    r = Renderer(scene, base, device)
    ref, ref_se = r.reference(8192, seed=1234)
    return r, base, ref @ LUM, ref_se @ LUM


def _blocks(a):
    return block_means(a, BLOCK)


def _block_se(pixel_se):
    return block_se(pixel_se, BLOCK)


def _restir_stats(r, base, **knobs):
    return seed_block_stats(r, base, SEEDS, FRAMES, BLOCK, LUM, **knobs)


def _rejected_blocks(r, base, ref, ref_se, **knobs):
    mean, se = _restir_stats(r, base, **knobs)
    return block_t_test(mean, se, _blocks(ref), _block_se(ref_se), SEEDS - 1, ALPHA)


@pytest.mark.parametrize("mis", ["balance", "pairwise", "defensive-pairwise"])
def test_restir_unbiased_per_pixel(setup, mis):
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis=mis)
    assert rejected == 0, f"{mis}: {rejected} blocks reject (min p {pmin:.2e})"


def test_restir_unbiased_without_spatial_or_temporal(setup):
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", spatial_neighbors=0, temporal=False)
    assert rejected == 0, f"initial RIS alone: {rejected} blocks reject (min p {pmin:.2e})"


def test_constant_mis_is_rejected(setup):
    """Negative control: constant 1/M weights are biased where supports differ."""
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="constant")
    assert rejected > 0, f"constant MIS should be detected as biased (min p {pmin:.2e})"


def test_visibility_reuse_with_balance_is_rejected(setup):
    """Negative control: visibility reuse removes occluded samples from the inputs,
    which the visibility-free targets in the balance weights do not know. The
    visibility-free weights are pinned: with the default visibility-aware reuse
    (temporal_visibility, spatial_visibility) the weights know, and the combination is
    unbiased (tests/test_visibility_reuse.py)."""
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="balance", visibility_reuse=True,
                                      temporal_visibility=False, spatial_visibility=False)
    assert rejected > 0, f"min p {pmin:.2e}"


def _camera_path(kind, cam):
    """orbit: 2 degrees a frame about the target; dolly-in: towards the target by 15-20 %
    of the distance a frame (more than depth_threshold: the history test must compare
    the previous camera's depth of the point, restir/neighbors.h history_depth)."""
    from clrestir.scene.camera_path import CameraPath

    if kind == "orbit":
        return CameraPath("orbit", cam, degrees_per_frame=2.0, center=(0.2, 0.0, 0.0))
    o, t = np.asarray(cam.origin, float), np.asarray(cam.target, float)
    return CameraPath("dolly", cam, to=tuple(o + 0.6 * (t - o)), frames=FRAMES)


@pytest.mark.parametrize("path", ["orbit", "dolly-in"])
@pytest.mark.parametrize("pixel_filter", ["box", "centre"])
def test_restir_unbiased_under_camera_motion(device, pixel_filter, path):
    """Temporal reuse along a camera orbit and a dolly towards the scene (reprojection
    through motion vectors, which with the box filter also remove the previous frame's
    jitter): the last frame's estimate over seeds matches the reference at that frame's
    camera, and the history is accepted in most pixels."""
    scene = toy_scenes.shadow_edge_scene()
    scene.camera_path = _camera_path(path, scene.camera)
    base = RenderSettings(resolution=(RES, RES), mutations=0, spatial_radius=6.0, spatial_neighbors=4,
                          mis="pairwise", pixel_filter=pixel_filter)
    r = Renderer(scene, base, device)
    ref, ref_se = r.reference(8192, seed=77, frame=FRAMES - 1)
    ref, ref_se = ref @ LUM, ref_se @ LUM
    est = []
    for s in range(SEEDS):
        r.set_settings(base.replace(seed=s + 1))
        last = r.render(FRAMES)
        est.append(last.image @ LUM)
    est = _blocks(np.array(est))
    mean, se = est.mean(0), est.std(0, ddof=1) / np.sqrt(SEEDS)
    rejected, pmin = block_t_test(mean, se, _blocks(ref), _block_se(ref_se), SEEDS - 1, ALPHA)
    assert rejected == 0, f"min p {pmin:.2e}"
    # temporal reuse did happen under motion: without spatial reuse, confidence above 1
    # can only come from accepted history
    r.set_settings(base.replace(seed=1, spatial_neighbors=0))
    r.render(FRAMES)
    conf = r.reservoirs()["confidence"][0]
    valid = r.gbuffer(FRAMES - 1)["triangle"] >= 0
    assert np.median(conf[valid]) >= FRAMES - 0.5
