"""MCMC mutation pass (kernels/restir/di/mutation.h, kernels/passes/di/mutate.cl).

Toy tests run the production ``mutate`` kernel on many independent chains that share
one hand-made shading point below three emitter triangles (tests/mutation_toy.py),
whose target is known in closed form on the host (``toy_target``), so exact
samples of p-hat can be drawn by rejection.

Randomised decisions in this module share alpha = 0.01, Sidak-corrected over the
acceptances (ALPHA); every test also runs a deliberately wrong variant that it must
reject at the same per-test level.
"""

import numpy as np
import pytest
from scipy import stats

from clrestir import layout
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.scene.model import Material
from conftest import load_mcguire_cornell
from mutation_toy import AREAS, expected_cells, histogram, start, toy, toy_target  # noqa: F401  (fixtures)
from stat_tools import chi2_gof, integrate_cells, sidak, z_test

C = layout.CONSTANTS
# acceptances: 4 stationarity chi2 + 1 W-update z-test + 1 scene z-test family
ALPHA = sidak(0.01, 6)


def test_stats_counts_carry_past_32_bits(toy, start):
    """The per-frame counts are 64-bit: started just below 2^32, the kernel's adds
    carry into the high words and the totals stay exact. Control: the same run
    started at 0 leaves the high words 0."""
    light, u, v = (x[:4096] for x in start)
    steps = 3
    near = (1 << 32) - 5
    _, acc = toy.run(light, u, v, np.ones(light.size, np.float32), steps, stats_start=(near, near))
    ms = toy.last_stats[0]
    props, accs = layout.mutation_counts(toy.last_stats)
    assert ms["proposals_hi"] == 1 and props == near + steps * light.size, ms
    assert accs > (1 << 32) and ms["accepts_hi"] == 1, ms
    assert 0.0 < acc < 1.0
    _, acc0 = toy.run(light, u, v, np.ones(light.size, np.float32), steps)
    assert toy.last_stats[0]["proposals_hi"] == 0 and toy.last_stats[0]["accepts_hi"] == 0
    assert acc0 == acc, "the same chains accept the same proposals whatever the counters' start"


def _stationarity(toy, start, steps, **knobs):
    light, u, v = start
    res, acc = toy.run(light, u, v, np.ones(light.size, np.float32), steps, **knobs)
    assert np.all((res["u"] >= 0) & (res["u"] < 1) & (res["v"] >= 0) & (res["v"] < 1))
    obs = histogram(res["light"], res["u"], res["v"])
    return chi2_gof(obs, expected_cells(light.size)), acc


MOVES = {
    "independence": (dict(independent_prob=1.0), dict(test_flags=C["CLR_TEST_NO_HASTINGS"])),
    # the light-bounds BVH as the source (light_sampler bvh); negative control: the
    # Hastings ratio with the power pdf of light_at for p_src(x)
    "independence-bvh": (dict(independent_prob=1.0, light_sampler="bvh"), dict(test_flags=C["CLR_TEST_BVH_POWER_PDF"])),
    "hop": (dict(hop_prob=1.0), dict(test_flags=C["CLR_TEST_NO_AREA_JACOBIAN"])),
    "walk-gaussian": (dict(step=0.15), dict(test_flags=C["CLR_TEST_CLAMP_WALK"])),
    "walk-exponential": (dict(step=0.3, exponential=True), None),
}


@pytest.mark.parametrize("move", list(MOVES))
def test_mutation_stationarity_chi2(toy, start, move):
    """k MH steps started from exact samples of p-hat leave them distributed by p-hat
    (chi-square over (triangle, u, v) cells); the move's negative control, the same
    chain without its Hastings ratio / area Jacobian, must be rejected."""
    good, wrong = MOVES[move]
    res, acc = _stationarity(toy, start, 4, **good)
    assert res.p_value > ALPHA, f"{move}: {res}"
    assert 0.05 < acc < 1.0, f"{move}: acceptance rate {acc}"
    if wrong is not None:
        bad, _ = _stationarity(toy, start, 4, **{**good, **wrong})
        assert bad.p_value < ALPHA, f"{move} negative control not rejected: {bad}"


