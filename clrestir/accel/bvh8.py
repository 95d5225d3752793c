"""BVH8: a BVH2 from ``clrestir.accel.build_bvh`` collapsed into 8-wide nodes.

The collapse is ``clrestir.accel.collapse``'s (greedy by surface area,
``wide_levels``) with 8 children per node; by default every BVH2 subtree of at most
``MERGE_LEAVES`` triangles first becomes one leaf
(``collapse.merge_small_subtrees``), which fills the 4-wide triangle test, and
lanes left empty are refilled by opening merged leaves again. A leaf's triangles are stored as ``Triangle4`` blocks (four triangles as vector
lanes, ``leaf_blocks``), so the 4-wide watertight test reads them without a
transpose; each lane carries its triangle's index in the BVH2's BVH order, so
triangle indices traced through either tree are the same
(``clrestir.accel.device.trace``). The
traversal (``kernels/scene/bvh8.h``) slab-tests the eight children with one float8
operation per plane.

Node format (``BVH8_NODE``, 256 bytes), lane i = child i, read as 8-vectors:
    bounds[0..5] : min x, min y, min z, max x, max y, max z of the eight children
                   (each two float4: lanes 0-3, 4-7)
    child        : >= 0 inner BVH8 node index, < 0 a leaf as ~first Triangle4 block
    count        : leaf: block count (>= 1). Inner: a prefetch hint, (first leaf block
                   of that child << 4) | min(its leaf block count, 15) (a node's leaf
                   blocks are contiguous). An empty lane has child = -1, count = 0
                   and an empty box (+inf min, -inf max).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import layout
from . import collapse as BC
from .build import Bvh, build_bvh

BVH8_NODE = layout.BVH8_NODE.dtype
TRIANGLE4 = layout.TRIANGLE4.dtype

#: BVH2 subtrees of at most this many triangles become one leaf (up to four
#: Triangle4 blocks), and a node's lanes left empty are refilled by opening its
#: largest merged leaves again (``collapse.wide_levels(refill=True)``): fewer, fuller
#: nodes. 99 k triangles: merging 8 is 1.0-1.09x faster than 4; 16 with refill
#: 1.01-1.06x faster than 8 without (1 M: 1.02-1.06x).
MERGE_LEAVES = 16


@dataclass
class Bvh8:
    """A collapsed BVH8.

    nodes : ``BVH8_NODE`` array, node 0 is the root; leaf lanes index ``leaf_first``.
    leaf_first, leaf_count : (B,) per Triangle4 block, its first BVH-order triangle
        and how many (1..4) of its lanes are used; ``leaf_blocks`` fills the blocks.
    order : the BVH2's triangle permutation (BVH triangle i is input ``order[i]``).
    depth : node levels on the longest root-to-leaf path; the traversal stack needs
        at most 7 * (depth - 1) slots.
    bvh2 : the source BVH2.
    """

    nodes: np.ndarray
    leaf_first: np.ndarray
    leaf_count: np.ndarray
    order: np.ndarray
    depth: int
    bvh2: Bvh

    def lanes(self):
        """(child, count, lo, hi) per node and lane: (N, 8), (N, 8), (N, 8, 3) x 2."""
        n = len(self.nodes)
        b = self.nodes["bounds"].reshape(n, 6, 8)
        return (self.nodes["child"].reshape(n, 8), self.nodes["count"].reshape(n, 8).astype(np.int64),
                b[:, 0:3, :].transpose(0, 2, 1), b[:, 3:6, :].transpose(0, 2, 1))


def collapse8(bvh: Bvh, merge_leaves: int = MERGE_LEAVES, refill: bool = True) -> Bvh8:
    """BVH8 from a BVH2 (greedy by area, up to 8 children; see the module doc);
    ``refill`` as in ``collapse.wide_levels``."""
    levels = BC.wide_levels(bvh, 8, merge_leaves, refill)
    nodes = BC.pack_levels(levels, BVH8_NODE)
    n = len(nodes)
    child = nodes["child"].reshape(n, 8).astype(np.int64)
    count = nodes["count"].reshape(n, 8).astype(np.int64)
    leaf = (child < 0) & (count > 0)
    # Blocks in node and lane order (a node's leaves side by side), ceil(count / 4)
    # blocks per leaf over its triangles ~child .. ~child + count.
    first, cnt = ~child[leaf], count[leaf]
    nb = (cnt + 3) // 4
    start = np.cumsum(nb) - nb
    rep = np.repeat(np.arange(len(nb)), nb)
    k = np.arange(len(rep)) - start[rep]  # block number within its leaf
    leaf_first = first[rep] + 4 * k
    leaf_count = np.minimum(cnt[rep] - 4 * k, 4)
    child[leaf] = ~start
    count[leaf] = nb
    # Inner lanes: where the child node's own leaf blocks lie (they are contiguous),
    # a prefetch hint (first block << 4) | min(block count, 15).
    first_block = np.where(leaf, child, np.iinfo(np.int64).min).max(1)  # ~start of a node's first leaf
    nblocks = np.where(leaf, count, 0).sum(1)
    first_block = np.where(nblocks > 0, ~first_block, 0)
    if len(leaf_first) >= 1 << 28:
        raise ValueError("too many leaf blocks for the 28-bit prefetch hint")
    inner = child >= 0
    cc = np.where(inner, child, 0)
    count[inner] = ((first_block[cc] << 4) | np.minimum(nblocks[cc], 15))[inner]
    nodes["child"] = child.astype(np.int32).reshape(nodes["child"].shape)
    nodes["count"] = count.astype(np.uint32).reshape(nodes["count"].shape)
    return Bvh8(nodes, leaf_first, leaf_count, bvh.order, len(levels), bvh)


def leaf_blocks(b8: Bvh8, v0, v1, v2) -> np.ndarray:
    """The ``Triangle4`` blocks of ``b8`` for input triangles (v0, v1, v2)."""
    nb = len(b8.leaf_first)
    if nb == 0:
        out = np.zeros(1, TRIANGLE4)
        out["id"] = -1
        return out
    # Every byte of a block is written (9 float4 + int4, no padding): the blocks are
    # filled as a raw (B, 40) float32 buffer, then viewed as TRIANGLE4.
    assert TRIANGLE4.itemsize == 160 and TRIANGLE4.fields["id"][1] == 144
    raw = np.empty((nb, 40), np.float32)
    first = b8.leaf_first.astype(np.intp, copy=False)
    idv = raw[:, 36:].view(np.int32)
    ids = first[:, None] + np.arange(4, dtype=np.intp)  # (B, 4) BVH-order triangles
    idv[...] = ids
    src = np.take(b8.order, ids, mode="clip").astype(np.intp, copy=False)  # (B, 4) input triangles
    part = np.flatnonzero(b8.leaf_count < 4)  # blocks with unused lanes: id -1, lane 0's triangle
    if len(part):
        unused = np.arange(4) >= b8.leaf_count[part, None]
        idv[part] = np.where(unused, -1, idv[part])
        src[part] = np.where(unused, src[part, :1], src[part])
    p = raw[:, :36].reshape(nb, 3, 3, 4)  # (block, vertex, axis, lane)
    g = np.empty((nb, 4, 3), np.float32)
    for k, v in enumerate((v0, v1, v2)):
        v = np.asarray(v)
        if v.dtype == np.float32 and v.ndim == 2 and v.shape[1] == 3:
            np.take(v, src, axis=0, out=g, mode="clip")
        else:  # gathered, then cast: the same values as casting first
            g[...] = v.reshape(-1, 3)[src]
        p[:, k] = g.transpose(0, 2, 1)
    return raw.view(TRIANGLE4).reshape(nb)


def build_bvh8(v0, v1, v2, **kw) -> Bvh8:
    """``collapse8(build_bvh(v0, v1, v2, **kw))``."""
    return collapse8(build_bvh(v0, v1, v2, **kw))
