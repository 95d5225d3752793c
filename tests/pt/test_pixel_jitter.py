"""``pixel_jitter = "fixed"`` (clrestir.pipeline.jitter_frame): the box filter's
sub-pixel offset of each pixel is frame 0's in every frame.

- Each frame stays unbiased for the box integral: a pixel's offset is uniform on the
  pixel (chi-square over the pixels of a wall facing the camera, as
  tests/di/test_pixel_filter.py does for the per-frame jitter), the same in frames 0, 1
  and 5, and another seed gives other offsets. Negative controls: the frame jitter's
  G-buffers differ between frames (so the equality check can fail), and one offset for
  every pixel is rejected by the same chi-square.
- What it is for: the temporal shift of a static camera (a path of frame 1 shifted to
  the same pixel's primary hit of frame 0, through the probe of
  tests/kernels/pt_shift_probe.cl) succeeds for every path, where with the frame jitter
  some fail because the primary hit moved inside the pixel (the negative control).
- ReSTIR PT with temporal and spatial reuse under the fixed jitter against the path
  reference: tests/pt/test_restir_pt_vs_reference.py (test_fixed_jitter_*).
"""

import numpy as np
import pyopencl as cl

import toy_scenes
from clrestir import program
from clrestir.integrators.pt import PathRenderer
from clrestir.pipeline import Renderer, camera_vectors, halton_point
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings
from conftest import TEST_KERNELS
from stat_tools import chi2_gof, sidak

ALPHA = 0.01
PROBE = TEST_KERNELS / "pt_shift_probe.cl"
MF = cl.mem_flags


def _offsets(r, sc, frame):
    """Each pixel's sub-pixel offset of ``frame``'s G-buffer ray, from where it hits the wall."""
    w, h = r.width, r.height
    cam = camera_vectors(sc.camera, w, h)
    o, f, rt, up = (cam[k][:3].astype(np.float64) for k in ("origin", "forward", "right", "up"))
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    d = r.gbuffer(frame)["position"][..., :3].astype(np.float64) - o
    z = d @ f
    px = ((d @ rt) / (rt @ rt * z) + 1) * 0.5 * w
    py = (1 - (d @ up) / (up @ up * z)) * 0.5 * h
    return np.stack([px - xs, py - ys], -1).reshape(-1, 2)


def _uniform_p(off):
    hist, _, _ = np.histogram2d(off[:, 0], off[:, 1], bins=4, range=[[-0.5, 0.5], [-0.5, 0.5]])
    return chi2_gof(hist, np.full(hist.shape, len(off) / 16)).p_value


def test_fixed_jitter_keeps_one_uniform_offset_per_pixel(device):
    w = h = 32
    wall = shapes.quad((-3, -3, -2), (6, 0, 0), (0, 6, 0))
    sc = toy_scenes.build([(*wall, 0)], [Material("wall")], Camera((0, 0, 0), (0, 0, -1), (0, 1, 0), 60.0))
    r = Renderer(sc, RenderSettings(resolution=(w, h), mutations=0, pixel_jitter="fixed"), device)
    off = {f: _offsets(r, sc, f) for f in (0, 1, 5)}
    assert np.all(np.abs(off[0]) <= 0.5 + 1e-4)
    # frame 0's offsets in every frame (the same rays, to the last bit of the hit points)
    assert np.array_equal(off[0], off[1]) and np.array_equal(off[0], off[5])
    assert _uniform_p(np.clip(off[0], -0.5, 0.4999)) > sidak(ALPHA, 2)
    # another seed: other offsets, uniform too
    r.set_settings(r.settings.replace(seed=1))
    other = _offsets(r, sc, 3)
    assert np.mean(np.abs(other - off[0]).max(1) > 1e-3) > 0.9
    assert _uniform_p(np.clip(other, -0.5, 0.4999)) > sidak(ALPHA, 2)
    # negative controls: the frame jitter moves every pixel's ray between frames; one
    # offset for all pixels is not uniform over them
    r.set_settings(r.settings.replace(seed=0, pixel_jitter="frame"))
    moved = _offsets(r, sc, 1)
    assert np.array_equal(_offsets(r, sc, 0), off[0])  # frame 0 is the same under both
    assert np.mean(np.abs(moved - off[0]).max(1) > 1e-3) > 0.9
    assert _uniform_p(np.tile(np.array(halton_point(0)) - 0.5, (w * h, 1))) < sidak(ALPHA, 2)


def _temporal_shift_success(device, jitter):
    """(paths of frame 1 tried, fraction whose shift to the same pixel's frame-0 primary
    hit succeeds) on the shadow-edge scene, no reuse."""
    base = RenderSettings(integrator="pt", resolution=(32, 32), spatial_neighbors=0, mutations=0, temporal=False,
                          max_depth=4, seed=3, pixel_jitter=jitter)
    r = PathRenderer(toy_scenes.shadow_edge_scene(glossy=False), base, device)
    tried = ok = 0
    prog = program.build(r.device, [PROBE], r.data.features)
    n = r.pixels
    out = np.zeros((n, 4), np.float32)
    bufs = [cl.Buffer(r.device.context, MF.WRITE_ONLY, out.nbytes) for _ in range(4)]
    kn = cl.Buffer(r.device.context, MF.WRITE_ONLY, n * 8)
    scene = r.data.buffers
    names = ["nodes", "blocks", "tris", "shading", "materials", *(["texels", "tex_info"] if "texels" in scene else []),
             "lights", "alias"]
    for seed in range(4):
        r.set_settings(base.replace(seed=seed))
        r.reset()
        r.render_frame()
        r.render_frame()  # frame 1's paths in `work` (G-buffer 1); G-buffer 0: frame 0's primary hits
        r._write_params(1, r.integrator._pt_values(1))
        r._clear_errors()
        prog.kernel("pt_shift_roundtrip")(r.device.queue, (n,), None, *[scene[k] for k in names], r.surfaces[0],
                                          r.integrator.work, *bufs, kn, np.int32(0), np.int32(0),
                                          r._params["pt_params"], r._errors, r._params["params"])
        cl.enqueue_copy(r.device.queue, out, bufs[0])
        assert not any(r._read_errors().values())
        has = r.integrator.reservoirs().ravel()["ucw"] > 0
        tried += int(has.sum())
        ok += int((out[:, 0] > 0)[has].sum())
    return tried, ok / max(tried, 1)


def test_fixed_jitter_temporal_shift_never_fails_on_a_static_camera(device):
    tried, fixed = _temporal_shift_success(device, "fixed")
    assert tried > 1000
    assert fixed == 1.0, f"{(1 - fixed) * tried:.0f} of {tried} temporal shifts failed between identical primary hits"
    # negative control: with a new offset each frame some shifts fail (occluded edges,
    # the light's plane, the box's silhouette seen from the moved hit)
    tried, moving = _temporal_shift_success(device, "frame")
    assert moving < 1.0
