"""The ReSTIR PT hybrid shift (kernels/restir/pt/shift.h), through the probe kernels of
tests/kernels/pt_shift_probe.cl.

- Inverse: shifting a pixel's path sample to a neighbour pixel and the result back
  returns the original path: the same integrand at the source pixel (float tolerance),
  and J(there) * J(back) = 1, wherever both shifts succeed; on a diffuse and a glossy
  scene, for samples with and without a reconnection vertex (each case must occur, so
  that the test cannot pass vacuously).
- Jacobian: the analytic reconnection factor [p_y G_y] / [p_x G_x] equals the
  determinant of the finite-difference Jacobian of the same map u -> u' (cosine-sampling
  numbers at x_(k-1) -> those at y_(k-1) that reach the same x_k).
"""

import numpy as np
import pyopencl as cl
import pytest

import toy_scenes
from clrestir import layout, program
from clrestir.integrators.pt import PathRenderer
from clrestir.settings import RenderSettings
from conftest import TEST_KERNELS

PROBE = TEST_KERNELS / "pt_shift_probe.cl"
MF = cl.mem_flags


@pytest.fixture(scope="module", params=[False, True], ids=["diffuse", "glossy"])
def rendered(device, request):
    scene = toy_scenes.shadow_edge_scene(glossy=request.param)
    base = RenderSettings(integrator="pt", resolution=(32, 32), spatial_neighbors=0, mutations=0, temporal=False, max_depth=4,
                          seed=3)
    r = PathRenderer(scene, base, device)
    r.render_frame()
    return r


def _roundtrip(r, dx, dy):
    dev = r.device
    prog = program.build(dev, [PROBE], r.data.features)
    n = r.pixels
    out = np.zeros((n, 4), np.float32)
    fs = [np.zeros((n, 4), np.float32) for _ in range(3)]
    kn = np.zeros((n, 2), np.int32)
    bufs = [cl.Buffer(dev.context, MF.WRITE_ONLY, a.nbytes) for a in (out, *fs, kn)]
    scene = r.data.buffers
    names = ["nodes", "blocks", "tris", "shading", "materials", *(["texels", "tex_info"] if "texels" in scene else []),
             "lights", "alias"]
    r._write_params(0, r.integrator._pt_values(0))
    r._clear_errors()
    prog.kernel("pt_shift_roundtrip")(dev.queue, (n,), None, *[scene[k] for k in names], r.surfaces[0], r.work, *bufs,
                                      np.int32(dx), np.int32(dy), r._params["pt_params"], r._errors,
                                      r._params["params"])
    for a, b in zip((out, *fs, kn), bufs):
        cl.enqueue_copy(dev.queue, a, b)
    assert not any(r._read_errors().values())
    return out, fs[0][:, :3], fs[1][:, :3], fs[2][:, :3], kn


def test_shift_then_inverse_is_identity(rendered):
    r = rendered
    cases = {"replay": 0, "reconnection": 0}
    changed = 0
    for dx, dy in [(1, 0), (0, 2), (-3, 1), (4, -4)]:
        out, f0, f1, f2, kn = _roundtrip(r, dx, dy)
        both = (out[:, 0] == 1) & (out[:, 1] == 1)
        cases["replay"] += int((both & (kn[:, 0] == 0)).sum())
        cases["reconnection"] += int((both & (kn[:, 0] > 0)).sum())
        # float tolerance: a replay retraces the same rays from the same numbers; the
        # reconnection re-evaluates the same BSDFs along directions rebuilt from stored
        # barycentrics, so agreement is to a few ulps times the depth
        scale = np.abs(f0[both]).max(axis=1, keepdims=True)
        err = np.abs(f2[both] - f0[both]) / np.maximum(scale, 1e-30)
        assert err.max(initial=0.0) < 1e-3, f"offset {(dx, dy)}: worst relative error {err.max():.2e}"
        jj = out[both, 2] * out[both, 3]
        assert np.all(np.abs(jj - 1) < 1e-3), f"J * J_inverse: {jj.min()} .. {jj.max()}"
        # the shift changed something: the integrand at the other pixel or the Jacobian
        changed += int(((np.abs(f1[both] - f0[both]).max(axis=1) > 1e-3 * scale[:, 0])
                        | (np.abs(out[both, 2] - 1) > 1e-3)).sum())
    assert cases["replay"] > 10 and cases["reconnection"] > 10, cases
    assert changed > 10, changed


