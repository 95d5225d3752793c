"""BVH8 (clrestir/bvh8.py, kernels/scene/bvh8.h) against the BVH2 traversal: the
collapse bounds its subtrees and its Triangle4 blocks hold every triangle once;
closest hits and occlusion agree ray by ray with bvh.trace / bvh.occluded. Also the
BVH4 with merged leaves (bvh4.collapse(merge_leaves=4)), the same checks."""

from __future__ import annotations

import numpy as np
import pytest

from clrestir import bvh as B
from clrestir import bvh4 as B4
from clrestir import bvh8 as B8
from clrestir import layout
from test_bvh import box, icosphere, random_dirs, soup, tri_arrays


def _both(device, v0, v1, v2, **kw):
    v0, v1, v2 = (np.asarray(x, np.float32) for x in (v0, v1, v2))
    bvh = B.build_bvh(v0, v1, v2, **kw)
    b8 = B8.collapse8(bvh)
    return bvh, b8, B.DeviceBvh(device, bvh, v0, v1, v2), B8.DeviceBvh8(device, b8, v0, v1, v2)


def _check_lanes(child, count, lo, hi, leaf_tris):
    """Wide-node invariants: every inner node but the root referenced once, a leaf
    lane's box holds its triangles (leaf_tris(node, lane) -> (K, 3, 3)), an inner
    lane's box holds its child's lanes, empty lanes are empty."""
    inner = child >= 0
    leaf = (child < 0) & (count > 0)
    refs = np.sort(child[inner])
    assert np.array_equal(refs, np.arange(1, len(child)))
    for a, c in zip(*np.nonzero(leaf)):
        t = leaf_tris(a, c).reshape(-1, 3)
        assert (t >= lo[a, c]).all() and (t <= hi[a, c]).all()
    n, lane = np.nonzero(inner)
    sub = child[n, lane]
    used = (child[sub] >= 0) | (count[sub] > 0)
    assert (np.where(used[..., None], lo[sub] >= lo[n, lane][:, None], True)).all()
    assert (np.where(used[..., None], hi[sub] <= hi[n, lane][:, None], True)).all()
    empty = ~inner & ~leaf
    assert (child[empty] == -1).all() and (lo[empty] == np.inf).all() and (hi[empty] == -np.inf).all()


def _check_structure8(bvh, b8, dbvh, v0, v1, v2):
    nodes = b8.nodes
    assert nodes.dtype.itemsize == 256 and layout.TRIANGLE4.dtype.itemsize == 160
    child, count, lo, hi = b8.lanes()
    blocks = dbvh.tris
    tv = np.stack([v0, v1, v2], 1)[bvh.order].astype(np.float32)  # (N, 3, 3) in BVH order
    n_tri = len(tv)
    ids = blocks["id"]
    # every BVH-order triangle in exactly one block lane; unused lanes repeat lane 0
    used = ids >= 0
    if n_tri:
        assert np.array_equal(np.sort(ids[used]), np.arange(n_tri))
        assert used[:, 0].all() and np.array_equal(used.sum(1), b8.leaf_count)
        p = blocks["p"].reshape(len(blocks), 3, 3, 4)  # (block, vertex, axis, lane)
        want = tv[np.where(used, ids, ids[:, :1])].transpose(0, 2, 3, 1)  # (block, vertex, axis, lane)
        assert np.array_equal(p, want)
    # leaf lanes reference consecutive blocks; together they use each block once
    leaf = (child < 0) & (count > 0)
    starts, nbs = ~child[leaf], count[leaf]
    cover = np.concatenate([np.arange(s, s + k) for s, k in zip(starts, nbs)]) if len(starts) else np.zeros(0)
    assert np.array_equal(np.sort(cover), np.arange(len(b8.leaf_first)))

    # inner lanes: prefetch hint (first leaf block of the child << 4) | min(its blocks, 15)
    inner = child >= 0
    for a, c in zip(*np.nonzero(inner)):
        sub = child[child[a, c]], count[child[a, c]]
        own = (sub[0] < 0) & (sub[1] > 0)
        nb = int(sub[1][own].sum())
        first = int((~sub[0][own]).min()) if nb else 0
        assert count[a, c] == (first << 4) | min(nb, 15)
        if nb:
            mine = np.concatenate([np.arange(~x, ~x + k) for x, k in zip(sub[0][own], sub[1][own])])
            assert np.array_equal(np.sort(mine), np.arange(first, first + nb))  # a node's leaf blocks are contiguous

    def leaf_tris(a, c):
        blk = np.arange(~child[a, c], ~child[a, c] + count[a, c])
        return tv[ids[blk][used[blk]]]

    _check_lanes(child, count, lo, hi, leaf_tris)
    assert b8.depth <= bvh.depth
    assert len(nodes) < len(bvh.nodes) or len(bvh.nodes) == 1


