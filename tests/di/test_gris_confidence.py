"""Confidence bookkeeping, the temporal input's camera and MIS partition of unity.

Deterministic unit tests of kernels/restir/di/gris.h (through tests/kernels/
oracle_probe.cl's probe_gris) and of the real kernels/passes/di/temporal.cl and
spatial.cl passes on host-made G-buffers and reservoirs; no image statistics.

* MIS partition of unity: every input holds the *same* light point x with W = 1 for
  one input j and W = 0 for the others (those still enter every denominator), so the
  combined reservoir's W is exactly m_j(x) (GRIS: weight = m_j p_q(x) W_j, W_out =
  weight / p_q(x)). Summing over j gives sum_j m_j(x), which must be 1 for every mode
  (constant: equal supports here) with unequal confidences and unequal targets.
* Confidence: gris_combine returns c_0 + sum_i min(c_i, cap); the temporal pass caps
  the history at H * c_current, so c_out <= (H + 1) c_current.
* Previous camera: with an empty history reservoir, the canonical's pairwise/balance
  weight is c_0 p_0(x) / (c_0 p_0(x) + c_1 p_1(x)), where p_1 is the *previous*
  surface's target seen from the *previous* eye; on a glossy surface with the eye
  moved, the current eye gives another value, which the same check rejects.
Tolerances: float32 rounding of a few operations (1e-5 relative; sums of k <= 4 terms).
"""

import numpy as np
import pyopencl as cl
import pytest

from clrestir import layout, passes, program
from clrestir.lights import build_lights
from clrestir.scene.model import Material
from conftest import TEST_KERNELS
from probes import DeclaredPass, f4, probe_target, upload

C = layout.CONSTANTS
MF = cl.mem_flags
MODES = ["constant", "balance", "pairwise", "defensive-pairwise"]
TOL = 1e-5


def _lights():
    """One large one-sided triangle at y = 2 facing down (every floor point sees all of it)."""
    v0, v1, v2 = np.array([[-3.0, 2.0, -3.0]]), np.array([[3.0, 2.0, -3.0]]), np.array([[0.0, 2.0, 3.0]])
    if np.cross(v1 - v0, v2 - v0)[0, 1] > 0:
        v1, v2 = v2, v1
    lights, alias, _ = build_lights(v0, v1, v2, np.array([0]), [Material(emission=(3.0, 2.0, 1.0))])
    return lights, alias


def _floor_surfaces(rng, m, glossy=True):
    s = layout.SURFACE.zeros(m)
    p = np.c_[rng.uniform(-1, 1, m), rng.uniform(0, 0.3, m), rng.uniform(-1, 1, m)]
    n = np.array([0.0, 1.0, 0.0]) + 0.1 * rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    s["position"] = f4(p)
    s["geo_normal"] = f4(n)
    # the BSDF kind rides in shading_normal.w (scene/surface.h)
    s["shading_normal"] = f4(n, layout.CONSTANTS["CLR_BSDF_METALLIC_ROUGHNESS" if glossy else "CLR_BSDF_LAMBERT"])
    s["base_color"] = f4(rng.uniform(0.2, 1.0, (m, 3)), 0.0)
    s["base_color"][:, 3] = rng.choice([0.0, 1.0], m) if glossy else 0.0
    s["emission"][:, 3] = rng.uniform(0.3, 0.6, m) if glossy else 1.0
    s["depth"] = 1.0
    return s


def _reservoirs(n):
    r = layout.RESERVOIR.zeros(n)
    r["light"] = -1
    return r


def _targets(device, lights, alias, surf, eye, sel):
    t, pd, _ = probe_target(device, True, lights, alias, surf, np.broadcast_to(eye, (len(surf), 3)), sel)
    return pd[:, 2]  # target_of, float32 values as the device computes them


@pytest.fixture(scope="module")
def gris_prog(device):
    return program.build(device, [TEST_KERNELS / "oracle_probe.cl"], {"CLR_BSDF_KINDS": 2, "CLR_LIGHT_KINDS": 1})


def _combine(device, prog, lights, alias, surf, res, k, cap, mode, eye, seed=5):
    g = len(surf) // (k + 1)
    out = layout.RESERVOIR.zeros(g)
    ob = cl.Buffer(device.context, MF.WRITE_ONLY, out.nbytes)
    eb = upload(device, np.zeros(C["CLR_ERR_COUNT"], np.uint32), MF.READ_WRITE)
    prog.kernel("probe_gris")(device.queue, (g,), None, upload(device, lights), upload(device, alias), upload(device, surf),
                              upload(device, res), np.uint32(k), np.float32(cap), np.uint32(layout.MIS_MODES[mode]),
                              f4(eye)[None][0], np.uint32(len(lights)), np.uint32(seed), ob, eb)
    cl.enqueue_copy(device.queue, out, ob)
    return out


