"""BVH2 over triangles: the binned-SAH build on the host.

Takes three (N, 3) vertex arrays; produces ``layout.BVH_NODE`` records (each node
holds both children's bounds) and the permutation of triangles into leaf order.
``clrestir.accel.bvh8`` collapses the result into the 8-wide tree the render passes
traverse; ``clrestir.accel.device`` uploads and traces either tree.

The build is vectorised per level: every node of one tree level is binned, costed
and partitioned at once with numpy, so the Python loop runs once per level (~20
times for 1 M triangles), never once per node. It bins by ``ufunc.at`` on (bin,
node) keys, evaluates large nodes on a strided sample, uses fewer bins for small
nodes, and finishes nodes of <= FAST_FINISH triangles in ``_finish_small``
(Morton-sorted ranges, every cut costed). The full binned-SAH build it is measured
against (about 4 % lower SAH cost, 4-7x slower) and an object-median baseline live
in ``benchmarks/bvh_yardsticks.py``.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .. import layout

#: SAH constants: cost of one node traversal (ray-box pair test) and of one
#: ray-triangle test. Cost of a tree = [sum_inner A(n) C_T + sum_leaf A(l) N_l C_I] / A(root).
SAH_TRAVERSAL = 1.0
SAH_INTERSECT = 1.0

#: Bins per axis for nodes with many triangles; small nodes use fewer.
SAH_BINS = 16

#: From this depth on, nodes are split in half by count (never by SAH), so the tree
#: depth stays <= MAX_SAH_DEPTH + ceil(log2 N): below CLR_BVH_STACK_SIZE (64) for
#: N <= 2^27, so the traversal stack (depth - 1 entries at most) cannot overflow.
MAX_SAH_DEPTH = 36


@dataclass
class Bvh:
    """A built BVH.

    nodes : ``layout.BVH_NODE.dtype`` array; node 0 is the root.
    order : int32, BVH triangle i is input triangle ``order[i]``.
    sah_cost : SAH cost with ``SAH_TRAVERSAL`` = ``SAH_INTERSECT`` = 1, relative to
        the root's surface area (a single-leaf tree of N triangles costs N + 1).
    depth : number of node levels on the longest root-to-leaf path (a root with two
        leaf children has depth 1); the traversal stack needs at most depth - 1 slots.
    """

    nodes: np.ndarray
    order: np.ndarray
    sah_cost: float
    depth: int


def _area(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Surface area of boxes (..., 3); 0 for empty boxes (lo > hi or inf)."""
    d = np.maximum(hi.astype(np.float64) - lo, 0.0)
    d = np.where(np.isfinite(d), d, 0.0)
    return 2.0 * (d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0])


def sah_cost(nodes: np.ndarray) -> float:
    """SAH cost of a node array (constants ``SAH_TRAVERSAL``, ``SAH_INTERSECT``)."""
    lmin, lmax = nodes["lmin"][:, :3], nodes["lmax"][:, :3]
    rmin, rmax = nodes["rmin"][:, :3], nodes["rmax"][:, :3]
    lcount, rcount = nodes["left_count"].astype(np.float64), nodes["right_count"].astype(np.float64)
    lleaf, rleaf = nodes["left"] < 0, nodes["right"] < 0
    # An empty leaf (count 0, only in a root over < 2 triangles) has no bounds.
    l_empty, r_empty = lleaf & (lcount == 0), rleaf & (rcount == 0)
    if l_empty.any():
        lmin = np.where(l_empty[:, None], rmin, lmin)
        lmax = np.where(l_empty[:, None], rmax, lmax)
    if r_empty.any():
        rmin = np.where(r_empty[:, None], lmin, rmin)
        rmax = np.where(r_empty[:, None], lmax, rmax)
    inner_area = _area(np.minimum(lmin, rmin), np.maximum(lmax, rmax))
    root_area = inner_area[0]
    leaf = np.sum(np.where(lleaf, _area(lmin, lmax) * lcount, 0.0)) + np.sum(
        np.where(rleaf, _area(rmin, rmax) * rcount, 0.0)
    )
    total = SAH_TRAVERSAL * inner_area.sum() + SAH_INTERSECT * leaf
    if root_area <= 0.0:
        # Everything in one point: every node has area 0; count node visits instead.
        return float(SAH_TRAVERSAL * len(nodes) + SAH_INTERSECT * (lcount.sum() + rcount.sum()))
    return float(total / root_area)


def _write_root_leaf(nodes, lo, hi, count) -> None:
    """A root over <= max_leaf triangles: one node, the left child a leaf of ``count``
    triangles starting at 0 with box [lo, hi], the right child empty."""
    r = nodes[0]
    r["lmin"][:3], r["lmax"][:3] = lo, hi
    r["left"], r["left_count"] = ~0, count
    r["right"], r["right_count"] = ~0, 0