def test_mutation_mixture_keeps_ucw_unbiased(toy):
    """E[f(Y) W'] = int f after mutations (all three moves mixed), starting from light
    samples X ~ p_src with W = 1/p_src(X), f = p-hat * h for a non-constant h.
    Negative control: keeping the old W (forgetting the S(1) update) is rejected."""
    rng = np.random.default_rng(12)
    n = 200_000
    pmf = toy.alias["pmf"].astype(np.float64)
    light = rng.choice(3, n, p=pmf / pmf.sum())
    u, v = rng.random(n).astype(np.float32), rng.random(n).astype(np.float32)
    ucw = (1.0 / toy.pdf_src(light, u, v)).astype(np.float32)

    def h(i, u, v):
        return 1.0 + 2.0 * u * (i == 1) + v

    def f(i, u, v):
        return toy_target(i, u, v) * h(i, u, v)

    edges = np.linspace(0, 1, 33)
    exact = sum(integrate_cells(lambda a, b, i=i: f(i, a, b) * AREAS[i], edges, edges, order=8).sum() for i in range(3))
    res, acc = toy.run(light, u, v, ucw, 3, seed=5, independent_prob=0.3, hop_prob=0.3, step=0.1)
    assert 0.05 < acc < 1.0
    fy = np.zeros(n)
    for i in range(3):
        s = res["light"] == i
        fy[s] = f(i, res["u"][s].astype(np.float64), res["v"][s].astype(np.float64))
    est = fy * res["ucw"]
    z, p = z_test(est.mean(), est.std(ddof=1) / np.sqrt(n), exact)
    assert p > ALPHA, f"E[f(Y) W'] = {est.mean():.6g} vs {exact:.6g} (z = {z:.2f})"
    stale = fy * ucw
    z, p = z_test(stale.mean(), stale.std(ddof=1) / np.sqrt(n), exact)
    assert p < ALPHA, f"negative control (no W update) not rejected: {stale.mean():.6g} vs {exact:.6g}"
    # the same chains started at X changed their sample, so the control is meaningful
    assert np.mean((res["u"] != u) | (res["light"] != light)) > 0.3


# --------------------------------------------------------------------------------------
# Scene level: the McGuire Cornell box plus a small, bright second emitter on the back
# wall (its radiance and area differ from the ceiling light's, so that the light
# sampler is not uniform in area and triangle areas differ: without it the Hastings
# ratio and the hop's area Jacobian would both be 1 and their controls could not fail).
SCENE_RES = (24, 24)
SEEDS, FRAMES = 24, 4
MAX_CV = 4.0  # see test_mutation_scene_unbiased


def cornell_two_lights(shared_scenes):
    sc = load_mcguire_cornell(shared_scenes)
    base = len(sc.positions)
    extra = np.array([[0.45, 1.45, -1.0], [0.85, 1.45, -1.0], [0.45, 1.75, -1.0]], np.float32)  # faces +z
    sc.positions = np.concatenate([sc.positions, extra]).astype(np.float32)
    sc.indices = np.concatenate([sc.indices, [[base, base + 1, base + 2]]]).astype(np.int32)
    sc.materials = list(sc.materials) + [Material(name="panel", emission=(60.0, 60.0, 60.0))]
    sc.material_ids = np.concatenate([sc.material_ids, [len(sc.materials) - 1]]).astype(np.int32)
    if sc.normals is not None:
        sc.normals = np.concatenate([sc.normals, np.tile([[0.0, 0.0, 1.0]], (3, 1))]).astype(np.float32)
    if sc.uvs is not None:
        sc.uvs = np.concatenate([sc.uvs, np.zeros((3, 2))]).astype(np.float32)
    return sc


@pytest.fixture(scope="module")
def cornell(device, shared_scenes):
    from clrestir.pipeline import Renderer
    from clrestir.settings import RenderSettings

    # Pixel-centre rays: these tests are about the chain; the box filter's variation over
    # each pixel's area (tests/di/test_pixel_filter.py) would add variance that takes the
    # image-level check below its stated power (7.7 % detectable instead of < 3 %).
    # Visibility-free reuse and mutations pinned (the defaults before 2026-12-17): the
    # negative control (no Hastings ratio) was calibrated there; with visibility-aware
    # reuse its bias is diluted below this test's power (image -0.07 %, measured).
    r = Renderer(cornell_two_lights(shared_scenes),
                 RenderSettings(resolution=SCENE_RES, mis="pairwise", pixel_filter="centre", temporal_visibility=False,
                                spatial_visibility=False, mutation_visibility=False), device=device)
    assert r.data.light_count == 3 and len(set(np.round(r.data.lights_host["area"], 4))) == 2
    ref, ref_se = r.reference(2048, seed=999)
    return r, ref, ref_se