def _mis_host(mode, c, p):
    """Documented MIS weights m_j(x) (gris.h), j = 0 canonical, from confidences c (k+1)
    and targets p_j(x) (k+1); the independent side of the check."""
    k = len(c) - 1
    if mode == "constant":
        return c / c.sum()
    if mode == "balance":
        return c * p / np.sum(c * p)
    m = np.zeros(k + 1)
    for i in range(1, k + 1):
        m[i] = c[i] * p[i] / (c[i] * p[i] + c[0] / k * p[0]) / k
        m[0] += (c[0] / k * p[0]) / (c[0] / k * p[0] + c[i] * p[i]) / k
    if mode == "defensive-pairwise":
        m = k * m / (k + 1)
        m[0] += 1 / (k + 1)
    return m


@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("mode", MODES)
def test_mis_weights_partition_of_unity(device, gris_prog, mode, k):
    rng = np.random.default_rng(2110 + k)
    lights, alias = _lights()
    g = 64
    surf = _floor_surfaces(rng, g * (k + 1))
    eye = np.array([0.3, 1.5, 2.5])
    sel = np.zeros((len(surf), 4))
    x = rng.random((g, 2)).astype(np.float32)
    sel[:, 1:3] = np.repeat(x, k + 1, axis=0)  # all inputs of config g hold the same x
    p = _targets(device, lights, alias, surf, eye, sel).reshape(g, k + 1)
    assert np.all(p > 0)  # equal supports: every surface sees x
    conf = rng.choice([0.5, 1.0, 3.0, 7.0, 20.0], (g, k + 1))
    m_dev = np.zeros((g, k + 1))
    for j in range(k + 1):
        res = _reservoirs(len(surf))
        res["light"] = 0
        res["u"], res["v"] = sel[:, 1], sel[:, 2]
        res["target"] = p.ravel()
        res["confidence"] = conf.ravel()
        res["ucw"] = np.tile(np.eye(k + 1)[j], g)
        res["weight_sum"] = res["ucw"] * res["target"]
        out = _combine(device, gris_prog, lights, alias, surf, res, k, np.inf, mode, eye)
        m_dev[:, j] = out["ucw"]
        np.testing.assert_allclose(out["confidence"], conf.sum(1), rtol=TOL)  # confidences add
    np.testing.assert_allclose(m_dev.sum(1), 1.0, rtol=0, atol=10 * TOL)
    m_host = np.array([_mis_host(mode, conf[i], p[i].astype(np.float64)) for i in range(g)])
    np.testing.assert_allclose(m_dev, m_host, rtol=1e-4, atol=1e-6)
    # negative control: pairwise without splitting the canonical's confidence k ways
    # (c_0 instead of c_0 / k) is not a partition of unity at these configurations
    if mode == "pairwise" and k > 1:
        bad = np.zeros((g, k + 1))
        for i in range(1, k + 1):
            bad[:, i] = conf[:, i] * p[:, i] / (conf[:, i] * p[:, i] + conf[:, 0] * p[:, 0]) / k
            c0k = conf[:, 0] / k * p[:, 0]  # canonical terms as documented
            bad[:, 0] += c0k / (c0k + conf[:, i] * p[:, i]) / k
        assert np.mean(np.abs(bad.sum(1) - 1) > 10 * TOL) > 0.5


def test_gris_confidence_cap(device, gris_prog):
    """c_out = c_0 + sum_i min(c_i, cap) whatever the inputs hold (empty ones too)."""
    rng = np.random.default_rng(2111)
    lights, alias = _lights()
    k, g = 3, 64
    surf = _floor_surfaces(rng, g * (k + 1))
    res = _reservoirs(len(surf))
    res["confidence"] = rng.choice([0.5, 2.0, 30.0, 400.0], len(surf))
    cap = 10.0
    out = _combine(device, gris_prog, lights, alias, surf, res, k, cap, "pairwise", np.array([0.0, 1.5, 2.0]))
    c = res["confidence"].reshape(g, k + 1)
    np.testing.assert_allclose(out["confidence"], c[:, 0] + np.minimum(c[:, 1:], cap).sum(1), rtol=TOL)
    assert np.any(c[:, 1:] > cap)  # the cap was exercised


# --------------------------------------------------------------------------------------
# The real temporal and spatial passes on host-made buffers
W = 64  # one row of pixels: one work group


