"""Host BVH build at scale (clrestir.accel.build_bvh): the same input gives
the same tree, and its SAH cost stays within 10 % of the full binned-SAH build's on
~50 k-triangle meshes. (tests/accel/test_bvh.py tests small and degenerate inputs and the
traversal; benchmarks/bench_build.py times 100 k and 1 M triangles.)"""

from __future__ import annotations

import numpy as np
import pytest

from clrestir import accel
from clrestir.accel import build as B
from bvh_yardsticks import build_yardstick
from clrestir.scene.benchmark_meshes import displaced_sphere, random_soup

N_TRIS = 50_000


MESHES = {"sphere": displaced_sphere, "soup": random_soup}  # the benchmarks' meshes


@pytest.fixture(scope="module", params=list(MESHES))
def mesh(request):
    return MESHES[request.param](N_TRIS)


def check_tree(bvh, v0, v1, v2, max_leaf=4):
    """Vectorised validity: a tree rooted at node 0 (every other node the child of
    exactly one node), every triangle in exactly one leaf of <= max_leaf triangles,
    every leaf box holding its triangles and every child box holding its node's."""
    nodes, n = bvh.nodes, len(v0)
    assert np.array_equal(np.sort(bvh.order), np.arange(n))
    lo = np.minimum(np.minimum(v0, v1), v2)[bvh.order]
    hi = np.maximum(np.maximum(v0, v1), v2)[bvh.order]
    ref = np.concatenate([nodes["left"], nodes["right"]])
    cnt = np.concatenate([nodes["left_count"], nodes["right_count"]]).astype(np.int64)
    bmin = np.concatenate([nodes["lmin"][:, :3], nodes["rmin"][:, :3]])
    bmax = np.concatenate([nodes["lmax"][:, :3], nodes["rmax"][:, :3]])
    leaf = ref < 0
    inner = ref[~leaf]
    assert np.array_equal(np.sort(inner), np.arange(1, len(nodes))), "each node but the root has one parent"
    first, k = ~ref[leaf], cnt[leaf]
    assert (k >= 1).all() and (k <= max_leaf).all()
    covered = np.zeros(n + 1, np.int64)
    np.add.at(covered, first, 1)
    np.add.at(covered, first + k, -1)
    assert (np.cumsum(covered)[:n] == 1).all(), "every triangle in exactly one leaf"
    tri_leaf = np.repeat(np.arange(len(k)), k)
    tri = np.repeat(first - (np.cumsum(k) - k), k) + np.arange(k.sum())  # leaf triangles, leaf by leaf
    assert (lo[tri] >= bmin[leaf][tri_leaf]).all() and (hi[tri] <= bmax[leaf][tri_leaf]).all()
    # a child's own two boxes lie inside the box its parent keeps for it
    c_lo = np.minimum(nodes["lmin"][inner, :3], nodes["rmin"][inner, :3])
    c_hi = np.maximum(nodes["lmax"][inner, :3], nodes["rmax"][inner, :3])
    assert (c_lo >= bmin[~leaf]).all() and (c_hi <= bmax[~leaf]).all()


def test_build_is_deterministic(mesh):
    """Two builds of the same input (fresh copies of it) give byte-identical trees."""
    a = B.build_bvh(*mesh)
    b = B.build_bvh(*(np.array(x, copy=True) for x in mesh))
    assert np.array_equal(a.nodes.view(np.uint8), b.nodes.view(np.uint8))
    assert np.array_equal(a.order, b.order)
    assert a.sah_cost == b.sah_cost and a.depth == b.depth


def test_threaded_build_matches_one_thread(mesh, monkeypatch):
    """The parts of a large build (_build_parts) run on two threads or one after
    the other: the same tree either way (nothing depends on timing)."""
    monkeypatch.setattr(B, "PARALLEL_MIN_TRIS", 0)  # the split path at 50 k triangles too
    monkeypatch.setattr(B, "BUILD_THREADS", 1)
    one = B.build_bvh(*mesh)
    monkeypatch.setattr(B, "BUILD_THREADS", 2)
    monkeypatch.setattr(B.os, "cpu_count", lambda: 2)  # two threads even on one core
    for _ in range(2):
        two = B.build_bvh(*mesh)
        assert np.array_equal(one.nodes.view(np.uint8), two.nodes.view(np.uint8))
        assert np.array_equal(one.order, two.order)
    check_tree(two, *mesh)


def test_sah_within_10_percent_of_full_build(mesh):
    """The default build is valid and costs at most 1.10x the full binned-SAH build; the
    object-median build, for scale, costs more than that (the bound discriminates)."""
    fast = B.build_bvh(*mesh)
    check_tree(fast, *mesh)
    full = build_yardstick(*mesh)
    assert fast.sah_cost <= 1.10 * full.sah_cost, (fast.sah_cost, full.sah_cost)
    assert build_yardstick(*mesh, method="median").sah_cost > 1.10 * full.sah_cost
