"""Yardstick BVH2 builds for tests and benchmarks, not used by the renderer.

``build_yardstick(..., method="sah-full")`` is the straightforward level-synchronous
binned SAH over all triangles of every node (16 bins per axis for large nodes): the
quality the default build (``clrestir.accel.build_bvh``) is measured against, about
4 % lower SAH cost at 1 M triangles and 4-7x slower. ``method="median"`` splits at the
object median of the longest centroid axis: a baseline that any SAH build must beat
(tests use it as a negative control). Both return ``clrestir.accel.Bvh`` in the same
node layout, so either can be uploaded and traced.
"""

from __future__ import annotations

import numpy as np

from clrestir import layout
from clrestir.accel.build import (
    MAX_SAH_DEPTH,
    SAH_BINS,
    SAH_INTERSECT,
    SAH_TRAVERSAL,
    Bvh,
    _area,
    _write_child_records,
    _write_root_leaf,
    empty_bvh,
    prepare_vertices,
    sah_cost,
)

METHODS = ("sah-full", "median")


def _area_lanes(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Surface area of boxes stored as lanes (3, ...); 0 for empty boxes (an empty
    bin has lo = +inf, hi = -inf, so every extent clamps to 0). float64: squared
    extents overflow float32 beyond ~1e19 scene units."""
    dx, dy, dz = (np.maximum(hi[i].astype(np.float64) - lo[i], 0.0) for i in range(3))
    return 2.0 * (dx * dy + dy * dz + dz * dx)


def _bins_for(avg_count: float) -> int:
    # Near the bottom of the tree there are ~N/4 nodes: 16 bins each would make the
    # bin arrays several times larger than the triangle arrays. A node of n
    # triangles has at most n - 1 distinct splits, so ~n bins lose little.
    return int(np.clip(np.ceil(avg_count), 4, SAH_BINS))


def build_yardstick(v0, v1, v2, method: str = "sah-full", max_leaf: int = 4,
                    max_sah_depth: int = MAX_SAH_DEPTH) -> Bvh:
    """A BVH2 by ``method`` ("sah-full" or "median", see the module docstring); the
    other parameters and the result as for ``clrestir.accel.build_bvh``."""
    if method not in METHODS:
        raise ValueError(f"unknown yardstick BVH build method {method!r}; choose one of {', '.join(METHODS)}")
    v0, v1, v2 = prepare_vertices(v0, v1, v2, max_leaf)
    n_tris = len(v0)
    if n_tris == 0:
        return empty_bvh()
    nodes = layout.BVH_NODE.zeros(n_tris)  # a binary tree over N leaves has < N inner nodes
    order = np.empty(n_tris, np.int32)

    # Working set, contiguous per segment (= node being built): [bmin, bmax, centroid].
    data = np.empty((n_tris, 9), np.float32)
    data[:, 0:3] = np.minimum(np.minimum(v0, v1), v2)
    data[:, 3:6] = np.maximum(np.maximum(v0, v1), v2)
    data[:, 6:9] = 0.5 * (data[:, 0:3] + data[:, 3:6])
    ids = np.arange(n_tris, dtype=np.int32)

    seg_start = np.zeros(1, np.int64)
    seg_count = np.array([n_tris], np.int64)
    seg_parent = np.array([-1], np.int64)  # node index of the parent, -1 for the root
    seg_side = np.zeros(1, np.int64)  # 0: parent's left child, 1: right
    n_nodes = 0
    leaf_base = 0
    level = 0
    root_is_leaf = False

    while len(seg_start):
        S = len(seg_start)
        n = len(ids)
        seg = np.repeat(np.arange(S), seg_count)
        lo = np.minimum.reduceat(data, seg_start, axis=0)
        hi = np.maximum.reduceat(data, seg_start, axis=0)
        bmin, bmax, cmin, cmax = lo[:, 0:3], hi[:, 3:6], lo[:, 6:9], hi[:, 6:9]
        area = _area(bmin, bmax)

        # -- best split per segment ------------------------------------------------
        best_cost = np.full(S, np.inf)
        best_axis = np.zeros(S, np.int64)
        best_k = np.zeros(S, np.int64)
        splittable = seg_count > 1
        use_sah = splittable & (level < max_sah_depth) & (method == "sah-full")
        bins = _bins_for(n / S)
        if use_sah.any():
            for axis in range(3):
                ext = (cmax[:, axis] - cmin[:, axis]).astype(np.float32)
                scale = np.where(ext > 0, np.float32(bins) / np.where(ext > 0, ext, 1), 0).astype(np.float32)
                b = _bin_of(data[:, 6 + axis], cmin[seg, axis], scale[seg], bins)
                # Bin-major layout (bins, S): the prefix/suffix scans below then run
                # along the leading axis with contiguous inner loops over segments.
                key = b * S + seg
                cnt = np.bincount(key, minlength=S * bins).reshape(bins, S)
                bl = np.empty((6, bins * S), np.float32)
                bl[:3] = np.inf
                bl[3:] = -np.inf
                for j in range(3):
                    np.minimum.at(bl[j], key, data[:, j])
                    np.maximum.at(bl[3 + j], key, data[:, 3 + j])
                bl = bl.reshape(6, bins, S)
                pre_lo = np.minimum.accumulate(bl[:3, :-1], axis=1)
                pre_hi = np.maximum.accumulate(bl[3:, :-1], axis=1)
                suf_lo = np.minimum.accumulate(bl[:3, :0:-1], axis=1)[:, ::-1]
                suf_hi = np.maximum.accumulate(bl[3:, :0:-1], axis=1)[:, ::-1]
                a_l = _area_lanes(pre_lo, pre_hi)
                a_r = _area_lanes(suf_lo, suf_hi)
                n_l = np.cumsum(cnt[:-1], axis=0)
                n_r = seg_count - n_l
                cost = a_l * n_l + a_r * n_r
                cost[(n_l == 0) | (n_r == 0)] = np.inf
                cost[:, ~use_sah | (ext <= 0)] = np.inf
                k = np.argmin(cost, axis=0)
                c = cost[k, np.arange(S)]
                better = c < best_cost
                best_cost = np.where(better, c, best_cost)
                best_axis = np.where(better, axis, best_axis)
                best_k = np.where(better, k, best_k)

        # -- leaf or split ---------------------------------------------------------
        # Leaf cost N*C_I against C_T + (A_L N_L + A_R N_R)/A * C_I (areas relative).
        split_cost = SAH_TRAVERSAL * area + SAH_INTERSECT * best_cost
        leaf_cheaper = SAH_INTERSECT * seg_count * area <= split_cost
        is_leaf = (seg_count <= 1) | ((seg_count <= max_leaf) & (leaf_cheaper | (method == "median")))
        sah_split = ~is_leaf & np.isfinite(best_cost)
        # Otherwise (no SAH candidate: coincident centroids, depth cap, or "median"):
        half_split = ~is_leaf & ~sah_split

        # -- leaves: final triangle ranges -----------------------------------------
        leaf_count = np.where(is_leaf, seg_count, 0)
        leaf_first = leaf_base + np.cumsum(leaf_count) - leaf_count
        in_leaf = is_leaf[seg]
        pos_in_seg = np.arange(n) - seg_start[seg]
        order[(leaf_first[seg] + pos_in_seg)[in_leaf]] = ids[in_leaf]
        leaf_base += int(leaf_count.sum())

        # -- node records: this level's segments are children of last level's nodes --
        inner_index = np.full(S, -1, np.int64)
        n_inner = int((~is_leaf).sum())
        inner_index[~is_leaf] = n_nodes + np.arange(n_inner)
        if level == 0 and is_leaf[0]:
            # A root over <= max_leaf triangles: one node, left leaf, right empty.
            root_is_leaf = True
            n_nodes = 1
            _write_root_leaf(nodes, bmin[0], bmax[0], seg_count[0])
            break
        child_ref = np.where(is_leaf, ~leaf_first, inner_index).astype(np.int32)
        child_cnt = np.where(is_leaf, seg_count, 0).astype(np.uint32)
        _write_child_records(nodes, seg_parent, seg_side, bmin, bmax, child_ref, child_cnt)
        n_nodes += n_inner
        if n_inner == 0:
            break
        level += 1

        # -- partition the inner segments' triangles into left / right children -----
        goes_left = np.zeros(n, bool)
        if sah_split.any():
            ax = best_axis[seg]
            c = data[np.arange(n), 6 + ax]
            ext = (cmax[np.arange(S), best_axis] - cmin[np.arange(S), best_axis]).astype(np.float32)
            scale = np.where(ext > 0, np.float32(bins) / np.where(ext > 0, ext, 1), 0).astype(np.float32)
            b = _bin_of(c, cmin[np.arange(S), best_axis][seg], scale[seg], bins)
            goes_left = np.where(sah_split[seg], b <= best_k[seg], goes_left)
        if half_split.any():
            if method == "median":
                goes_left = _median_halves(data, seg, seg_start, seg_count, cmin, cmax, half_split, goes_left)
            else:
                goes_left = np.where(half_split[seg], pos_in_seg < (seg_count // 2)[seg], goes_left)
        inner_elem = ~in_leaf
        left_n = np.bincount(seg, weights=goes_left & inner_elem, minlength=S).astype(np.int64)
        excl = np.cumsum(goes_left) - goes_left
        left_rank = excl - excl[seg_start][seg]
        right_rank = pos_in_seg - left_rank
        inner_count = np.where(is_leaf, 0, seg_count)
        new_base = np.cumsum(inner_count) - inner_count
        new_pos = new_base[seg] + np.where(goes_left, left_rank, left_n[seg] + right_rank)
        n_new = int(inner_count.sum())
        new_data = np.empty((n_new, 9), np.float32)
        new_ids = np.empty(n_new, np.int32)
        dest = new_pos[inner_elem]
        new_data[dest] = data[inner_elem]
        new_ids[dest] = ids[inner_elem]
        data, ids = new_data, new_ids

        inner = ~is_leaf
        base_i, left_i, cnt_i = new_base[inner], left_n[inner], seg_count[inner]
        seg_start = np.stack([base_i, base_i + left_i], axis=1).ravel()
        seg_count = np.stack([left_i, cnt_i - left_i], axis=1).ravel()
        seg_parent = np.repeat(inner_index[inner], 2)
        seg_side = np.tile(np.array([0, 1]), n_inner)
        if (seg_count == 0).any():  # cannot happen: every split has both sides non-empty
            raise AssertionError("BVH build produced an empty child")

    nodes = nodes[:n_nodes]
    depth = 1 if root_is_leaf else level
    return Bvh(nodes, order, sah_cost(nodes), depth)


def _bin_of(c, cmin, scale, bins):
    # The same float32 expression bins triangles for costing and for partitioning,
    # so the counts the SAH was evaluated on are exactly the counts of the split.
    b = ((c - cmin) * scale).astype(np.int64)
    return np.clip(b, 0, bins - 1)


def _median_halves(data, seg, seg_start, seg_count, cmin, cmax, mask, goes_left):
    """Object-median split along each segment's longest centroid axis (baseline)."""
    axis = np.argmax(cmax - cmin, axis=1)
    c = data[np.arange(len(seg)), 6 + axis[seg]]
    o = np.lexsort((c, seg))  # sorted by segment, then centroid
    rank = np.empty(len(seg), np.int64)
    rank[o] = np.arange(len(seg)) - seg_start[seg[o]]
    return np.where(mask[seg], rank < (seg_count // 2)[seg], goes_left)
