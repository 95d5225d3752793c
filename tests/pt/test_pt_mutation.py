"""The ReSTIR PT mutation pass (kernels/restir/pt/mutation.h, passes/pt/mutate.cl).

(a) Stationary distribution. A one-bounce toy (max_depth 2: direct light only), a
glossy metal floor under one large, close emitting triangle, reconnection switched off
(rc_min_distance above the scene's size, so every path has k = 0 and the small step
replays the whole path). Every pixel of a 128^2 "image" holds the same primary hit x_1
(the G-buffer is overwritten), so the production kernels run 16384 independent chains
on one target. A path is (ending c, numbers u): NEE paths depend on the light numbers
u(1, LIGHT).yz (one triangle: .x is unused), BSDF hits on the direction numbers
u(1, BSDF).xy (= PathReservoir.pss; one GGX lobe: the lobe number .z is unused). After 128
steps from the sampler's own picks the chains' states are histogrammed in 8x8 cells
of the two numbers that matter, per ending (128 cells), against the target p-hat_c
integrated per cell: for hits by the midpoint rule on 64x64 points per cell, for NEE
(whose numbers come from the seed) by Monte Carlo over 2^20 seeds, the same pt_walk
evaluated by a probe kernel (its relative error per cell is under a tenth of the
counts' Poisson error). Chi-square test at ALPHA (stat_tools.chi2_gof, cells pooled to
>= 5 expected). The same test must reject the negative controls
CLR_PT_TEST_MUT_NO_HASTINGS (the independence move without P(c_X)/P(c_Y): the NEE/hit
split is off by up to 3x) and CLR_PT_TEST_MUT_NO_JACOBIAN (the small step targets
f-hat = p-hat p in PSS: the GGX pdf skews the hits' density).

(b) Unbiasedness in the renderer, paired by seed as tests/pt/test_restir_pt_reuse.py
(its _paired_rejects): ReSTIR PT with one mutation per pixel and frame, then spatial
reuse (and temporal + mutation + spatial over 4 frames), against the
initial-sampling-only estimator (the path tracer) of the same seed. Per seed s the
difference d_s of the two images' 6x6-pixel tile means is formed for two projections,
luminance and red minus blue; under unbiasedness E[d_s] = 0, so t = mean(d) / (sd(d) /
sqrt(S)) is Student-t with S - 1 degrees of freedom (S = 128 seeds, the tiles' means
over 36 pixels being close to normal), and a tile rejects when its two-sided p is below
the Šidák level 1 - (1 - ALPHA)^(1/m), m = 32 tests: family-wise ALPHA = 0.01 per test
function. Why both projections: a mutation leaves p-hat(X) W, the luminance of a
pixel's own estimate, unchanged by construction (S(1)), so a wrong chain shows in
luminance only through the reuse that follows, while the chroma F(Y)/p-hat(Y) follows
the chain's distribution of Y directly (red box, blue wall). Scenes: the reuse test's
floor scene in colour, with a diffuse floor and a near-specular one (roughness 0.1 <
0.2: not reconnectible, so floor paths have k = 0 or k = 3 and the small step moves
their random-replay prefix, replays it and re-reconnects with the shift's Jacobian).
Negative control rejected by the same test: CLR_PT_TEST_MUT_STALE_RECORD (the accepted
path's cached integrand not rebuilt), 16 steps, 384 seeds. (The acceptance-ratio
controls of (a) are too subtle for this size: 1 spp at 24^2 in a scene where most
indirect paths miss; the chi-square test is where they are rejected.)

(c) No NaN/Inf at the extremes of the knobs (step 0 and 1, 64 mutations, both step
kernels); (d) mutations = 0 is bit-identical to a renderer without the pass; the pass
rejects the placements it does not support with a one-line error.
"""

import numpy as np
import pyopencl as cl
import pytest