def _check_structure4_merged(bvh, b4, v0, v1, v2, merge):
    nodes = b4.nodes
    child, count = nodes["child"], nodes["count"].astype(np.int64)
    lo = nodes["bounds"][:, 0:3, :].transpose(0, 2, 1)
    hi = nodes["bounds"][:, 3:6, :].transpose(0, 2, 1)
    leaf = (child < 0) & (count > 0)
    # leaves are contiguous ranges that tile [0, N): BVH2 leaves or merged subtrees
    l4 = np.stack([~child[leaf], count[leaf]], 1)
    l4 = l4[np.argsort(l4[:, 0])]
    n_tri = len(bvh.order)
    if n_tri:
        assert l4[0, 0] == 0 and np.array_equal(l4[1:, 0], l4[:-1, 0] + l4[:-1, 1]) and l4[-1].sum() == n_tri
    l2 = {(~int(a), int(k)) for a, k in zip(np.r_[bvh.nodes["left"], bvh.nodes["right"]],
                                            np.r_[bvh.nodes["left_count"], bvh.nodes["right_count"]]) if a < 0 and k}
    assert all((int(a), int(k)) in l2 or k <= merge for a, k in l4)
    tv = np.stack([v0, v1, v2], 1)[bvh.order].astype(np.float32)
    _check_lanes(child, count, lo, hi, lambda a, c: tv[~child[a, c]:~child[a, c] + count[a, c]])


def _compare(device, d2, trace, occluded, o, d, tmax=np.inf, min_hit=0.0):
    """Closest hits of the BVH2 and the wide tree agree ray by ray; occlusion exactly."""
    t2, i2, b12, b22 = B.trace(device, d2, o, d, tmax)
    t4, i4, b14, b24 = trace(o, d, tmax)
    assert np.array_equal(i2 >= 0, i4 >= 0)
    hit = i2 >= 0
    assert hit.mean() >= min_hit
    assert np.allclose(t4[hit], t2[hit], rtol=1e-6, atol=0.0)
    # same triangle, except where two triangles are hit at the same t up to rounding
    # (a shared edge or vertex; see tests/test_bvh4.py)
    same = i2 == i4
    dt = np.subtract(t4, t2, out=np.zeros_like(t2), where=hit)
    tie = ~same & hit & (np.abs(dt) <= 1e-6 * np.abs(t2))
    assert (same | tie).all()
    assert tie.mean() <= 0.5
    assert np.array_equal(t2[same], t4[same]) and np.array_equal(b12[same], b14[same])
    assert np.array_equal(b22[same], b24[same])
    tm = np.broadcast_to(np.asarray(tmax, np.float32), (len(o),))
    assert np.array_equal(B.occluded(device, d2, o, d, tm), occluded(o, d, tm))
    return t4, i4, tie


def _wide(device, v0, v1, v2, which, **kw):
    """(bvh, tree, d2, trace, occluded, check) for which in {"bvh8", "bvh4m"}."""
    v0, v1, v2 = (np.asarray(x, np.float32) for x in (v0, v1, v2))
    bvh = B.build_bvh(v0, v1, v2, **kw)
    d2 = B.DeviceBvh(device, bvh, v0, v1, v2)
    if which.startswith("bvh8"):
        b8 = B8.collapse8(bvh) if which == "bvh8" else B8.collapse8(bvh, merge_leaves=4, refill=False)
        dw = B8.DeviceBvh8(device, b8, v0, v1, v2)
        return (bvh, b8, d2, lambda o, d, t: B8.trace8(device, dw, o, d, t),
                lambda o, d, t: B8.occluded8(device, dw, o, d, t), lambda: _check_structure8(bvh, b8, dw, v0, v1, v2))
    b4 = B4.collapse(bvh, merge_leaves=4)
    dw = B4.DeviceBvh4(device, b4, v0, v1, v2)
    return (bvh, b4, d2, lambda o, d, t: B4.trace4(device, dw, o, d, t),
            lambda o, d, t: B4.occluded4(device, dw, o, d, t), lambda: _check_structure4_merged(bvh, b4, v0, v1, v2, 4))


