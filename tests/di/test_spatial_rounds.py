"""Several spatial reuse rounds per frame (spatial_rounds, clrestir/integrators/di.py
ReSTIRDI._spatial_rounds): RTXDI-style ping-pong, round r reading round r-1's output,
each round with its own random streams, and on-read mutation in every round.

Why it stays unbiased: a reservoir out of a GRIS round at pixel i is an unbiased
contribution-weight pair for supp p-hat_i (its canonical input covers that domain), which
is all the next round needs of an input, for plain GRIS and for on-read chains alike
(kernels/restir/di/mutation.h, "On-read mutation" (a), (b)); that neighbouring inputs
of round 2 share round-1 inputs does not matter by linearity.

The test is tests/test_restir_unbiased.py's block t-test, reused: on the shadow-edge
scene, the mean over 128 seeds of each 2x2 block's estimate (mean of 4 frames) against
the reference (8192 spp), Šidák over the 144 blocks at family-wise α = 0.01, i.e.
|t| > 4.1 per block (df 127): a detectable bias of ~4.1 block standard errors (~2.6 %
of a lit block's mean with one round, see tests/test_mutation_on_read.py; more rounds
lower the standard error, so the detectable bias shrinks with them).
Negative control: CLR_TEST_READ_MIXED_TARGET, the on-read chain accepting with the
neighbour's p-hat but updating W with the receiver's, in two rounds; it must be rejected.
"""

import numpy as np
import pytest

from clrestir.layout import CONSTANTS as C
from test_mutation_on_read import CHAIN
from test_restir_unbiased import _rejected_blocks, setup  # noqa: F401  (setup is a fixture)


@pytest.mark.parametrize("mis", ["pairwise", "balance"])
def test_two_spatial_rounds_unbiased(setup, mis):  # noqa: F811
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis=mis, spatial_rounds=2)
    assert rejected == 0, f"2 rounds, {mis}: {rejected} blocks reject (min p {pmin:.2e})"


@pytest.mark.parametrize("rounds,placement", [(2, "on-read"), (3, "on-read"), (2, "on-read-all")])
def test_spatial_rounds_with_on_read_mutation_unbiased(setup, rounds, placement):  # noqa: F811
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", spatial_rounds=rounds,
                                      mutation_placement=placement, **CHAIN)
    assert rejected == 0, f"{rounds} rounds, {placement}: {rejected} blocks reject (min p {pmin:.2e})"


def test_spatial_rounds_mixed_target_is_rejected(setup):  # noqa: F811
    """Negative control: the mixed-target chain in every one of two rounds."""
    r, base, ref, ref_se = setup
    r.test_flags = C["CLR_TEST_READ_MIXED_TARGET"]
    try:
        rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", spatial_rounds=2,
                                          mutation_placement="on-read", **CHAIN)
    finally:
        r.test_flags = 0
    assert rejected > 0, f"the mixed-target chain in two rounds should be detected as biased (min p {pmin:.2e})"


def test_second_round_reads_the_first(setup):  # noqa: F811
    """Without temporal reuse a round adds the (uncapped) confidences of the pixel and
    its n neighbours: one round gives at most 1 + n, a second round reading the first's
    output sums 1 + n such reservoirs, so well over 1 + n where neighbours are valid. A
    second round that read the initial candidates again would stay at most 1 + n."""
    r, base, _, _ = setup
    n = base.spatial_neighbors
    conf = {}
    for rounds in (1, 2):
        r.set_settings(base.replace(seed=3, mutations=0, temporal=False, spatial_rounds=rounds))
        r.render(1)
        c = r.reservoirs()["confidence"][0]
        conf[rounds] = c[c > 0]
    assert conf[1].max() <= 1 + n
    assert np.median(conf[2]) > 1 + n, f"median confidence after 2 rounds {np.median(conf[2])}"


def test_one_round_is_the_default_pass(setup):  # noqa: F811
    """spatial_rounds = 1 is the one-pass pipeline: the same image bits with the knob
    spelled out as with the default settings, and two rounds give a different image."""
    r, base, _, _ = setup
    imgs = []
    for kw in ({}, {"spatial_rounds": 1}, {"spatial_rounds": 2}):
        r.set_settings(base.replace(seed=4, mutation_placement="on-read", **kw))
        imgs.append(r.render(2).image)
    assert np.array_equal(imgs[0], imgs[1])
    assert not np.array_equal(imgs[0], imgs[2])