import toy_scenes
from conftest import TEST_KERNELS
from stat_tools import chi2_gof
from test_restir_pt import LUM
from test_restir_pt_reuse import RES, _paired_rejects, _renderer
from clrestir import layout, passes, program
from clrestir.errors import ClrestirError
from clrestir.integrators.pt import PathRenderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings

ALPHA = 0.01
C = layout.CONSTANTS
NO_HASTINGS = C["CLR_PT_TEST_MUT_NO_HASTINGS"]
NO_JACOBIAN = C["CLR_PT_TEST_MUT_NO_JACOBIAN"]
STALE_RECORD = C["CLR_PT_TEST_MUT_STALE_RECORD"]
NEE = C["CLR_PT_NEE"]
MF = cl.mem_flags
PROBE = TEST_KERNELS / "pt_mutation_probe.cl"

CHAIN_RES, STEPS, BINS, SUB = 128, 128, 8, 64  # chains = CHAIN_RES^2; SUB^2 midpoints per cell


def toy_scene():
    """A glossy metal floor (roughness 0.4: one GGX lobe, so the lobe number is unused
    and the sampler's pdf varies strongly over the light) under one large triangle
    light 0.5 above it, facing down; the camera looks at x_1 = (2, 0, 0) from below the
    light's plane, and the reflection lobe grazes the light's edge."""
    mats = [Material("floor", (0.9, 0.9, 0.9), metallic=1.0, roughness=0.4),
            Material("light", (0, 0, 0), emission=(6.0, 5.0, 4.0))]
    floor = shapes.quad((-3, 0, 3), (9, 0, 0), (0, 0, -6))
    tri = np.array([[0.8, 0.5, -1.2], [3.0, 0.5, -0.6], [1.8, 0.5, 1.4]], np.float32)
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    if n[1] > 0:  # emit downwards
        tri = tri[[0, 2, 1]]
    light = (tri, np.array([[0, 1, 2]], np.int32), None)
    cam = Camera((3.5, 0.45, 0.0), (2.0, 0.0, 0.0), (0.0, 1.0, 0.0), 10.0)
    return toy_scenes.build([(*floor, 0), (*light, 1)], mats, cam, "pt mutation toy")


