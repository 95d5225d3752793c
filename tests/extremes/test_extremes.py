"""The extremes matrix (tests/extremes_table.py) and the kernels' numerical guards.

Every case renders the full pipeline and checks: no NaN, Inf or negative pixel; every
device anomaly counter 0 (the inputs are all valid); and the exact relation of the
case (module docstring of extremes_table). The guard tests write garbage into the
reservoir buffers between frames and check the drop counters. Summary table:
``python -m tests.extremes_table`` (``--all`` for the slow cases).
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

import extremes_table as E
from clrestir import layout
from clrestir.pipeline import Renderer
from clrestir.scene.model import Camera, Material, Scene


def _param(case):
    marks = []
    if case.slow:
        marks.append(pytest.mark.slow)
    return pytest.param(case, id=case.name.replace(" ", "_"), marks=marks)


@pytest.mark.parametrize("case", [_param(c) for c in E.CASES])
def test_extremes_case(device, case):
    out = E.run_case(case, device)
    assert out.finite_nonneg, f"{case.name}: NaN, Inf or negative pixel (max {out.max_pixel})"
    ok, bad = E.errors_explained(out)
    assert ok, f"{case.name}: unexplained device anomaly counts {bad}"
    if case.relation:
        assert out.relation_ok, f"{case.name}: {out.relation_detail}"
    if out.mean_ok is not None:
        assert out.mean_ok, f"{case.name}: {out.mean_detail}"
    if not case.warns:
        assert not [w for w in out.warnings if "emitter" in w], out.warnings


def test_extremes_reference_negative_control(device):
    """The reference t-test rejects a 3 % bias at the same seeds and alpha (it has power)."""
    case = next(c for c in E.CASES if c.name == "roughness 0.5 metallic 0")
    ok, detail, _ = E.reference_test(E.build_scene(**case.scene), E.settings_for(case), device,
                                     scale_reference=1.03)
    assert not ok, f"a 3 % biased reference passed: {detail}"


def test_extremes_mean_negative_control(device):
    """The mean test rejects a 10 % bias (a reference scaled by 1.1) at the same seeds and
    level, and its detectable bias is below that: it has power against errors that
    keep the image linear in the emission."""
    case = next(c for c in E.CASES if c.name == "mis balance")
    scene, st = E.build_scene(**case.scene), E.settings_for(case)
    ok, detail, mde = E.mean_test(scene, st, device, scale_reference=1.1)
    assert not ok, f"a 10 % biased reference passed: {detail}"
    assert mde < 0.1, detail


def _reference_image_mean(scene, st, device, spp=4096, recentre=True):
    """Image mean of the reference estimator and its standard error (pixels independent)."""
    m, se = Renderer(scene, st, device, recentre=recentre).reference(spp, seed=5)
    return float(m.mean()), float(np.sqrt(np.sum(se.mean(axis=2) ** 2)) / (m.shape[0] * m.shape[1]))


def test_translation_keeps_reference_mean(device):
    """The reference estimator's image mean is the same with the scene and camera moved
    by 1e5 (geometry exactly representable): two-sample z-test of the image means at
    alpha = 0.01, with the Renderer's default render space, which moves the scene back
    near the origin exactly (pipeline.render_origin). Negative controls: the same test
    rejects a 2 % dimmer light, and rejects the 1e5 scene rendered in world space
    (recentre=False), where float32 spacing 2^-7 moves triangle edges, hence the
    coverage of edge pixels (measured: +0.13 %, z = 6, 40 % of it in one pixel beside
    the occluder)."""
    from scipy import stats

    case = next(c for c in E.CASES if c.name == "translated 1e5")
    st = E.settings_for(case)
    far = E.build_scene(**case.scene)
    a, sa = _reference_image_mean(far, st, device)
    b, sb = _reference_image_mean(E.build_scene(), st, device)
    d, _ = _reference_image_mean(E.build_scene(radiance=5.0 * 0.98), st, device)
    w, sw = _reference_image_mean(far, st, device, recentre=False)
    zc = stats.norm.isf(0.01 / 2)
    assert abs(d - b) / np.hypot(sb, sb) > zc  # the dimmer light is rejected
    assert abs(w - b) / np.hypot(sw, sb) > zc, (w, b, sw, sb)  # world space at 1e5 is rejected
    assert abs(a - b) / np.hypot(sa, sb) < zc, (a, b, sa, sb)


def test_render_origin_moves_far_scenes_exactly(device):
    """The render-space move is exact and happens only far from the origin: the 1e5 scene
    reaches the device with exactly the untranslated scene's positions and camera; a
    scene near the origin (every shipped scene's position) is not moved; G-buffer
    positions come back in world space."""
    from clrestir.pipeline import render_origin

    case = next(c for c in E.CASES if c.name == "translated 1e5")
    st = E.settings_for(case)
    far, near = E.build_scene(**case.scene), E.build_scene()
    assert not render_origin(near).any()
    rf, rn = Renderer(far, st, device), Renderer(near, st, device)
    assert np.array_equal(rf.scene.positions, near.positions)
    assert rf.scene.camera_at(0) == near.camera_at(0)
    assert np.array_equal(rf.world_origin, [1e5, 1e5, 1e5])
    gf, gn = rf.gbuffer(), rn.gbuffer()
    hit = gn["triangle"] >= 0
    assert hit.any() and np.array_equal(gf["triangle"], gn["triangle"])
    assert np.allclose(gf["position"][hit, :3], gn["position"][hit, :3] + 1e5, atol=2.0**-7)


def test_extremes_linear_negative_control(device):
    """The linearity check fails when the two renders really differ (seed change)."""
    case = next(c for c in E.CASES if c.name == "radiance 10000")
    scene = E.build_scene(**case.scene)
    st = E.settings_for(case)
    _, a, _ = E.render(scene, st, device)
    _, b, _ = E.render(scene, st.replace(seed=8), device)
    tol = E.LINEAR_RTOL * np.abs(b.image) + 1e-6 * b.image.max()
    assert np.any(np.abs(a.image - b.image) > tol)


# ----------------------------------------------------------------------------- guards
def _renderer(device, frames=3, **st):
    # centre filter: with a static camera every pixel's history is then its own pixel
    st = dict(dict(resolution=(12, 12), frames=frames, seed=3, mutations=0, spatial_radius=3.0,
                   pixel_filter="centre"), **st)
    r = Renderer(E.build_scene(), E.RenderSettings(**st), device)
    r.render(frames)
    return r


def test_guard_reservoir_garbage_dropped_and_counted(device):
    r = _renderer(device)
    # pixels with a primary hit (from a second renderer: gbuffer() restarts the sequence)
    probe = Renderer(r.scene, r.settings, device)
    valid = np.nonzero(probe.gbuffer(0)["triangle"].reshape(-1) >= 0)[0]
    assert len(valid) > 20
    # the next frame's temporal pass reads final[(frame - 1) % 2] at the same pixel
    # (static camera), exactly once per valid pixel
    buf = r.final[(r.frame - 1) % 2]
    res = layout.RESERVOIR.zeros(r.pixels)
    cl.enqueue_copy(r.device.queue, res, buf)
    rng = np.random.default_rng(5)
    pick = rng.permutation(valid)
    nan_px, inf_px, neg_px, negc_px = pick[:7], pick[7:11], pick[11:20], pick[20:23]
    res["ucw"][nan_px] = np.nan
    res["weight_sum"][inf_px] = np.inf
    res["ucw"][neg_px] = -1.0
    res["confidence"][negc_px] = -3.0
    cl.enqueue_copy(r.device.queue, buf, res)
    out = r.render_frame()
    assert out.errors["NAN_DROP"] == len(nan_px) + len(inf_px), out.errors
    assert out.errors["NEGATIVE_DROP"] == len(neg_px) + len(negc_px), out.errors
    assert out.errors["NAN_RADIANCE"] == 0
    assert np.all(np.isfinite(out.image)) and np.all(out.image >= 0) and out.image.max() > 0
    # control: the following frame reads clean history again
    assert r.render_frame().errors["NAN_DROP"] == 0


def test_guard_ucw_zero_when_target_or_weight_sum_zero(device):
    r = _renderer(device, frames=3)
    res = r.reservoirs().reshape(-1)
    live = res["ucw"] > 0
    assert live.sum() > 20
    assert np.all(res["target"][live] > 0) and np.all(res["weight_sum"][live] > 0)
    assert np.all(res["light"][live] >= 0)
    assert np.all(res["ucw"][res["target"] == 0] == 0)
    # lights facing away: every target is 0, so every W must be 0 and the pick empty
    r2 = Renderer(E.build_scene(light_facing="up"), r.settings, device)
    r2.render(3)
    res2 = r2.reservoirs().reshape(-1)
    assert np.all(res2["ucw"] == 0) and np.all(res2["light"] == -1)


def test_guard_pdf_clamped_light_touching_surface(device):
    """A vertical light standing on the floor: d^2 -> 0 and cos -> 0 along the contact
    line; the pdf conversions must stay finite (no NaN drops, no NaN radiance)."""
    from clrestir.scene import shapes

    fp, fi, _ = shapes.make("quad", {"corner": [-1, 0, -1], "edge_u": [0, 0, 2], "edge_v": [2, 0, 0]}, "t")
    lp, li, _ = shapes.make("quad", {"corner": [-0.5, 0, 0], "edge_u": [1, 0, 0], "edge_v": [0, 0.5, 0]}, "t")
    scene = Scene(np.concatenate([fp, lp]), np.concatenate([fi, li + 4]).astype(np.int32),
                  np.array([0, 0, 1, 1], np.int32),
                  [Material("floor", roughness=0.3), Material("light", (0, 0, 0), 0, 1, (10, 10, 10))],
                  camera=Camera((0.0, 0.6, 1.6), (0.0, 0.0, 0.0), (0, 1, 0), 60.0))
    for mut in (0, 1):
        r = Renderer(scene, E.RenderSettings(resolution=(16, 16), frames=4, seed=1, mutations=mut), device)
        img = r.render(4).image
        assert np.all(np.isfinite(img)) and img.min() >= 0 and img.max() > 0
        assert all(v == 0 for v in r.error_totals.values()), r.error_totals
        mean, se = r.reference(64)
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(se))


def _leaning_normal_scene(light_y: float) -> Scene:
    """Floor facing +y whose shading normals lean towards +x; a light at x = 2 whose
    height is light_y, facing -x. With light_y < 0 the light is behind the geometric
    surface but inside the shading normal's hemisphere."""
    pos = np.array([[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1],
                    [2, light_y - 0.25, -0.5], [2, light_y - 0.25, 0.5], [2, light_y, 0.5], [2, light_y, -0.5]],
                   np.float32)
    idx = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]], np.int32)
    n = np.zeros_like(pos)
    lean = np.array([1.0, 0.05, 0.0]) / np.linalg.norm([1.0, 0.05, 0.0])
    n[:4] = lean
    n[4:] = (-1, 0, 0)
    cross = np.cross(pos[5] - pos[4], pos[6] - pos[4])
    assert cross[0] < 0  # the light faces -x, towards the floor
    return Scene(pos, idx, np.array([0, 0, 1, 1], np.int32),
                 [Material("floor", roughness=1.0), Material("light", (0, 0, 0), 0, 1, (50, 50, 50))],
                 normals=n, camera=Camera((0, 3, 0), (0, 0, 0), (0, 0, -1), 30.0))


