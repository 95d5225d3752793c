"""BVH4 prototype: a BVH2 from ``clrestir.bvh.build_bvh`` collapsed into 4-wide nodes.

Each 4-wide node stores its (up to) four children's boxes as SoA float4 lanes, so the
traversal (``kernels/scene/bvh4.h``) slab-tests all four with float4 ops. The collapse
is greedy by surface area: a node starts from a BVH2 node's two children and
repeatedly opens (replaces by its two children) the inner child with the largest
surface area until it has four children or only leaves. Leaves are the BVH2's leaves
unchanged or, with ``merge_leaves`` (``MERGE_LEAVES`` is measured best), whole BVH2
subtrees of up to that many triangles, which fill the 4-wide triangle test; either
way a leaf is a range of the BVH-ordered ``Triangle`` array (``bvh.triangles``),
which is shared, and triangle indices returned by ``trace4`` are the same as
``bvh.trace``'s.

The collapse is vectorised per BVH4 level (all nodes of one level at once).

Node format (``BVH4_NODE``, 128 bytes), lane i = child i:
    bounds[0..2] : min x, min y, min z of the four children (float4 each)
    bounds[3..5] : max x, max y, max z
    child        : int4, >= 0 inner BVH4 node index, < 0 a leaf as ~first_triangle
    count        : uint4, leaf triangle count; 0 for an inner child. An empty lane has
                   child = -1, count = 0 and an empty box (+inf min, -inf max).
Defined once in ``clrestir/layout.py`` (``BVH4_NODE``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from . import bvh as B
from . import layout

BVH4_NODE = layout.BVH4_NODE.dtype  # the one definition, shared with kernels/scene/bvh4.h

#: ``merge_leaves`` measured best for the BVH4 (benchmarks/README.md; no render pass
#: uses the BVH4 now, they traverse the BVH8 of ``clrestir.bvh8``, which reuses this
#: module's collapse): BVH2 subtrees of at most 4 triangles become one leaf, one
#: 4-wide triangle test.
MERGE_LEAVES = 4


@dataclass
class Bvh4:
    """A collapsed BVH4.

    nodes : ``BVH4_NODE`` array, node 0 is the root.
    order : the BVH2's triangle permutation (BVH triangle i is input ``order[i]``).
    depth : node levels on the longest root-to-leaf path; the traversal stack needs
        at most 3 * (depth - 1) slots.
    bvh2 : the source BVH2.
    """

    nodes: np.ndarray
    order: np.ndarray
    depth: int
    bvh2: B.Bvh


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

    def __init__(self, bvh: B.Bvh, merge_leaves: int, refill: bool):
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


def wide_levels(bvh: B.Bvh, width: int, merge_leaves: int = 0, refill: bool = False):
    """Greedy collapse of a BVH2 into ``width``-wide nodes, level by level.

    Each wide node starts from a BVH2 node's two children and repeatedly opens (replaces
    by its two children) the inner child with the largest surface area until it has
    ``width`` children or only leaves. With ``refill`` (and ``merge_leaves``), lanes
    still empty then are filled by opening merged leaves again, largest area first,
    into the BVH2 subtree's children (smaller leaves in the same node: the node's
    8-wide test costs the same, its leaves' tests less). Returns a list, root level
    first, of
    ``(ref, cnt, lo, hi)`` with shapes (M, width), (M, width), (M, width, 3) x 2: BVH2
    child references (>= 0 an inner BVH2 node, the next level's nodes in row-major
    order; < 0 a leaf ~first), leaf counts and boxes (empty lanes: ref -1, count 0,
    +inf/-inf box). ``merge_leaves`` as in ``collapse``.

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


def collapse(bvh: B.Bvh, merge_leaves: int = 0) -> Bvh4:
    """BVH4 from a BVH2 (greedy: open the largest-area inner child, up to 4 children).

    merge_leaves : if > 0, first make every BVH2 subtree of at most this many
        triangles one leaf (``merge_small_subtrees``), so that leaves fill the 4-wide
        triangle test; 0 keeps the BVH2's leaves unchanged.
    """
    levels = wide_levels(bvh, 4, merge_leaves)
    return Bvh4(pack_levels(levels, BVH4_NODE), bvh.order, len(levels), bvh)


def build_bvh4(v0, v1, v2, **kw) -> Bvh4:
    """``collapse(bvh.build_bvh(v0, v1, v2, **kw))``."""
    return collapse(B.build_bvh(v0, v1, v2, **kw))


def sah_cost4(b4: Bvh4) -> float:
    """SAH cost (one unit per 4-wide node visit and per triangle), relative to the root."""
    nodes = b4.nodes
    lo = nodes["bounds"][:, 0:3, :].transpose(0, 2, 1)
    hi = nodes["bounds"][:, 3:6, :].transpose(0, 2, 1)
    a = _area(lo, hi)  # (N, 4); 0 for empty lanes
    node_area = _area(lo.min(1), hi.max(1))
    root = node_area[0]
    if root <= 0:
        return float("nan")
    return float((node_area.sum() + (a * nodes["count"]).sum()) / root)


class DeviceBvh4:
    """BVH4 nodes and BVH-ordered triangles uploaded to a device (read-only)."""

    closest_kernel = ("passes/trace4_closest.cl", "trace4_closest")
    occluded_kernel = ("passes/trace4_occluded.cl", "trace4_occluded")

    def __init__(self, device, b4: Bvh4, v0, v1, v2):
        mf = cl.mem_flags
        self.bvh4 = b4
        self.tris = B.triangles(v0, v1, v2, b4.order)
        if len(self.tris) == 0:
            self.tris = layout.TRIANGLE.zeros(1)
        self.nodes_buf = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=b4.nodes)
        self.tris_buf = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=self.tris)


def trace4(device, dbvh: DeviceBvh4, origins, dirs, tmax, *, defines=None, return_errors=False):
    """Closest hits through the BVH4; same contract as ``bvh.trace`` (which it is)."""
    return B.trace(device, dbvh, origins, dirs, tmax, defines=defines, return_errors=return_errors)


def occluded4(device, dbvh: DeviceBvh4, origins, dirs, tmax, *, defines=None, return_errors=False):
    """Any hit through the BVH4; same contract as ``bvh.occluded`` (which it is)."""
    return B.occluded(device, dbvh, origins, dirs, tmax, defines=defines, return_errors=return_errors)
