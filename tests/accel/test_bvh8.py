"""BVH8 specifics (clrestir/accel/bvh8.py, kernels/scene/bvh8.h): the portable lane mask
traverses like the AVX one; accel.collapse.merge_small_subtrees (the collapse's leaf
merge) against a recursive reference. The parametrized checks (structure, hits and
occlusion against the BVH2, stack overflow) are in tests/accel/test_bvh_wide.py."""

from __future__ import annotations

import numpy as np

from clrestir import accel
from clrestir.accel import build as B
from clrestir.accel import collapse as BC
from meshes import random_dirs, soup
from test_bvh_wide import build


def test_bvh8_portable_lane_mask_same_hits(device):
    """The non-AVX lane mask (CLR_BVH_PORTABLE_MASKS) traverses identically."""
    rng = np.random.default_rng(47)
    v0, v1, v2 = soup(rng, 3000, 0.03)
    bvh, b8, d2, d8 = build(device, v0, v1, v2, "bvh8")
    o, d = rng.random((3000, 3)), random_dirs(rng, 3000)
    port = {"CLR_BVH_PORTABLE_MASKS": 1}
    a = accel.trace(device, d8, o, d, np.inf)
    b = accel.trace(device, d8, o, d, np.inf, defines=port)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    tm = rng.uniform(0.01, 0.5, len(o))
    assert np.array_equal(accel.occluded(device, d8, o, d, tm), accel.occluded(device, d8, o, d, tm, defines=port))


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
    for got, want in zip(BC.merge_small_subtrees(cref, ccnt, 16), (cref, ccnt, np.full((3, 2), -1))):
        assert np.array_equal(got, want)
    v0, v1, v2 = soup(np.random.default_rng(11), 3000)
    nd = B.build_bvh(v0, v1, v2).nodes
    cref = np.stack([nd["left"], nd["right"]], 1).astype(np.int64)
    ccnt = np.stack([nd["left_count"], nd["right_count"]], 1).astype(np.int64)
    for m in (4, 16):
        for got, want in zip(BC.merge_small_subtrees(cref, ccnt, m), _merge_reference(cref, ccnt, m)):
            assert np.array_equal(got, want)
