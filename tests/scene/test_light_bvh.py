"""The light-bounds BVH sampler (light_sampler = bvh; clrestir.lights.build_light_bvh,
kernels/scene/light_bvh.h) on a scene of many lights of every kind.

Checked: the device pmf sums to 1 over all lights at random shading points (x, n)
and matches the float64 numpy oracle; the pdf a sample reports is the pdf the
evaluation gives for the same light point; the device's pick frequencies match its
pmf by a chi-square test (alpha = 0.01 over the module, Sidak-corrected), while two
negative controls on the same samples are rejected: the oracle's pmf without the
receiver's normal, and the power pmf of the alias table; no light that sends light to
x gets pmf 0; the extremes (one light, lights coplanar with x, 100 k lights) give
finite pmfs summing to 1.
"""

import numpy as np
import pyopencl as cl
import pytest
from conftest import TEST_KERNELS

from clrestir import layout, program
from clrestir.lights import build_light_bvh, build_lights, light_bvh_importance, light_bvh_pmf
from clrestir.scene.model import Material, PunctualLight
from probes import f4, upload
from stat_tools import chi2_gof, sidak

KERNEL = str(TEST_KERNELS / "light_bvh_probe.cl")
MF = cl.mem_flags
POINTS = 4  # shading points of the chi-square test
ALPHA = sidak(0.01, POINTS)  # the acceptances; every rejection below must also pass at this level


def many_lights(n_tri=3000, seed=5):
    """Small triangles of random orientation in a 10 m box (a tenth double-sided),
    plus point and spot lights; returns (lights, alias)."""
    rng = np.random.default_rng(seed)
    c = rng.random((n_tri, 3)) * 10.0
    e1, e2 = rng.normal(size=(n_tri, 3)) * 0.05, rng.normal(size=(n_tri, 3)) * 0.05
    mats = [Material(emission=(1.0, 0.8, 0.5)), Material(emission=(0.2, 0.4, 3.0), double_sided=True),
            Material(emission=(5.0, 5.0, 5.0))]
    mat = np.where(rng.random(n_tri) < 0.1, 1, np.where(rng.random(n_tri) < 0.05, 2, 0))
    punctual = [PunctualLight("point", tuple(rng.random(3) * 10), (0.3, 0.3, 0.3)) for _ in range(20)]
    punctual += [PunctualLight("spot", tuple(rng.random(3) * 10), (2.0, 2.0, 2.0), tuple(rng.normal(size=3)), 0.2,
                               0.6) for _ in range(10)]
    lights, alias, _ = build_lights(c, c + e1, c + e2, mat, mats, punctual)
    return lights, alias


def with_tree(lights, alias):
    """(lights, alias with the BVH paths, tree), as clrestir.scene_data uploads them."""
    tree, alias["bvh_path"] = build_light_bvh(lights)
    return lights, alias, tree


@pytest.fixture(scope="module")
def scene():
    return with_tree(*many_lights())


@pytest.fixture(scope="module")
def prog(device):
    return program.build(device, [KERNEL], {"CLR_LIGHT_KINDS": 7})


def device_pmf(device, prog, tree, alias, x, n):
    count = alias.size
    out = np.empty(count, np.float32)
    ob = cl.Buffer(device.context, MF.WRITE_ONLY, out.nbytes)
    prog.kernel("test_bvh_pmf")(device.queue, (count,), None, upload(device, tree), upload(device, alias),
                                 np.uint32(count),
                                 upload(device, f4(np.array([x, n], np.float32))), ob)
    cl.enqueue_copy(device.queue, out, ob)
    return out.astype(np.float64)


def device_sample(device, prog, tree, lights, alias, x, n, u):
    m = u.shape[0]
    out = np.empty((m, 4), np.float32)
    ob = cl.Buffer(device.context, MF.WRITE_ONLY, out.nbytes)
    xs = np.repeat(f4(np.asarray(x, np.float32))[None], m, axis=0)
    ns = np.repeat(f4(np.asarray(n, np.float32))[None], m, axis=0)
    prog.kernel("test_bvh_sample")(device.queue, (m,), None, upload(device, tree), upload(device, lights),
                                    upload(device, alias), np.uint32(lights.size), upload(device, xs),
                                    upload(device, ns), upload(device, f4(u)), ob)
    cl.enqueue_copy(device.queue, out, ob)
    return out


def random_points(rng, k, lo=-2.0, hi=12.0):
    x = rng.uniform(lo, hi, (k, 3))
    n = rng.normal(size=(k, 3))
    return x, n / np.linalg.norm(n, axis=1, keepdims=True)