@pytest.mark.parametrize("mutations", [0, 1])
def test_guard_light_tested_against_geometric_normal(device, mutations):
    st = E.RenderSettings(resolution=(12, 12), frames=4, seed=2, mutations=mutations)
    behind = Renderer(_leaning_normal_scene(-0.1), st, device)
    img = behind.render(4).image
    assert np.all(img == 0.0), f"light behind the geometric surface leaked: max {img.max()}"
    mean, _ = behind.reference(64)
    assert np.all(mean == 0.0), "the reference estimator leaks light through the geometric surface"
    # control: the same light just above the surface does light it
    front = Renderer(_leaning_normal_scene(0.3), st, device)
    assert front.render(4).image.max() > 0


def test_guard_float32_fields_no_overflow_at_1e8_and_large_confidence(device):
    # centre filter: a static camera's history chain stays on one pixel, so confidence grows
    st = E.RenderSettings(resolution=(12, 12), frames=24, seed=4, mutations=0, temporal_cap=1e6,
                          spatial_radius=3.0, pixel_filter="centre")
    r = Renderer(E.build_scene(radiance=5e8), st, device)
    img = r.render(24).image
    res = r.reservoirs().reshape(-1)
    assert res["confidence"].max() > 1e6, "the case did not reach a large confidence"
    for f in ("target", "weight_sum", "ucw", "confidence"):
        assert np.all(np.isfinite(res[f])), f
    assert np.all(np.isfinite(img)) and img.max() >= 5e8 * 0.99
    assert all(v == 0 for v in r.error_totals.values()), r.error_totals
