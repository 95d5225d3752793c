"""BVH4 prototype: a BVH2 from ``clrestir.bvh.build_bvh`` collapsed into 4-wide nodes.

Each 4-wide node stores its (up to) four children's boxes as SoA float4 lanes, so the
traversal (``kernels/scene/bvh4.h``) slab-tests all four with float4 ops. The collapse
is greedy by surface area: a node starts from a BVH2 node's two children and
repeatedly opens (replaces by its two children) the inner child with the largest
surface area until it has four children or only leaves. Leaves are the BVH2's leaves
unchanged or, with ``merge_leaves`` (the mutation pass uses ``MERGE_LEAVES``), whole BVH2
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

#: ``merge_leaves`` for the BVH4 of the mutation pass (``pipeline.SceneData``; the other
#: passes traverse the BVH8, ``clrestir.bvh8``): BVH2
#: subtrees of at most 4 triangles become one leaf, one 4-wide triangle test.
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
    d = np.maximum(hi.astype(np.float64) - lo, 0.0)
    d = np.where(np.isfinite(d), d, 0.0)
    return 2.0 * (d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0])


def _bvh2_levels(cref):
    """Inner BVH2 nodes level by level from the root (children have larger indices)."""
    levels, cur = [], np.zeros(1, np.int64)
    while len(cur):
        levels.append(cur)
        c = cref[cur].ravel()
        cur = c[c >= 0]
    return levels


def merge_small_subtrees(cref, ccnt, max_tris):
    """Child references of the BVH2 with every inner child whose subtree holds at most
    ``max_tris`` triangles replaced by one leaf over the subtree's triangles.

    The merged leaf is ``(~first, count)``, so only a subtree whose triangles form one
    contiguous range in BVH order is merged (the build keeps small subtrees
    contiguous; larger ones need not be). Returns new (cref, ccnt, csrc): csrc is the
    BVH2 node a merged leaf replaces (-1 for the BVH2's own leaves and inner
    children); the dropped subtrees are simply no longer referenced.
    """
    n2 = len(cref)
    sub_first = np.zeros(n2, np.int64)
    sub_cnt = np.zeros(n2, np.int64)
    contiguous = np.zeros(n2, bool)
    big = np.iinfo(np.int64).max // 2
    for lv in reversed(_bvh2_levels(cref)):
        r, c = cref[lv], ccnt[lv]
        inner = r >= 0
        rr = np.where(inner, r, 0)
        first = np.where(inner, sub_first[rr], ~r)
        cnt = np.where(inner, sub_cnt[rr], c)
        ok = np.where(inner, contiguous[rr], True).all(1)
        first = np.where(cnt > 0, first, big)  # an empty leaf has no range
        lo = first.min(1)
        tot = cnt.sum(1)
        hi = np.where(cnt > 0, first + cnt, 0).max(1)
        sub_first[lv], sub_cnt[lv] = np.where(tot > 0, lo, 0), tot
        contiguous[lv] = ok & (hi - lo == tot) & (tot > 0)
    rr = np.where(cref >= 0, cref, 0)
    small = (cref >= 0) & (sub_cnt[rr] <= max_tris) & contiguous[rr]
    csrc = np.where(small, cref, -1)
    cref = np.where(small, ~sub_first[rr], cref)
    ccnt = np.where(small, sub_cnt[rr], ccnt)
    return cref, ccnt, csrc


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
    """
    nd = bvh.nodes
    # Children of every BVH2 node: (N2, 2) references, counts, boxes (N2, 2, 3), areas.
    cref = np.stack([nd["left"], nd["right"]], 1).astype(np.int64)
    ccnt = np.stack([nd["left_count"], nd["right_count"]], 1).astype(np.int64)
    csrc = np.full(cref.shape, -1, np.int64)
    if merge_leaves > 0:
        cref, ccnt, csrc = merge_small_subtrees(cref, ccnt, merge_leaves)
    if not refill:
        csrc[:] = -1
    clo = np.stack([nd["lmin"][:, :3], nd["rmin"][:, :3]], 1).astype(np.float32)
    chi = np.stack([nd["lmax"][:, :3], nd["rmax"][:, :3]], 1).astype(np.float32)
    empty = (cref < 0) & (ccnt == 0)  # an empty leaf (root of < 2 triangles)
    clo[empty] = np.inf
    chi[empty] = -np.inf
    carea = np.where((cref >= 0) | (csrc >= 0), _area(clo, chi), -1.0)

    levels = []
    cur = np.zeros(1, np.int64)  # BVH2 nodes that become the wide nodes of this level
    while len(cur):
        m = len(cur)
        rows = np.arange(m)
        ref = np.full((m, width), -1, np.int64)
        cnt = np.zeros((m, width), np.int64)
        lo = np.full((m, width, 3), np.inf, np.float32)
        hi = np.full((m, width, 3), -np.inf, np.float32)
        area = np.full((m, width), -1.0)
        src = np.full((m, width), -1, np.int64)
        ref[:, :2], cnt[:, :2], lo[:, :2], hi[:, :2], area[:, :2] = cref[cur], ccnt[cur], clo[cur], chi[cur], carea[cur]
        src[:, :2] = csrc[cur]
        fill = np.full(m, 2)
        for _ in range(width - 2):  # 2 -> 3 -> ... -> width children
            a = np.where(ref >= 0, area, -np.inf)
            j = np.argmax(a, 1)
            has_inner = ref[rows, j] >= 0
            # no inner child left: a merged leaf to open again (refill)
            al = np.where((ref < 0) & (src >= 0), area, -np.inf)
            jl = np.argmax(al, 1)
            j = np.where(has_inner, j, jl)
            has = has_inner | (src[rows, jl] >= 0) & (ref[rows, jl] < 0)
            r, jj, f = rows[has], j[has], fill[has]
            n = np.where(has_inner[has], ref[r, jj], src[r, jj])
            ref[r, f], cnt[r, f], lo[r, f], hi[r, f], area[r, f] = cref[n, 1], ccnt[n, 1], clo[n, 1], chi[n, 1], carea[n, 1]
            src[r, f] = csrc[n, 1]
            ref[r, jj], cnt[r, jj], lo[r, jj], hi[r, jj], area[r, jj] = cref[n, 0], ccnt[n, 0], clo[n, 0], chi[n, 0], carea[n, 0]
            src[r, jj] = csrc[n, 0]
            fill[has] += 1
        levels.append((ref, cnt, lo, hi))
        inner = ref >= 0
        cur = ref[inner]  # row-major: the next level's nodes in this order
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