def test_reconnection_jacobian_matches_finite_differences(device):
    prog = program.build(device, [PROBE], {"CLR_LIGHT_KINDS": 1})
    rng = np.random.default_rng(5)
    u = rng.uniform(0.05, 0.95, (400, 2)).astype(np.float32)
    geom = dict(xa=(0.0, 0.0, 0.0, 0), na=(0.0, 1.0, 0.0, 0), pp=(0.0, 2.0, 0.0, 0), np=(0.2, -1.0, 0.1, 0),
                ya=(0.7, 0.3, -0.4, 0), nb=(0.3, 0.9, 0.2, 0))
    vec = {k: np.array(v, np.float32) for k, v in geom.items()}
    for k in ("na", "np", "nb"):
        vec[k][:3] /= np.linalg.norm(vec[k][:3])

    def run(points):
        points = np.ascontiguousarray(points, np.float32)
        out = np.zeros((len(points), 4), np.float32)
        ub = cl.Buffer(device.context, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=points)
        ob = cl.Buffer(device.context, MF.WRITE_ONLY, out.nbytes)
        prog.kernel("pt_edge_probe")(device.queue, (len(points),), None, ub, ob, *[vec[k] for k in geom],
                                     np.uint32(len(points)))
        cl.enqueue_copy(device.queue, out, ob)
        return out.astype(np.float64)

    def fd_det(h):
        """|det du'/du| by central differences of step h, its float32 rounding bound, and
        whether no u' wrapped: each u' in [0, 1) is off by <= 2^-24, so an entry is off
        by <= 2 * 2^-24 / (2h) and the determinant by that times the sum of |entries|."""
        cols, ok = [], np.ones(len(u), bool)
        for d in range(2):
            e = np.zeros(2, np.float32)
            e[d] = h
            a, b = run(u + e), run(u - e)
            ok &= (np.abs(a[:, 1] - b[:, 1]) < 0.25) & (a[:, 3] > 0) & (b[:, 3] > 0)  # phi seam
            cols.append((a[:, :2] - b[:, :2]) / (2 * h))
        m = np.stack([cols[0], cols[1]], axis=-1)
        det = np.abs(m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0])
        rounding = 2.0**-24 / h * np.abs(m).sum(axis=(1, 2))
        return det, rounding, ok

    base = run(u)
    det_h, round_h, ok_h = fd_det(2e-3)
    det_2h, round_2h, ok_2h = fd_det(4e-3)
    # J = 0 where y_(k-1) sees x_k from below its surface: there the shift fails (no map)
    ok = ok_h & ok_2h & (base[:, 3] > 0) & (base[:, 2] > 0) & np.isfinite(base[:, 2])
    assert ok.sum() > 300
    det = det_h[ok]
    rel = np.abs(base[ok, 2] / det - 1)
    # Bound from the finite differences' own convergence: the O(h^2) truncation error
    # at h is about |det_h - det_2h| / 3 (Richardson), give or take the two rounding
    # bounds; plus the rounding at h and 1e-5 for the float32 analytic value.
    fd_err = (np.abs(det_h[ok] - det_2h[ok]) + round_h[ok] + round_2h[ok]) / (3 * det)
    bad = rel > 3 * fd_err + round_h[ok] / det + 1e-5
    assert not bad.any(), (rel[bad][:5], fd_err[bad][:5])
    assert np.median(rel) < 1e-3, np.median(rel)
    # negative control: this geometry is one where dropping the Jacobian (J = 1) is
    # measurably wrong, so the comparison above has power
    assert np.median(np.abs(1.0 / det - 1)) > 0.1
