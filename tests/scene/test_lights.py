"""Light table, alias table and device light sampling (kernels/scene/lights.h).

Randomised decisions in this module share alpha = 0.01 (Sidak-corrected, ALPHA);
every chi-square test has a negative control that must be rejected.
"""


import numpy as np
import pyopencl as cl
import pytest
from conftest import TEST_KERNELS

from clrestir import layout, program
from clrestir.errors import KernelBuildError
from clrestir.lights import (
    alias_implied_pmf,
    alias_sample,
    alias_table_f64,
    build_alias_table,
    build_lights,
    light_kinds_mask,
    luminance,
)
from clrestir.scene.model import Material, PunctualLight
from probes import upload
from stat_tools import chi2_gof, sidak

ALPHA = sidak(0.01, 6)  # 6 chi-square acceptances in this module
KERNEL = str(TEST_KERNELS / "sampling_lights.cl")
C = layout.CONSTANTS
MF = cl.mem_flags

# --------------------------------------------------------------------------------------
# A small scene with known areas: right triangles with legs a, b have area a*b/2.
MATS = [
    Material(emission=(1.0, 1.0, 1.0)),  # 0: one-sided white
    Material(emission=(2.0, 0.5, 0.1), double_sided=True),  # 1
    Material(),  # 2: not emissive
]
V0 = np.array([[0, 0, 0], [2, 0, 0], [0, 0, 5], [0, 0, 0], [0, 0, 1]], np.float32)
V1 = np.array([[1, 0, 0], [4, 0, 0], [1, 0, 5], [1, 1, 1], [0, 3, 1]], np.float32)
V2 = np.array([[0, 1, 0], [2, 1, 0], [0, 1, 5], [2, 2, 2], [0, 0, 1.5]], np.float32)
TRI_MAT = np.array([0, 1, 2, 0, 0])  # triangle 3 is degenerate (collinear)
AREAS = {0: 0.5, 1: 1.0, 4: 0.75}
SPOT = PunctualLight("spot", (0.0, 0.0, 3.0), (2.0, 2.0, 2.0), (0.0, 0.0, -1.0), 0.2, 0.5)
PUNCTUAL = [
    PunctualLight("point", (0.0, 0.0, 3.0), (1.0, 1.0, 1.0)),
    PunctualLight("point", (1.0, 0.0, 3.0), (0.0, 0.0, 0.0)),  # zero power: dropped
    SPOT,
]


def expected_power():
    p = [np.pi * 0.5 * 1.0, np.pi * 1.0 * luminance((2.0, 0.5, 0.1)) * 2, np.pi * 0.75 * 1.0, 4 * np.pi]
    p.append(2 * np.pi * (1 - (np.cos(0.2) + np.cos(0.5)) / 2) * 2.0)
    return np.array(p)


@pytest.fixture(scope="module")
def scene():
    return build_lights(V0, V1, V2, TRI_MAT, MATS, PUNCTUAL)


def test_build_lights_table(scene):
    lights, alias, tri_light = scene
    assert tri_light.dtype == np.int32 and tri_light.tolist() == [0, 1, -1, -1, 2]
    assert lights["kind"].tolist() == [C["CLR_LIGHT_TRIANGLE"]] * 3 + [C["CLR_LIGHT_POINT"], C["CLR_LIGHT_SPOT"]]
    assert lights["triangle"].tolist() == [0, 1, 4, -1, -1]
    assert lights["flags"].tolist() == [0, C["CLR_LIGHT_DOUBLE_SIDED"], 0, 0, 0]
    np.testing.assert_allclose(lights["area"][:3], [0.5, 1.0, 0.75], rtol=1e-6)
    p = expected_power()
    np.testing.assert_allclose(alias["pmf"], p / p.sum(), rtol=1e-6)
    np.testing.assert_allclose(alias_implied_pmf(alias["threshold"], alias["alias"]), p / p.sum(), rtol=1e-6)
    assert lights["p1"][4, 3] == pytest.approx(np.cos(0.5)) and lights["p2"][4, 3] == pytest.approx(np.cos(0.2))
    np.testing.assert_allclose(lights["p1"][4, :3], [0, 0, -1])
    assert light_kinds_mask(lights) == 7
    assert light_kinds_mask(lights[:3]) == 1 and light_kinds_mask(lights[3:4]) == 2


