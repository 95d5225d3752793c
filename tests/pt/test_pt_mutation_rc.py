"""The ReSTIR PT mutation chain on paths that reconnect (kernels/restir/pt/mutation.h):
the k >= 3 small step (replayed prefix, re-reconnection with the shift's Jacobian) and the
k = 2 direction move (x_2 moved in solid angle at x_1, the end kept, ratio with D).

(a) Stationary distribution, as tests/pt/test_pt_mutation.py (a) does for k = 0: every
pixel of a 128^2 "image" holds the same primary hit x_1 = (0, 0, 0) on a floor (the
G-buffer is overwritten), so the production mutation pass runs 16384 independent
chains on one target. They start at the target: i.i.d. draws (by p-hat) from the
Monte Carlo pool below, rebuilt by pt_walk (the RIS pick of one walk is far from p-hat
here, a hit of the light rarely being a candidate, and local moves would take hundreds
of steps to forget it), and STEPS = 128 steps of the chain under test must keep that
distribution. Indirect light only (min_depth = max_depth = 3), so a path is x_1 -> x_2
on a diffuse wall -> x_3 on a triangle light (ending NEE at x_2, or a BSDF hit of the
light). Two floors:
  - diffuse (`direction` toy): x_1 -> x_2 is connectible, so every path has k = 2 and
    the small step's slot is the direction move. The state's x_2 is histogrammed in
    8x8 cells of the wall, per ending (128 cells);
  - glossy metal, roughness 0.2, not > rc_roughness (`prefix` toy): x_1 is not rough, so
    NEE paths have k = 0 (the whole path replayed) and BSDF hits of the light k = 3
    (the prefix x_2 replayed from u_1 and reconnected to the same x_3, ratio with J).
    States are histogrammed in 8x8 cells of u_1 (PathReservoir.pss, the path's own
    number for k = 0 and k = 3), per ending.
The expected cell masses are Monte Carlo integrals of the PSS target p-hat_c over
2^23 uniform (seed, u_1) per ending, each evaluated by pt_walk in a probe kernel
(tests/kernels/pt_mutation_rc_probe.cl); the fixture checks, from the samples, that the
estimate's variance adds at most a tenth to every cell's multinomial variance (so the
chi-square statistic is not inflated by the reference). Three Pearson tests per chain
(stat_tools.chi2_gof, cells pooled to >= 5 expected): all cells, and each ending's
cells given its count (a conditional multinomial: it sees the shape of the within-ending
distribution whatever the split between endings); family-wise ALPHA by Šidák over the
three. The correct chain must pass all three; the negative controls must be rejected:
CLR_PT_TEST_MUT_NO_X2_JACOBIAN (direction move without D = p_1 [p_2 G]) on the
direction toy, CLR_PT_TEST_MUT_NO_JACOBIAN (k >= 3 without the shift's J; it also drops
k = 0's PSS Jacobian, so the k = 3 ending's own test is the one that must reject) on
the prefix toy.

(b) Unbiasedness in the renderer where the direction move fires: ReSTIR PT + one
mutation then spatial reuse against the path tracer of the same seed, paired per seed
(tests/pt/test_pt_mutation.py's paired t-test, alpha 0.01 family-wise), on this file's
diffuse scene with direct light too (n = 2 hits of the light also have k = 2) and
temporal reuse over 4 frames (shifted k = 2 samples, whose pss is not theirs).

(c) Extremes of the reconnection conditions with the direction move firing: roughness
at the threshold on both sides, rc_min_distance tiny and near the scene's size, a
scene scaled by 1e-3 and 1e3; zero device errors and finite, non-negative weights.
"""

import numpy as np
import pyopencl as cl
import pytest

import toy_scenes
from conftest import TEST_KERNELS
from stat_tools import chi2_gof, sidak
from test_pt_mutation import WEIGHTS, mutate_work, render_finite, run_probe
from test_restir_pt_reuse import _paired_rejects
from clrestir import layout, program
from clrestir.integrators.pt import PathRenderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings

ALPHA = 0.01
C = layout.CONSTANTS
NO_X2_JACOBIAN = C["CLR_PT_TEST_MUT_NO_X2_JACOBIAN"]
NO_JACOBIAN = C["CLR_PT_TEST_MUT_NO_JACOBIAN"]
NEE = C["CLR_PT_NEE"]
MF = cl.mem_flags
PROBE = TEST_KERNELS / "pt_mutation_rc_probe.cl"