def with_test_flags(renderer, flags):
    """Make every frame's FrameParams carry ``flags`` (negative controls only)."""
    renderer.test_flags = flags


def restir_seed_means(renderer, test_flags=0, **knobs):
    """Per-seed mean over FRAMES frames of the pixel luminance (SEEDS, H, W), and the
    mean acceptance rate. Seeds are independent; frames within a seed are not."""
    from clrestir.lights import luminance

    with_test_flags(renderer, test_flags)
    out, acc = [], []
    try:
        for s in range(SEEDS):
            renderer.set_settings(renderer.settings.replace(seed=100 + s, **knobs))
            frames = []
            for _ in range(FRAMES):
                fr = renderer.render_frame() if frames else renderer.render(frames=1)
                assert not any(fr.errors.values()), fr.errors
                frames.append(luminance(fr.image))
                acc.append(fr.acceptance_rate)
            out.append(np.mean(frames, axis=0))
    finally:
        renderer.test_flags = 0
    return np.array(out), (float(np.mean(acc)) if None not in acc else None)


def pixel_pvalues(samples, ref, ref_se):
    """Per-pixel two-sided Welch t-test of the mean of ``samples`` (S, H, W) against the
    reference mean (H, W) with standard error ref_se (from 2048 spp)."""
    s = samples.shape[0]
    mean = samples.mean(axis=0)
    a = samples.var(axis=0, ddof=1) / s
    b = ref_se**2
    den = np.sqrt(a + b)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (mean - ref) / den
        dof = (a + b) ** 2 / (a**2 / (s - 1) + b**2 / (2048 - 1))
    p = 2 * stats.t.sf(np.abs(t), np.where(np.isfinite(dof), dof, s - 1))
    exact = den == 0  # e.g. pixels on the emitter: no direct light, emission only
    p[exact] = np.where(np.abs(mean - ref)[exact] <= 1e-5 * np.maximum(np.abs(ref[exact]), 1e-3), 1.0, 0.0)
    return p


