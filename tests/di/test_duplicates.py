"""Multi-sample reservoirs: duplicate fraction (clrestir/instruments.py) with and
without mutations (docs/algorithm.md §3, sample impoverishment)."""

import numpy as np
import pytest

from clrestir import layout
from clrestir.instruments import duplicate_fraction, duplicate_mask, shared_fraction
from conftest import load_mcguire_cornell



def _res(samples):
    """(R, 1, P) reservoirs from per-pixel lists of (light, u, v)."""
    r = layout.RESERVOIR.zeros(len(samples[0]) * len(samples)).reshape(len(samples[0]), 1, len(samples))
    for p, pix in enumerate(samples):
        for s, (light, u, v) in enumerate(pix):
            r[s, 0, p]["light"], r[s, 0, p]["u"], r[s, 0, p]["v"] = light, u, v
    return r


def test_duplicate_fraction_counts():
    a, b, c = (0, 0.25, 0.5), (1, 0.25, 0.5), (0, 0.25, 0.5000001)
    r = _res([[a, a, b, c], [a, a, a, a], [a, b, c, (-1, 0, 0)], [(-1, 0, 0)] * 4])
    assert duplicate_mask(r)[:, 0, 0].tolist() == [True, True, False, False]
    assert duplicate_fraction(r) == pytest.approx((0.5 + 1.0 + 0.0 + 0.0) / 4)
    assert duplicate_fraction(r[:1]) == 0.0
    with pytest.raises(ValueError):
        duplicate_fraction(r[0])


@pytest.fixture(scope="module")
def cornell(device, shared_scenes):
    from clrestir.pipeline import Renderer
    from clrestir.settings import RenderSettings

    sc = load_mcguire_cornell(shared_scenes)
    s = RenderSettings(resolution=(32, 32), samples_per_pixel=4, spatial_neighbors=4, mis="pairwise", seed=3)
    return Renderer(sc, s, device=device)


def test_shared_fraction_counts():
    a, b = (0, 0.25, 0.5), (1, 0.25, 0.5)
    r = _res([[a, b], [a, (-1, 0, 0)], [(2, 0.1, 0.1), b]])
    # a twice, b twice, one unique, one empty: 4 of 5 non-empty samples are shared
    assert shared_fraction(r) == pytest.approx(4 / 5)
    assert shared_fraction(_res([[(-1, 0, 0)]])) == 0.0


def test_duplicates_drop_with_mutations(cornell):
    """R = 4 samples, spatial reuse. Each sample index is reused only with the same
    index at other pixels, so within-pixel duplicates (duplicate_fraction) need two
    independent layers to pick one light point: never, with or without mutations.
    The copies are across pixels: after temporal reuse of last frame's spatially
    reused samples, many pixels hold the same light point (shared_fraction of the
    buffer the mutation pass works on); one mutation per sample with per-pixel
    random numbers removes nearly all of them.

    The two claims are effect sizes, tested over SEEDS independent seeds by one-sided
    t-tests (alpha 0.01, Sidak over the two): impoverishment without mutations, mean
    shared fraction > 0.2; and one mutation keeps less than a tenth of it, mean
    shared_1 - 0.1 shared_0 < 0 (paired by seed). Negative control: the second test
    does not accept k = 0 values of other seeds as the k = 1 result. (Until
    2026-12-17: shared_0 > 0.2 and shared_1 < 0.1 shared_0 on one seed.)"""
    from scipy import stats

    from stat_tools import sidak

    seeds = 6
    r = cornell
    base = r.settings
    shared = {0: [], 1: []}
    for seed in range(seeds):
        for k in (0, 1):
            r.set_settings(base.replace(mutations=k, seed=3 + seed))
            r.render(frames=4)
            shared[k].append(shared_fraction(r.reservoirs(final=False)))
            assert duplicate_fraction(r.reservoirs()) == 0.0
    r.set_settings(base)
    s0, s1 = np.array(shared[0]), np.array(shared[1])
    level = sidak(0.01, 2)
    p_imp = stats.ttest_1samp(s0, 0.2, alternative="greater").pvalue
    assert p_imp < level, f"expected impoverishment without mutations: {s0} (p {p_imp:.2g})"
    p_cut = stats.ttest_1samp(s1 - 0.1 * s0, 0.0, alternative="less").pvalue
    assert p_cut < level, f"shared samples {s0.mean():.3f} -> {s1.mean():.3f} with one mutation (p {p_cut:.2g})"
    # negative control: "mutations did nothing" (k = 0 values of other seeds in place of
    # k = 1) must not pass the cut test
    assert stats.ttest_1samp(np.roll(s0, 1) - 0.1 * s0, 0.0, alternative="less").pvalue > level