def _write_child_records(nodes, seg_parent, seg_side, lo, hi, child_ref, child_cnt) -> None:
    """Write each segment's bounds and child reference into its parent's left or right
    half (seg_side 0 / 1); segments without a parent (the root) are skipped."""
    for side, (fmin, fmax, fref, fcnt) in enumerate(
        (("lmin", "lmax", "left", "left_count"), ("rmin", "rmax", "right", "right_count"))
    ):
        m = (seg_parent >= 0) & (seg_side == side)
        p = seg_parent[m]
        nodes[fmin][p, :3] = lo[m]
        nodes[fmax][p, :3] = hi[m]
        nodes[fref][p] = child_ref[m]
        nodes[fcnt][p] = child_cnt[m]


def prepare_vertices(v0, v1, v2, max_leaf):
    """(v0, v1, v2) as contiguous float32 (N, 3) arrays, the precision the device traces
    in (so bounds are exact for the uploaded data); ValueError on inconsistent input."""
    v0, v1, v2 = (np.ascontiguousarray(np.asarray(v, dtype=np.float32).reshape(-1, 3)) for v in (v0, v1, v2))
    n_tris = len(v0)
    if not (len(v1) == n_tris and len(v2) == n_tris):
        raise ValueError("v0, v1, v2 must have the same length")
    if max_leaf < 1:
        raise ValueError("max_leaf must be >= 1")
    if n_tris and not (np.isfinite(v0).all() and np.isfinite(v1).all() and np.isfinite(v2).all()):
        raise ValueError("triangle vertices must be finite")
    return v0, v1, v2


def empty_bvh() -> Bvh:
    """The tree over no triangles: one root whose two leaves are empty."""
    nodes = layout.BVH_NODE.zeros(1)
    nodes["left"] = nodes["right"] = ~0
    return Bvh(nodes, np.empty(0, np.int32), 1.0, 1)


def build_bvh(v0, v1, v2, max_leaf: int = 4, max_sah_depth: int = MAX_SAH_DEPTH) -> Bvh:
    """Build a BVH2 over triangles (v0[i], v1[i], v2[i]) by binned SAH over all three axes.

    Parameters
    ----------
    v0, v1, v2 : (N, 3) array_like, world-space vertices (converted to float32).
    max_leaf : a node with more triangles is always split; one with at most this
        many becomes a leaf when SAH says the leaf is cheaper than its best split.
    max_sah_depth : depth from which nodes are halved by count (``MAX_SAH_DEPTH``;
        tests raise it to show the cap matters).

    Returns
    -------
    Bvh. At 1 M triangles its SAH cost is ~4 % above the full binned-SAH build's
    (4-7 % at 100 k) for ~4x (100 k) to ~7x (1 M, two cores) less build time.
    """
    v0, v1, v2 = prepare_vertices(v0, v1, v2, max_leaf)
    if len(v0) == 0:
        return empty_bvh()
    nodes, order, depth = _build_fast(v0, v1, v2, max_leaf, max_sah_depth)
    return Bvh(nodes, order, sah_cost(nodes), depth)


# ------------------------------------------------------------------------------------
# Default build ("sah"): level-synchronous binned SAH, O(N) numpy per level

#: Segments with more triangles than this evaluate the SAH on an evenly strided
#: sample of about this many triangles (bin counts scaled back up); the partition
#: and the node bounds always use every triangle.
SAH_SAMPLE = 512
#: bins per axis ~ average triangles per node / this (4 .. SAH_BINS)
FAST_BIN_DIV = 4.0
#: Nodes of at most this many triangles (or max_leaf, if larger) are finished by
#: ``_finish_small``: a full SAH sweep over sorted rows instead of binning. (Ranges
#: keep their initial Morton order; re-sorting them by centroid at every level gave
#: ~1 % lower SAH cost for ~+0.4 s at 1 M triangles and was removed.)
FAST_FINISH = 32


def _seg_reduce(ufunc, x, key, size, fill):
    """ufunc (minimum/maximum) of rows of x (k, m) grouped by key (m,) into (k, size);
    empty groups hold ``fill``. ufunc.at is a fast path in numpy >= 2 for 1-D."""
    out = np.full((x.shape[0], size), fill, np.float32)
    for j in range(x.shape[0]):
        ufunc.at(out[j], key, x[j])
    return out


def _take_rows(src, idx, out=None):
    """``src[:, idx]`` row by row into ``out`` (contiguous rows). idx: intp, in range
    by construction; ``mode="clip"`` spares numpy the copy of out it makes to undo a
    failed "raise" gather (~4x faster)."""
    if out is None:
        out = np.empty((src.shape[0], len(idx)), src.dtype)
    for j in range(src.shape[0]):
        np.take(src[j], idx, out=out[j], mode="clip")
    return out