WIDE = ["bvh8", "bvh8-merge4", "bvh4m"]


@pytest.mark.parametrize("which", WIDE)
def test_wide_structure_and_hits_on_soups(device, which):
    rng = np.random.default_rng(31)
    for n, size in ((1, 0.3), (2, 0.3), (3, 0.3), (7, 0.2), (300, 0.08), (6000, 0.02)):
        v0, v1, v2 = soup(rng, n, size)
        bvh, tree, d2, trace, occ, check = _wide(device, v0, v1, v2, which)
        check()
        m = 3000
        o = rng.random((m, 3)) * 1.4 - 0.2
        d = random_dirs(rng, m)
        _compare(device, d2, trace, occ, o, d)
        _compare(device, d2, trace, occ, o, d, rng.uniform(0.01, 0.5, m))
        if n >= 300:
            tri = rng.integers(0, n, m)
            w = rng.dirichlet(np.ones(3), m)
            p = w[:, :1] * v0[tri] + w[:, 1:2] * v1[tri] + w[:, 2:] * v2[tri]
            _compare(device, d2, trace, occ, p - 2 * d, d, min_hit=0.99)


@pytest.mark.parametrize("which", WIDE)
def test_wide_empty_and_median_builds(device, which):
    rng = np.random.default_rng(37)
    o, d = rng.random((200, 3)), random_dirs(rng, 200)
    e = np.zeros((0, 3))
    bvh, tree, d2, trace, occ, check = _wide(device, e, e, e, which)
    check()
    t, i, _, _ = trace(o, d, np.inf)
    assert (i == -1).all() and np.isinf(t).all()
    assert not occ(o, d, np.inf).any()
    v0, v1, v2 = soup(rng, 2000, 0.03)
    for method in ("median", "morton"):
        bvh, tree, d2, trace, occ, check = _wide(device, v0, v1, v2, which, method=method)
        check()
        _compare(device, d2, trace, occ, rng.random((2000, 3)), random_dirs(rng, 2000))
    # BVH2 leaves larger than one 4-wide block (several Triangle4 blocks per leaf)
    bvh, tree, d2, trace, occ, check = _wide(device, v0, v1, v2, which, max_leaf=11)
    check()
    _compare(device, d2, trace, occ, rng.random((2000, 3)), random_dirs(rng, 2000))


@pytest.mark.parametrize("which", WIDE)
@pytest.mark.parametrize("mesh", ["icosphere", "box"])
def test_wide_closed_mesh_interior_and_edge_rays(device, mesh, which):
    rng = np.random.default_rng(41)
    if mesh == "icosphere":
        v, f = icosphere(3, 2.0, (0.3, -0.2, 5.0))
        o_in = (0.3, -0.2, 5.0) + random_dirs(rng, 3000) * rng.uniform(0, 1.8, (3000, 1))
    else:
        v, f = box(6, (-1.0, -2.0, 3.0), (2.0, 1.0, 4.0))
        o_in = rng.uniform((-0.99, -1.99, 3.01), (1.99, 0.99, 3.99), (3000, 3))
    v0, v1, v2 = tri_arrays(v, f)
    bvh, tree, d2, trace, occ, check = _wide(device, v0, v1, v2, which)
    check()
    _, i, _ = _compare(device, d2, trace, occ, o_in, random_dirs(rng, 3000))
    assert (i >= 0).all()  # closed: every interior ray hits
    vf = v.astype(np.float32)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    s = rng.random((len(e), 1)).astype(np.float32)
    targets = np.concatenate([vf, vf[e[:, 0]] * (1 - s) + vf[e[:, 1]] * s, 0.5 * (vf[e[:, 0]] + vf[e[:, 1]])])
    center = vf.mean(axis=0)
    out = targets - center
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    rays = [(targets + 3.0 * out, -3.0 * out), (targets + 2.0 * (out + 0.3 * random_dirs(rng, len(out))),
                                                  -2.0 * (out + 0.3 * random_dirs(rng, len(out))))]
    if mesh == "box":  # axis-aligned: direction components exactly 0, origins on slab planes
        for axis in range(3):
            dd = np.zeros((len(targets), 3), np.float32)
            dd[:, axis] = -np.sign(targets[:, axis] - center[axis] + (targets[:, axis] == center[axis]))
            rays.append((targets - 3.0 * dd, 3.0 * dd))
    for o, d in rays:
        _compare(device, d2, trace, occ, o, d)
    _, i, _ = _compare(device, d2, trace, occ, rays[0][0], rays[0][1])
    assert (i >= 0).all(), "a ray slipped between triangles"


