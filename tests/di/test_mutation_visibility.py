"""Stationarity of the mutation chain whose target includes visibility
(``mutation_visibility``): started from exact samples of p-hat * V, k steps of the
production ``mutate`` kernel must leave them distributed by p-hat * V. The toy of
tests/di/test_mutation.py gains one non-emissive blocker triangle that hides a large
part of the biggest emitter from the shading point. Two-sample chi-square
(homogeneity) between the kernel's output and a fresh host sample of p-hat * V,
alpha = 0.01; negative control: the same chain with visibility off drifts back into
the shadowed region and must be rejected."""

import numpy as np
import pytest
from scipy import stats

import mutation_toy as tm
from clrestir.accel import build_bvh, collapse8, leaf_blocks
from probes import upload

ALPHA = 0.01
N = 100_000
# blocker at z = 1 between the origin and the big far emitter (z = 2)
BLOCKER = np.array([[-0.75, -0.5, 1.0], [0.0, -0.5, 1.0], [-0.75, 0.25, 1.0]])


def _blocked(p):
    """Segments origin -> p (rows of p) that cross the blocker (Moller-Trumbore, float64)."""
    a, b, c = BLOCKER
    e1, e2 = b - a, c - a
    h = np.cross(p, e2)
    f = 1.0 / (h @ e1)
    s = -a  # origin - a
    u = f * (h @ s)
    q = np.cross(s, e1)
    v = f * (p @ q)
    t = f * (q @ e2)
    return (u > 0) & (v > 0) & (u + v < 1) & (t > 0) & (t < 1)


def _visible_samples(n, rng):
    """Exact samples of p-hat * V: exact samples of p-hat, the blocked ones rejected."""
    out = [[], [], []]
    got = 0
    while got < n:
        light, u, v = tm.exact_samples(n, rng)
        keep = np.ones(light.size, bool)
        for i in range(3):
            sel = light == i
            keep[sel] = ~_blocked(tm.warp(i, u[sel], v[sel]))
        for k, a in enumerate((light, u, v)):
            out[k].append(a[keep])
        got += int(keep.sum())
    return tuple(np.concatenate(a)[:n] for a in out)


class BlockedToy(tm.Toy):
    """The toy with the blocker in the BVH (lights unchanged: three emitters)."""

    def __init__(self, device):
        super().__init__(device)
        tri = np.concatenate([tm.TRIS, BLOCKER[None]]).astype(np.float32)
        b8 = collapse8(build_bvh(tri[:, 0], tri[:, 1], tri[:, 2]))
        self.scene = {**self.scene, "nodes": upload(device, b8.nodes),
                      "blocks": upload(device, leaf_blocks(b8, tri[:, 0], tri[:, 1], tri[:, 2]))}


def _homogeneity(a, b):
    obs = np.stack([tm.histogram(*a), tm.histogram(*b)])
    obs = obs[:, obs.sum(0) > 0]
    return stats.chi2_contingency(obs)[1]


@pytest.fixture(scope="module")
def setup(device):
    rng = np.random.default_rng(5)
    toy = BlockedToy(device)
    start = _visible_samples(N, rng)
    fresh = _visible_samples(N, rng)
    return toy, start, fresh


def test_blocker_hides_a_real_part_of_the_target():
    light, u, v = tm.exact_samples(20_000, np.random.default_rng(1))
    frac = np.mean([_blocked(tm.warp(i, u[light == i], v[light == i])).mean() * (light == i).mean() for i in range(3)]) * 3
    assert 0.1 < frac < 0.9, frac


def test_mutation_with_visibility_is_stationary(setup):
    toy, start, fresh = setup
    light, u, v = start
    cl_start = (light, u, v)
    res, acc = toy.run(*cl_start, np.ones(light.size, np.float32), 4, step=0.15, independent_prob=0.2,
                       visibility=True)
    out = (res["light"], res["u"], res["v"])
    assert 0.05 < acc < 1.0
    p = _homogeneity(out, fresh)
    assert p > ALPHA, p
    # negative control: the same chain without visibility leaks into the shadow
    res_nv, _ = toy.run(*cl_start, np.ones(light.size, np.float32), 4, step=0.15, independent_prob=0.2)
    p_nv = _homogeneity((res_nv["light"], res_nv["u"], res_nv["v"]), fresh)
    assert p_nv < ALPHA, p_nv