def test_build_lights_without_emitters():
    lights, alias, tri_light = build_lights(V0, V1, V2, np.full(5, 2), MATS, [])
    assert lights.size == 0 and alias.size == 0 and tri_light.tolist() == [-1] * 5
    assert light_kinds_mask(lights) == 0


def test_alias_table_exact():
    rng = np.random.default_rng(21)
    w = np.concatenate([rng.pareto(1.0, 200_000), np.zeros(100), [1e7], rng.random(50_000) * 1e-9])
    rng.shuffle(w)
    thr, al, pmf = alias_table_f64(w)  # timed in benchmarks/bench_host_timings.py
    implied = alias_implied_pmf(thr, al)
    # float64 rounding of the cumulative sums ends up in the last columns: ~1e-13 in
    # probability, far below the float32 storage error (6e-8 relative) on the device.
    np.testing.assert_allclose(implied, pmf, rtol=1e-9, atol=1e-12)
    # negative control: a table with one alias redirected must fail the same check
    moved = al.copy()
    i = int(np.flatnonzero(thr < 0.5)[0])
    moved[i] = (moved[i] + 1) % w.size
    assert not np.allclose(alias_implied_pmf(thr, moved), pmf, rtol=1e-9, atol=1e-12)
    assert np.all(implied[w == 0] == 0.0)  # zero-power entries are never picked
    assert np.all((thr >= 0) & (thr <= 1))
    with pytest.raises(ValueError):
        alias_table_f64([1.0, -1.0])


def test_alias_sample_oracle_chi2():
    rng = np.random.default_rng(22)
    w = rng.random(50) ** 3
    table = build_alias_table(w)
    n = 400_000
    picks = alias_sample(table, rng.random((n, 2), dtype=np.float32))
    obs = np.bincount(picks, minlength=w.size)
    res = chi2_gof(obs, table["pmf"].astype(np.float64) / table["pmf"].sum() * n)
    assert res.p_value > ALPHA, res
    # negative control: one light's weight off by 10 %
    wrong = w.copy()
    wrong[np.argmax(w)] *= 1.1
    res_bad = chi2_gof(obs, wrong / wrong.sum() * n)
    assert res_bad.p_value < ALPHA, res_bad


# --------------------------------------------------------------------------------------
# Device
def _prog(device, kinds):
    return program.build(device, [KERNEL], {"CLR_LIGHT_KINDS": kinds})


def _run_sample(device, lights, alias, u, kinds=7):
    k = _prog(device, kinds).kernel("test_light_sample")
    n = u.shape[0]
    outs = [np.empty((n, 4), np.float32) for _ in range(4)]
    bufs = [cl.Buffer(device.context, MF.WRITE_ONLY, o.nbytes) for o in outs]
    k(device.queue, (n,), None, upload(device, lights), upload(device, alias), np.uint32(lights.size), upload(device, u), *bufs)
    for o, b in zip(outs, bufs):
        cl.enqueue_copy(device.queue, o, b)
    return outs


def _barycentrics(pos, lt):
    """Barycentrics (b1, b2) of points on triangle lt, by least squares."""
    p0, e1, e2 = lt["p0"][:3], lt["p1"][:3] - lt["p0"][:3], lt["p2"][:3] - lt["p0"][:3]
    A = np.stack([e1, e2], axis=1).astype(np.float64)
    b, *_ = np.linalg.lstsq(A, (pos - p0).T.astype(np.float64), rcond=None)
    return b[0], b[1]


def _area_cells(b1, b2, k=8):
    """Cell index in the subdivision of the triangle into k^2 congruent (equal-area)
    triangles: row i = floor(k b1), column j = floor(k b2), upper half if the
    fractional parts sum to >= 1. Points outside the triangle get cell k^2."""
    x, y = b1 * k, b2 * k
    i, j = np.floor(x).astype(int), np.floor(y).astype(int)
    upper = (x - i) + (y - j) >= 1
    inside = (b1 >= -1e-6) & (b2 >= -1e-6) & (b1 + b2 <= 1 + 1e-6)
    i, j = np.clip(i, 0, k - 1), np.clip(j, 0, k - 1)
    cell = (i * k + j) * 2 + upper
    # only cells with i + j <= k - 1 exist (upper ones need i + j <= k - 2)
    valid = (i + j + upper <= k - 1) & inside
    cells = np.full(b1.shape, 2 * k * k, int)
    cells[valid] = cell[valid]
    return cells, np.array([(ii + jj + uu <= k - 1) for ii in range(k) for jj in range(k) for uu in (0, 1)])


