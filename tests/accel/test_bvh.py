"""BVH build (clrestir/accel/build.py) and traversal (kernels/scene/bvh.h) against a float64
brute-force Moeller-Trumbore oracle, on triangle soups and closed meshes."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from clrestir import accel
from clrestir.accel import build as B
from bvh_yardsticks import build_yardstick
from clrestir import layout, program
from conftest import TEST_KERNELS
from meshes import box, closed_mesh_interior, edge_targets, icosphere, random_dirs, soup, tri_arrays
from probes import upload

# ---------------------------------------------------------------------------------
# Oracle


def brute_force(o, d, v0, v1, v2, tmax=np.inf, chunk=256):
    """float64 Moeller-Trumbore, closest hit with t in (0, tmax).

    Returns t (inf on a miss), triangle (-1), b1, b2, ``near``: some triangle with
    t in (0, tmax) is passed within 1e-5 (barycentric) of its boundary, from inside
    or outside, so float32 may legitimately decide either way, and the
    second-closest t (to spot ties)."""
    o, d = np.asarray(o, float), np.asarray(d, float)
    a, e1, e2 = (np.asarray(x, float) for x in (v0, np.asarray(v1, float) - v0, np.asarray(v2, float) - v0))
    n = len(o)
    tmax_all = np.broadcast_to(np.asarray(tmax, float), (n,))
    out = [np.full(n, np.inf), np.full(n, -1), np.zeros(n), np.zeros(n), np.zeros(n, bool), np.full(n, np.inf)]
    for s in range(0, n, chunk):
        oo, dd = o[s:s + chunk, None, :], d[s:s + chunk, None, :]
        tm = tmax_all[s:s + chunk, None]
        p = np.cross(dd, e2[None])
        det = np.sum(e1[None] * p, -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            sv = oo - a[None]
            u = np.sum(sv * p, -1) * inv
            q = np.cross(sv, e1[None])
            v = np.sum(dd * q, -1) * inv
            t = np.sum(e2[None] * q, -1) * inv
        in_range = (det != 0) & (t > 0) & (t < tm)
        ok = in_range & (u >= 0) & (v >= 0) & (u + v <= 1)
        # near: measured on every triangle the ray's line crosses in range, hit or
        # missed. (Flagging only triangles that were hit would miss a float64 ray
        # that passes a vertex -1e-16 outside each of its triangles.)
        mn = np.minimum(np.minimum(u, v), 1 - u - v)
        out[4][s:s + chunk] = np.any(in_range & (np.abs(mn) < 1e-5), axis=1)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        r = np.arange(len(k))
        tk = t[r, k]
        hit = np.isfinite(tk)
        out[0][s:s + chunk] = tk
        out[1][s:s + chunk] = np.where(hit, k, -1)
        out[2][s:s + chunk] = u[r, k]
        out[3][s:s + chunk] = v[r, k]
        t[r, k] = np.inf
        out[5][s:s + chunk] = t.min(axis=1)
    return out


def check_against_oracle(device, v0, v1, v2, o, d, tmax=np.inf, require_all_hit=False, build=None, min_clear=0.5):
    bvh = B.build_bvh(v0, v1, v2, **(build or {}))
    dev = accel.DeviceBvh(device, bvh, v0, v1, v2)
    t, tri, b1, b2 = accel.trace(device, dev, o, d, tmax)
    rt, rtri, rb1, rb2, near, second = brute_force(o, d, v0, v1, v2, tmax)
    hit = tri >= 0
    if require_all_hit:
        assert hit.all(), f"{(~hit).sum()} rays slipped through a closed mesh"
    clear = ~near
    assert clear.mean() >= min_clear  # the comparison is not vacuous
    assert (hit == np.isfinite(rt))[clear].all(), "hit/miss disagrees with the oracle"
    both = hit & np.isfinite(rt)
    # float32 error in t scales with the coordinates (|o|, |v| ~ 1 here), not with t:
    # ~100 ulps of the scene scale per unit |dir| allows for non-grazing float32 rounding.
    scale = max(np.abs(np.asarray(v0)).max(), np.abs(np.asarray(o)).max(), 1.0)
    dlen = np.linalg.norm(np.asarray(d, float), axis=1)
    cmp = both & clear
    assert np.all(np.abs(t[cmp] - rt[cmp]) <= 1e-5 * rt[cmp] + 1e-5 * scale / dlen[cmp])
    input_tri = np.where(hit, bvh.order[np.maximum(tri, 0)], -1)
    unique = both & clear & (second > rt * (1 + 1e-4) + 1e-6)
    assert (input_tri[unique] == rtri[unique]).all()
    np.testing.assert_allclose(b1[unique], rb1[unique], atol=1e-4)
    np.testing.assert_allclose(b2[unique], rb2[unique], atol=1e-4)
    assert np.all(t[~hit] == np.inf)
    return bvh, dev, (t, tri), (rt, rtri)


# ---------------------------------------------------------------------------------
# Build


def _check_structure(bvh, v0, v1, v2):
    n = len(v0)
    assert np.array_equal(np.sort(bvh.order), np.arange(n))
    nodes = bvh.nodes
    lo = np.minimum(np.minimum(v0, v1), v2)[bvh.order]
    hi = np.maximum(np.maximum(v0, v1), v2)[bvh.order]
    covered = np.zeros(n, int)
    for side, cnt in (("l", "left_count"), ("r", "right_count")):
        ref = nodes["left" if side == "l" else "right"]
        for i in np.flatnonzero(ref < 0):
            first, k = ~ref[i], nodes[cnt][i]
            covered[first:first + k] += 1
            assert (lo[first:first + k] >= nodes[side + "min"][i, :3]).all()
            assert (hi[first:first + k] <= nodes[side + "max"][i, :3]).all()
        inner = ref[ref >= 0]
        assert (inner > 0).all() and (inner < len(nodes)).all()
    assert (covered == 1).all(), "every triangle in exactly one leaf"


def build_case(case, rng):
    """Triangle arrays (float32) of a named build-test input: "soup", "icosphere",
    "box", "coincident" (500 copies of one triangle), "wide" (extents whose squared
    areas overflow float32), "one" and "few" (1 and 7 triangles)."""
    if case == "soup":
        v = soup(rng, 5000, 0.02)
    elif case == "icosphere":
        v = tri_arrays(*icosphere(4))
    elif case == "box":
        v = tri_arrays(*box(12))
    elif case == "coincident":
        v = [np.repeat(x[:1], 500, axis=0) for x in soup(rng, 1)]
    elif case == "wide":
        v = [x * 1e18 for x in soup(rng, 2000, 0.05)]
    elif case == "one":
        v = soup(rng, 1)
    elif case == "few":
        v = soup(rng, 7)
    else:
        raise ValueError(case)
    return [np.asarray(x, np.float32) for x in v]


@pytest.mark.parametrize("case", ["soup", "one", "coincident", "degenerate", "icosphere"])
def test_bvh_build_structure(case):
    rng = np.random.default_rng(7)
    if case == "soup":
        v = soup(rng, 3000)
    elif case == "one":
        v = soup(rng, 1)
    elif case == "coincident":
        v = [np.repeat(x[:1], 300, axis=0) for x in soup(rng, 1)]
    elif case == "degenerate":  # zero-area: points and collinear slivers
        p = rng.random((200, 3))
        v = [p, p, p + rng.random((200, 1)) * np.array([1.0, 0, 0]) * (rng.random((200, 1)) < 0.5)]
    else:
        v = tri_arrays(*icosphere(3))
    v = [np.asarray(x, np.float32) for x in v]
    bvh = B.build_bvh(*v)
    _check_structure(bvh, *v)
    assert 1 <= bvh.depth < layout.CONSTANTS["CLR_BVH_STACK_SIZE"]
    assert np.isfinite(bvh.sah_cost) and bvh.sah_cost >= 1.0


def test_bvh_sah_beats_median_split():
    rng = np.random.default_rng(3)
    for v in (soup(rng, 4000, 0.02), tri_arrays(*icosphere(4)), tri_arrays(*box(12))):
        sah = B.build_bvh(*v).sah_cost
        med = build_yardstick(*v, method="median").sah_cost
        assert sah < 0.97 * med, (sah, med)


@pytest.mark.parametrize("case", ["soup", "icosphere", "box", "coincident", "wide"])
@pytest.mark.parametrize("sample", [None, 64])
def test_bvh_fast_build_matches_full_sah(monkeypatch, case, sample):
    """The default build ("sah", _build_fast) gives a valid tree within 10 % of the
    full binned-SAH build's cost, also when large nodes are costed on a sample
    (SAH_SAMPLE lowered so that several levels are sampled)."""
    if sample is not None:
        monkeypatch.setattr(B, "SAH_SAMPLE", sample)
    v = build_case(case, np.random.default_rng(43))
    fast = B.build_bvh(*v)
    _check_structure(fast, *v)
    assert 1 <= fast.depth < layout.CONSTANTS["CLR_BVH_STACK_SIZE"]
    full = build_yardstick(*v)
    _check_structure(full, *v)
    assert np.isfinite(fast.sah_cost) and fast.sah_cost <= 1.10 * full.sah_cost, (fast.sah_cost, full.sah_cost)
    assert B.sah_cost(fast.nodes) == fast.sah_cost


@pytest.mark.parametrize("case", ["soup", "icosphere", "box", "coincident", "wide", "one", "few"])
@pytest.mark.parametrize("finish", [4, 32, 64])
def test_bvh_fast_build_small_node_finisher(monkeypatch, case, finish):
    """_finish_small (Morton-sorted ranges, every cut costed) at several finisher
    sizes, on small inputs too: a valid tree within 10 % of the full build."""
    monkeypatch.setattr(B, "FAST_FINISH", finish)
    monkeypatch.setattr(B, "SAH_SAMPLE", 64)
    v = build_case(case, np.random.default_rng(45))
    fast = B.build_bvh(*v)
    _check_structure(fast, *v)
    assert 1 <= fast.depth < layout.CONSTANTS["CLR_BVH_STACK_SIZE"]
    full = build_yardstick(*v)
    assert np.isfinite(fast.sah_cost) and fast.sah_cost <= 1.10 * full.sah_cost, (fast.sah_cost, full.sah_cost)
    assert B.sah_cost(fast.nodes) == fast.sah_cost


def test_bvh_small_node_finisher_depth_cap_and_traces(device):
    rng = np.random.default_rng(46)
    n = 3000
    v0, v1, v2 = soup(rng, n, 0.03)
    capped = B.build_bvh(v0, v1, v2, max_sah_depth=3)
    assert capped.depth <= 3 + int(np.ceil(np.log2(n)))
    _check_structure(capped, *(x.astype(np.float32) for x in (v0, v1, v2)))
    o = rng.random((1000, 3))
    check_against_oracle(device, v0, v1, v2, o, random_dirs(rng, 1000))
    check_against_oracle(device, v0, v1, v2, o, random_dirs(rng, 1000), build={"max_sah_depth": 3})


def test_bvh_fast_build_small_inputs():
    """1 .. 2 * max_leaf triangles: a root leaf or a shallow valid tree."""
    rng = np.random.default_rng(44)
    for n in range(1, 10):
        v = [np.asarray(x, np.float32) for x in soup(rng, n)]
        bvh = B.build_bvh(*v)
        _check_structure(bvh, *v)
        assert bvh.depth >= 1 and len(bvh.nodes) >= 1


def test_bvh_depth_cap_halves_nodes_and_traces(device):
    # Below max_sah_depth nodes are halved by count, so depth <= cap + ceil(log2 N):
    # what keeps pathological (SAH-peeling) inputs within CLR_BVH_STACK_SIZE.
    rng = np.random.default_rng(5)
    n = 3000
    v0, v1, v2 = soup(rng, n, 0.03)
    free = B.build_bvh(v0, v1, v2, max_sah_depth=1000)
    capped = B.build_bvh(v0, v1, v2, max_sah_depth=3)
    assert capped.depth <= 3 + int(np.ceil(np.log2(n))) < free.depth + 3
    _check_structure(capped, *(x.astype(np.float32) for x in (v0, v1, v2)))
    assert capped.sah_cost > free.sah_cost
    o = rng.random((1000, 3))
    check_against_oracle(device, v0, v1, v2, o, random_dirs(rng, 1000), build={"max_sah_depth": 3})


# ---------------------------------------------------------------------------------
# Traversal


def test_bvh_closest_hit_matches_oracle_on_soup(device):
    rng = np.random.default_rng(11)
    v0, v1, v2 = soup(rng, 1500)
    o = rng.random((3000, 3)) * 1.6 - 0.3
    d = random_dirs(rng, 3000) * rng.uniform(0.5, 2.0, (3000, 1))  # t is parametric
    tmax = rng.uniform(0.2, 3.0, 3000)
    _, _, (t, _), _ = check_against_oracle(device, v0, v1, v2, o, d, tmax)
    assert 0.2 < np.isfinite(t).mean() < 0.95  # the rays exercise both outcomes


def test_bvh_degenerate_and_coincident_inputs_trace(device):
    rng = np.random.default_rng(12)
    p = rng.random((100, 3))
    v0, v1, v2 = soup(rng, 300)
    # zero-area triangles mixed in, plus 50 copies of one triangle
    v0 = np.concatenate([v0, p, np.repeat(v0[:1], 50, 0)])
    v1 = np.concatenate([v1, p, np.repeat(v1[:1], 50, 0)])
    v2 = np.concatenate([v2, p + [0.1, 0, 0], np.repeat(v2[:1], 50, 0)])
    o = rng.random((1000, 3)) * 1.6 - 0.3
    d = random_dirs(rng, 1000)
    check_against_oracle(device, v0, v1, v2, o, d)
    # a single triangle
    tri = [np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])]
    o = np.c_[rng.random((200, 2)) * 1.2 - 0.1, np.full(200, 1.0)]
    _, _, (t, _), _ = check_against_oracle(device, *tri, o, np.tile([0.0, 0, -1], (200, 1)))
    assert np.isfinite(t).sum() > 50


@pytest.mark.parametrize("mesh", ["icosphere", "box"])
def test_bvh_closed_mesh_interior_rays_all_hit(device, mesh):
    rng = np.random.default_rng(13)
    v, f, o = closed_mesh_interior(rng, mesh, 2000)
    check_against_oracle(device, *tri_arrays(v, f), o, random_dirs(rng, 2000), require_all_hit=True)


@pytest.mark.parametrize("mesh", ["icosphere", "box"])
def test_bvh_rays_at_shared_edges_and_vertices_hit(device, mesh):
    """Rays from outside aimed exactly at vertices and edge points must hit."""
    rng = np.random.default_rng(17)
    v, f = icosphere(2, 1.5, (1.0, 2.0, -3.0)) if mesh == "icosphere" else box(4, (-1, -1, -1), (1, 1, 1))
    v0, v1, v2 = tri_arrays(v, f)
    targets, center, out = edge_targets(rng, v, f)
    # Outward normals of the faces that contain each target (the meshes are convex).
    fv = v[f].astype(float)
    fn = np.cross(fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    fn *= np.sign(np.sum(fn * (fv.mean(axis=1) - center), 1))[:, None]
    rel = targets[:, None, :].astype(float) - fv[None, :, 0]
    on_plane = np.abs(np.sum(rel * fn[None], -1)) < 1e-6
    e1, e2 = fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0]
    bary = np.linalg.solve(np.stack([e1, e2, fn], -1)[None], rel[..., None])[..., 0]
    incident = on_plane & (bary[..., 0] >= -1e-6) & (bary[..., 1] >= -1e-6) & (bary[..., :2].sum(-1) <= 1 + 1e-6)
    assert incident.any(axis=1).all()
    # From outside along the inward radial direction, and tilted away from it. A
    # tilted ray must enter the solid at the target (dot with every incident face's
    # outward normal < -0.2): one that only grazes an edge or vertex may miss.
    rays = []
    for tilt in (0.0, 0.7):
        dirs_in = -(out + tilt * random_dirs(rng, len(targets)))
        dhat = dirs_in / np.linalg.norm(dirs_in, axis=1, keepdims=True)
        cos_in = np.where(incident, np.einsum("ti,fi->tf", dhat, fn), -np.inf).max(axis=1)
        shallow = cos_in > -0.2
        dirs_in[shallow] = -out[shallow]
        if tilt:
            assert shallow.mean() < 0.5  # most rays stay tilted
        rays.append((targets - 2.0 * dirs_in, 2.0 * dirs_in))
    if mesh == "box":  # axis-aligned rays: direction components exactly 0
        for axis in range(3):
            d = np.zeros((len(targets), 3), np.float32)
            d[:, axis] = -np.sign(targets[:, axis] + (targets[:, axis] == 0))
            rays.append((targets - 3.0 * d, 3.0 * d))
    for o, d in rays:
        # An axis-aligned ray at a point of a face parallel to it runs inside that
        # face's plane and must hit the perpendicular face exactly on its edge.
        # (aimed at edges by construction: almost no ray is clear of a boundary)
        _, _, (t, tri), _ = check_against_oracle(device, v0, v1, v2, o, d, min_clear=0.0)
        assert (tri >= 0).all(), "a ray slipped between triangles"
        assert (t <= 1.0 + 1e-5).all()


def test_bvh_occlusion_agrees_with_closest_hit(device):
    rng = np.random.default_rng(19)
    v, f = icosphere(2, 0.3, (0.5, 0.5, 0.5))
    s0, s1, s2 = soup(rng, 800)
    v0, v1, v2 = (np.concatenate([a, b]) for a, b in zip(tri_arrays(v, f), (s0, s1, s2)))
    bvh = B.build_bvh(v0, v1, v2)
    dev = accel.DeviceBvh(device, bvh, v0, v1, v2)
    o = rng.random((4000, 3)) * 1.6 - 0.3
    d = random_dirs(rng, 4000)
    tmax = rng.uniform(0.05, 2.0, 4000)
    t, _, _, _ = accel.trace(device, dev, o, d, np.inf)
    occ = accel.occluded(device, dev, o, d, tmax)
    clear = np.abs(t - tmax) > 1e-5 * tmax
    assert np.array_equal(occ[clear], (t < tmax)[clear])
    assert 0.1 < occ.mean() < 0.9


def test_bvh_stack_overflow_is_counted(device):
    rng = np.random.default_rng(23)
    v0, v1, v2 = soup(rng, 3000, 0.03)
    bvh = B.build_bvh(v0, v1, v2)
    assert bvh.depth > 4
    dev = accel.DeviceBvh(device, bvh, v0, v1, v2)
    o = rng.random((1000, 3))
    d = random_dirs(rng, 1000)
    (t_ok, _, _, _), err_ok = accel.trace(device, dev, o, d, np.inf, return_errors=True)
    assert err_ok[layout.CONSTANTS["CLR_ERR_STACK_OVERFLOW"]] == 0
    tiny = {"CLR_BVH_TRAVERSAL_STACK": 1}
    (t, _, _, _), err = accel.trace(device, dev, o, d, np.inf, defines=tiny, return_errors=True)
    overflows = err[layout.CONSTANTS["CLR_ERR_STACK_OVERFLOW"]]
    assert 0 < overflows <= len(o)  # counted once per affected ray
    # a ray that lost a subtree still reports only real hits, never a closer one
    assert np.all(t >= t_ok * (1 - 1e-6))
    with pytest.raises(accel.TraversalError):
        accel.occluded(device, dev, o, d, np.inf, defines=tiny)


# ---------------------------------------------------------------------------------
# ray_offset and bvh_visible


def _probe_program(device, no_offset=False):
    return program.build(device, [TEST_KERNELS / "bvh_probe.cl"], {"CLR_TEST_NO_OFFSET": 1} if no_offset else {})


def _run(device, kernel, n, args, outs):
    mf = cl.mem_flags
    ctx, q = device.context, device.queue
    errors = np.zeros(layout.CONSTANTS["CLR_ERR_COUNT"], np.uint32)
    bufs = [upload(device, a) for a in args]
    ebuf = upload(device, errors, mf.READ_WRITE)
    hosts = [np.empty(shape, dt) for shape, dt in outs]
    obufs = [cl.Buffer(ctx, mf.WRITE_ONLY, h.nbytes) for h in hosts]
    g = (n + 63) // 64 * 64
    kernel(q, (g,), (64,), *bufs, ebuf, *obufs, np.uint32(n))
    for h, b in zip(hosts, obufs):
        cl.enqueue_copy(q, h, b)
    cl.enqueue_copy(q, errors, ebuf)
    q.finish()
    assert not errors.any()
    return hosts


def _surface_samples(rng, tris, n, tri=None):
    tri = rng.integers(0, len(tris), n) if tri is None else np.asarray(tri)
    u = np.sqrt(rng.random(n))  # uniform on the triangle
    w = rng.random(n)
    b1, b2 = u * (1 - w), u * w
    s = np.zeros((n, 4), np.float32)
    s[:, 0] = tri.astype(np.int32).view(np.float32)
    s[:, 1], s[:, 2] = b1, b2
    v0, v1, v2 = (tris[k][tri, :3].astype(float) for k in ("v0", "v1", "v2"))
    normal = np.cross(v1 - v0, v2 - v0)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return tri, s, normal


@pytest.mark.parametrize("scale", [1.0, 1e4])
def test_bvh_ray_offset_leaving_surface_does_not_rehit(device, scale):
    """Rays leaving a convex mesh outward miss everything; inward ones hit another triangle."""
    rng = np.random.default_rng(29)
    center = np.array([0.3, -0.7, 0.2]) * scale
    v, f = icosphere(3, 0.5 * scale, center)
    v0, v1, v2 = tri_arrays(v, f)
    bvh = B.build_bvh(v0, v1, v2)
    dev = accel.DeviceBvh(device, bvh, v0, v1, v2)
    n = 4000
    tri, s, normal = _surface_samples(rng, dev.tris, n)
    d = random_dirs(rng, n)
    outward = np.sum(d * normal, 1) > 0
    d4 = layout.pack_float4(d)
    kernel = _probe_program(device).kernel("bvh_probe_leave")
    hits, hit_tri = _run(device, kernel, n, [bvh.nodes, dev.tris, s, d4], [((n, 4), np.float32), ((n,), np.int32)])
    assert (hit_tri[outward] == -1).all(), "an outward ray re-hit the convex mesh"
    assert (hit_tri[~outward] >= 0).all(), "an inward ray escaped the closed mesh"
    assert (hit_tri[~outward] != tri[~outward]).all(), "an inward ray re-hit its own triangle"
    # negative control: without the offset the same rays do re-hit their own surface
    kernel = _probe_program(device, no_offset=True).kernel("bvh_probe_leave")
    _, raw_tri = _run(device, kernel, n, [bvh.nodes, dev.tris, s, d4], [((n, 4), np.float32), ((n,), np.int32)])
    assert (raw_tri == tri).sum() > 20


def _visible_oracle(dev, a_tri, a, b_tri, b, occluders, punctual_scale=None):
    """Surface points of the samples in float64, and the float64 segment test against
    ``occluders`` only: blocked, near (some occluder crossed within 1e-5 of its boundary)."""
    def point(tri, s):
        w = np.c_[1 - s[:, 1] - s[:, 2], s[:, 1:3]].astype(float)
        return np.einsum("ni,nij->nj", w, np.stack([dev.tris[k][tri, :3] for k in ("v0", "v1", "v2")], 1).astype(float))

    pa, pb = point(a_tri, a), point(b_tri, b)
    pb *= np.where(b[:, 3] != 0, b[:, 3], 1.0)[:, None]
    rt, _, _, _, near, _ = brute_force(pa, pb - pa, *occluders, tmax=1.0)
    return np.isfinite(rt), near


def test_bvh_visible_between_surface_points(device):
    """Two-point visibility inside a convex sphere around a small occluder: only the
    occluder can block (the chord of a convex mesh stays inside it), including for
    pairs on one triangle, whose segment lies in the surface itself."""
    rng = np.random.default_rng(31)
    vb, fb = icosphere(3, 1.0)
    vs, fs = icosphere(2, 0.3, (0.1, 0.0, 0.0))
    big = tri_arrays(vb, fb)
    small = tri_arrays(vs, fs)
    v0, v1, v2 = (np.concatenate([a, b]) for a, b in zip(big, small))
    bvh = B.build_bvh(v0, v1, v2)
    dev = accel.DeviceBvh(device, bvh, v0, v1, v2)
    on_big_tris = np.flatnonzero(bvh.order < len(fb))  # BVH indices of the big sphere
    n, n_same = 3000, 400
    a_tri, a, _ = _surface_samples(rng, dev.tris, n, rng.choice(on_big_tris, n))
    b_tri = np.concatenate([a_tri[:n_same], rng.choice(on_big_tris, n - n_same)])
    b_tri, b, _ = _surface_samples(rng, dev.tris, n, b_tri)  # the first n_same: same triangle as a
    b[n // 2:, 3] = 0.95  # second half: b is a punctual end inside the big sphere
    kernel = _probe_program(device).kernel("bvh_probe_visible")
    (vis,) = _run(device, kernel, n, [bvh.nodes, dev.tris, a, b], [((n,), np.uint32)])
    blocked, near = _visible_oracle(dev, a_tri, a, b_tri, b, small)
    same = np.arange(n) < n_same
    assert not near[same].any() and not blocked[same].any()
    assert vis[same].all(), "a segment inside one triangle was blocked by that triangle"
    clear = ~near
    assert np.array_equal(vis[clear].astype(bool), ~blocked[clear])
    assert 0.05 < blocked[clear].mean() < 0.95


def test_bvh_visible_between_coplanar_triangles(device):
    """Points on a tessellated floor see each other (the segment lies in the floor)
    unless a box standing through the floor is in the way."""
    rng = np.random.default_rng(37)
    k = 8
    g = np.linspace(-1.0, 1.0, k + 1)
    gv = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    gv = np.c_[gv, np.full(len(gv), 0.25)]  # floor plane z = 0.25 (exact in float32)
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    c = (i * (k + 1) + j).ravel()
    gf = np.concatenate([np.stack([c, c + k + 1, c + k + 2], 1), np.stack([c, c + k + 2, c + 1], 1)])
    floor = tri_arrays(gv, gf)
    occ = tri_arrays(*box(1, (-0.3, -0.2, 0.1), (0.2, 0.3, 0.4)))
    v0, v1, v2 = (np.concatenate([a, b]) for a, b in zip(floor, occ))
    bvh = B.build_bvh(v0, v1, v2)
    dev = accel.DeviceBvh(device, bvh, v0, v1, v2)
    on_floor = np.flatnonzero(bvh.order < len(gf))
    n = 3000
    a_tri, a, _ = _surface_samples(rng, dev.tris, n, rng.choice(on_floor, n))
    b_tri, b, _ = _surface_samples(rng, dev.tris, n, rng.choice(on_floor, n))
    kernel = _probe_program(device).kernel("bvh_probe_visible")
    (vis,) = _run(device, kernel, n, [bvh.nodes, dev.tris, a, b], [((n,), np.uint32)])
    blocked, near = _visible_oracle(dev, a_tri, a, b_tri, b, occ)
    clear = ~near
    assert clear.mean() > 0.9
    assert np.array_equal(vis[clear].astype(bool), ~blocked[clear])
    assert 0.1 < blocked[clear].mean() < 0.9
