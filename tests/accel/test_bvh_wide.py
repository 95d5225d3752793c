"""Wide BVHs against the BVH2 traversal (accel.trace / accel.occluded on a DeviceBvh), one test per
property, parametrized over the tree kind (TREES): the BVH8 (clrestir/accel/bvh8.py,
kernels/scene/bvh8.h) as the renderer builds it, the BVH8 with leaves merged into one
Triangle4 block per four triangles without refill, and the BVH8 with the BVH2's leaves
unchanged (merge_leaves=0; the collapse of clrestir/accel/collapse.py without merging).
The collapse keeps every triangle and bounds its subtrees; closest hits and occlusion
agree ray by ray. (The 4-wide BVH4 these tests also covered was retired.)"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np
import pytest

from clrestir import accel
from clrestir.accel import build as B
from bvh_yardsticks import build_yardstick
from clrestir import layout
from meshes import closed_mesh_interior, edge_targets, random_dirs, soup, tri_arrays

# ---------------------------------------------------------------------------------
# Structure checks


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


def _check_leaf_ranges(bvh, first, count, merge):
    """Leaves (first, count) in BVH order tile [0, N), and each is a BVH2 leaf or a
    merged BVH2 subtree of at most ``merge`` triangles (merge 0: exactly the BVH2's
    leaves)."""
    l8 = np.stack([first, count], 1)
    l8 = l8[np.argsort(l8[:, 0])]
    n_tri = len(bvh.order)
    if n_tri:
        assert l8[0, 0] == 0 and np.array_equal(l8[1:, 0], l8[:-1, 0] + l8[:-1, 1]) and l8[-1].sum() == n_tri
    l2 = {(~int(a), int(k)) for a, k in zip(np.r_[bvh.nodes["left"], bvh.nodes["right"]],
                                            np.r_[bvh.nodes["left_count"], bvh.nodes["right_count"]]) if a < 0 and k}
    assert all((int(a), int(k)) in l2 or k <= merge for a, k in l8)
    if merge == 0:
        assert len(l8) == len(l2)


def _check_structure8(bvh, b8, dbvh, v0, v1, v2, merge=accel.MERGE_LEAVES):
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
    # a leaf's blocks hold its triangle range in order, four per block but the last
    for s, k in zip(starts, nbs):
        f, c = b8.leaf_first[s:s + k], b8.leaf_count[s:s + k]
        assert np.array_equal(f, f[0] + 4 * np.arange(k)) and (c[:-1] == 4).all() and 1 <= c[-1] <= 4
    n_leaf = np.array([b8.leaf_count[s:s + k].sum() for s, k in zip(starts, nbs)], np.int64)
    _check_leaf_ranges(bvh, b8.leaf_first[starts], n_leaf, merge)
    assert np.array_equal(b8.order, bvh.order)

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


# ---------------------------------------------------------------------------------
# The tree kinds


@dataclass(frozen=True)
class Tree:
    collapse: Callable  # Bvh -> wide tree
    device_bvh: type  # (device, tree, v0, v1, v2) -> device buffers
    trace: Callable  # (device, dbvh, o, d, tmax, *, defines, return_errors)
    occluded: Callable
    check: Callable  # (bvh, tree, dbvh, v0, v1, v2): structure asserts
    stack_define: str  # the traversal stack's size
    min_depth: int  # the stack-overflow soup's tree is deeper than this


_BVH8 = dict(device_bvh=accel.DeviceBvh8, trace=accel.trace, occluded=accel.occluded,
             stack_define="CLR_BVH8_TRAVERSAL_STACK", min_depth=2)
TREES = {
    "bvh8": Tree(collapse=accel.collapse8, check=_check_structure8, **_BVH8),
    "bvh8-merge4": Tree(collapse=partial(accel.collapse8, merge_leaves=4, refill=False),
                        check=partial(_check_structure8, merge=4), **_BVH8),
    "bvh8-bvh2-leaves": Tree(collapse=partial(accel.collapse8, merge_leaves=0, refill=False),
                             check=partial(_check_structure8, merge=0), **_BVH8),
}
WIDE = list(TREES)


def build(device, v0, v1, v2, kind, **kw):
    """(bvh, wide tree, BVH2 device buffers, wide device buffers); kw go to build_bvh,
    or to the yardstick build with ``method=``."""
    v0, v1, v2 = (np.asarray(x, np.float32) for x in (v0, v1, v2))
    bvh = build_yardstick(v0, v1, v2, **kw) if "method" in kw else B.build_bvh(v0, v1, v2, **kw)
    tree = TREES[kind].collapse(bvh)
    return bvh, tree, accel.DeviceBvh(device, bvh, v0, v1, v2), TREES[kind].device_bvh(device, tree, v0, v1, v2)


def _built(device, v0, v1, v2, kind, **kw):
    """build() and the structure check."""
    bvh, tree, d2, dw = build(device, v0, v1, v2, kind, **kw)
    v0, v1, v2 = (np.asarray(x, np.float32) for x in (v0, v1, v2))
    TREES[kind].check(bvh, tree, dw, v0, v1, v2)
    return bvh, tree, d2, dw


def _compare(device, kind, d2, dw, o, d, tmax=np.inf, min_hit=0.0):
    """Closest hits of the BVH2 and the wide tree agree ray by ray; occlusion exactly."""
    t2, i2, b12, b22 = accel.trace(device, d2, o, d, tmax)
    tw, iw, b1w, b2w = TREES[kind].trace(device, dw, o, d, tmax)
    assert np.array_equal(i2 >= 0, iw >= 0)
    hit = i2 >= 0
    assert hit.mean() >= min_hit
    assert np.allclose(tw[hit], t2[hit], rtol=1e-6, atol=0.0)
    # same triangle, except where two triangles are hit at the same t up to rounding
    # (a shared edge or vertex): the accept test compares t*det against best*|det|, so
    # which of them wins depends on the visiting order
    same = i2 == iw
    dt = np.subtract(tw, t2, out=np.zeros_like(t2), where=hit)
    tie = ~same & hit & (np.abs(dt) <= 1e-6 * np.abs(t2))
    assert (same | tie).all()
    assert tie.mean() <= 0.5
    assert np.array_equal(t2[same], tw[same]) and np.array_equal(b12[same], b1w[same])
    assert np.array_equal(b22[same], b2w[same])
    tm = np.broadcast_to(np.asarray(tmax, np.float32), (len(o),))
    assert np.array_equal(accel.occluded(device, d2, o, d, tm), TREES[kind].occluded(device, dw, o, d, tm))
    return tw, iw, tie


# ---------------------------------------------------------------------------------
# Tests


@pytest.mark.parametrize("kind", WIDE)
def test_wide_structure_and_hits_on_soups(device, kind):
    rng = np.random.default_rng(31)
    for n, size in ((1, 0.3), (2, 0.3), (3, 0.3), (7, 0.2), (300, 0.08), (6000, 0.02)):
        v0, v1, v2 = soup(rng, n, size)
        bvh, tree, d2, dw = _built(device, v0, v1, v2, kind)
        m = 3000
        o = rng.random((m, 3)) * 1.4 - 0.2
        d = random_dirs(rng, m)
        _compare(device, kind, d2, dw, o, d)
        _compare(device, kind, d2, dw, o, d, rng.uniform(0.01, 0.5, m))
        if n >= 300:
            # aimed at triangle interiors: most rays hit
            tri = rng.integers(0, n, m)
            w = rng.dirichlet(np.ones(3), m)
            p = w[:, :1] * v0[tri] + w[:, 1:2] * v1[tri] + w[:, 2:] * v2[tri]
            _compare(device, kind, d2, dw, p - 2 * d, d, min_hit=0.99)


@pytest.mark.parametrize("kind", WIDE)
def test_wide_empty_and_median_builds(device, kind):
    rng = np.random.default_rng(37)
    o, d = rng.random((200, 3)), random_dirs(rng, 200)
    e = np.zeros((0, 3))
    bvh, tree, d2, dw = _built(device, e, e, e, kind)
    t, i, _, _ = TREES[kind].trace(device, dw, o, d, np.inf)
    assert (i == -1).all() and np.isinf(t).all()
    assert not TREES[kind].occluded(device, dw, o, d, np.inf).any()
    v0, v1, v2 = soup(rng, 2000, 0.03)
    for method in ("median",):
        bvh, tree, d2, dw = _built(device, v0, v1, v2, kind, method=method)
        _compare(device, kind, d2, dw, rng.random((2000, 3)), random_dirs(rng, 2000))
    # BVH2 leaves larger than one 4-wide block (several Triangle4 blocks per leaf)
    bvh, tree, d2, dw = _built(device, v0, v1, v2, kind, max_leaf=11)
    _compare(device, kind, d2, dw, rng.random((2000, 3)), random_dirs(rng, 2000))


@pytest.mark.parametrize("kind", WIDE)
@pytest.mark.parametrize("mesh", ["icosphere", "box"])
def test_wide_closed_mesh_interior_and_edge_rays(device, mesh, kind):
    rng = np.random.default_rng(41)
    v, f, o_in = closed_mesh_interior(rng, mesh, 3000)
    v0, v1, v2 = tri_arrays(v, f)
    bvh, tree, d2, dw = _built(device, v0, v1, v2, kind)
    _, i, _ = _compare(device, kind, d2, dw, o_in, random_dirs(rng, 3000))
    assert (i >= 0).all()  # closed: every interior ray hits
    # from outside, aimed exactly at vertices and at points of edges
    targets, center, out = edge_targets(rng, v, f)
    rays = [(targets + 3.0 * out, -3.0 * out), (targets + 2.0 * (out + 0.3 * random_dirs(rng, len(out))),
                                                  -2.0 * (out + 0.3 * random_dirs(rng, len(out))))]
    if mesh == "box":  # axis-aligned: direction components exactly 0, origins on slab planes
        for axis in range(3):
            dd = np.zeros((len(targets), 3), np.float32)
            dd[:, axis] = -np.sign(targets[:, axis] - center[axis] + (targets[:, axis] == center[axis]))
            rays.append((targets - 3.0 * dd, 3.0 * dd))
    for o, d in rays:
        _compare(device, kind, d2, dw, o, d)
    _, i, _ = _compare(device, kind, d2, dw, rays[0][0], rays[0][1])
    assert (i >= 0).all(), "a ray slipped between triangles"


@pytest.mark.parametrize("kind", ["bvh8"])
def test_wide_stack_overflow_is_counted(device, kind):
    tr = TREES[kind]
    rng = np.random.default_rng(43)
    v0, v1, v2 = soup(rng, 3000, 0.03)
    bvh, tree, d2, dw = build(device, v0, v1, v2, kind)
    assert tree.depth > tr.min_depth
    o, d = rng.random((1000, 3)), random_dirs(rng, 1000)
    (t_ok, _, _, _), err_ok = tr.trace(device, dw, o, d, np.inf, return_errors=True)
    k = layout.CONSTANTS["CLR_ERR_STACK_OVERFLOW"]
    assert err_ok[k] == 0
    tiny = {tr.stack_define: 1}
    (t, _, _, _), err = tr.trace(device, dw, o, d, np.inf, defines=tiny, return_errors=True)
    assert 0 < err[k] <= len(o)  # once per affected ray
    assert np.all(t >= t_ok * (1 - 1e-6))  # only real hits, never a closer one
    with pytest.raises(accel.TraversalError):
        tr.occluded(device, dw, o, d, np.inf, defines=tiny)
    with pytest.raises(accel.TraversalError):
        tr.trace(device, dw, o, d, np.inf, defines=tiny)