def _gather_lanes(fs, s0, c, W, sentinel):
    """(rows, W, len(s0)) array: lane i of range j is column s0[j] + i of fs, or the
    sentinel column for i >= c[j]. Gathered in blocks of ranges whose sources
    (~32 k columns) stay in cache: a transposing gather of the whole level at once
    misses the cache on every lane (~3x slower)."""
    out = np.empty((fs.shape[0], W, len(s0)), fs.dtype)
    lane = np.arange(W)[:, None]
    bs = max(1, 32768 // W)
    for j0 in range(0, len(s0), bs):
        j1 = j0 + bs
        at = np.where(lane < c[j0:j1], s0[j0:j1] + lane, sentinel)
        for r in range(fs.shape[0]):
            out[r, :, j0:j1] = np.take(fs[r], at, mode="clip")
    return out


def _area_f32(lo, hi, wide):
    """Surface area of boxes as lanes (3, ...), float32 unless ``wide`` (scene
    extents whose squares could overflow float32), where float64. (In place on one
    temporary: 2 (d0 d1 + d1 d2 + d2 d0), rounded as written.)"""
    d = np.subtract(hi, lo, dtype=np.float64 if wide else np.float32)
    np.maximum(d, 0, out=d)
    a = d[0] * d[1]
    a += np.multiply(d[1], d[2], out=d[1])
    a += np.multiply(d[2], d[0], out=d[2])
    a *= 2
    return a


@functools.lru_cache(maxsize=None)
def _tie_table(W):
    """(W - 1, W + 1) float32 factors 1 + 1e-6 |2 (j + 1) - c| / c on the cost of cut j
    of a range of c triangles: among equal costs, argmin finds the most balanced cut."""
    jj = np.arange(W - 1)[:, None]
    c = np.arange(W + 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (1 + 1e-6 * np.abs(2 * (jj + 1) - c) / c).astype(np.float32)


def _build_fast(v0, v1, v2, max_leaf, max_sah_depth):
    """Binned SAH (all three axes), every node of a level at once.

    The working set is one (7, n) uint32 array (rows: box min xyz, box max xyz as
    float32 bits, triangle id), contiguous per segment (= node being built); leaf
    triangles leave it. Per level: centroid bounds by ``reduceat`` over the segments,
    bin counts and bin bounds per (segment, bin) by ``bincount`` / ``ufunc.at`` on
    keys bin * segments + segment, prefix/suffix scans over (bin, segment) arrays,
    then a stable two-way partition of every segment by one gather (``np.take``).
    Centroids are kept doubled (min + max) so they need no storage. Segments of
    <= FAST_FINISH triangles leave the working
    set and are finished by ``_finish_small`` after the loop.

    Builds of >= PARALLEL_MIN_TRIS triangles run the first PARALLEL_SPLIT_LEVEL levels
    once, then BUILD_PARTS parts of the remaining segments (contiguous, about equal
    triangle counts) as independent ``_Forest`` builds (``_build_parts``), on two
    threads where there are two cores: numpy releases the GIL in the array operations
    that make up most of the time (not in ``ufunc.at`` or ``np.repeat``), so this
    uses the second core; smaller working sets also stay in cache better (one thread
    builds 1 M triangles ~1.2x faster in 4 parts than in one). The parts are fixed by
    the input, never by the thread count or timing, so the tree is the same on one
    thread or two.
    """
    n_tris = len(v0)
    data = np.empty((7, n_tris), np.uint32)
    f = data.view(np.float32)
    np.minimum(np.minimum(v0, v1), v2, out=f[0:3].T)
    np.maximum(np.maximum(v0, v1), v2, out=f[3:6].T)
    data[6] = np.arange(n_tris, dtype=np.uint32)
    wide = bool(np.max(f[3:6].max(axis=1) - f[0:3].min(axis=1)) > 1e15)

    # a binary tree over n_tris triangles has < n_tris inner nodes; so does every
    # reservation below (see _build_parts)
    nodes = layout.BVH_NODE.zeros(max(n_tris, 1))
    assert nodes.dtype.itemsize == 80 and nodes.dtype.fields["left"][1] == 64
    order = np.empty(n_tris, np.int32)
    small_k = max(FAST_FINISH, max_leaf)
    out = _Out(nodes, order, max_leaf, max_sah_depth, wide, small_k)
    top = _Forest(out, data, np.array([n_tris], np.int64), np.full(1, -1, np.int64), np.zeros(1, np.int64), 0, 0, 0)
    split = n_tris >= PARALLEL_MIN_TRIS
    top.run(stop_level=PARALLEL_SPLIT_LEVEL if split else None)
    if top.root_leaf:
        return nodes[:1], order, 1
    depth = top.finish()
    if top.root_leaf:
        return nodes[:1], order, 1
    n_nodes = top.n_nodes
    if len(top.seg_count):  # stopped at PARALLEL_SPLIT_LEVEL with segments left
        n_nodes, d = _build_parts(out, top, BUILD_PARTS)
        depth = max(depth, d)
    return nodes[:n_nodes], order, depth


#: Builds of at least this many triangles split into BUILD_PARTS parts after
#: PARALLEL_SPLIT_LEVEL levels (see _build_fast); the parts run on BUILD_THREADS
#: threads, at most os.cpu_count(). (At 100 k triangles neither the parts nor the
#: threads pay for their per-level overhead.)
PARALLEL_MIN_TRIS = 1 << 18
PARALLEL_SPLIT_LEVEL = 3
BUILD_PARTS = 4
#: Threads for the parts (1: one after the other; the tree is the same). Two: the
#: machines we build on have two cores; numpy's GIL-free work does not scale further.
BUILD_THREADS = 2


@dataclass
class _Out:
    """What every _Forest of one build writes into (rows / positions of its own)."""

    nodes: np.ndarray
    order: np.ndarray
    max_leaf: int
    max_sah_depth: int
    wide: bool
    small_k: int

    def __post_init__(self):
        self.nf = self.nodes.view(np.float32).reshape(-1, 20)  # lmin 0:4, lmax 4:8, rmin 8:12, rmax 12:16
        self.ni, self.nu = self.nf.view(np.int32), self.nf.view(np.uint32)  # left 16, right 17, counts 18, 19


def _build_parts(out, top, n_parts):
    """Finish the segments ``top`` stopped at as ``n_parts`` independent forests of
    contiguous segments, cut where the running triangle count is nearest to i / n_parts
    of the total. Part i numbers its nodes from the end of the space reserved for
    part i - 1 (its triangles - its segments: more inner nodes than it can have);
    afterwards each part's rows move down to follow the previous part's, and its
    references (inside, and its roots' records in top's nodes) shift by the gap.
    Returns (node count, depth)."""
    cnt, par, side = top.seg_count, top.seg_parent, top.seg_side
    cs = np.concatenate([[0], np.cumsum(cnt)])
    S = len(cnt)
    cuts = np.searchsorted(cs, cs[-1] * np.arange(1, n_parts) / n_parts)
    cuts = np.unique(np.clip(cuts, 1, S - 1)) if S > 1 else np.zeros(0, np.int64)
    bounds = [0, *cuts.tolist(), S]
    parts = []
    base, leaf = top.n_nodes, top.leaf_base
    for a, b in zip(bounds[:-1], bounds[1:]):
        e0, e1 = int(cs[a]), int(cs[b])
        parts.append(_Forest(out, top.data[:, e0:e1], cnt[a:b], par[a:b], side[a:b], top.level, base, leaf))
        base += (e1 - e0) - (b - a)
        leaf += e1 - e0
    top.data = None

    def build(forest):
        forest.run()
        return forest.finish()

    threads = max(1, min(BUILD_THREADS, os.cpu_count() or 1, len(parts)))
    if threads > 1:
        with ThreadPoolExecutor(max_workers=threads) as ex:
            depths = list(ex.map(build, parts))
    else:
        depths = [build(p) for p in parts]
    nf, ni = out.nf, out.ni
    end = parts[0].n_nodes
    for p in parts[1:]:
        gap, n_p = p.base - end, p.n_nodes - p.base
        if gap and n_p:
            refs = ni[p.base:p.n_nodes, 16:18]
            refs[refs >= 0] -= gap  # inner references: all to the part's own nodes
            nf[end:end + n_p] = nf[p.base:p.n_nodes]
            r = ni[p.root_parent, 16 + p.root_side]  # its roots' records, in top's nodes
            ni[p.root_parent, 16 + p.root_side] = np.where(r >= 0, r - gap, r)
        end += n_p
    return end, max(depths)


class _Forest:
    """Subtrees over the segments of a working set, built level by level: the body
    of the "sah" build. Its nodes are numbered from ``n_nodes`` up and its leaves
    take triangle positions from ``leaf_base`` up; it writes only those rows of
    ``out.nodes`` / ``out.order``, and the child records of its segments' parents."""

    def __init__(self, out, data, seg_count, seg_parent, seg_side, level, n_nodes, leaf_base):
        self.out = out
        self.data = data
        self.seg_count, self.seg_parent, self.seg_side = seg_count, seg_parent, seg_side
        self.root_parent, self.root_side = seg_parent, seg_side
        self.level, self.n_nodes, self.leaf_base = level, n_nodes, leaf_base
        self.base = n_nodes
        self.deferred = []  # (data columns, counts, parents, sides, level) of small segments
        self.root_leaf = False

    def run(self, stop_level=None):
        """Split segments level by level until all are leaves or deferred (or the
        level reaches stop_level; then the open segments stay in self.seg_*)."""
        out = self.out
        nf, ni, nu, order = out.nf, out.ni, out.nu, out.order
        max_leaf, max_sah_depth, wide, small_k = out.max_leaf, out.max_sah_depth, out.wide, out.small_k
        data, seg_count, seg_parent, seg_side = self.data, self.seg_count, self.seg_parent, self.seg_side
        level, n_nodes, leaf_base = self.level, self.n_nodes, self.leaf_base
        seg_start = np.cumsum(seg_count) - seg_count
        spare = None
        while len(seg_count) and level != stop_level:
            small = seg_count <= small_k
            if small.any():
                # segments of <= small_k triangles leave for _finish_small (after this loop)
                e_small = np.repeat(small, seg_count)
                self.deferred.append((_take_rows(data, np.flatnonzero(e_small)), seg_count[small], seg_parent[small], seg_side[small], level))
                big = ~small
                data = _take_rows(data, np.flatnonzero(~e_small))
                spare = None
                seg_count, seg_parent, seg_side = seg_count[big], seg_parent[big], seg_side[big]
                seg_start = np.cumsum(seg_count) - seg_count
                if not len(seg_count):
                    break
            S = len(seg_start)
            n = data.shape[1]
            f = data.view(np.float32)
            # per-segment values reach the elements by np.take(x, seg_e): np.repeat
            # would be a little faster, but holds the GIL
            seg_e = np.repeat(np.arange(S), seg_count)
            bin_f = [None] * 3
            use_sah = (seg_count > 1) & (level < max_sah_depth)
            B = int(np.clip(np.ceil(n / S / FAST_BIN_DIV), 4, SAH_BINS))
            sampled = use_sah & (seg_count > SAH_SAMPLE)
            if sampled.any():
                stride = np.where(sampled, -(-seg_count // SAH_SAMPLE), 1)
                s_count = -(-seg_count // stride)
                s_start = np.cumsum(s_count) - s_count
                sseg = np.repeat(np.arange(S), s_count)
                # sample i of segment s: seg_start[s] + (i - s_start[s]) * stride[s]
                sidx = np.take(seg_start - s_start * stride, sseg) + np.arange(len(sseg)) * np.take(stride, sseg)
                sf = _take_rows(f[:6], sidx)
                # exact node bounds from every triangle (few segments here: reduceat is cheap)
                bmin = np.minimum.reduceat(f[0:3], seg_start, axis=1)
                bmax = np.maximum.reduceat(f[3:6], seg_start, axis=1)
            else:
                s_count, s_start, sf, sidx, sseg = seg_count, seg_start, f[:6], None, seg_e
                bmin = bmax = None
            c2 = sf[0:3] + sf[3:6]
            cmin = np.minimum.reduceat(c2, s_start, axis=1)
            cmax = np.maximum.reduceat(c2, s_start, axis=1)
            weight = seg_count / s_count  # sample -> segment counts

            best_cost = np.full(S, np.inf)
            best_axis = np.zeros(S, np.int64)
            best_k = np.zeros(S, np.int64)
            scales = np.zeros((3, S), np.float32)
            s_cnt_f = s_count.astype(np.float32)
            for axis in range(3):
                ext = cmax[axis] - cmin[axis]
                ok = ext > 0
                scale = np.where(ok, np.float32(B) / np.where(ok, ext, 1), 0).astype(np.float32)
                scales[axis] = scale
                bf = (c2[axis] - np.take(cmin[axis], sseg, mode="clip")) * np.take(scale, sseg, mode="clip")
                if sidx is None:
                    bin_f[axis] = bf  # reused by the partition
                b = bf.astype(np.intp)
                np.minimum(b, B - 1, out=b)
                # bin-major (B, S) layout: the scans over bins below are then elementwise
                # operations on contiguous (S,) rows
                key = b * S + sseg
                cnt = np.bincount(key, minlength=S * B).reshape(B, S).astype(np.float32)
                lo = _seg_reduce(np.minimum, sf[0:3], key, S * B, np.inf).reshape(3, B, S)
                hi = _seg_reduce(np.maximum, sf[3:6], key, S * B, -np.inf).reshape(3, B, S)
                slo, shi = lo.copy(), hi.copy()
                for j in range(1, B):  # in place: prefix unions, bins 0..j
                    np.minimum(lo[:, j - 1], lo[:, j], out=lo[:, j])
                    np.maximum(hi[:, j - 1], hi[:, j], out=hi[:, j])
                    np.add(cnt[j - 1], cnt[j], out=cnt[j])
                if bmin is None and axis == 0:
                    bmin, bmax = lo[:, B - 1].copy(), hi[:, B - 1].copy()
                for j in range(B - 2, -1, -1):
                    np.minimum(slo[:, j + 1], slo[:, j], out=slo[:, j])
                    np.maximum(shi[:, j + 1], shi[:, j], out=shi[:, j])
                n_l = cnt[:-1]
                n_r = s_cnt_f - n_l
                cost = _area_f32(lo[:, :-1], hi[:, :-1], wide) * n_l
                cost += _area_f32(slo[:, 1:], shi[:, 1:], wide) * n_r
                cost[(n_l == 0) | (n_r == 0)] = np.inf
                cost[:, ~(use_sah & ok)] = np.inf
                k = np.argmin(cost, axis=0)
                c = cost[k, np.arange(S)] * weight
                better = c < best_cost
                best_cost = np.where(better, c, best_cost)
                best_axis = np.where(better, axis, best_axis)
                best_k = np.where(better, k, best_k)
            bmin, bmax = bmin.T, bmax.T  # (S, 3)
            area = _area(bmin, bmax)

            # -- leaf or split (as in the full build) --------------------------------------
            split_cost = SAH_TRAVERSAL * area + SAH_INTERSECT * best_cost
            leaf_cheaper = SAH_INTERSECT * seg_count * area <= split_cost
            is_leaf = (seg_count <= 1) | ((seg_count <= max_leaf) & leaf_cheaper)
            sah_split = ~is_leaf & np.isfinite(best_cost)
            half_split = ~is_leaf & ~sah_split

            leaf_count = np.where(is_leaf, seg_count, 0)
            leaf_first = leaf_base + np.cumsum(leaf_count) - leaf_count
            any_leaf = bool(is_leaf.any())
            if any_leaf:
                e = np.flatnonzero(np.take(is_leaf, seg_e))
                order[e + np.take(leaf_first - seg_start, seg_e[e])] = data[6, e].view(np.int32)
            leaf_base += int(leaf_count.sum())

            inner = ~is_leaf
            n_inner = int(inner.sum())
            inner_index = np.full(S, -1, np.int64)
            inner_index[inner] = n_nodes + np.arange(n_inner)
            if level == 0 and is_leaf[0]:
                r = out.nodes[0]
                r["lmin"][:3], r["lmax"][:3] = bmin[0], bmax[0]
                r["left"], r["left_count"] = ~0, seg_count[0]
                r["right"], r["right_count"] = ~0, 0
                self.root_leaf = True
                return
            child_ref = np.where(is_leaf, ~leaf_first, inner_index).astype(np.int32)
            child_cnt = np.where(is_leaf, seg_count, 0).astype(np.uint32)
            _write_children(nf, ni, nu, seg_parent, seg_side, bmin, bmax, child_ref, child_cnt)
            n_nodes += n_inner
            level += 1
            if n_inner == 0:
                seg_count = seg_count[:0]
                break

            # -- partition: per element side, then one stable gather ------------------------
            # goes left iff the (unclipped) bin index along the best axis is <= k: the
            # costing expression exactly (float bin value < k + 1)
            goes_left = np.zeros(n, bool)
            for axis in range(3):
                on = sah_split & (best_axis == axis)
                if not on.any():
                    continue
                bf = bin_f[axis]
                if bf is None:
                    bf = (f[axis] + f[axis + 3] - np.take(cmin[axis], seg_e, mode="clip")) * np.take(scales[axis], seg_e, mode="clip")
                goes_left |= bf < np.take(np.where(on, best_k + 1, -np.inf).astype(np.float32), seg_e, mode="clip")
            if half_split.any():
                hs = np.take(half_split, seg_e, mode="clip")
                pos = np.arange(n) - np.take(seg_start, seg_e, mode="clip")
                goes_left[hs] = (pos < np.take(seg_count // 2, seg_e, mode="clip"))[hs]
            if any_leaf:
                inner_e = np.take(inner, seg_e, mode="clip")
                L = np.flatnonzero(goes_left & inner_e)
                R = np.flatnonzero(~goes_left & inner_e)
            else:
                L = np.flatnonzero(goes_left)
                R = np.flatnonzero(~goes_left)
            left_n = np.diff(np.searchsorted(L, seg_start), append=len(L))
            right_n = np.where(inner, seg_count - left_n, 0)
            r_before = np.cumsum(right_n) - right_n
            l_incl = np.cumsum(left_n)
            # new order: per segment its left triangles, then its right ones (stable)
            gidx = np.empty(len(L) + len(R), np.intp)
            gidx[np.arange(len(L)) + np.take(r_before, seg_e[L], mode="clip")] = L
            gidx[np.arange(len(R)) + np.take(l_incl, seg_e[R], mode="clip")] = R
            # row by row into a reused buffer (contiguous rows; a fresh 28 MB array each
            # level would be page-faulted in anew)
            m = len(gidx)
            if spare is None or spare.base is data.base:
                spare = np.empty((7, n), np.uint32)
            _take_rows(data, gidx, spare[:, :m])
            data, spare = spare[:, :m], data

            li, ri = left_n[inner], right_n[inner]
            base = np.cumsum(li + ri) - (li + ri)
            seg_start = np.stack([base, base + li], axis=1).ravel()
            seg_count = np.stack([li, ri], axis=1).ravel()
            seg_parent = np.repeat(inner_index[inner], 2)
            seg_side = np.tile(np.array([0, 1]), n_inner)
            if (seg_count == 0).any():  # cannot happen: every split has both sides non-empty
                raise AssertionError("BVH build produced an empty child")
        self.data, self.seg_count, self.seg_parent, self.seg_side = data, seg_count, seg_parent, seg_side
        self.level, self.n_nodes, self.leaf_base = level, n_nodes, leaf_base

    def finish(self):
        """Subtrees of the deferred segments (``_finish_small``), after the open
        segments' triangles' positions if run stopped early: those follow its
        leaves. Returns the depth so far."""
        depth = self.level
        if self.deferred:
            m = sum(d[0].shape[1] for d in self.deferred)
            out = self.out
            self.n_nodes, fdepth = _finish_small(self.deferred, out.nodes, out.nf, out.ni, out.nu, out.order, self.n_nodes,
                                                 self.leaf_base, out.max_leaf, out.max_sah_depth, out.wide)
            self.deferred = []
            self.leaf_base += m
            if fdepth < 0:  # the root itself was a leaf
                self.root_leaf = True
            depth = max(depth, fdepth)
        return depth


def _write_children(nf, ni, nu, seg_parent, seg_side, bmin, bmax, child_ref, child_cnt):
    """Bounds, reference and leaf count of each segment into its parent's record
    (side 0: left fields, 1: right); segments with parent -1 (the root) are skipped."""
    for side in (0, 1):
        m = (seg_side == side) & (seg_parent >= 0)
        if not m.any():
            continue
        p = seg_parent[m]
        o = 8 * side
        nf[p, o:o + 3], nf[p, o + 4:o + 7] = bmin[m], bmax[m]
        ni[p, 16 + side] = child_ref[m]
        nu[p, 18 + side] = child_cnt[m]


def _write_sibling_rows(nf, ni, nu, p0, bmin, bmax, child_ref, child_cnt):
    """Child records of nodes p0, p0 + 1, ... whose left / right children are the
    segments 0, 2, 4, ... / 1, 3, 5, ... (bmin, bmax as lanes (3, segments))."""
    k = len(child_ref) // 2
    rows = slice(p0, p0 + k)
    for side in (0, 1):
        o = 8 * side
        nf[rows, o:o + 3] = bmin[:, side::2].T
        nf[rows, o + 4:o + 7] = bmax[:, side::2].T
        ni[rows, 16 + side] = child_ref[side::2]
        nu[rows, 18 + side] = child_cnt[side::2]


def _finish_small(deferred, nodes, nf, ni, nu, order, n_nodes, leaf_base, max_leaf, max_sah_depth, wide):
    """Subtrees of the small segments (<= FAST_FINISH triangles) set aside by
    ``_build_fast``: every segment is sorted once by a Morton code over its own
    centroid bounds; its subtree is then built over ranges of that order, with the
    SAH of *every* cut of a range, level by level over all ranges at once.

    A level pads its ranges into lane-major (W, ranges) arrays, W the next power of
    two of the count (so at most half the lanes are padding), and costs all cuts by
    prefix/suffix unions along the lanes (elementwise ops over (ranges,) rows).
    Leaves are ranges of the sorted order, which is the leaf order. Returns
    (node count, depth); depth -1 if the root itself is a leaf (then node 0 holds it).
    """
    fd = np.concatenate([d[0] for d in deferred], axis=1)
    cnt = np.concatenate([d[1] for d in deferred])
    par = np.concatenate([d[2] for d in deferred])
    side = np.concatenate([d[3] for d in deferred])
    lvl = np.concatenate([np.full(len(d[1]), d[4], np.int64) for d in deferred])
    m = fd.shape[1]
    start = np.cumsum(cnt) - cnt
    # -- one sort: by (segment, Morton code of the centroid in the segment's bounds) --
    f = fd.view(np.float32)
    cen = 0.5 * f[0:3] + 0.5 * f[3:6]
    cmin = np.minimum.reduceat(cen, start, axis=1)
    cmax = np.maximum.reduceat(cen, start, axis=1)
    # one scale for all three axes (cubic cells: a flat segment is cut along its
    # long axes first), the longest axis on the most significant bit
    ext = cmax - cmin
    emax = ext.max(axis=0)
    scale = np.where(emax > 0, np.float32(1023.0) / np.where(emax > 0, emax, 1), 0).astype(np.float32)
    rank = np.argsort(np.argsort(-ext, axis=0, kind="stable"), axis=0, kind="stable")  # 0: longest
    seg = np.repeat(np.arange(len(cnt), dtype=np.int64), cnt)
    code = seg.astype(np.uint64) << np.uint64(30)
    sc = scale[seg]
    for a in range(3):
        q = np.clip((cen[a] - cmin[a][seg]) * sc, 0, 1023).astype(np.uint64)
        code |= _spread21(q) << (2 - rank[a][seg]).astype(np.uint64)
    perm = np.argsort(code)
    fs = np.empty((6, m + 1), np.float32)  # sorted boxes and a sentinel (empty box) last
    _take_rows(f[:6], perm, fs[:, :m])
    fs[0:3, m], fs[3:6, m] = np.inf, -np.inf
    depth = 0
    first = True
    while len(cnt):
        # this level's child records, in range order, written after the level
        lv_bmin, lv_bmax = np.empty((3, len(cnt)), np.float32), np.empty((3, len(cnt)), np.float32)
        lv_ref, lv_cnt = np.empty(len(cnt), np.int32), np.empty(len(cnt), np.uint32)
        width = np.ones(len(cnt), np.int64)
        while (width < cnt).any():
            width = np.where(width < cnt, 2 * width, width)
        new_start, new_cnt, new_par, new_side, new_lvl = [], [], [], [], []
        for W in np.unique(width):
            sel = np.flatnonzero(width == W)
            c, s0, lv = cnt[sel], start[sel], lvl[sel]
            Sb = len(sel)
            box = _gather_lanes(fs, s0, c, W, m)
            lo, hi = box[0:3], box[3:6]
            if W > 1:
                # prefix and suffix unions along the lanes, one (Sb,) row op per lane
                # (ufunc.accumulate along a middle axis is ~10x slower)
                pl, ph, ql, qh = lo.copy(), hi.copy(), lo, hi
                for k in range(1, W):
                    np.minimum(pl[:, k - 1], pl[:, k], out=pl[:, k])
                    np.maximum(ph[:, k - 1], ph[:, k], out=ph[:, k])
                    np.minimum(ql[:, W - k], ql[:, W - 1 - k], out=ql[:, W - 1 - k])
                    np.maximum(qh[:, W - k], qh[:, W - 1 - k], out=qh[:, W - 1 - k])
                bmin, bmax = pl[:, -1], ph[:, -1]
                jj = np.arange(W - 1)[:, None]
                n_l = (jj + 1).astype(np.float32)
                n_r = c.astype(np.float32) - n_l
                cost = _area_f32(pl[:, :-1], ph[:, :-1], wide)
                cost *= n_l
                cost += _area_f32(ql[:, 1:], qh[:, 1:], wide) * n_r
                # ties (e.g. coincident triangles) go to the most balanced cut
                cost *= np.take(_tie_table(W), c, axis=1, mode="clip")
                cost[n_r <= 0] = np.inf
                capped = lv >= max_sah_depth
                if capped.any():  # depth cap: halve by count
                    cost[:, capped] = np.where((c[capped] // 2 - 1) == jj, cost[:, capped], np.inf)
                best_j = np.argmin(cost, axis=0)
                best_cost = cost[best_j, np.arange(Sb)].astype(np.float64)
            else:
                bmin, bmax = lo[:, 0], hi[:, 0]
                best_j = np.zeros(Sb, np.int64)
                best_cost = np.full(Sb, np.inf)
            area = _area_f32(bmin, bmax, wide).astype(np.float64)
            split_cost = SAH_TRAVERSAL * area + SAH_INTERSECT * best_cost
            leaf_cheaper = SAH_INTERSECT * c * area <= split_cost
            is_leaf = (c <= 1) | ((c <= max_leaf) & leaf_cheaper) | ~np.isfinite(best_cost)
            inner = ~is_leaf
            n_inner = int(inner.sum())
            idx = np.full(Sb, -1, np.int64)
            idx[inner] = n_nodes + np.arange(n_inner)
            p = par[sel]
            if (p < 0).any() and is_leaf[p < 0].all():  # the root is a leaf
                _write_root_leaf(nodes, bmin[:, 0], bmax[:, 0], c[0])
                order[leaf_base:leaf_base + m] = np.take(fd[6], perm).view(np.int32)
                return 1, -1
            lv_ref[sel] = np.where(is_leaf, ~(leaf_base + s0), idx)
            lv_cnt[sel] = np.where(is_leaf, c, 0)
            lv_bmin[:, sel], lv_bmax[:, sel] = bmin, bmax
            n_nodes += n_inner
            if n_inner:
                depth = max(depth, int(lv[inner].max()) + 1)
                si, ci, ji = s0[inner], c[inner], best_j[inner]
                new_start.append(np.stack([si, si + ji + 1], axis=1).ravel())
                new_cnt.append(np.stack([ji + 1, ci - ji - 1], axis=1).ravel())
                new_par.append(np.repeat(idx[inner], 2))
                new_side.append(np.tile(np.array([0, 1]), n_inner))
                new_lvl.append(np.repeat(lv[inner] + 1, 2))
        if first:  # the deferred segments: parents anywhere in the big build's nodes
            _write_children(nf, ni, nu, par, side, lv_bmin.T, lv_bmax.T, lv_ref, lv_cnt)
            first = False
        else:
            # ranges 2i, 2i + 1 are the children of node par[0] + i (numbered in
            # order by the last level): whole rows, no scattered writes
            _write_sibling_rows(nf, ni, nu, int(par[0]), lv_bmin, lv_bmax, lv_ref, lv_cnt)
        if not new_cnt:
            break
        start, cnt, par, side, lvl = (np.concatenate(x) for x in (new_start, new_cnt, new_par, new_side, new_lvl))
    order[leaf_base:leaf_base + m] = np.take(fd[6], perm).view(np.int32)
    return n_nodes, depth


def _spread21(x):
    """Spread the low 21 bits of uint64 x to every third bit (Morton interleave)."""
    x = x & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x