def _params(lights, stage, **kw):
    """The frame's parameters and the ``stage``'s (a struct of layout.PARAMS), each
    ``kw`` set in whichever of the two has that field."""
    p, s = layout.FRAME_PARAMS.zeros(1), layout.PARAMS[stage].zeros(1)
    p["width"], p["height"], p["samples_per_pixel"] = W, 1, 1
    p["light_count"] = len(lights)
    s["normal_threshold"], s["depth_threshold"] = 0.5, 0.5
    p["seed"], p["frame"] = 3, 1
    for key, v in kw.items():
        (p if key in p.dtype.names else s)[key] = f4(v)[None] if key.endswith(("origin", "forward")) else v
    return p, s


def _run_pass(device, p, lights, alias, params, returned, **inputs):
    """Launch the declared pass ``p`` (clrestir/passes.py) on one row of W pixels with
    the host arrays ``inputs`` bound by name, and ``params`` (the frame's and the
    stage's struct, from _params); returns the array named ``returned``."""
    launch = DeclaredPass(device, p, {"CLR_BSDF_KINDS": 2, "CLR_LIGHT_KINDS": 1})
    bufs = {k: upload(device, a, MF.READ_WRITE) for k, a in inputs.items()}
    eb = upload(device, np.zeros(C["CLR_ERR_COUNT"], np.uint32), MF.READ_WRITE)
    frame, stage = params
    launch(W, C["CLR_LOCAL_SIZE"], lights=upload(device, lights), alias=upload(device, alias), **bufs, errors=eb,
           params=upload(device, frame), **{p.params[0]: upload(device, stage)})
    result = np.empty_like(inputs[returned])
    cl.enqueue_copy(device.queue, result, bufs[returned])
    errs = np.empty(C["CLR_ERR_COUNT"], np.uint32)
    cl.enqueue_copy(device.queue, errs, eb)
    assert not errs.any(), errs
    return result


def _temporal(device, lights, alias, surf, prev_surf, prev_res, cur_res, **kw):
    """The temporal pass. The history test compares the previous surface's depth with
    the point's depth along the previous camera's axis (restir/neighbors.h
    history_depth): a camera looking straight down from the eyes used here sees the
    floor points (y in [0, 0.3]) at depths 1.0-1.5, which agree with _floor_surfaces'
    depth of 1 within the threshold of 0.5."""
    kw.setdefault("prev_cam_forward", (0.0, -1.0, 0.0))
    params = _params(lights, "temporal", **kw)
    return _run_pass(device, passes.TEMPORAL, lights, alias, params, "reservoirs", surfaces=surf,
                     prev_surfaces=prev_surf, prev_reservoirs=prev_res, reservoirs=cur_res)


def _canonical(device, lights, alias, surf, eye, rng):
    """Current reservoirs: each pixel holds a lit light point x with W = 1."""
    sel = np.zeros((len(surf), 4))
    sel[:, 1:3] = rng.random((len(surf), 2)).astype(np.float32)
    p = _targets(device, lights, alias, surf, eye, sel)
    res = _reservoirs(len(surf))
    res["light"], res["u"], res["v"] = 0, sel[:, 1], sel[:, 2]
    res["target"], res["ucw"], res["weight_sum"] = p, 1.0, p
    return res, sel, p


@pytest.mark.parametrize("cap", [1.0, 20.0])
def test_temporal_confidence_cap(device, cap):
    """After temporal reuse c <= (H + 1) c_current: a history of confidence 1000 is
    capped at H c_current (c_out = c_current + min(c_prev, H c_current) exactly); a
    history below the cap is kept whole."""
    rng = np.random.default_rng(2112)
    lights, alias = _lights()
    surf = _floor_surfaces(rng, W)
    eye = np.array([0.0, 1.5, 2.0])
    cur, _, _ = _canonical(device, lights, alias, surf, eye, rng)
    cur["confidence"] = rng.choice([1.0, 2.0, 4.0], W)
    prev = _reservoirs(W)
    prev["confidence"] = np.where(np.arange(W) % 2 == 0, 1000.0, 0.5)
    out = _temporal(device, lights, alias, surf, surf, prev, cur, cam_origin=eye, prev_cam_origin=eye,
                    cap=cap, mis=layout.MIS_MODES["pairwise"])
    expect = cur["confidence"] + np.minimum(prev["confidence"], cap * cur["confidence"])
    np.testing.assert_allclose(out["confidence"], expect, rtol=TOL)
    assert np.all(out["confidence"] <= (cap + 1) * cur["confidence"] * (1 + TOL))