def test_tree_structure(scene):
    """Every light is the leaf of exactly one lane, its stored path leads there, the
    depth is ceil(log4 L), and every lane's sphere contains every light below it."""
    lights, alias, tree = scene
    L = lights.size
    child = tree["child"]
    used = tree["phi"] > 0
    leaves = np.sort(-1 - child[used & (child < 0)])
    assert np.array_equal(leaves, np.arange(L))
    inner = np.sort(child[used & (child >= 0)])
    assert np.array_equal(inner, np.arange(1, tree.size))  # every node but the root has one parent
    depth = np.floor(np.log2(alias["bvh_path"].astype(np.float64)) / 2).astype(int)
    assert depth.max() == int(np.ceil(np.log(L) / np.log(4)))
    tri = lights["kind"] == layout.CONSTANTS["CLR_LIGHT_TRIANGLE"]
    verts = [lights[f][:, :3].astype(np.float64) for f in ("p0", "p1", "p2")]
    for i in range(L):
        path, node = int(alias["bvh_path"][i]), 0
        while path > 1:
            k = path & 3
            c = np.array([tree["cx"][node, k], tree["cy"][node, k], tree["cz"][node, k]], np.float64)
            for v in (verts if tri[i] else verts[:1]):
                assert np.linalg.norm(v[i] - c) <= tree["radius"][node, k]
            node, path = child[node, k], path >> 2
        assert node == -1 - i
    np.testing.assert_allclose(tree["phi"][0].sum(), 1.0, rtol=1e-5)


def test_pmf_sums_to_one_and_matches_oracle(device, prog, scene):
    lights, alias, tree = scene
    rng = np.random.default_rng(31)
    xs, ns = random_points(rng, 32)
    for x, n in zip(xs, ns):
        p = device_pmf(device, prog, tree, alias, x, n)
        assert np.all(np.isfinite(p)) and np.all(p >= 0)
        # float32 products of <= 6 factors: 1e-5 is ~100 ulps of the sum
        assert abs(p.sum() - 1.0) < 1e-5, p.sum()
        q = light_bvh_pmf(tree, lights.size, x, n)
        # float32 device vs float64 oracle: total variation far below any sampling effect
        assert 0.5 * np.abs(p - q).sum() < 1e-3
        # device importance = oracle importance on every node (rtol of float32 arithmetic)
        imp = np.empty((tree.size, 4), np.float32)
        ib = cl.Buffer(device.context, MF.WRITE_ONLY, imp.nbytes)
        prog.kernel("test_bvh_importance")(device.queue, (tree.size,), None, upload(device, tree),
                                            upload(device, f4(np.array([x, n], np.float32))), ib)
        cl.enqueue_copy(device.queue, imp, ib)
        ref = light_bvh_importance(tree, x.astype(np.float32), n.astype(np.float32))
        # float32 cosines are good to ~1e-6 absolute: an error of 1e-5 in each cosine
        # factor of I = phi (c_p + m)(c_i + m) / d^2, plus 1e-4 relative
        d2 = sum((x[i] - tree[f].astype(np.float64)) ** 2 for i, f in enumerate(("cx", "cy", "cz")))
        scale = tree["phi"] / np.maximum(np.maximum(d2, tree["radius"].astype(np.float64) ** 2), 1e-12)
        bad = np.abs(imp - ref) > 1e-4 * ref + 2e-5 * scale
        assert not bad.any(), (np.flatnonzero(bad)[:5], imp[bad][:5], ref[bad][:5])


def _lit_by(lights, x, n):
    """Lights that send light to (x, n) somewhere (DI integrand > 0 for some point of
    the light): by dense point sampling of each triangle, exact for punctual lights."""
    C = layout.CONSTANTS
    lit = np.zeros(lights.size, bool)
    tri = lights["kind"] == C["CLR_LIGHT_TRIANGLE"]
    p0, p1, p2 = (lights[f][:, :3].astype(np.float64) for f in ("p0", "p1", "p2"))
    nrm = np.stack([lights["p0"][:, 3], lights["p1"][:, 3], lights["p2"][:, 3]], 1).astype(np.float64)
    two = (lights["flags"] & C["CLR_LIGHT_DOUBLE_SIDED"]) != 0
    g = np.linspace(0, 1, 9)
    for b1 in g:
        for b2 in g[g <= 1 - b1 + 1e-12]:
            y = p0 + b1 * (p1 - p0) + b2 * (p2 - p0)
            d = x - y
            em = np.sum(nrm * d, 1)
            ok = (np.where(two, em != 0, em > 0)) & (np.sum(-d * n, 1) > 0)
            lit |= tri & ok
    pos = lights["p0"][:, :3].astype(np.float64)
    d = x - pos
    point = lights["kind"] == C["CLR_LIGHT_POINT"]
    lit |= point & (np.sum(-d * n, 1) > 0)
    spot = lights["kind"] == C["CLR_LIGHT_SPOT"]
    axis = lights["p1"][:, :3].astype(np.float64)
    cd = np.sum(axis * d, 1) / np.linalg.norm(d, axis=1)
    lit |= spot & (cd > lights["p1"][:, 3]) & (np.sum(-d * n, 1) > 0)
    return lit


