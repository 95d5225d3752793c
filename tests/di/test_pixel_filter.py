"""The pixel filter: ReSTIR and the reference estimate the same pixel integral.

With ``pixel_filter="box"`` every estimator's expectation is the box-filtered pixel
integral of emitted + direct radiance (the mean over the pixel's area; the reference
jitters each sample, ReSTIR each frame's G-buffer); with ``"centre"`` it is the
radiance through the pixel centre. The scene makes the two differ: emitters smaller
than a pixel, seen directly in front of a lit wall, and a slanted emitter whose
edges cross pixels at arbitrary fractions.

Statistics, as in test_restir_unbiased.py: for every 2x2-pixel block, the mean over
S independent seeds of ReSTIR's F-frame averages is compared with a reference's
mean by a t-test (df = S - 1) on luminance, with the standard errors measured in the test
(over seeds, and the reference's per-pixel ones); Šidák-corrected over blocks at
family-wise α = 0.01. Two references are compared by a z-test from their
measured standard errors at the same level. Negative controls: the centre
reference, and box ReSTIR scored against it, must be rejected against a box
estimate (and the same test must accept like with like).
"""

import numpy as np
import pytest
import pyopencl as cl

import toy_scenes
from stat_tools import block_means, block_se, block_t_test, seed_block_stats, sidak
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings

ALPHA = 0.01
SEEDS = 96
FRAMES = 4
BLOCK = 2
RES = 16
REF_SPP = 4096
LUM = np.asarray(LUMINANCE_WEIGHTS, np.float64)


def subpixel_scene():
    """A wall at z = -2 lit by an emitter outside the view, in front of it (z = -1.9,
    facing the camera at the origin) eight squares of 0.3 x 0.3 pixels and a slanted
    parallelogram emitter. One pixel spans 2 * 1.9 * tan(30 deg) / 16 = 0.137 at
    the emitters' depth."""
    mats = [
        Material("wall", (0.5, 0.5, 0.5)),
        Material("fill", (0, 0, 0), emission=(4.0, 4.0, 4.0)),
        Material("dots", (0, 0, 0), emission=(20.0, 12.0, 6.0)),
        Material("slant", (0, 0, 0), emission=(3.0, 6.0, 9.0)),
    ]
    wall = shapes.quad((-3, -3, -2), (6, 0, 0), (0, 6, 0))
    fill = shapes.quad((-1, 0.5, -0.3), (0, 0.5, 0), (2, 0, 0))  # faces -z, above the view
    px = 2 * 1.9 * np.tan(np.radians(30.0)) / RES
    side = 0.3 * px
    parts = [(*wall, 0), (*fill, 1)]
    rng = np.random.default_rng(5)
    for i in range(8):  # one dot per 2x2 block of the left half, at a random place in it
        bx, by = i % 2, i // 2
        x0 = -RES / 2 * px + (2 * bx + rng.uniform(0.1, 1.6)) * px
        y0 = (RES / 2 - 2 * by) * px - rng.uniform(0.4, 1.9) * px
        parts.append((*shapes.quad((x0, y0, -1.9), (side, 0, 0), (0, side, 0)), 2))
    parts.append((*shapes.quad((0.05, -0.6, -1.9), (0.6, 0.15, 0), (-0.1, 0.5, 0)), 3))
    return toy_scenes.build(parts, mats, Camera((0, 0, 0), (0, 0, -1), (0, 1, 0), 60.0), "subpixel_scene")


def _blocks(a):
    return block_means(a, BLOCK)


def _block_se(pixel_se):
    return block_se(pixel_se, BLOCK)


@pytest.fixture(scope="module")
def runs(device):
    """Per filter: the reference (block means and standard errors of luminance) and
    ReSTIR's block means over seeds with their standard errors."""
    base = RenderSettings(resolution=(RES, RES), mutations=0, spatial_radius=6.0, spatial_neighbors=4)
    r = Renderer(subpixel_scene(), base, device)
    out = {}
    for i, pf in enumerate(("box", "centre")):
        r.set_settings(base.replace(pixel_filter=pf))
        ref, ref_se = r.reference(REF_SPP, seed=101 + i)
        assert not any(r.error_totals.values()), r.error_totals
        mean, se = seed_block_stats(r, base, SEEDS, FRAMES, BLOCK, LUM, pixel_filter=pf)
        out[pf] = {"ref": _blocks(ref @ LUM), "ref_se": _block_se(ref_se @ LUM), "restir": mean, "restir_se": se}
    return out


def _rejected(mean, se, ref, ref_se, df):
    """Blocks whose difference is significant at family-wise ALPHA (Šidák), and min p."""
    return block_t_test(mean, se, ref, ref_se, df, ALPHA)


@pytest.mark.parametrize("pf", ["box", "centre"])
def test_restir_agrees_with_the_reference_of_its_filter(runs, pf):
    r = runs[pf]
    rejected, pmin = _rejected(r["restir"], r["restir_se"], r["ref"], r["ref_se"], SEEDS - 1)
    assert rejected == 0, f"{pf}: {rejected} blocks reject (min p {pmin:.2e})"


