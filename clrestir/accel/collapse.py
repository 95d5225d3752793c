"""Collapse a binary BVH into an N-wide one (used by ``clrestir.accel.bvh8``, width 8).

A BVH2 from ``clrestir.accel.build_bvh`` becomes ``width``-wide nodes, greedy by
surface area (``wide_levels``): a wide node starts from a BVH2 node's two children
and repeatedly opens (replaces by its two children) the inner child with the largest
surface area until it has ``width`` children or only leaves. Leaves are the BVH2's
leaves unchanged or, with ``merge_leaves``, whole BVH2 subtrees of up to that many
triangles (``merge_small_subtrees``); either way a leaf is a range of the BVH-ordered
triangles, so triangle indices are the BVH2's. ``pack_levels`` writes the levels as
SoA node records (fields bounds, child, count; lane i = child i).

The collapse is vectorised per wide level (all nodes of one level at once); it works
for any width, and the renderer uses 8.
"""

from __future__ import annotations

import numpy as np

from .build import Bvh


def _area(lo, hi):
    """Surface areas (float64) of boxes (..., 3); empty or non-finite extents count 0."""
    d = np.subtract(hi, lo, dtype=np.float64)  # float32 -> float64, then the difference
    np.maximum(d, 0.0, out=d)
    d[~np.isfinite(d)] = 0.0
    return 2.0 * (d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0])


def _bvh2_levels(cref):
    """Inner BVH2 nodes level by level from the root (children have larger indices)."""
    levels, cur = [], np.zeros(1, np.int64)
    while len(cur):
        levels.append(cur)
        c = cref[cur].ravel()
        cur = c[c >= 0]
    return levels


_EMPTY_FIRST = np.iinfo(np.int64).max // 2  # first of an empty range (neutral for min)
_SPLIT = -(1 << 62)  # first of a non-contiguous subtree: every ancestor is non-contiguous too


def _subtrees(cref, ccnt):
    """Per BVH2 node, its subtree's triangles as (first, count, contiguous): the
    smallest BVH-order index, the count, and whether they are exactly
    first .. first + count - 1 (count > 0). ``first`` is meaningful only where
    contiguous.

    Bottom-up over the BVH2 levels. A subtree is contiguous iff its children are and
    their ranges tile [min first, max end): every value is kept as (first, end, count)
    and a non-contiguous subtree gets first = ``_SPLIT``, which makes end - first !=
    count for all its ancestors (their min first is ``_SPLIT`` as well).
    """
    n2 = len(cref)
    leaf = cref < 0
    # Values of every child slot: inner children by node index, leaves (and empty
    # leaves: an empty range) in extra slots n2 + 2 * node + side.
    slot = np.where(leaf, n2 + np.arange(2 * n2, dtype=np.int64).reshape(n2, 2), cref)
    first = np.empty(3 * n2, np.int64)
    end = np.empty(3 * n2, np.int64)
    count = np.empty(3 * n2, np.int64)
    has = ccnt > 0
    first[n2:] = np.where(has, ~cref, _EMPTY_FIRST).ravel()
    end[n2:] = np.where(has, ~cref + ccnt, 0).ravel()
    count[n2:] = ccnt.ravel()
    for lv in reversed(_bvh2_levels(cref)):
        s = slot[lv]
        f, e, c = first[s], end[s], count[s]
        f = np.minimum(f[:, 0], f[:, 1])
        e = np.maximum(e[:, 0], e[:, 1])
        c = c[:, 0] + c[:, 1]
        first[lv] = np.where((e - f == c) & (c > 0), f, _SPLIT)
        end[lv] = e
        count[lv] = c
    first, end, count = first[:n2], end[:n2], count[:n2]
    return first, count, (end - first == count) & (count > 0)


def merge_small_subtrees(cref, ccnt, max_tris):
    """Child references of the BVH2 with every inner child whose subtree holds at most
    ``max_tris`` triangles replaced by one leaf over the subtree's triangles.

    The merged leaf is ``(~first, count)``, so only a subtree whose triangles form one
    contiguous range in BVH order is merged (the build keeps small subtrees
    contiguous; larger ones need not be). Returns new (cref, ccnt, csrc): csrc is the
    BVH2 node a merged leaf replaces (-1 for the BVH2's own leaves and inner
    children); the dropped subtrees are simply no longer referenced.
    """
    sub_first, sub_cnt, contiguous = _subtrees(cref, ccnt)
    rr = np.where(cref >= 0, cref, 0)
    small = (cref >= 0) & (sub_cnt[rr] <= max_tris) & contiguous[rr]
    csrc = np.where(small, cref, -1)
    cref = np.where(small, ~sub_first[rr], cref)
    ccnt = np.where(small, sub_cnt[rr], ccnt)
    return cref, ccnt, csrc


