"""The path reference (kernels/passes/path/reference.cl, clrestir.integrators.path)
against what can be computed without it.

- White furnace: inside a closed box whose walls are all Lambert of albedo a and emit
  Le (both faces), the radiance is the same everywhere and, truncated at paths of D
  segments, is the geometric series L_D = Le (1 + a + ... + a^(D-1)) = Le (1 - a^D) /
  (1 - a); without the emitters seen directly (hide_emitters) L_D - Le, indirect only
  L_D - Le (1 + a). Tested for several D.
- max_depth 2 is the DI reference (passes/reference.cl: emitted + direct light), and
  max_depth 1 the emission seen through the same camera rays.
- indirect_only(D) = path(D) - path(2); Russian roulette leaves the mean unchanged.
- No NaN/Inf at the extremes (roughness 0 .. 1, metallic 0 and 1, depth 1 .. 16), counted
  by the device error buffer.

Statistics: every comparison is a two-sided z-test per 4 x 4-pixel block and channel
of the difference of two independent estimates (or of one estimate and the exact
value), with the standard errors measured in the test (per-pixel sample variances of
the references, pixels independent); family-wise alpha = 0.01 per test, Sidak over its
blocks and channels. Negative controls the same tests must reject: the kernel without
MIS weights (CLR_TEST_PATH_NO_MIS: direct light counted by both strategies), NEE at the
last vertex too (CLR_TEST_PATH_EXTRA_NEE: paths of D + 1 segments), depth 3 against the
DI reference, indirect-only against path(D) - path(1), roulette against one bounce less.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy import stats

from clrestir import layout
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.integrators.path import PathReference
from clrestir.pipeline import Renderer
from clrestir.scene import load_scene, shapes
from clrestir.scene.catalog import shipped_scenes
from clrestir.scene.model import Camera, Material, PunctualLight
from clrestir.settings import RenderSettings
from stat_tools import block_means, block_se, sidak_z
from toy_scenes import build

ALPHA = 0.01
BLOCK = 4
C = layout.CONSTANTS


def block_z(a, b):
    """z per BLOCK x BLOCK tile and channel of mean(a) - mean(b): a and b are (mean,
    stderr) pairs of (H, W, 3) arrays (b's stderr may be 0: an exact value)."""
    (ma, sa), (mb, sb) = a, b
    ma, sa, mb, sb = (np.moveaxis(np.broadcast_to(x, ma.shape), -1, 0) for x in (ma, sa, mb, sb))
    diff = block_means(ma, BLOCK) - block_means(mb, BLOCK)
    se = np.sqrt(block_se(sa, BLOCK) ** 2 + block_se(sb, BLOCK) ** 2)
    return np.where(se > 0, diff / np.where(se > 0, se, 1.0), np.where(np.abs(diff) < 1e-6, 0.0, np.inf)).ravel()


def rejects(z) -> bool:
    """Whether the family of block tests rejects equality at ALPHA (Sidak)."""
    return bool(np.max(np.abs(z)) >= sidak_z(ALPHA, z.size))


def shipped(name):
    return load_scene(next(s.path for s in shipped_scenes() if s.name == name))


# ----------------------------------------------------------------------------- furnace
A, LE = 0.5, 1.0
FURNACE_RES = (16, 16)


def furnace_scene():
    """A closed 2 m box, every face Lambert of albedo A emitting LE from both faces,
    the camera inside looking at a corner (the walls at several angles and distances)."""
    mats = [Material("wall", (A, A, A), emission=(LE, LE, LE), double_sided=True, bsdf="lambert")]
    box = shapes.make("box", {"min": [-1.0, -1.0, -1.0], "max": [1.0, 1.0, 1.0]}, "<furnace>")
    cam = Camera((0.3, -0.2, 0.4), (-1.0, 0.7, -1.0), (0.0, 1.0, 0.0), 70.0)
    return build([(box[0], box[1], None, 0)], mats, cam, "furnace")


def furnace_value(depth, hide_emitters=False, indirect_only=False):
    """Le (a^k0 + ... + a^(D-1)): k0 = 0, or 1 without the emitters seen, 2 indirect only."""
    k0 = 2 if indirect_only else (1 if hide_emitters else 0)
    return LE * sum(A**k for k in range(k0, depth))


@pytest.fixture(scope="module")
def furnace(device):
    return PathReference(furnace_scene(), RenderSettings(resolution=FURNACE_RES), device)


def furnace_z(ref, depth, spp=256, test_flags=0, **kw):
    ref.test_flags = test_flags
    try:
        ref.set_settings(ref.settings.replace(max_depth=depth, indirect_only=kw.pop("indirect_only", False)))
        mean, se = ref.reference(spp, seed=depth, **kw)
    finally:
        ref.test_flags = 0
    assert not any(ref.error_totals.values()), ref.error_totals
    return mean, se


@pytest.mark.parametrize("depth", [1, 2, 3, 5, 8])
def test_white_furnace_is_the_truncated_geometric_series(furnace, depth):
    mean, se = furnace_z(furnace, depth)
    expected = furnace_value(depth)
    if depth == 1:  # one deterministic term: every sample is Le exactly
        assert np.all(mean == LE) and np.all(se == 0)
        return
    z = block_z((mean, se), (expected, 0.0))
    assert not rejects(z), (depth, mean.mean(), expected, np.abs(z).max())
    # and the mean is not trivially close: the next depth's value is far outside the noise
    assert rejects(block_z((mean, se), (furnace_value(depth + 1), 0.0)))


@pytest.mark.parametrize("depth", [2, 4])
def test_white_furnace_hide_emitters_and_indirect_only(furnace, depth):
    for kw in ({"hide_emitters": True}, {"indirect_only": True}):
        mean, se = furnace_z(furnace, depth, **dict(kw))
        expected = furnace_value(depth, **kw)
        if expected == 0:  # indirect only at depth 2: nothing is left, exactly
            assert np.all(mean == 0), kw
            continue
        assert not rejects(block_z((mean, se), (expected, 0.0))), (kw, mean.mean(), expected)


@pytest.mark.parametrize("flag,depth", [("CLR_TEST_PATH_NO_MIS", 2), ("CLR_TEST_PATH_NO_MIS", 4),
                                        ("CLR_TEST_PATH_EXTRA_NEE", 3)])
def test_white_furnace_negative_controls_are_rejected(furnace, flag, depth):
    mean, se = furnace_z(furnace, depth, test_flags=C[flag])
    z = block_z((mean, se), (furnace_value(depth), 0.0))
    assert rejects(z), (flag, depth, mean.mean(), furnace_value(depth))


# ----------------------------------------------------------------------------- against the DI reference
RES = (24, 24)


def _with_point_light():
    sc = shipped("cornell-box")
    sc.lights = [PunctualLight("point", (0.2, 0.45, 0.25), (0.05, 0.05, 0.04))]
    return sc


DI_SCENES = {"cornell-box-glossy": lambda: shipped("cornell-box-glossy"), "cornell-point": _with_point_light}


@pytest.fixture(scope="module", params=sorted(DI_SCENES))
def di_pair(request, device):
    sc = DI_SCENES[request.param]()
    sc.camera = sc.camera_at(0)
    sc.camera_path = None
    st = RenderSettings(resolution=RES, mutations=0, max_depth=2)
    di = Renderer(sc, st, device)
    return request.param, di, PathReference(sc, st, device, data=di.data)


def test_depth_2_is_the_di_reference(di_pair):
    name, di, path = di_pair
    ours = path.reference(1024, seed=11)
    theirs = di.reference(1024, seed=12)
    assert not any(path.error_totals.values()), path.error_totals
    z = block_z(ours, theirs)
    assert not rejects(z), (name, np.abs(z).max())
    # negative controls, the same test: one more bounce; the strategies without MIS weights
    path.set_settings(path.settings.replace(max_depth=3))
    try:
        assert rejects(block_z(path.reference(1024, seed=13), theirs)), name
        path.set_settings(path.settings.replace(max_depth=2))
        path.test_flags = C["CLR_TEST_PATH_NO_MIS"]
        assert rejects(block_z(path.reference(1024, seed=14), theirs)), name
    finally:
        path.test_flags = 0
        path.set_settings(path.settings.replace(max_depth=2))


@pytest.mark.parametrize("pixel_filter", ["centre", "box"])
def test_depth_1_is_the_emission_through_the_same_camera_rays(di_pair, pixel_filter):
    """Centre filter: exactly the G-buffer's emission. Box filter: the path reference
    draws its points in the pixel from the DI reference's stream, so for one seed depth 1
    equals the DI reference minus the DI reference without the emitters seen (same
    draws, so the difference is the seen emission, up to float32 accumulation)."""
    name, di, path = di_pair
    st = di.settings.replace(pixel_filter=pixel_filter)
    di.set_settings(st)
    path.set_settings(st.replace(max_depth=1))
    try:
        mean, se = path.reference(128, seed=5)
        if pixel_filter == "centre":
            np.testing.assert_allclose(mean, di.aovs(0)["emission"], rtol=1e-6, atol=0)
            # deterministic: what variance is left is the float32 sums' rounding (~sqrt(eps))
            assert np.all(se <= 1e-3 * mean.max()) and mean.max() > 0
        else:
            full, _ = di.reference(128, seed=5)
            hidden, _ = di.reference(128, seed=5, hide_emitters=True)
            assert mean.max() > 0, name  # the light is in view
            np.testing.assert_allclose(mean, full - hidden, rtol=0, atol=1e-5 * full.max())
    finally:
        di.set_settings(st.replace(pixel_filter="box"))
        path.set_settings(st.replace(pixel_filter="box", max_depth=2))


# ----------------------------------------------------------------------------- identities between depths
@pytest.fixture(scope="module")
def glossy(device):
    sc = shipped("cornell-box-glossy")
    sc.camera = sc.camera_at(0)
    sc.camera_path = None
    return PathReference(sc, RenderSettings(resolution=RES), device)


def _run(ref, spp, seed, **kw):
    rr = kw.pop("rr_depth", 0)
    ref.set_settings(ref.settings.replace(**kw))
    return ref.reference(spp, seed=seed, rr_depth=rr)


def test_indirect_only_is_path_minus_direct(glossy):
    d = 4
    ind = _run(glossy, 1024, 21, max_depth=d, indirect_only=True)
    full = _run(glossy, 1024, 22, max_depth=d, indirect_only=False)
    two = _run(glossy, 1024, 23, max_depth=2, indirect_only=False)
    one = _run(glossy, 1024, 24, max_depth=1, indirect_only=False)
    assert not any(glossy.error_totals.values()), glossy.error_totals
    diff = (full[0] - two[0], np.sqrt(full[1] ** 2 + two[1] ** 2))
    assert not rejects(block_z(ind, diff))
    # negative control: dropping only the emission seen (path(D) - path(1)) is not indirect only
    assert rejects(block_z(ind, (full[0] - one[0], np.sqrt(full[1] ** 2 + one[1] ** 2))))


def test_russian_roulette_keeps_the_mean(glossy):
    base = _run(glossy, 512, 31, max_depth=6, indirect_only=False)
    rr = _run(glossy, 1024, 32, max_depth=6, rr_depth=2)
    assert not rejects(block_z(rr, base))
    # power: the same test sees one bounce less
    assert rejects(block_z(rr, _run(glossy, 512, 33, max_depth=5)))


# ----------------------------------------------------------------------------- extremes
def _extreme_scene(metallic, roughness):
    """The Cornell box with every non-emissive material metallic-roughness at the given
    parameters, plus a point light: interreflections on glossy walls of any roughness."""
    sc = shipped("cornell-box")
    sc.camera = sc.camera_at(0)
    sc.camera_path = None
    mats = []
    for m in sc.materials:
        m = copy.copy(m)
        if not m.is_emissive:
            m.bsdf, m.metallic, m.roughness = "metallic-roughness", metallic, roughness
        mats.append(m)
    sc.materials = mats
    sc.lights = [PunctualLight("point", (0.3, 0.5, 0.3), (0.02, 0.02, 0.02))]
    return sc


@pytest.mark.parametrize("metallic", [0.0, 1.0])
@pytest.mark.parametrize("roughness", [0.0, 0.01, 0.2, 1.0])
def test_no_nan_or_inf_at_extremes(device, metallic, roughness):
    sc = _extreme_scene(metallic, roughness)
    ref = PathReference(sc, RenderSettings(resolution=(16, 16)), device)
    for depth in (1, 2, 3, 8, 16):
        ref.set_settings(ref.settings.replace(max_depth=depth))
        mean, se = ref.reference(16, seed=depth)
        assert np.all(np.isfinite(mean)) and np.all(mean >= 0) and np.all(np.isfinite(se)), depth
    assert not any(ref.error_totals.values()), ref.error_totals
    assert mean.max() > 0


def test_the_error_counter_counts(device):
    """Negative control of the extremes test: radiance overflowing float (a point light
    of intensity 3e38 W/sr 1 mm above the floor: I / d^2 = 3e44) must be counted, not
    silently written."""
    sc = _extreme_scene(0.0, 1.0)
    sc.lights = [PunctualLight("point", (0.278, 0.001, 0.28), (3e38, 3e38, 3e38))]
    ref = PathReference(sc, RenderSettings(resolution=(16, 16), max_depth=3), device)
    with np.errstate(invalid="ignore", over="ignore"):
        mean, _ = ref.reference(8, seed=1)
    assert ref.error_totals["NAN_RADIANCE"] > 0


# ----------------------------------------------------------------------------- the indirect-light scene
def indirect_share_exceeds(device, name, share, spp=128, depth=8):
    """One-sided z-test (alpha = ALPHA) that the indirect light (paths of 3 .. depth
    segments) is more than ``share`` of the image's emitted + reflected light, from the
    image means of indirect_only(depth) (I) and path(2) (D, independent seeds): rejects
    I <= share / (1 - share) D. Returns (decision, I, D)."""
    sc = shipped(name)
    sc.camera = sc.camera_at(0)
    sc.camera_path = None
    ref = PathReference(sc, RenderSettings(resolution=(32, 24), max_depth=depth, indirect_only=True), device)
    mi, si = ref.reference(spp, seed=41)
    ref.set_settings(ref.settings.replace(max_depth=2, indirect_only=False))
    md, sd = ref.reference(spp, seed=42)
    assert not any(ref.error_totals.values()), ref.error_totals
    lum = LUMINANCE_WEIGHTS
    n = mi.shape[0] * mi.shape[1]
    i, d = float((mi @ lum).mean()), float((md @ lum).mean())
    se_i, se_d = np.sqrt(((si @ lum) ** 2).sum()) / n, np.sqrt(((sd @ lum) ** 2).sum()) / n  # pixels independent
    k = share / (1 - share)
    z = (i - k * d) / np.hypot(se_i, k * se_d)
    return bool(z > stats.norm.isf(ALPHA)), i, d


def test_door_ajar_is_lit_indirectly(device):
    """scenes/door-ajar: more than 90 % of what the camera sees is indirect light; the same
    test on the Cornell box (direct light dominates there) does not find it."""
    ok, i, d = indirect_share_exceeds(device, "door-ajar", 0.9)
    assert ok, (i, d)
    ok, i, d = indirect_share_exceeds(device, "cornell-box", 0.9)
    assert not ok, (i, d)
