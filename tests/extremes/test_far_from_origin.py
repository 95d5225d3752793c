"""No light is lost far from the origin, nor in a tiny scene: the reference estimate of
one closed room with many small emitters is the same at translations 0, 1e3, 1e4 and
1e5, and scaled by 2^-14 (1.3e-4 units wide) at the origin.

Every copy holds exactly the same triangles relative to each other: the room is moved
by the largest translation, rounded to float32 there, and moved back by each smaller
one; the float32 grid at 1e5 (2^-7) is coarser than at any smaller translation, so
every copy's coordinates are exact in float32 and their differences are exact. Only
the magnitude of the coordinates differs, and with it the rounding of hit points and
rays. Scaling by a power of two is exact too, and radiance does not depend on scale.
Secondary-ray offsets that do not follow the hit points' error bounds lose or leak
light there (shadow rays re-hit their own surface or start beyond a nearby one).

The estimates (Renderer.reference: per-pixel emitted + direct radiance, light + BSDF
MIS, 256 samples) are compared per 4x4-pixel block of luminance by a two-sided z-test
over independent seeds, Sidak-corrected over all blocks and cases to a family-wise
alpha of 0.01 (with Renderer(recentre=False): by default the renderer moves a scene
far from the origin near it, exactly, before the kernels see it); a fixed tiny offset (CLR_TEST_RAY_OFFSET, compiled in only here) is
the negative control that the same test must reject. Measured with the offsets of 78b64c9
(Waechter-Binder offsets: 32 ulps, 2^-16 below |p| = 1/32): translated 1e5 p = 8e-132
(-2.3 %), scaled 2^-14 p = 4e-125 (-2.4 %), against a per-block alpha of 3.9e-5.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from clrestir import program
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.scene.generators import many_lights
from clrestir.scene.model import Camera
from clrestir.settings import RenderSettings
from stat_tools import block_means, block_se, sidak, z_test

OFFSETS = (0.0, 1e3, 1e4, 1e5)
TINY = 2.0**-14  # the scale of the tiny copy (at the origin)
AXIS = np.ones(3)  # every coordinate moves
RES, BLOCK, SPP = 32, 4, 256
ALPHA = 0.01  # family-wise false-rejection rate of the whole comparison
SCALE = 4.0  # the room is 2.2 units wide: the grid at 1e5 is 0.35 % of it
GAP = 0.1  # emitters this far below the ceiling: 13 float spacings at 1e5, beyond every error bound
CONTROL_OFFSET = "1e-4f"  # the negative control's fixed offset (scene units)


def _room():
    """The Cornell room lit by 12 x 12 small ceiling emitters (288 triangles), scaled."""
    s = many_lights(n=12, seed=1, frames=1)
    p = s.positions.astype(np.float64) * SCALE
    emissive = np.zeros(len(p), bool)
    emissive[s.indices[s.material_ids >= 3].ravel()] = True  # materials 0-2: the room
    p[emissive, 1] -= GAP
    cam = s.camera
    scaled = Camera(tuple(np.asarray(cam.origin) * SCALE), tuple(np.asarray(cam.target) * SCALE), cam.up, cam.fov)
    return dataclasses.replace(s, positions=p, camera=scaled, camera_path=None)


def _translated(room, offset, scale=1.0):
    """The room moved by offset along AXIS (or scaled by a power of two at the origin),
    pre-rounded to float32 at the largest offset."""
    far = OFFSETS[-1] * AXIS
    t = offset * AXIS

    def place(x):
        return ((np.asarray(x, np.float64) + far).astype(np.float32).astype(np.float64) - far + t) * scale

    pos = place(room.positions)
    assert np.array_equal(pos.astype(np.float32).astype(np.float64), pos)  # exact in float32
    cam = room.camera
    camera = Camera(tuple(place(cam.origin).tolist()), tuple(place(cam.target).tolist()), cam.up, cam.fov)
    return dataclasses.replace(room, positions=pos.astype(np.float32), camera=camera)


def _reference(device, scene, seed, control):
    # recentre=False: the kernels see the coordinates at 1e5 (the renderer would otherwise
    # move the room to the origin first; tests/extremes/test_extremes.py checks that move)
    r = Renderer(scene, RenderSettings(resolution=(RES, RES), frames=1, seed=seed), device, recentre=False)
    if control:  # the same program with a fixed offset in ray_offset
        opts = r.program.options + [f"-DCLR_TEST_RAY_OFFSET={CONTROL_OFFSET}"]
        r.program = program.Program(device.context, r.program.source, opts, "control: fixed ray offset")
    mean, se = r.reference(SPP, seed=seed)
    assert all(v == 0 for v in r.error_totals.values()), r.error_totals
    return mean, se


CASES = [(f"translated {o:g}", o, 1.0) for o in OFFSETS[1:]] + [(f"scaled 2^{np.log2(TINY):.0f}", 0.0, TINY)]


def _compare(device, control=False):
    """For every case against the untranslated room: the smallest block p-value and the
    relative difference of the image means; and the Sidak-corrected per-block alpha."""
    room = _room()
    w = np.asarray(LUMINANCE_WEIGHTS, np.float64)
    est = {}
    for k, (name, off, scale) in enumerate([("origin", 0.0, 1.0)] + CASES):
        mean, se = _reference(device, _translated(room, off, scale), seed=11 + k, control=control)
        # luminance per pixel; its standard error is at most sum_c w_c se_c (the
        # standard deviation of a sum is at most the sum of the deviations), so the z
        # below is conservative. Pixels are independent: a block's error adds in squares.
        lum, lum_se = mean @ w, se @ w
        est[name] = (block_means(lum, BLOCK), block_se(lum_se, BLOCK), lum.mean())
    m0, s0, mean0 = est["origin"]
    alpha_block = sidak(ALPHA, len(CASES) * m0.size)
    worst, rel = {}, {}
    for name, _, _ in CASES:
        m1, s1, mean1 = est[name]
        z = [z_test(a - b, np.hypot(sa, sb), 0.0) for a, b, sa, sb in zip(m1.ravel(), m0.ravel(), s1.ravel(),
                                                                            s0.ravel())]
        worst[name] = min(p for _, p in z)
        rel[name] = mean1 / mean0 - 1.0
    return worst, alpha_block, rel


def test_reference_same_at_any_translation(device):
    worst, alpha_block, rel = _compare(device)
    detail = ", ".join(f"{n}: p_min {worst[n]:.2g} mean {rel[n]:+.2%}" for n in worst)
    assert all(p > alpha_block for p in worst.values()), f"a block differs (Sidak alpha {alpha_block:.2g}): {detail}"


def test_reference_fixed_offset_loses_light_far_away(device):
    """Negative control: a fixed 1e-4 offset (below the float spacing 2^-7 at 1e5 and
    2^-10 at 1e4, so shadow rays re-hit their own surface there; and most of the tiny
    room's size) must fail the same test, in each of those cases."""
    worst, alpha_block, rel = _compare(device, control=True)
    for name in ("translated 10000", "translated 100000", "scaled 2^-14"):
        assert worst[name] <= alpha_block, f"the fixed-offset control passed {name}: {worst}, means {rel}"
    assert rel["translated 100000"] < 0, rel  # light lost, not gained