def test_no_lit_light_has_pmf_zero(device, prog, scene):
    """Conservative culling: every light that reaches (x, n) keeps pmf > 0 (the light
    strategy alone, N_B = 0, stays unbiased); and some are culled (the bounds work)."""
    lights, alias, tree = scene
    rng = np.random.default_rng(32)
    culled = 0
    for x, n in zip(*random_points(rng, 12)):
        p = device_pmf(device, prog, tree, alias, x, n)
        lit = _lit_by(lights, x, n)
        assert np.all(p[lit] > 0), np.flatnonzero(lit & (p == 0))[:5]
        culled += int(np.count_nonzero(~lit & (p == 0)))
    assert culled > 0.2 * 12 * lights.size  # about half of the lights are behind x's horizon


@pytest.fixture(scope="module")
def picks(device, prog, scene):
    lights, alias, tree = scene
    rng = np.random.default_rng(33)
    xs, ns = random_points(rng, POINTS, 2.0, 8.0)  # inside the cloud: the normal culls half
    out = []
    for x, n in zip(xs, ns):
        u = rng.random((400_000, 3), dtype=np.float32)
        out.append((x, n, device_sample(device, prog, tree, lights, alias, x, n, u)))
    return out


def test_sample_reports_its_own_pdf(scene, picks):
    lights, _, _ = scene
    tri = lights["kind"] == layout.CONSTANTS["CLR_LIGHT_TRIANGLE"]
    for _, _, s in picks:
        light = s[:, 0].astype(int)
        assert light.min() >= 0  # the pmf sums to 1: no sample fails
        assert np.array_equal(s[:, 1], s[:, 2])  # light_bvh_pdf of the point is bit-identical
        area = np.where(tri[light], lights["area"][light], 1.0).astype(np.float32)
        np.testing.assert_allclose(s[:, 1], s[:, 3] / area, rtol=2e-7)


def test_pick_frequencies_chi2(device, prog, scene, picks):
    lights, alias, tree = scene
    for x, n, s in picks:
        obs = np.bincount(s[:, 0].astype(int), minlength=lights.size)
        m = obs.sum()
        p = device_pmf(device, prog, tree, alias, x, n)
        res = chi2_gof(obs, p / p.sum() * m)
        assert res.p_value > ALPHA, res
        # negative control 1: the oracle's pmf without the receiver's normal (x's
        # orientation ignored) must be rejected on the same samples
        q = light_bvh_pmf(tree, lights.size, x, n, use_normal=False)
        bad = chi2_gof(obs, q / q.sum() * m)
        assert bad.p_value < ALPHA, bad
        # negative control 2: the power pmf of the alias table
        pw = alias["pmf"].astype(np.float64)
        assert chi2_gof(obs, pw / pw.sum() * m).p_value < ALPHA


def test_extremes(device, prog):
    """One light; lights coplanar with x (edge-on, and x on an emitter); 100 k lights."""
    mats = [Material(emission=(1.0, 1.0, 1.0))]
    one = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    lights, alias, tree = with_tree(*build_lights(*one, [0], mats)[:2])
    assert tree.size == 1
    p = device_pmf(device, prog, tree, alias, (0.2, 0.2, 1.0), (0.0, 0.0, -1.0))
    assert p.tolist() == [1.0]
    # 64 triangles in the plane z = 0 facing +z, x in that plane, normal +z: every light
    # is edge-on (the DI integrand is 0); the pmf is still a distribution
    rng = np.random.default_rng(34)
    c = np.c_[rng.random((64, 2)) * 4, np.zeros(64)]
    v1, v2 = c + [0.1, 0, 0], c + [0, 0.1, 0]
    lights, alias, tree = with_tree(*build_lights(c, v1, v2, np.zeros(64, int), mats)[:2])
    for x in [(2.0, 2.0, 0.0), tuple(c[5] + [0.02, 0.02, 0.0])]:  # beside the lights, and on one
        for n in [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0)]:
            p = device_pmf(device, prog, tree, alias, x, n)
            assert np.all(np.isfinite(p)) and abs(p.sum() - 1.0) < 1e-5
    # 100 k lights: build, pmf over all of them, samples (depth 9)
    c = rng.random((100_000, 3)) * 100
    lights, alias, tree = with_tree(*build_lights(c, c + rng.normal(size=c.shape) * 0.1,
                                                  c + rng.normal(size=c.shape) * 0.1, np.zeros(100_000, int), mats)[:2])
    x, n = np.array([50.0, 50.0, 50.0]), np.array([0.0, 0.0, 1.0])
    p = device_pmf(device, prog, tree, alias, x, n)
    assert np.all(np.isfinite(p)) and abs(p.sum() - 1.0) < 1e-4
    s = device_sample(device, prog, tree, lights, alias, x, n, rng.random((20_000, 3), dtype=np.float32))
    assert s[:, 0].min() >= 0 and np.all(s[:, 1] > 0) and np.array_equal(s[:, 1], s[:, 2])
