"""Unbiasedness of on-read mutation (mutation_placement on-read / on-read-receiver /
on-read-all): inside spatial reuse every receiver mutates its own copy of each
borrowed neighbour sample (and, with on-read-all, its own sample too);
kernels/restir/di/mutation.h, "On-read mutation", has the argument.

The test is test_restir_unbiased.py's, reused rather than copied: on its shadow-edge
scene (hard shadow, glossy floor, an emitter whose support ends inside the image, so
neighbouring pixels have different targets and supports), the mean over 128 seeds of
each 2x2 block's ReSTIR estimate (mean of 4 frames) is t-tested against the reference
estimator (8192 spp), Šidák-corrected over the 144 blocks at family-wise α = 0.01.
Per block that is |t| > 4.1 (df 127, per-block α = 7.0e-5), so the test detects a
bias of about 4.1 block standard errors: with on-read pairwise the median standard
error of a lit block is 0.63 % of its mean (measured at 24x24, 128 seeds), i.e. a
detectable effect of ≈ 2.6 % per block, less where several blocks share it.

Negative controls (CLR_TEST_READ_MIXED_TARGET): the chain accepts with one pixel's
p-hat but updates W with the other's (neighbour target: W' = W p-hat_q(X)/p-hat_q(Y);
receiver target: W' = W p-hat_i(X)/p-hat_i(Y)); no longer a contribution weight for
the copy, the same test must reject both (measured: 8 and 30 of 144 blocks reject).
CLR_TEST_READ_NO_RESTRICT: the receiver-target chain without its support indicator
1[p-hat_i > 0], so a copy can leave its domain (the scene's one-sided emitter B is
below the horizon of the floor points with x < 1): rejected too (10 blocks).
"""

import numpy as np
import pytest

from clrestir.layout import CONSTANTS as C
from test_restir_unbiased import _rejected_blocks, setup  # noqa: F401  (setup is a fixture)

#: several steps per copy with independence and hop moves: the chain moves far, so a
#: wrong stationary density or W update shows; the moves themselves are the mutation
#: pass's (tests/di/test_mutation.py tests each one's invariance on its own).
CHAIN = dict(mutations=3, mutation_independent_prob=0.3, mutation_hop_prob=0.1, mutation_step=0.1,
             mutation_step_mode="fixed")
#: on-read-receiver restricts its chain to p-hat_i > 0, which is input i's support only
#: without visibility-aware reuse (clrestir.knobs.bias_status): pinned visibility-free.
VIS_FREE = dict(temporal_visibility=False, spatial_visibility=False)


@pytest.mark.parametrize("placement", ["on-read", "on-read-receiver", "on-read-all"])
@pytest.mark.parametrize("mis", ["pairwise", "balance"])
def test_on_read_mutation_unbiased(setup, placement, mis):  # noqa: F811
    r, base, ref, ref_se = setup
    pin = VIS_FREE if placement == "on-read-receiver" else {}
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis=mis, mutation_placement=placement, **CHAIN, **pin)
    assert rejected == 0, f"{placement}, {mis}: {rejected} blocks reject (min p {pmin:.2e})"


def test_on_read_mutation_unbiased_with_two_samples_per_pixel(setup):  # noqa: F811
    """R = 2: every sample plane's copy gets its own chain (stream keyed by sample)."""
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", mutation_placement="on-read",
                                      samples_per_pixel=2, **CHAIN)
    assert rejected == 0, f"R = 2: {rejected} blocks reject (min p {pmin:.2e})"


@pytest.mark.parametrize("placement", ["on-read", "on-read-receiver", "on-read-all"])
def test_on_read_chains_run_per_copy(setup, placement):  # noqa: F811
    """The chains do run (acceptance strictly between 0 and 1), and they change the
    borrowed copies: fewer final samples are bit-identical copies of another pixel's
    than without mutation, where spatial reuse copies neighbours' samples verbatim."""
    from clrestir.instruments import shared_fraction

    r, base, _, _ = setup
    r.set_settings(base.replace(seed=5, mis="pairwise", mutations=0))
    r.render(3)
    shared_plain = shared_fraction(r.reservoirs())
    r.set_settings(base.replace(seed=5, mis="pairwise", mutation_placement=placement, **CHAIN))
    last = r.render(3)
    shared_mut = shared_fraction(r.reservoirs())
    assert last.acceptance_rate is not None and 0.0 < last.acceptance_rate < 1.0, last.acceptance_rate
    assert shared_plain > 0.1, f"the scene should make spatial reuse copy samples ({shared_plain:.3f})"
    assert shared_mut < 0.5 * shared_plain, f"shared {shared_plain:.3f} -> {shared_mut:.3f}"


@pytest.mark.parametrize("placement", ["on-read", "on-read-receiver"])
def test_on_read_mixed_target_is_rejected(setup, placement):  # noqa: F811
    """Negative control: acceptance with one pixel's p-hat, W update with the
    other's, must be detected as biased by the same test."""
    r, base, ref, ref_se = setup
    r.test_flags = C["CLR_TEST_READ_MIXED_TARGET"]
    try:
        rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", mutation_placement=placement,
                                          **CHAIN)
    finally:
        r.test_flags = 0
    assert rejected > 0, f"the mixed-target chain should be detected as biased (min p {pmin:.2e})"


def test_default_placement_ignores_mixed_target_flag(setup):  # noqa: F811
    """The flag only touches on-read chains: the mutation pass's images with and
    without it are bit-identical (so the control tests the on-read code alone)."""
    r, base, _, _ = setup
    imgs = []
    for flags in (0, C["CLR_TEST_READ_MIXED_TARGET"]):
        r.test_flags = flags
        try:
            r.set_settings(base.replace(seed=3, **CHAIN))
            imgs.append(r.render(2).image)
        finally:
            r.test_flags = 0
    assert np.array_equal(imgs[0], imgs[1])


def test_on_read_receiver_without_support_restriction_is_rejected(setup):  # noqa: F811
    """Negative control: the receiver's target must be restricted to the neighbour's
    support (mutation.h, "On-read mutation" (a)); without it the test rejects."""
    r, base, ref, ref_se = setup
    r.test_flags = C["CLR_TEST_READ_NO_RESTRICT"]
    try:
        rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", mutation_placement="on-read-receiver",
                                          **CHAIN)
    finally:
        r.test_flags = 0
    assert rejected > 0, f"the unrestricted receiver chain should be detected as biased (min p {pmin:.2e})"