@pytest.fixture(scope="module")
def samples(device, scene):
    lights, alias, _ = scene
    rng = np.random.default_rng(23)
    u = np.zeros((300_000, 4), np.float32)
    u[:, :3] = rng.random((u.shape[0], 3), dtype=np.float32)
    return u, _run_sample(device, lights, alias, u)


def test_light_sample_pick_frequencies(scene, samples):
    lights, alias, _ = scene
    u, (pos, nrm, em, uv) = samples
    picks = em[:, 3].astype(int)
    assert picks.min() >= 0
    n = picks.size
    obs = np.bincount(picks, minlength=lights.size)
    p = expected_power()
    res = chi2_gof(obs, p / p.sum() * n)
    assert res.p_value > ALPHA, res
    # the device pick equals the numpy oracle's, uniform by uniform
    assert np.array_equal(picks, alias_sample(alias, u[:, :2]))
    # negative control: pmf with the two punctual lights' powers swapped
    q = p.copy()
    q[3], q[4] = q[4], q[3]
    assert chi2_gof(obs, q / q.sum() * n).p_value < ALPHA


def test_light_sample_fields(scene, samples):
    lights, alias, _ = scene
    u, (pos, nrm, em, uv) = samples
    picks = em[:, 3].astype(int)
    pmf = alias["pmf"][picks]
    tri = picks < 3
    area = np.where(tri, lights["area"][picks], 1.0)
    np.testing.assert_allclose(pos[:, 3], pmf / area, rtol=1e-6)  # area measure / counting measure
    np.testing.assert_allclose(uv[:, 2], pos[:, 3], rtol=1e-6)  # light_at agrees
    assert np.all(uv[:, 3] <= 1e-6)
    assert np.all((uv[:, :2] >= 0) & (uv[:, :2] < 1))
    np.testing.assert_allclose(em[:, :3], lights["emission"][picks, :3])
    assert np.array_equal(nrm[:, 3], (~tri).astype(np.float32))
    e1 = lights["p1"][:, :3] - lights["p0"][:, :3]
    e2 = lights["p2"][:, :3] - lights["p0"][:, :3]
    n_ref = np.cross(e1, e2)
    n_ref[:3] /= np.linalg.norm(n_ref[:3], axis=1, keepdims=True)
    n_ref[3:] = 0
    np.testing.assert_allclose(nrm[:, :3], n_ref[picks], atol=1e-6)
    np.testing.assert_allclose(pos[~tri, :3], lights["p0"][picks[~tri], :3])


@pytest.mark.parametrize("light", [0, 1, 2])
def test_light_sample_uniform_over_area(scene, samples, light):
    lights, _, _ = scene
    u, (pos, nrm, em, uv) = samples
    sel = em[:, 3].astype(int) == light
    b1, b2 = _barycentrics(pos[sel, :3], lights[light])
    k = 8
    cells, exists = _area_cells(b1, b2, k)
    obs = np.bincount(cells, minlength=2 * k * k + 1)
    expected = np.append(exists / exists.sum() * sel.sum(), 0.0)  # equal areas; outside: 0
    res = chi2_gof(obs, expected)
    assert res.p_value > ALPHA, res
    # negative control: the naive warp b1 = u, b2 = (1 - u) v on the same uniforms is
    # not uniform in area and must be rejected
    uu, vv = uv[sel, 0].astype(np.float64), uv[sel, 1].astype(np.float64)
    cells_bad, _ = _area_cells(uu, (1 - uu) * vv, k)
    obs_bad = np.bincount(cells_bad, minlength=2 * k * k + 1)
    assert chi2_gof(obs_bad, expected).p_value < ALPHA