def test_box_restir_is_rejected_against_the_centre_reference(runs):
    """Negative control: the same test tells the two integrals apart."""
    b, c = runs["box"], runs["centre"]
    rejected, pmin = _rejected(b["restir"], b["restir_se"], c["ref"], c["ref_se"], SEEDS - 1)
    assert rejected > 0, f"box ReSTIR should differ from the centre reference (min p {pmin:.2e})"


def test_centre_reference_is_rejected_against_the_box_reference(runs):
    """Negative control: point-sampling pixel centres misses or over-counts the
    sub-pixel emitters and the edges; the box reference with an independent seed
    (same test) agrees with box ReSTIR above, so only the filter differs."""
    b, c = runs["box"], runs["centre"]
    rejected, pmin = _rejected(c["ref"], c["ref_se"], b["ref"], b["ref_se"], 0)
    assert rejected > 0, f"centre and box references should differ (min p {pmin:.2e})"


def test_box_jitter_is_uniform_over_the_pixel(device):
    """Each pixel's ray offset in a frame is uniform on [-1/2, 1/2)^2 (the condition for
    unbiasedness, pipeline.halton_point), measured where the G-buffer rays of 32x32
    pixels hit a wall facing the camera: chi-square on a 4x4 grid for frames 0 and 5,
    Šidák over the two. Negative control: the frame's Halton point without the per-pixel
    rotation (one offset for every pixel) is rejected by the same test."""
    from stat_tools import chi2_gof

    from clrestir.pipeline import camera_vectors, halton_point

    w = h = 32
    wall = shapes.quad((-3, -3, -2), (6, 0, 0), (0, 6, 0))
    sc = toy_scenes.build([(*wall, 0)], [Material("wall")], Camera((0, 0, 0), (0, 0, -1), (0, 1, 0), 60.0))
    r = Renderer(sc, RenderSettings(resolution=(w, h), mutations=0), device)
    cam = camera_vectors(sc.camera, w, h)
    o, f, rt, up = (cam[k][:3].astype(np.float64) for k in ("origin", "forward", "right", "up"))
    ys, xs = np.mgrid[0:h, 0:w] + 0.5

    def uniform_p(off):
        hist, _, _ = np.histogram2d(off[:, 0], off[:, 1], bins=4, range=[[-0.5, 0.5], [-0.5, 0.5]])
        return chi2_gof(hist, np.full(hist.shape, len(off) / 16)).p_value

    for frame in (0, 5):
        d = r.gbuffer(frame)["position"][..., :3].astype(np.float64) - o
        z = d @ f
        px = ((d @ rt) / (rt @ rt * z) + 1) * 0.5 * w
        py = (1 - (d @ up) / (up @ up * z)) * 0.5 * h
        off = np.stack([px - xs, py - ys], -1).reshape(-1, 2)
        assert np.all(np.abs(off) <= 0.5 + 1e-4)
        assert uniform_p(np.clip(off, -0.5, 0.4999)) > sidak(ALPHA, 2), frame
    shared = np.tile(np.array(halton_point(5)) - 0.5, (w * h, 1))
    assert uniform_p(shared) < sidak(ALPHA, 2)


def test_frame_hits_reference_sits_at_the_frames_primary_hits(device):
    """``reference(at_frame_hits=True)`` samples at the primary hits the render traced
    in that frame: its G-buffer is byte for byte the one the render's last frame used
    (box filter: that frame's sub-pixel offsets). With the centre filter it is the
    ordinary reference, bit for bit; with the box filter it is not (the box reference
    traces a ray per sample), which is the negative control of the comparison."""
    from clrestir import layout

    frames = 3
    base = RenderSettings(resolution=(RES, RES), mutations=0, spatial_neighbors=2, seed=4)
    r = Renderer(subpixel_scene(), base, device)
    r.render(frames)
    rendered = layout.SURFACE.zeros(r.pixels)
    cl.enqueue_copy(r.device.queue, rendered, r.surfaces[(frames - 1) % 2])
    hit_ref, _ = r.reference(64, seed=9, frame=frames - 1, at_frame_hits=True)
    used = layout.SURFACE.zeros(r.pixels)
    cl.enqueue_copy(r.device.queue, used, r.surfaces[0])
    assert rendered.tobytes() == used.tobytes()
    other = layout.SURFACE.zeros(r.pixels)  # an earlier frame's offsets differ: the check can fail
    r.reference(1, seed=9, frame=0, at_frame_hits=True)
    cl.enqueue_copy(r.device.queue, other, r.surfaces[0])
    assert rendered.tobytes() != other.tobytes()
    box_ref, _ = r.reference(64, seed=9, frame=frames - 1)
    assert not np.array_equal(hit_ref, box_ref)
    r.set_settings(base.replace(pixel_filter="centre"))
    a, a_se = r.reference(64, seed=9, frame=frames - 1, at_frame_hits=True)
    b, b_se = r.reference(64, seed=9, frame=frames - 1)
    assert np.array_equal(a, b) and np.array_equal(a_se, b_se)
    assert not any(r.error_totals.values()), r.error_totals