class _Children:
    """The two children of BVH2 nodes, as ``wide_levels`` sees them (merged leaves
    applied), gathered on demand for the nodes the collapse opens."""

    def __init__(self, bvh: Bvh, merge_leaves: int, refill: bool):
        self.nd = nd = bvh.nodes
        self.merge = merge_leaves > 0
        self.refill = refill
        if self.merge:
            cref = np.stack([nd["left"], nd["right"]], 1).astype(np.int64)
            ccnt = np.stack([nd["left_count"], nd["right_count"]], 1).astype(np.int64)
            first, count, contiguous = _subtrees(cref, ccnt)
            self.sub_first, self.sub_cnt = first, count
            self.mergeable = contiguous & (count <= merge_leaves)

    def __call__(self, n):
        """(ref, cnt, src, lo, hi, key_inner, key_leaf) of nodes n's children, (k, 2)
        and (k, 2, 3): key_inner is the area of an inner child (-inf otherwise),
        key_leaf that of a merged leaf that may be opened again (refill)."""
        rec = self.nd[n]
        ref = np.stack([rec["left"], rec["right"]], 1).astype(np.int64)
        cnt = np.stack([rec["left_count"], rec["right_count"]], 1).astype(np.int64)
        lo = np.stack([rec["lmin"][:, :3], rec["rmin"][:, :3]], 1)
        hi = np.stack([rec["lmax"][:, :3], rec["rmax"][:, :3]], 1)
        if self.merge:
            inner = ref >= 0
            rr = np.where(inner, ref, 0)
            small = inner & self.mergeable[rr]
            src = np.where(small, ref, -1) if self.refill else np.full(ref.shape, -1, np.int64)
            cnt = np.where(small, self.sub_cnt[rr], cnt)
            ref = np.where(small, ~self.sub_first[rr], ref)
        else:
            src = np.full(ref.shape, -1, np.int64)
        empty = (ref < 0) & (cnt == 0)  # an empty leaf (root of < 2 triangles)
        if empty.any():
            lo[empty] = np.inf
            hi[empty] = -np.inf
        area = _area(lo, hi)
        inner = ref >= 0
        key_inner = np.where(inner, area, -np.inf)
        key_leaf = np.where(~inner & (src >= 0), area, -np.inf)
        return ref, cnt, src, lo, hi, key_inner, key_leaf


def wide_levels(bvh: Bvh, width: int, merge_leaves: int = 0, refill: bool = False):
    """Greedy collapse of a BVH2 into ``width``-wide nodes, level by level.

    Each wide node starts from a BVH2 node's two children and repeatedly opens (replaces
    by its two children) the inner child with the largest surface area until it has
    ``width`` children or only leaves. With ``refill`` (and ``merge_leaves``), lanes
    still empty then are filled by opening merged leaves again, largest area first,
    into the BVH2 subtree's children (smaller leaves in the same node: the node's
    wide test costs the same, its leaves' tests less). Returns a list, root level
    first, of
    ``(ref, cnt, lo, hi)`` with shapes (M, width), (M, width), (M, width, 3) x 2: BVH2
    child references (>= 0 an inner BVH2 node, the next level's nodes in row-major
    order; < 0 a leaf ~first), leaf counts and boxes (empty lanes: ref -1, count 0,
    +inf/-inf box). ``merge_leaves``: if > 0, every BVH2 subtree of at most this many
    triangles is first one leaf (``merge_small_subtrees``); 0 keeps the BVH2's leaves.

    Ties between equal areas go to the lowest lane (``argmax``). Areas are float64
    (``_area``); children are gathered only for the BVH2 nodes that are opened.
    """
    children = _Children(bvh, merge_leaves, refill)
    levels = []
    cur = np.zeros(1, np.int64)  # BVH2 nodes that become the wide nodes of this level
    while len(cur):
        m = len(cur)
        ref = np.full((m, width), -1, np.int64)
        cnt = np.zeros((m, width), np.int64)
        lo = np.full((m, width, 3), np.inf, np.float32)
        hi = np.full((m, width, 3), -np.inf, np.float32)
        src = np.full((m, width), -1, np.int64)
        kin = np.full((m, width), -np.inf)  # area of an inner lane, else -inf
        klf = np.full((m, width), -np.inf)  # area of a merged leaf lane (refill), else -inf
        arrays = (ref, cnt, src, lo, hi, kin, klf)
        for a, c in zip(arrays, children(cur)):
            a[:, :2] = c
        # Rows still growing all have the same fill: a row without a lane to open
        # never gets one (nothing in it changes).
        act = np.arange(m)
        for f in range(2, width):  # 2 -> 3 -> ... -> width children
            ki, kl = kin[act], klf[act]
            j = np.argmax(ki, 1)
            has_inner = ki[np.arange(len(act)), j] > -np.inf
            jl = np.argmax(kl, 1)
            has = has_inner | (kl[np.arange(len(act)), jl] > -np.inf)
            if not has.all():
                act, j, jl, has_inner = act[has], j[has], jl[has], has_inner[has]
            if not len(act):
                break
            jj = np.where(has_inner, j, jl)
            n = np.where(has_inner, ref[act, jj], src[act, jj])
            ch = children(n)
            for a, c in zip(arrays, ch):
                a[act, f] = c[:, 1]
            for a, c in zip(arrays, ch):
                a[act, jj] = c[:, 0]
        levels.append((ref, cnt, lo, hi))
        cur = ref[ref >= 0]  # row-major: the next level's nodes in this order
    return levels


def pack_levels(levels, dtype) -> np.ndarray:
    """Wide nodes of ``dtype`` (fields bounds, child, count; lane i = child i) from
    ``wide_levels``, level after level: child >= 0 the wide node index, < 0 a leaf
    ~first, -1 with count 0 an empty lane."""
    width = levels[0][0].shape[1]
    total = sum(len(lv[0]) for lv in levels)
    nodes = np.zeros(total, dtype)
    base = 0
    for ref, cnt, lo, hi in levels:
        m = len(ref)
        inner = ref >= 0
        idx = base + m + np.cumsum(inner.ravel()).reshape(m, width) - 1
        out = nodes[base:base + m]
        out["child"] = np.where(inner, idx, np.where(cnt > 0, ref, -1)).astype(np.int32).reshape(out["child"].shape)
        out["count"] = np.where(inner, 0, cnt).astype(np.uint32).reshape(out["count"].shape)
        b = out["bounds"].reshape(m, 6, width)
        b[:, 0:3, :] = lo.transpose(0, 2, 1)
        b[:, 3:6, :] = hi.transpose(0, 2, 1)
        out["bounds"] = b.reshape(out["bounds"].shape)
        nodes[base:base + m] = out
        base += m
    return nodes
