"""ReSTIR PT spatial reuse (kernels/restir/pt/reuse.h: GRIS over hybrid shifts with
pairwise MIS) is unbiased, and the deliberately wrong variants are detected.

Against the initial-sampling-only estimator (a path tracer, tests/test_restir_pt.py
checks it against exact furnace values and the DI reference): for every seed the same
frame is rendered with and without spatial reuse. Both use the same initial paths (the
same seed), so the per-seed difference d_s = reuse_s - initial_s has mean 0 exactly
when reuse is unbiased, and a smaller variance than either estimate: a paired t-test on
d per 2x2 block (df = S - 1), Šidák-corrected over blocks at family-wise ALPHA.
Scenes: the shadow-edge scene (tests/toy_scenes.py: a hard shadow, a light whose
support ends inside the image) with a diffuse and a glossy floor, direct + indirect and
indirect-only, at depth 3. Negative controls, each rejected by the same test:
  - the shift's Jacobian dropped (J = 1);
  - reconnection allowed at a near-specular y_(k-1) that the sampler would not connect
    (floor roughness 0.1 < 0.2): the shift is then not invertible;
  - constant MIS weights c_i / sum c (wrong where a shift fails: supports differ).
Temporal reuse (generalised balance heuristic of current and history, over 4 frames)
is checked the same way, alone and followed by spatial reuse, and under an orbiting
camera, where constant MIS weights are rejected (slow).
And in the white furnace (exact value known at every pixel) reuse matches it.
"""

import numpy as np
import pytest
from scipy import stats

import toy_scenes
from stat_tools import frame_average_blocks
from test_restir_pt import LUM, furnace_scene, furnace_value
from clrestir import layout
from clrestir.integrators.pt import PathRenderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings

ALPHA = 0.01
RES, BLOCK, FRAMES = 24, 2, 2
NO_JACOBIAN = layout.CONSTANTS["CLR_PT_TEST_NO_JACOBIAN"]
RC_NO_ROUGH = layout.CONSTANTS["CLR_PT_TEST_RC_NO_ROUGH"]


def floor_scene(roughness: float, checker: bool = False):
    """The shadow-edge scene's geometry with a floor of the given roughness (checker:
    tiles of 0.5 alternate between it and Lambert, so that neighbouring pixels with the
    same normal differ in whether their primary hit is reconnectible), a Lambert wall
    and a coloured box, so that indirect light is a sizeable share."""
    mats = [
        Material("floor", (0.7, 0.7, 0.7), metallic=0.0, roughness=roughness),
        Material("box", (0.8, 0.6, 0.4)),
        Material("lightA", (0, 0, 0), emission=(20.0, 20.0, 20.0)),
        Material("lightB", (0, 0, 0), emission=(30.0, 15.0, 5.0)),
        Material("tile", (0.7, 0.7, 0.7)),
    ]
    if checker:
        floor = [(*shapes.quad((-2 + 0.5 * i, 0, 2 - 0.5 * j), (0.5, 0, 0), (0, 0, -0.5)), 0 if (i + j) % 2 else 4)
                 for i in range(8) for j in range(8)]
    else:
        floor = [(*shapes.quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)), 0)]
    box = shapes.box((-0.35, 0.0, -0.35), (0.35, 0.6, 0.35))
    wall = shapes.quad((-2, 0, -2), (4, 0, 0), (0, 2.5, 0))
    light_a = shapes.quad((-0.25, 2.0, -0.25), (0.5, 0, 0), (0, 0, 0.5))
    light_b = shapes.quad((1.0, 0.3, -0.25), (0, 0.5, 0), (0, 0, 0.5))
    cam = Camera((0.0, 4.0, 3.0), (0.2, 0.0, 0.0), (0.0, 1.0, 0.0), 50.0)
    return toy_scenes.build([*floor, (*box, 1), (*wall, 1), (*light_a, 2), (*light_b, 3)], mats, cam,
                            f"floor_scene({roughness}, checker={checker})")


