"""Black-pixel and blotch measures (clrestir.metrics): pixels the reference lights but
a frame shows black, and how they cluster. Exact counts on constructed images, so each
assertion fails for an off-by-one threshold, a wrong denominator or a wrong
connectivity."""

import numpy as np
import pytest

from clrestir import metrics


def _images(h=32, w=32):
    ref = np.zeros((h, w, 3))
    ref[:, : w // 2] = 1.0  # the left half is lit, the right half black in the reference too
    return ref, ref.copy()


def test_black_fraction_counts_lit_pixels_only():
    ref, img = _images()
    img[0, 0] = 0.0  # isolated black pixel, lit in the reference
    img[10:13, 3:6] = 0.0  # a 3x3 blotch
    img[5, 20] = 0.0  # already black in the reference: not counted
    lit = 32 * 16
    assert metrics.black_pixel_fraction(img, ref) == pytest.approx(10 / lit)
    rep = metrics.black_pixel_report(img, ref)
    assert rep["black_fraction"] == pytest.approx(10 / lit)
    assert rep["blotch_fraction"] == pytest.approx(9 / lit)
    assert rep["largest_blotch"] == 9


def test_black_threshold_is_relative_to_the_reference():
    ref, img = _images()
    img[:, :16] = ref[:, :16] * (metrics.BLACK_FRACTION * 1.01)  # just above 2 %: not black
    assert metrics.black_pixel_fraction(img, ref) == 0.0
    img[:, :16] = ref[:, :16] * (metrics.BLACK_FRACTION * 0.99)  # just below: every lit pixel black
    assert metrics.black_pixel_fraction(img, ref) == 1.0
    # negative control: a uniformly dark but not black frame has no black pixels
    assert metrics.black_pixel_fraction(0.5 * ref, ref) == 0.0


def test_lit_needs_the_reference_above_its_noise():
    ref, img = _images()
    stderr = np.zeros_like(ref)
    stderr[:, :8] = 1.0 / metrics.LIT_Z * 1.5  # left quarter: reference within 4 stderr of 0
    img[:] = 0.0
    assert metrics.black_pixel_fraction(img, ref) == 1.0
    assert metrics.black_pixel_fraction(img, ref, stderr) == 1.0  # of the 8 lit columns, all black
    assert metrics.lit_pixels(ref, stderr).sum() == 32 * 8
    assert metrics.lit_pixels(ref).sum() == 32 * 16


def test_blotches_use_eight_connectivity_and_the_size_threshold():
    m = np.zeros((10, 10), bool)
    m[0, 0] = m[1, 1] = m[2, 2] = m[3, 3] = True  # a diagonal: one 8-connected group of 4
    m[8, 8] = m[8, 9] = True  # a pair: isolated
    m[5, 0] = True
    b = metrics.blotches(m)
    assert b == {"count": 1, "pixels": 4, "largest": 4, "isolated": 3}
    assert metrics.blotches(m, min_pixels=5)["count"] == 0
    assert metrics.blotches(np.zeros((4, 4), bool)) == {"count": 0, "pixels": 0, "largest": 0, "isolated": 0}
    with pytest.raises(Exception, match="mask"):
        metrics.blotches(np.zeros((4, 4, 3), bool))


# ------------------------------------------------------------------ rendered scenes
# The measures applied to renders: visibility-aware reuse (the defaults since
# 2026-12-17: temporal_visibility, spatial_visibility, mutation_visibility) must remove
# the black pixels that visibility-free reuse leaves where an occluded sample is reused.
# Centre filter: with the box filter one jittered primary ray per frame makes a pixel
# that straddles a lit and an unlit surface black in the frames whose ray misses the lit
# part, whatever the reuse does (on this scene 6 % of the lit pixels at 48x48, against
# 7.5 % without visibility-aware reuse), which would hide the effect tested here.
BP_ALPHA = 0.01
BP_SEEDS = 8
NO_VIS = dict(temporal_visibility=False, spatial_visibility=False, mutation_visibility=False)


def _shadow_edge(device, pixel_filter):
    """The shadow-edge scene's renderer at 48x48 with ``pixel_filter``, and its settings."""
    import toy_scenes
    from clrestir.pipeline import Renderer
    from clrestir.settings import RenderSettings

    base = RenderSettings(resolution=(48, 48), spatial_radius=8.0, pixel_filter=pixel_filter)
    return Renderer(toy_scenes.shadow_edge_scene(), base, device), base


def _bounds(v):
    """The lower and upper one-sided (1 - BP_ALPHA) confidence bounds of the mean of v."""
    from scipy import stats

    q = stats.t.isf(BP_ALPHA, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    return v.mean() - q, v.mean() + q


@pytest.fixture(scope="module")
def shadow_edge_black(device):
    r, base = _shadow_edge(device, "centre")
    ref, se = r.reference(2048, seed=5)
    out = {}
    for name, kn in (("defaults", {}), ("no-visibility", NO_VIS)):
        fr = []
        for s in range(BP_SEEDS):
            r.set_settings(base.replace(seed=s + 1, **kn))
            fr.append(metrics.black_pixel_fraction(r.render(8).image, ref, se))
        out[name] = np.array(fr)
    return out


def test_visibility_aware_defaults_remove_black_pixels(shadow_edge_black):
    """Paired over seeds, one-sided t-test at BP_ALPHA: the defaults have fewer black
    pixels than visibility-free reuse (measured: 0.10 % against 2.1 %)."""
    from scipy import stats

    d = shadow_edge_black["no-visibility"] - shadow_edge_black["defaults"]
    t = d.mean() / (d.std(ddof=1) / np.sqrt(d.size))
    assert t > stats.t.isf(BP_ALPHA, d.size - 1), f"t = {t:.2f}, differences {d}"


def test_visibility_aware_defaults_meet_the_target(shadow_edge_black):
    """Issue 22's target, <= 0.5 % black pixels, by the upper one-sided (1 - BP_ALPHA)
    confidence bound of the mean over seeds; visibility-free reuse is the negative
    control and must miss it by the lower bound."""
    v = shadow_edge_black["defaults"]
    upper = _bounds(v)[1]
    assert upper <= 0.005, f"defaults: mean {v.mean():.4f}, upper bound {upper:.4f}"
    n = shadow_edge_black["no-visibility"]
    lower = _bounds(n)[0]
    assert lower > 0.005, f"no visibility: mean {n.mean():.4f}, lower bound {lower:.4f}"


# The same scene with the box filter. Against the box-filtered reference a pixel whose
# one ray of the last frame landed on the unlit side of the shadow edge is black
# whatever the reuse does (coverage); against the reference at that frame's own primary
# hits (Renderer.reference(at_frame_hits=True), the quantity the frame's lighting
# estimators estimate) it is not, while a sample that reuse lost still is.
@pytest.fixture(scope="module")
def shadow_edge_black_box(device):
    r, base = _shadow_edge(device, "box")
    box_ref, box_se = r.reference(2048, seed=5)
    out = {}
    for name, kn in (("defaults", {}), ("no-visibility", NO_VIS)):
        own, box = [], []
        for s in range(BP_SEEDS):
            r.set_settings(base.replace(seed=s + 1, **kn))
            img = r.render(8).image.copy()
            hit_ref, hit_se = r.reference(1024, seed=5, frame=7, at_frame_hits=True)
            own.append(metrics.black_pixel_fraction(img, hit_ref, hit_se))
            box.append(metrics.black_pixel_fraction(img, box_ref, box_se))
        out[name] = {"own hits": np.array(own), "box": np.array(box)}
    return out


def test_box_filter_black_pixels_against_the_frames_own_hits(shadow_edge_black_box):
    """One-sided (1 - BP_ALPHA) confidence bounds of the mean over seeds. The defaults
    meet <= 0.5 % against the reference at the last frame's own hits (measured: 0.32 %,
    upper bound 0.40 %); against the box
    reference the same images miss it (coverage: the negative control that shows what
    the own-hit reference removes), and visibility-free reuse misses it against the
    own-hit reference too (it counts what reuse loses)."""
    d, n = shadow_edge_black_box["defaults"], shadow_edge_black_box["no-visibility"]
    assert _bounds(d["own hits"])[1] <= 0.005, d
    assert _bounds(d["box"])[0] > 0.005, d
    assert _bounds(n["own hits"])[0] > 0.005, n