@pytest.fixture(scope="module")
def toy(device):
    base = RenderSettings(integrator="pt", resolution=(CHAIN_RES, CHAIN_RES), spatial_neighbors=0, temporal=False,
                          max_depth=2, mutations=STEPS, mutation_independent_prob=0.3, mutation_step=0.05, seed=7)
    r = PathRenderer(toy_scene(), base, device)
    r.integrator.rc_min_distance = 1e3  # no reconnection: every path has k = 0
    r.render_frame()  # the G-buffer of frame 0 in surfaces[0]
    surf = layout.SURFACE.zeros(r.pixels)
    cl.enqueue_copy(r.device.queue, surf, r.surfaces[0])
    x1 = surf[(CHAIN_RES // 2) * CHAIN_RES + CHAIN_RES // 2]
    assert x1["triangle"] >= 0 and abs(x1["position"][0] - 2.0) < 0.05
    same = np.repeat(x1[None], r.pixels)
    cl.enqueue_copy(r.device.queue, r.surfaces[0], same)
    return r, base


def mutate_work(r):
    """The mutation pass on ``r``'s PT work reservoirs over its surfaces[0]: the final
    states (read back) and the acceptance rate, after checking the device error
    counters. Shared by the chain tests of test_pt_mutation_rc.py."""
    from clrestir.integrators import pt_mutation

    pt = r.integrator
    ev = {"mutation": pt_mutation.mutate(pt, r.surfaces[0], pt.work)}
    rate = pt_mutation.acceptance_rate(pt, ev)
    res = layout.PATH_RESERVOIR.zeros(r.pixels)
    cl.enqueue_copy(r.device.queue, res, pt.work)
    assert not any(r._read_errors().values())
    return res, rate


def _chains(r, flags):
    """Run pt_initial and the mutation pass on the uniform G-buffer; the final states
    and the acceptance rate."""
    r.integrator.test_flags = flags
    try:
        r._write_params(0, r.integrator._pt_values(0))
        r._clear_errors()
        pt = r.integrator
        r._run(passes.PT_INITIAL, r.pixels, surfaces=r.surfaces[0], reservoirs=pt.work)
        return mutate_work(r)
    finally:
        r.integrator.test_flags = 0


def run_probe(r, prog, kernel, seeds, pss, want):
    """Launch probe ``kernel`` of ``prog`` (a pt_*_probe of tests/kernels: the scene
    buffers, the primary hits, (seed, pss) per item, two float4 outputs, ``want``) at
    each (seed, pss) with renderer ``r``'s frame-0 parameters; its two outputs as
    float64, after checking the device error counters. Shared by the probe tests of
    test_pt_mutation_rc.py."""
    dev = r.device
    m = len(seeds)
    outs = [np.zeros((m, 4), np.float32) for _ in range(2)]
    bufs = [cl.Buffer(dev.context, MF.WRITE_ONLY, a.nbytes) for a in outs]
    ins = [cl.Buffer(dev.context, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))
           for a in (seeds.astype(np.uint32), pss.astype(np.float32))]
    scene = r.data.buffers
    names = ["nodes", "blocks", "tris", "shading", "materials", *(["texels", "tex_info"] if "texels" in scene else []),
             "lights", "alias"]
    r._write_params(0, r.integrator._pt_values(0))
    r._clear_errors()
    prog.kernel(kernel)(dev.queue, (m,), None, *[scene[k] for k in names], r.surfaces[0], *ins, *bufs,
                        np.uint32(want), np.uint32(m), r._errors, r._params["pt_params"], r._params["params"])
    for a, b in zip(outs, bufs):
        cl.enqueue_copy(dev.queue, a, b)
    assert not any(r._read_errors().values())
    return outs[0].astype(np.float64), outs[1].astype(np.float64)


def _probe(r, seeds, pss, want):
    """pt_target_probe (module docstring) at each (seed, pss): (out, nums) as float64."""
    return run_probe(r, program.build(r.device, [PROBE], r.data.features), "pt_target_probe", seeds, pss, want)


def _cell(u):
    """8x8 cell index of numbers u (..., 2) in [0,1)^2."""
    ij = np.minimum((u * BINS).astype(int), BINS - 1)
    return ij[..., 0] * BINS + ij[..., 1]


@pytest.fixture(scope="module")
def expected(toy):
    """Cell masses of the normalised target: 64 NEE cells (light numbers), 64 hit cells
    (direction numbers), each an estimate of int_cell p-hat_c du."""
    r, _ = toy
    rng = np.random.default_rng(11)
    mc = 1 << 20
    out, nums = _probe(r, rng.integers(0, 2**32, mc, dtype=np.uint64), np.full((mc, 2), 0.5), 2 | NEE)
    assert np.all(out[:, 2] == 0)
    nee = np.bincount(_cell(nums[:, :2]), weights=out[:, 0], minlength=BINS * BINS) / mc
    g = SUB * BINS
    mid = (np.arange(g) + 0.5) / g
    a, b = np.meshgrid(mid, mid, indexing="ij")
    grid = np.stack([a.ravel(), b.ravel()], axis=1)
    out, _ = _probe(r, np.full(g * g, 12345), grid, 2)
    assert np.all(out[:, 2] == 0)  # k = 0 everywhere: the small step replays the whole path
    hit = out[:, 0].reshape(BINS, SUB, BINS, SUB).sum(axis=(1, 3)).ravel() / (g * g)
    cells = np.concatenate([nee, hit])
    assert 0.1 < hit.sum() / cells.sum() < 0.9, hit.sum() / cells.sum()  # both endings matter
    return cells / cells.sum()


def _histogram(r, res):
    """The chains' states per cell (the numbers of their ending, as in `expected`)."""
    nee = (res["flags"] & NEE) != 0
    assert np.all((res["flags"] & 15) == 2) and np.all(res["ucw"] > 0)
    _, nums = _probe(r, res["seed"], res["pss"], 0)
    cell = np.where(nee, _cell(nums[:, :2]), BINS * BINS + _cell(nums[:, 2:]))
    return np.bincount(cell, minlength=2 * BINS * BINS)


def test_chain_is_stationary_on_the_pss_target(toy, expected):
    r, _ = toy
    res, rate = _chains(r, 0)
    assert rate is not None and 0.05 < rate < 0.95, rate  # the chain moves (both moves accept)
    obs = _histogram(r, res)
    result = chi2_gof(obs, expected * obs.sum())
    assert result.p_value > ALPHA, str(result)


@pytest.mark.parametrize("flag", [NO_HASTINGS, NO_JACOBIAN], ids=["no-hastings", "no-pss-jacobian"])
def test_chain_rejects_wrong_acceptance(toy, expected, flag):
    r, _ = toy
    res, _ = _chains(r, flag)
    obs = _histogram(r, res)
    result = chi2_gof(obs, expected * obs.sum())
    assert result.p_value < ALPHA, f"control not rejected: {result}"


# ---------------------------------------------------------------------------------- (b)
SEEDS = 128
CONTROL_SEEDS = 384
TILE = 6  # the t-tests' tiles (24 / 6: 16 tiles per projection): the biases here are smooth
MUTATE = dict(spatial_neighbors=4, temporal=False, mutations=1)
# Tested projections: luminance, and red minus blue. A mutation leaves p-hat(X) W, the
# luminance of a pixel's own estimate, unchanged by construction (S(1)), so a wrong
# chain shows in luminance only through the reuse that follows; its chroma F/p-hat(Y)
# follows the chain's distribution of Y directly (red box, blue wall).
WEIGHTS = np.stack([LUM, [1.0, 0.0, -1.0]], axis=1)


def colour_scene(roughness):
    """test_restir_pt_reuse's floor scene with a red box and a blue wall."""
    mats = [Material("floor", (0.7, 0.7, 0.7), metallic=0.0, roughness=roughness),
            Material("box", (0.8, 0.2, 0.15)), Material("wall", (0.15, 0.3, 0.8)),
            Material("lightA", (0, 0, 0), emission=(20.0, 20.0, 20.0)),
            Material("lightB", (0, 0, 0), emission=(30.0, 15.0, 5.0))]
    floor = shapes.quad((-2, 0, 2), (4, 0, 0), (0, 0, -4))
    box = shapes.box((-0.35, 0.0, -0.35), (0.35, 0.6, 0.35))
    wall = shapes.quad((-2, 0, -2), (4, 0, 0), (0, 2.5, 0))
    light_a = shapes.quad((-0.25, 2.0, -0.25), (0.5, 0, 0), (0, 0, 0.5))
    light_b = shapes.quad((1.0, 0.3, -0.25), (0, 0.5, 0), (0, 0, 0.5))
    cam = Camera((0.0, 4.0, 3.0), (0.2, 0.0, 0.0), (0.0, 1.0, 0.0), 50.0)
    return toy_scenes.build([(*floor, 0), (*box, 1), (*wall, 2), (*light_a, 3), (*light_b, 4)], mats, cam,
                            f"colour_scene({roughness})")


def _colour_renderer(device, roughness):
    base = RenderSettings(integrator="pt", resolution=(RES, RES), spatial_neighbors=4, spatial_radius=12.0,
                          mutations=0, temporal=False, max_depth=3, mutation_independent_prob=0.2)
    return PathRenderer(colour_scene(roughness), base, device), base



@pytest.fixture(scope="module", params=[1.0, 0.1], ids=["diffuse", "near-specular"])
def floor(device, request):
    return _colour_renderer(device, request.param)


@pytest.mark.parametrize("indirect_only", [False, True], ids=["all", "indirect"])
def test_mutation_then_spatial_reuse_unbiased(floor, indirect_only):
    r, base = floor
    rejected, pmin = _paired_rejects(r, base, SEEDS, indirect_only=indirect_only, reuse=MUTATE, weights=WEIGHTS,
                                     block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_temporal_mutation_spatial_unbiased(floor):
    """Frames 0..3: the mutation then sees shifted history samples (k = 0 and k >= 3 on
    the near-specular floor: the prefix replay and re-reconnection)."""
    r, base = floor
    rejected, pmin = _paired_rejects(r, base, SEEDS // 2, frames=4, indirect_only=True,
                                     reuse=dict(MUTATE, temporal=True), weights=WEIGHTS, block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_renderer_rejects_stale_record(device):
    """Negative control of the paired test: the accepted path's record is not rebuilt
    (its cached integrand stays X's), then spatial reuse. The bias is p-hat(X)/p-hat(Y)
    per accepted move, small for one small step: 16 steps, half of them independence
    moves, and CONTROL_SEEDS (at this size the per-pixel noise is large)."""
    r, base = _colour_renderer(device, 0.1)
    rejected, pmin = _paired_rejects(r, base.replace(mutation_independent_prob=0.5), CONTROL_SEEDS,
                                     flags=STALE_RECORD, frames=1, indirect_only=True, reuse=dict(MUTATE, mutations=16),
                                     weights=WEIGHTS, block=TILE)
    assert rejected > 0, f"control not detected (min p {pmin:.2e})"


# ---------------------------------------------------------------------------------- (c), (d)
def render_finite(r, frames: int = 3):
    """Render ``frames`` frames of ``r`` from a reset, each with no device anomaly and a
    finite image; return the path reservoirs after temporal reuse, checked to have
    finite, non-negative contribution weights."""
    r.reset()
    for _ in range(frames):
        res = r.render_frame()
        assert not any(res.errors.values()), res.errors
        assert np.all(np.isfinite(res.image))
    rs = r.reservoirs(final=False)
    assert np.all(np.isfinite(rs["ucw"])) and np.all(rs["ucw"] >= 0)
    return rs


@pytest.mark.parametrize("knobs", [dict(mutation_step=0.0), dict(mutation_step=1.0), dict(mutations=64),
                                   dict(mutation_kernel="exponential", mutation_step=1.0),
                                   dict(mutation_independent_prob=1.0)],
                         ids=["step0", "step1", "k64", "exp-step1", "independent-only"])
def test_extremes_finite(device, knobs):
    r, base = _renderer(device, 0.1)
    r.set_settings(base.replace(resolution=(16, 16), temporal=True, max_depth=5, **{"mutations": 4, **knobs}))
    rs = render_finite(r)
    assert np.all((rs["pss"] >= 0) & (rs["pss"] < 1))


def test_zero_mutations_bit_identical(device):
    r, base = _renderer(device, 0.1)
    r.set_settings(base.replace(temporal=True, mutations=0))
    imgs = [r.render_frame().image for _ in range(3)]
    r.set_settings(base.replace(temporal=True, mutations=3))
    r.reset()
    moved = [r.render_frame().image for _ in range(3)]
    r.set_settings(base.replace(temporal=True, mutations=0))
    r.reset()
    again = [r.render_frame() for _ in range(3)]
    assert all("mutation" not in a.stage_ms for a in again)
    for a, b in zip(imgs, again):
        assert np.array_equal(a, b.image)
    assert not np.array_equal(imgs[-1], moved[-1])  # the pass does change frames when on


@pytest.mark.parametrize("knobs", [dict(mutation_placement="before-temporal"), dict(mutation_hop_prob=0.5),
                                   dict(mutation_step_mode="adaptive")])
def test_unsupported_knobs_fail_clearly(device, knobs):
    r, base = _renderer(device, 1.0)
    r.set_settings(base.replace(mutations=1, **knobs))
    with pytest.raises(ClrestirError, match="not supported for pt"):
        r.render_frame()