def _paired_rejects(r, base, seeds, flags=0, frames=FRAMES, reuse=None, weights=LUM, block=BLOCK, **knobs):
    """Blocks where reuse's mean differs from the initial-only estimator's (module
    docstring), and the smallest p-value. `reuse`: the knobs of the reuse run (default:
    base's spatial reuse, no temporal); the initial-only run has neither. The frames of
    one seed are averaged (each frame draws new initial paths). `weights`: the RGB
    projection tested (luminance), or a (3, m) matrix of m projections, all tested;
    `block`: the tile size of the t-tests."""
    r.integrator.test_flags = flags
    reuse = reuse or dict(spatial_neighbors=base.spatial_neighbors, temporal=False)
    d = []
    try:
        for s in range(seeds):
            acc = []
            for run in (reuse, dict(spatial_neighbors=0, temporal=False)):
                acc.append(frame_average_blocks(r, base.replace(seed=s + 1, **run, **knobs), frames, block, weights))
            d.append(acc[0] - acc[1])
    finally:
        r.integrator.test_flags = 0
    d = np.array(d)
    t = d.mean(0) / np.maximum(d.std(0, ddof=1) / np.sqrt(seeds), 1e-30)
    p = 2 * stats.t.sf(np.abs(t), df=seeds - 1)
    p = np.where(np.abs(d).max(0) > 0, p, 1.0)  # blocks where reuse changed nothing
    return int((p < 1 - (1 - ALPHA) ** (1 / p.size)).sum()), float(p.min())


def _renderer(device, roughness, checker=False, **knobs):
    base = RenderSettings(integrator="pt", resolution=(RES, RES), spatial_neighbors=4, spatial_radius=12.0, mutations=0,
                          temporal=False, max_depth=3, **knobs)
    return PathRenderer(floor_scene(roughness, checker), base, device), base


@pytest.fixture(scope="module", params=[1.0, 0.3], ids=["diffuse", "glossy"])
def scene(device, request):
    return _renderer(device, request.param)


SEEDS = 192  # unbiasedness
CONTROL_SEEDS = 384  # negative controls: the biases are small at this size


@pytest.mark.parametrize("indirect_only", [False, True], ids=["all", "indirect"])
def test_spatial_reuse_unbiased(scene, indirect_only):
    r, base = scene
    rejected, pmin = _paired_rejects(r, base, SEEDS, indirect_only=indirect_only)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


@pytest.mark.parametrize("spatial", [0, 4], ids=["temporal", "temporal+spatial"])
def test_temporal_reuse_unbiased(scene, spatial):
    """Frames 0..3 of a sequence (temporal reuse from frame 1, the history capped at 20x
    the current confidence), averaged, against the same frames' initial paths."""
    r, base = scene
    rejected, pmin = _paired_rejects(r, base, SEEDS // 2, frames=4, indirect_only=True,
                                     reuse=dict(spatial_neighbors=spatial, temporal=True))
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"
    # the history was combined: without spatial reuse, confidence > 1 comes only from it
    r.set_settings(base.replace(seed=1, spatial_neighbors=0, temporal=True, indirect_only=True))
    r.render(4)
    conf = r.reservoirs()["confidence"]
    assert np.median(conf[r.gbuffer(3)["triangle"] >= 0]) >= 3.5, np.median(conf)


@pytest.mark.parametrize("roughness", [1.0, pytest.param(0.3, marks=pytest.mark.slow)], ids=["diffuse", "glossy"])
def test_spatial_reuse_rejects_dropped_jacobian(device, roughness):
    r, base = _renderer(device, roughness)
    rejected, pmin = _paired_rejects(r, base, CONTROL_SEEDS, flags=NO_JACOBIAN, indirect_only=True)
    assert rejected > 0, f"J = 1 not detected (min p {pmin:.2e})"


def test_spatial_reuse_rejects_constant_mis(scene):
    r, base = scene
    rejected, pmin = _paired_rejects(r, base, SEEDS, mis="constant")
    assert rejected > 0, f"constant MIS not detected (min p {pmin:.2e})"


@pytest.mark.slow
def test_spatial_reuse_rejects_reconnection_at_near_specular(device):
    """Checker floor: Lambert tiles and tiles of roughness 0.1 (near-specular: below the
    0.2 threshold). The shift must refuse to reconnect from a near-specular y_1."""
    r, base = _renderer(device, 0.1, checker=True)
    rejected, pmin = _paired_rejects(r, base, SEEDS, indirect_only=True)
    assert rejected == 0, f"the correct shift on this scene: {rejected} blocks reject (min p {pmin:.2e})"
    # the bias lives only on tile pairs where a Lambert pixel's k = 2 sample reaches a
    # near-specular neighbour, whose BSDF is small off the mirror direction: 2x the seeds
    rejected, pmin = _paired_rejects(r, base, 2 * CONTROL_SEEDS, flags=RC_NO_ROUGH, indirect_only=True)
    assert rejected > 0, f"reconnection at a near-specular vertex not detected (min p {pmin:.2e})"