def test_triangle_warp_roundtrip(device):
    rng = np.random.default_rng(24)
    uv = rng.random((50_000, 2), dtype=np.float32)
    uv[:4] = [[0, 0], [0, 0.5], [0.999999, 0.999999], [1e-8, 0.3]]
    k = _prog(device, 1).kernel("test_triangle_warp")
    out = np.empty((uv.shape[0], 4), np.float32)
    ob = cl.Buffer(device.context, MF.WRITE_ONLY, out.nbytes)
    k(device.queue, (uv.shape[0],), None, upload(device, uv), ob)
    cl.enqueue_copy(device.queue, out, ob)
    u, v = uv[:, 0].astype(np.float64), uv[:, 1].astype(np.float64)
    # documented convention: b1 = v sqrt(u), b2 = (1 - v) sqrt(u)
    np.testing.assert_allclose(out[:, 0], v * np.sqrt(u), atol=2e-7)
    np.testing.assert_allclose(out[:, 1], (1 - v) * np.sqrt(u), atol=2e-7)
    assert np.all((out[:, 2:] >= 0) & (out[:, 2:] < 1))
    np.testing.assert_allclose(out[:, 2], u, atol=1e-6)
    ok = u > 1e-4  # v is ill-conditioned at the vertex p0 (u -> 0): error ~ eps / sqrt(u)
    np.testing.assert_allclose(out[ok, 3], v[ok], atol=2e-5)


def _emission(device, lights, alias, light, x, u=0.3, v=0.4, kinds=7):
    k = _prog(device, kinds).kernel("test_light_emission")
    x4 = np.zeros((len(x), 4), np.float32)
    x4[:, :3] = x
    out = np.empty_like(x4)
    ob = cl.Buffer(device.context, MF.WRITE_ONLY, out.nbytes)
    k(device.queue, (len(x),), None, upload(device, lights), upload(device, alias), np.int32(light),
      np.float32(u), np.float32(v), upload(device, x4), ob)
    cl.enqueue_copy(device.queue, out, ob)
    return out


def test_one_sided_emitters_dark_behind(device, scene):
    lights, alias, _ = scene
    # light 0 lies in z = 0 with normal +z (cross(e1, e2) = +z); light 1 is double-sided
    x = [(0.2, 0.2, 1.0), (0.2, 0.2, -1.0), (5.0, 0.0, 0.0)]
    out = _emission(device, lights, alias, 0, x)
    np.testing.assert_allclose(out[0, :3], 1.0)
    assert np.all(out[1] == 0) and np.all(out[2] == 0)  # behind and edge-on: no light, pdf 0
    # solid-angle pdf in front: pmf / A * d^2 / cos
    s = np.sqrt(0.3)
    p = np.array([0.4 * s, 0.6 * s, 0.0])  # b1 = v sqrt(u), b2 = (1-v) sqrt(u) on legs (1,0,0), (0,1,0)
    d = np.array(x[0]) - p
    want = alias["pmf"][0] / 0.5 * (d @ d) / (d[2] / np.linalg.norm(d))
    assert out[0, 3] == pytest.approx(want, rel=1e-5)
    out1 = _emission(device, lights, alias, 1, [(3, 0.2, 1.0), (3, 0.2, -1.0)])
    np.testing.assert_allclose(out1[:, :3], [[2.0, 0.5, 0.1]] * 2)
    assert np.all(out1[:, 3] > 0)


def test_spot_falloff_matches_khr(device, scene):
    lights, alias, _ = scene
    ang = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.49, 0.5, 0.7, 2.0])
    x = np.stack([np.sin(ang), np.zeros_like(ang), 3.0 - np.cos(ang)], axis=1)  # unit distance from the spot
    out = _emission(device, lights, alias, 4, x)
    ci, co = np.cos(0.2), np.cos(0.5)
    t = np.clip((np.cos(ang) - co) / max(1e-3, ci - co), 0, 1)
    np.testing.assert_allclose(out[:, 0], 2.0 * t * t, atol=2e-5)
    assert out[0, 0] == 2.0 and out[-1, 0] == 0.0
    pt = _emission(device, lights, alias, 3, x)
    np.testing.assert_allclose(pt[:, :3], 1.0)  # a point light is isotropic
    np.testing.assert_allclose(pt[:, 3], alias["pmf"][3])  # counting measure


def test_absent_kinds_compiled_out(device, scene):
    lights, alias, _ = scene
    # a triangles-only program reads a point light as invalid (pdf 0)
    out = _emission(device, lights, alias, 3, [(0, 0, 0)], kinds=1)
    assert np.all(out == 0)
    assert np.any(_emission(device, lights, alias, 3, [(0, 0, 0)], kinds=2) != 0)
    with pytest.raises(KernelBuildError, match="CLR_LIGHT_KINDS must be defined"):
        program.build(device, [KERNEL], {})