@pytest.mark.parametrize("moved", [False, True], ids=["static", "moved"])
@pytest.mark.parametrize("mode", ["balance", "pairwise"])
def test_temporal_target_uses_previous_camera(device, mode, moved):
    """The history's target p_1(x_0) in the canonical's MIS weight is evaluated on the
    previous surface seen from the previous eye (docs/algorithm.md §2.3). With an empty
    history (so only the canonical is streamed) W_out = m_0 = c_0 p_0 / (c_0 p_0 + c_1 p_1)
    for k = 1 in both modes; the eye moves by 1.2 units over glossy surfaces, so p_1
    from the current eye differs (negative control, same check). 'moved': motion
    vectors of +1 px and a different previous G-buffer, so the history's surface is
    prev_surfaces[pixel + 1] (the surface at the current pixel index gives another
    weight: second negative control); the last pixel has no history (unchanged)."""
    rng = np.random.default_rng(2113)
    lights, alias = _lights()
    surf = _floor_surfaces(rng, W)
    eye, prev_eye = np.array([0.0, 1.5, 2.0]), np.array([1.2, 1.3, 1.6])
    cur, sel, p0 = _canonical(device, lights, alias, surf, eye, rng)
    c0, c1 = 2.0, 5.0
    cur["confidence"] = c0
    prev = _reservoirs(W)
    prev["confidence"] = c1
    prev_surf = _floor_surfaces(np.random.default_rng(2115), W) if moved else surf.copy()
    if moved:
        surf["motion"][:, 0] = 1.0
    out = _temporal(device, lights, alias, surf, prev_surf, prev, cur, cam_origin=eye, prev_cam_origin=prev_eye,
                    cap=20.0, mis=layout.MIS_MODES[mode])
    hist = np.roll(prev_surf, -1) if moved else prev_surf  # the history's surface of each pixel
    p1 = _targets(device, lights, alias, hist, prev_eye, sel)
    p1_wrong = _targets(device, lights, alias, hist, eye, sel)
    m0 = lambda q: c0 * p0 / (c0 * p0 + c1 * q)
    n = W - 1 if moved else W
    np.testing.assert_allclose(out["ucw"][:n], m0(p1)[:n], rtol=1e-4)
    # the configuration discriminates: the current eye's target moves m_0 beyond the tolerance
    assert np.mean(np.abs(m0(p1_wrong) / m0(p1) - 1)[:n] > 1e-3) > 0.8
    if moved:
        assert out["ucw"][-1] == 1.0 and out["confidence"][-1] == c0  # no history beyond the edge
        p1_here = _targets(device, lights, alias, prev_surf, prev_eye, sel)  # the surface at the current index
        assert np.mean(np.abs(m0(p1_here) / m0(p1) - 1)[:n] > 1e-3) > 0.8


def test_spatial_confidence_adds_accepted_neighbours(device):
    """spatial_reuse's output confidence is c_0 plus the confidence of each accepted
    neighbour (no cap): c_out - c_0 is a sum of n or fewer terms of 1 or 0.25 (a
    checkerboard of confidences 0.25 and 1), and interior pixels accept at least one."""
    rng = np.random.default_rng(2114)
    lights, alias = _lights()
    surf = _floor_surfaces(rng, W, glossy=False)
    surf["shading_normal"] = surf["geo_normal"] = f4(np.tile([0.0, 1.0, 0.0], (W, 1)))
    eye = np.array([0.0, 1.5, 2.0])
    res, _, _ = _canonical(device, lights, alias, surf, eye, rng)
    n = 4
    params = _params(lights, "spatial", cam_origin=eye, neighbors=n, radius=1.6, mis=layout.MIS_MODES["pairwise"])
    params[0]["width"], params[0]["height"] = 8, 8
    x, y = np.arange(W) % 8, np.arange(W) // 8
    res["confidence"] = np.where((x + y) % 2 == 0, 0.25, 1.0)
    out = _run_pass(device, passes.SPATIAL, lights, alias, params, "out", surfaces=surf, reservoirs=res,
                    out=layout.RESERVOIR.zeros(W))
    extra = out["confidence"] - res["confidence"]
    assert np.all(extra >= -TOL) and np.all(extra <= n + TOL)
    # every accepted neighbour adds 1 or 0.25: the sum is a multiple of 0.25 no larger than n
    np.testing.assert_allclose(np.round(extra * 4) / 4, extra, atol=1e-5)
    interior = (x > 0) & (x < 7) & (y > 0) & (y < 7)
    assert np.all(extra[interior] >= 0.25 - TOL)
    # negative control: confidence not added would give extra = 0 everywhere
    assert np.mean(extra[interior]) > 1.0