@pytest.mark.parametrize("depth", [3, 4])
def test_spatial_reuse_in_the_furnace(device, depth):
    """Every pixel's exact value is known: per-pixel t-tests of reuse's mean."""
    base = RenderSettings(integrator="pt", resolution=(8, 8), spatial_neighbors=4, spatial_radius=3.0, mutations=0, temporal=False,
                          max_depth=depth, indirect_only=True)
    r = PathRenderer(furnace_scene(), base, device)
    seeds = 96
    est = []
    for s in range(seeds):
        r.set_settings(base.replace(seed=s + 1))
        r.reset()
        res = r.render_frame()
        assert not any(res.errors.values()), res.errors
        est.append(res.image @ LUM)
    est = np.array(est)
    t = (est.mean(0) - furnace_value(depth, True)) / (est.std(0, ddof=1) / np.sqrt(seeds))
    p = 2 * stats.t.sf(np.abs(t), df=seeds - 1)
    assert (p < 1 - (1 - ALPHA) ** (1 / p.size)).sum() == 0, f"min p {p.min():.2e}, mean {est.mean():.4f}"
    assert r.reservoirs()["confidence"].mean() > 2  # reuse did combine neighbours


@pytest.fixture(scope="module")
def orbit(device):
    """The glossy floor scene under an orbiting camera: the history's primary hits move,
    so temporal shifts have Jacobians != 1 and supports that differ."""
    from clrestir.scene.camera_path import CameraPath

    r, base = _renderer(device, 0.3)
    r.scene.camera_path = CameraPath("orbit", r.scene.camera, degrees_per_frame=3.0, center=(0.2, 0.0, 0.0))
    return r, base


@pytest.fixture(scope="module")
def dolly_in(device):
    """The glossy floor scene, the camera moving towards its target by 15 % of the
    distance a frame: more than depth_threshold, so the history test must compare the
    depth at which the previous camera saw the point (restir/neighbors.h history_depth)."""
    from clrestir.scene.camera_path import CameraPath

    r, base = _renderer(device, 0.3)
    cam = r.scene.camera
    o, t = np.asarray(cam.origin, float), np.asarray(cam.target, float)
    r.scene.camera_path = CameraPath("dolly", cam, to=tuple(o + 0.6 * (t - o)), frames=4)
    return r, base


TEMPORAL_ONLY = dict(spatial_neighbors=0, temporal=True)


@pytest.mark.parametrize("path", ["orbit", "dolly_in"])
def test_temporal_reuse_unbiased_under_camera_motion(request, path):
    r, base = request.getfixturevalue(path)
    rejected, pmin = _paired_rejects(r, base, SEEDS, frames=4, indirect_only=True, reuse=TEMPORAL_ONLY)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"
    # the history was accepted: without spatial reuse only history raises confidence above 1
    r.integrator.test_flags = 0
    r.set_settings(base.replace(seed=1, **TEMPORAL_ONLY))
    r.render(4)
    conf = r.reservoirs()["confidence"]
    valid = r.gbuffer(3)["triangle"] >= 0
    assert np.median(conf.reshape(valid.shape)[valid]) >= 3.5


@pytest.mark.slow
def test_temporal_reuse_under_motion_rejects_constant_mis(orbit):
    """Negative control for temporal reuse: constant weights, wrong where the history's
    shift fails. (Dropping the Jacobian is not detected here at 384 seeds: with 3 degrees
    per frame the temporal Jacobians stay near 1; the spatial test rejects it.)"""
    r, base = orbit
    rejected, pmin = _paired_rejects(r, base, CONTROL_SEEDS, frames=4, indirect_only=True, reuse=TEMPORAL_ONLY,
                                     mis="constant")
    assert rejected > 0, f"constant MIS not detected (min p {pmin:.2e})"