CHAIN_RES, STEPS, BINS = 128, 128, 8
MC, BATCH = 1 << 23, 1 << 20  # Monte Carlo samples of the expected masses per ending, per probe launch
WALL_X, WALL_Y, WALL_Z = -1.5, (0.0, 2.5), (-2.0, 2.0)
GLOSSY = 0.2  # perceptual roughness of the glossy floor: not > rc_roughness 0.2, so not reconnectible
TESTS = 3  # per chain: all cells, NEE cells, hit cells
LEVEL = sidak(ALPHA, TESTS)


CHAIN_CAMERA = ((2.0, 2.3, 0.0), (0.0, 0.0, 0.0), 10.0)  # eye, target, fov: at x_1 = (0, 0, 0)
VIEW_CAMERA = ((2.5, 2.2, 1.5), (-0.5, 0.6, 0.0), 60.0)  # the floor and the wall in view


def rc_scene(floor_roughness=None, scale=1.0, camera=CHAIN_CAMERA):
    """A floor (Lambert, or GGX metal of `floor_roughness`), a diffuse green wall at x =
    -1.5 facing +x, and a triangle light at height 2 facing down; CHAIN_CAMERA looks at
    x_1 = (0, 0, 0) from (2, 2.3, 0), so a glossy floor reflects it onto the wall just
    below the light (where G(x_2, x_3), hence J, varies most).
    Everything (the camera too) scaled by `scale`."""
    floor_mat = (Material("floor", (0.8, 0.8, 0.8)) if floor_roughness is None else
                 Material("floor", (0.9, 0.9, 0.9), metallic=1.0, roughness=floor_roughness))
    mats = [floor_mat, Material("wall", (0.3, 0.8, 0.4)), Material("light", (0, 0, 0), emission=(8.0, 7.0, 6.0))]
    s = scale
    floor = shapes.quad((-3 * s, 0, 3 * s), (9 * s, 0, 0), (0, 0, -6 * s))
    wall = shapes.quad((WALL_X * s, 0, WALL_Z[1] * s), (0, 0, (WALL_Z[0] - WALL_Z[1]) * s), (0, WALL_Y[1] * s, 0))
    tri = np.array([[-1.2, 2.0, -1.0], [1.0, 2.0, -0.8], [-0.2, 2.0, 1.2]], np.float32) * s
    if np.cross(tri[1] - tri[0], tri[2] - tri[0])[1] > 0:  # emit downwards
        tri = tri[[0, 2, 1]]
    light = (tri, np.array([[0, 1, 2]], np.int32), None)
    eye, target, fov = camera
    cam = Camera(tuple(s * np.asarray(eye)), tuple(s * np.asarray(target)), (0.0, 1.0, 0.0), fov)
    return toy_scenes.build([(*floor, 0), (*wall, 1), (*light, 2)], mats, cam, f"rc_scene({floor_roughness}, {scale})")