def aggregate(samples, ref, ref_se, mask, block):
    """Means over the tested pixels of each block x block tile and of the whole image:
    (samples (S, n, 1), ref (n, 1), ref_se (n, 1)) for n tiles, and the same for the
    image (n = 1). Seeds stay independent, so a Welch t-test over seeds stays valid
    however strongly reuse correlates the pixels within a seed; the reference's pixels
    are independent (one RNG stream per pixel), so its standard errors add in
    quadrature."""
    s, h, w = samples.shape
    tiles = (np.arange(h)[:, None] // block) * ((w + block - 1) // block) + np.arange(w)[None, :] // block
    ids = tiles[mask]
    n = np.bincount(ids)
    keep = n > 0
    sm = np.stack([np.bincount(ids, x[mask], minlength=n.size) for x in samples])[:, keep] / n[keep]
    rm = np.bincount(ids, ref[mask], minlength=n.size)[keep] / n[keep]
    rse = np.sqrt(np.bincount(ids, ref_se[mask] ** 2, minlength=n.size)[keep]) / n[keep]
    m = mask.sum()
    img = (samples[:, mask].mean(axis=1)[:, None, None], np.array([[ref[mask].mean()]]),
           np.array([[np.sqrt(np.sum(ref_se[mask] ** 2)) / m]]))
    return (sm[:, :, None], rm[:, None], rse[:, None]), img


def scene_decisions(samples, ref, ref_se, tested, alpha):
    """Three tests of the same seeds, each at Sidak(alpha, 3): per pixel (Sidak over
    pixels), per 4x4 block (Sidak over blocks) and the image mean. Returns
    (passed, detail, relative minimum detectable image bias at power 0.5)."""
    a3 = sidak(alpha, 3)
    p_pix = pixel_pvalues(samples, ref, ref_se)[tested]
    blk, img = aggregate(samples, ref, ref_se, tested, 4)
    p_blk = pixel_pvalues(*blk).ravel()
    p_img = float(pixel_pvalues(*img).ravel()[0])
    ok = p_pix.min() > sidak(a3, p_pix.size) and p_blk.min() > sidak(a3, p_blk.size) and p_img > a3
    se_img = np.sqrt(img[0].var(ddof=1) / samples.shape[0] + img[2][0, 0] ** 2)
    mde = stats.t.isf(a3 / 2, samples.shape[0] - 1) * se_img / img[1][0, 0]
    detail = dict(pixel=p_pix.min(), block=p_blk.min(), image=p_img, image_rel=float(img[0].mean() / img[1][0, 0] - 1))
    return ok, detail, float(mde)


def test_mutation_scene_unbiased(cornell):
    """ReSTIR (pairwise MIS, spatial reuse) with every mutation move on matches the
    reference: Welch t-tests over SEEDS independent seeds per pixel, per 4x4 block and
    of the image mean, each at Sidak(ALPHA, 3) and Sidak-corrected over pixels/blocks.
    Per-pixel tests over heavy-tailed seed means have little power (a W update
    inverted, +75 % on the image mean, passed them); the image mean averages the tails.
    Detectable effect: the image test rejects a relative bias of
    t(1 - a/2, S-1) se/mean with probability 1/2 -- measured 0.15 % on this scene (we
    assert it is below 3 %, so the test always has that power). Negative control: the
    same decisions reject mutations whose independence move omits the Hastings ratio."""
    from clrestir.lights import luminance

    r, ref, ref_se = cornell
    ref_l = luminance(ref)
    # luminance's stderr, bounded above by the triangle inequality (channels correlate)
    ref_l_se = ref_se @ LUMINANCE_WEIGHTS
    # Validity of the per-pixel t-test: pixels whose direct light is a rare event
    # (per-sample coefficient of variation of the reference > MAX_CV, e.g. deep
    # penumbrae where almost every pick is occluded) have heavily skewed seed means; a
    # t-test there has the wrong size for *any* estimator, so they are left out. The
    # criterion uses the reference only, never the estimator under test.
    cv = ref_l_se * np.sqrt(2048) / np.maximum(ref_l, 1e-30)
    tested = (cv < MAX_CV) | (ref_l_se == 0)
    assert tested.mean() > 0.8, f"only {tested.mean():.0%} of the pixels are testable"
    knobs = dict(mutations=3, mutation_independent_prob=0.3, mutation_hop_prob=0.2, mutation_step=0.1,
                 mutation_step_mode="fixed")
    good, acc = restir_seed_means(r, **knobs)
    ok, detail, mde = scene_decisions(good, ref_l, ref_l_se, tested, ALPHA)
    assert ok, detail
    assert mde < 0.03, f"image-level test too weak: detectable bias {mde:.1%}"
    assert 0.0 < acc < 1.0
    bad, _ = restir_seed_means(
        r, test_flags=C["CLR_TEST_NO_HASTINGS"], mutations=3, mutation_independent_prob=1.0, mutation_hop_prob=0.0
    )
    ok_bad, detail_bad, _ = scene_decisions(bad, ref_l, ref_l_se, tested, ALPHA)
    assert not ok_bad, f"negative control not rejected: {detail_bad}"


def test_mutation_acceptance_rate_falls_with_step(cornell):
    """The pipeline reports the acceptance rate; on a real scene it is strictly
    between 0 and 1 and falls as the random-walk step grows (walk moves only): each
    consecutive pair of steps by a one-sided Welch t-test over 4 independent seeds
    (the rate of one seed's 2 frames is one sample), alpha = 0.01 Sidak over the 3
    pairs. (Until 2026-12-17: a strict decrease of single-seed rates, no error bar.)
    Negative control: with the pair reversed the same test finds no fall."""
    r = cornell[0]
    steps = (0.01, 0.05, 0.2, 0.5)
    rates = []
    for step in steps:
        per_seed = []
        for seed in range(4):
            r.set_settings(r.settings.replace(seed=7 + seed, mutations=2, mutation_independent_prob=0.0,
                                              mutation_hop_prob=0.0, mutation_step=step, mutation_step_mode="fixed"))
            acc = []
            r.render(frames=2, on_frame=lambda fr: acc.append(fr.acceptance_rate))
            assert all(a is not None for a in acc)
            per_seed.append(float(np.mean(acc)))
        rates.append(np.array(per_seed))
    assert all(np.all((0.0 < a) & (a < 1.0)) for a in rates), rates
    level = sidak(0.01, len(steps) - 1)
    for x, y in zip(rates, rates[1:]):
        p = stats.ttest_ind(x, y, equal_var=False, alternative="greater").pvalue
        assert p < level, f"acceptance by step: {[a.mean() for a in rates]} (p {p:.2g})"
    # negative control: the same test does not find the rate rising with the step
    assert stats.ttest_ind(rates[1], rates[0], equal_var=False, alternative="greater").pvalue > level
    r.set_settings(r.settings.replace(mutations=0))
    assert r.render(frames=1).acceptance_rate is None