def test_bvh8_stack_overflow_is_counted(device):
    rng = np.random.default_rng(43)
    v0, v1, v2 = soup(rng, 3000, 0.03)
    bvh, b8, d2, d8 = _both(device, v0, v1, v2)
    assert b8.depth > 2
    o, d = rng.random((1000, 3)), random_dirs(rng, 1000)
    (t_ok, _, _, _), err_ok = B8.trace8(device, d8, o, d, np.inf, return_errors=True)
    k = layout.CONSTANTS["CLR_ERR_STACK_OVERFLOW"]
    assert err_ok[k] == 0
    tiny = {"CLR_BVH8_TRAVERSAL_STACK": 1}
    (t, _, _, _), err = B8.trace8(device, d8, o, d, np.inf, defines=tiny, return_errors=True)
    assert 0 < err[k] <= len(o)  # once per affected ray
    assert np.all(t >= t_ok * (1 - 1e-6))  # only real hits, never a closer one
    with pytest.raises(B.TraversalError):
        B8.occluded8(device, d8, o, d, np.inf, defines=tiny)
    with pytest.raises(B.TraversalError):
        B8.trace8(device, d8, o, d, np.inf, defines=tiny)


def test_bvh8_portable_lane_mask_same_hits(device):
    """The non-AVX lane mask (CLR_BVH8_PORTABLE) traverses identically."""
    rng = np.random.default_rng(47)
    v0, v1, v2 = soup(rng, 3000, 0.03)
    bvh, b8, d2, d8 = _both(device, v0, v1, v2)
    o, d = rng.random((3000, 3)), random_dirs(rng, 3000)
    port = {"CLR_BVH8_PORTABLE": 1}
    a = B8.trace8(device, d8, o, d, np.inf)
    b = B8.trace8(device, d8, o, d, np.inf, defines=port)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    tm = rng.uniform(0.01, 0.5, len(o))
    assert np.array_equal(B8.occluded8(device, d8, o, d, tm), B8.occluded8(device, d8, o, d, tm, defines=port))


def _merge_reference(cref, ccnt, max_tris):
    """merge_small_subtrees by recursion: a subtree's triangle set, merged if it has at
    most max_tris triangles forming one range and every inner descendant's does too."""
    sets = {}

    def tris(n):
        if n not in sets:
            out, ok = [], True
            for r, c in zip(cref[n], ccnt[n]):
                if r >= 0:
                    t, o = tris(r)
                    out += t
                    ok &= o
                else:
                    out += list(range(~r, ~r + c))
            ok &= bool(out) and max(out) - min(out) + 1 == len(out)
            sets[n] = (out, ok)
        return sets[n]

    ref, cnt, src = cref.copy(), ccnt.copy(), np.full(cref.shape, -1, np.int64)
    for n, s in zip(*np.nonzero(cref >= 0)):
        t, ok = tris(cref[n, s])
        if ok and len(t) <= max_tris:
            ref[n, s], cnt[n, s], src[n, s] = ~min(t), len(t), cref[n, s]
    return ref, cnt, src


def test_merge_small_subtrees_matches_recursion():
    # node 1 holds triangles {0, 2}, node 2 {1, 3}: the root's set is one range, but
    # its children's are not, so nothing is merged
    cref = np.array([[1, 2], [~0, ~2], [~1, ~3]], np.int64)
    ccnt = np.array([[0, 0], [1, 1], [1, 1]], np.int64)
    for got, want in zip(B4.merge_small_subtrees(cref, ccnt, 16), (cref, ccnt, np.full((3, 2), -1))):
        assert np.array_equal(got, want)
    v0, v1, v2 = soup(np.random.default_rng(11), 3000)
    nd = B.build_bvh(v0, v1, v2).nodes
    cref = np.stack([nd["left"], nd["right"]], 1).astype(np.int64)
    ccnt = np.stack([nd["left_count"], nd["right_count"]], 1).astype(np.int64)
    for m in (4, 16):
        for got, want in zip(B4.merge_small_subtrees(cref, ccnt, m), _merge_reference(cref, ccnt, m)):
            assert np.array_equal(got, want)