def _toy(device, floor_roughness):
    base = RenderSettings(integrator="pt", resolution=(CHAIN_RES, CHAIN_RES), spatial_neighbors=0, temporal=False,
                          max_depth=3, indirect_only=True, mutations=STEPS, mutation_independent_prob=0.3,
                          mutation_step=0.2, seed=7)
    r = PathRenderer(rc_scene(floor_roughness), base, device)
    r.render_frame()  # the G-buffer of frame 0 in surfaces[0]
    surf = layout.SURFACE.zeros(r.pixels)
    cl.enqueue_copy(r.device.queue, surf, r.surfaces[0])
    x1 = surf[(CHAIN_RES // 2) * CHAIN_RES + CHAIN_RES // 2]
    assert x1["triangle"] >= 0 and np.abs(x1["position"][:3]).max() < 0.05
    cl.enqueue_copy(r.device.queue, r.surfaces[0], np.repeat(x1[None], r.pixels))
    return r


def _program(r):
    return program.build(r.device, [PROBE], r.data.features)


def _walks(r, seeds, pss, want):
    """pt_rc_target_probe (module docstring): (out, pos) as float64."""
    return run_probe(r, _program(r), "pt_rc_target_probe", seeds, pss, want)


def _positions(r, res):
    """x_k of the reservoirs `res` (pt_rc_position)."""
    dev = r.device
    m = len(res)
    pos = np.zeros((m, 4), np.float32)
    buf = cl.Buffer(dev.context, MF.WRITE_ONLY, pos.nbytes)
    b = np.stack([res["rc_b1"], res["rc_b2"]], axis=1).astype(np.float32)
    ins = [cl.Buffer(dev.context, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))
           for a in (res["rc_triangle"].astype(np.int32), b)]
    _program(r).kernel("pt_rc_position")(dev.queue, (m,), None, r.data.buffers["tris"], *ins, buf, np.uint32(m))
    cl.enqueue_copy(dev.queue, pos, buf)
    return pos.astype(np.float64)


def _grid_cell(a, lo, hi):
    return np.clip(((a - lo) / (hi - lo) * BINS).astype(int), 0, BINS - 1)


def _wall_cell(pos):
    """8x8 cell of a point on the wall, (y, z)."""
    assert np.all(np.abs(pos[:, 0] - WALL_X) < 1e-3), "x_2 off the wall"
    return _grid_cell(pos[:, 1], *WALL_Y) * BINS + _grid_cell(pos[:, 2], *WALL_Z)


def _pss_cell(u):
    return _grid_cell(u[:, 0], 0.0, 1.0) * BINS + _grid_cell(u[:, 1], 0.0, 1.0)


KS = {"direction": (2, 2), "prefix": (0, 3)}  # toy -> (k of NEE paths, k of BSDF hits)


def _expected(r, toy):
    """Cell masses p of the normalised target (64 NEE cells, then 64 hit cells; module
    docstring), and 16384 start states drawn from that estimate."""
    rng = np.random.default_rng(23)
    mean, var, pool = [], [], []
    for ending, want in enumerate((3 | NEE, 3)):
        s1 = s2 = 0.0
        for _ in range(MC // BATCH):
            seeds = rng.integers(0, 2**32, BATCH, dtype=np.uint64)
            pss = rng.random((BATCH, 2))
            out, pos = _walks(r, seeds, pss, want)
            live = out[:, 0] > 0
            assert np.all(out[live, 1] == KS[toy][ending]), np.unique(out[live, 1])
            cell = _wall_cell(pos[live]) if toy == "direction" else _pss_cell(pss[live])
            s1 = s1 + np.bincount(cell, weights=out[live, 0], minlength=BINS * BINS)
            s2 = s2 + np.bincount(cell, weights=out[live, 0] ** 2, minlength=BINS * BINS)
            pool.append((seeds[live], pss[live], np.full(live.sum(), want), out[live, 0]))
        mean.append(s1 / MC)
        var.append((s2 / MC - (s1 / MC) ** 2) / MC)  # of the cell's mean estimate
    mean, var = np.concatenate(mean), np.concatenate(var)
    total = mean.sum()
    hit_share = mean[BINS * BINS:].sum() / total
    assert 0.05 < hit_share < 0.95, hit_share  # both endings matter (>= 800 chains each)
    p, vp = mean / total, var / total**2  # the total's own error is second order here
    n = CHAIN_RES * CHAIN_RES
    e = n * p
    big = e >= 5.0
    inflation = (n**2 * vp[big]) / e[big]  # the reference's variance over the counts' (~ e)
    assert inflation.max() < 0.1, f"reference too noisy: variance inflation {inflation.max():.3f}"
    # start states: i.i.d. draws from the same estimate (the pool of both endings, MC
    # samples each, weighted by p-hat), so the chains start at p
    seeds, pss, wants, w = (np.concatenate(a) for a in zip(*pool))
    pick = rng.choice(len(w), size=n, p=w / w.sum())
    return p, _records(r, seeds[pick], pss[pick], wants[pick])


def _records(r, seeds, pss, wants):
    """pt_rc_record: the walks' reservoirs (the chains' start states)."""
    dev = r.device
    m = len(seeds)
    res = layout.PATH_RESERVOIR.zeros(m)
    buf = cl.Buffer(dev.context, MF.WRITE_ONLY, res.nbytes)
    ins = [cl.Buffer(dev.context, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))
           for a in (seeds.astype(np.uint32), pss.astype(np.float32), wants.astype(np.uint32))]
    scene = r.data.buffers
    names = ["nodes", "blocks", "tris", "shading", "materials", *(["texels", "tex_info"] if "texels" in scene else []),
             "lights", "alias"]
    r._write_params(0, r.integrator._pt_values(0))
    r._clear_errors()
    _program(r).kernel("pt_rc_record")(dev.queue, (m,), None, *[scene[k] for k in names], r.surfaces[0], *ins, buf,
                                       np.uint32(m), r._errors, r._params["pt_params"], r._params["params"])
    cl.enqueue_copy(dev.queue, res, buf)
    assert not any(r._read_errors().values())
    assert np.all(res["ucw"] > 0)
    return res


@pytest.fixture(scope="module", params=["direction", "prefix"])
def toy(device, request):
    r = _toy(device, None if request.param == "direction" else GLOSSY)
    return (request.param, r, *_expected(r, request.param))


def _chains(r, starts, flags, **knobs):
    """The mutation pass (the toy's knobs, then `knobs`) from `starts` on the uniform
    G-buffer: the final states and the acceptance rate."""
    pt, base = r.integrator, r.settings
    pt.test_flags = flags
    r.set_settings(base.replace(**knobs))
    try:
        r._write_params(0, pt._pt_values(0))
        r._clear_errors()
        cl.enqueue_copy(r.device.queue, pt.work, starts)
        return mutate_work(r)
    finally:
        pt.test_flags = 0
        r.set_settings(base)


def _histogram(r, toy, res):
    n, k, nee = res["flags"] & 15, (res["flags"] >> 4) & 15, (res["flags"] & NEE) != 0
    assert np.all(n == 3) and np.all(res["ucw"] > 0)
    assert np.all(k == np.where(nee, *KS[toy]))
    cell = _wall_cell(_positions(r, res)) if toy == "direction" else _pss_cell(res["pss"].astype(np.float64))
    return np.bincount(np.where(nee, cell, BINS * BINS + cell), minlength=2 * BINS * BINS)


def _tests(obs, p):
    """p-values of the three chi-square tests (module docstring): all, NEE, hit."""
    out = [chi2_gof(obs, p * obs.sum())]
    for part in (slice(0, BINS * BINS), slice(BINS * BINS, None)):
        o, q = obs[part], p[part]
        out.append(chi2_gof(o, q / q.sum() * o.sum()))
    return out


def test_chain_is_stationary_on_reconnecting_paths(toy):
    name, r, p, starts = toy
    res, rate = _chains(r, starts, 0)
    assert rate is not None and 0.05 < rate < 0.95, rate  # the chain moves
    results = _tests(_histogram(r, name, res), p)
    assert all(t.p_value > LEVEL for t in results), [str(t) for t in results]


def test_chain_rejects_dropped_jacobian(toy):
    """Direction toy: the direction move without D (each ending's own test must see it);
    prefix toy: the k >= 3 step without J (the k = 3 hits' own test must see it)."""
    name, r, p, starts = toy
    res, _ = _chains(r, starts, NO_X2_JACOBIAN if name == "direction" else NO_JACOBIAN)
    results = _tests(_histogram(r, name, res), p)
    if name == "direction":  # both endings: D = p_1 (NEE) and D = p_1 p_2 G (hits)
        assert max(results[1].p_value, results[2].p_value) < LEVEL, f"control not rejected: {[str(t) for t in results]}"
    else:
        assert results[2].p_value < LEVEL, f"k = 3 control not rejected: {results[2]}"


# ---------------------------------------------------------------------------------- (b)
SEEDS = 128
TILE = 6
RES = 24


def _scene_renderer(device, **kw):
    base = RenderSettings(integrator="pt", resolution=(RES, RES), spatial_neighbors=4, spatial_radius=12.0,
                          mutations=0, temporal=False, max_depth=3, mutation_independent_prob=0.2, mutation_step=0.2)
    return PathRenderer(rc_scene(camera=VIEW_CAMERA, **kw), base, device), base


def test_direction_move_then_spatial_reuse_unbiased(device):
    r, base = _scene_renderer(device)
    rejected, pmin = _paired_rejects(r, base, SEEDS, indirect_only=False,
                                     reuse=dict(spatial_neighbors=4, temporal=False, mutations=1), weights=WEIGHTS,
                                     block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_direction_move_temporal_spatial_unbiased(device):
    r, base = _scene_renderer(device)
    rejected, pmin = _paired_rejects(r, base, SEEDS // 2, frames=4, indirect_only=True,
                                     reuse=dict(spatial_neighbors=4, temporal=True, mutations=1), weights=WEIGHTS,
                                     block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


# ---------------------------------------------------------------------------------- (c)
@pytest.mark.parametrize("case", [dict(roughness=0.2), dict(roughness=0.2001), dict(rc_min_distance=1e-6),
                                  dict(rc_min_distance=3.0), dict(scale=1e-3), dict(scale=1e3)],
                         ids=["rough-at-threshold", "rough-above-threshold", "rc-dist-tiny", "rc-dist-huge",
                              "scene-1e-3", "scene-1e3"])
def test_direction_move_extremes_finite(device, case):
    rough = case.get("roughness")
    r, base = _scene_renderer(device, floor_roughness=rough, scale=case.get("scale", 1.0))
    if "rc_min_distance" in case:
        r.integrator.rc_min_distance = case["rc_min_distance"]
    if "scale" in case:  # the same reconnection decisions at every scale
        r.integrator.rc_min_distance *= case["scale"]
    r.set_settings(base.replace(resolution=(16, 16), temporal=True, mutations=8, mutation_independent_prob=0.1))
    rs = render_finite(r)
    k2 = ((rs["flags"] >> 4) & 15) == 2
    assert k2.any(), "no k = 2 paths: the direction move was not exercised"
