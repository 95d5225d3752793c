"""ReSTIR PT with on-read mutation (kernels/restir/pt/reuse.h, "On-read mutation")
against the independent path reference, by the control-variate statistic of
tests/pt/test_restir_pt_vs_reference.py (its module docstring: per 4 x 4 block, z =
(mean_S(R - I) + mean_S2(I') - ref) / sqrt(var(R - I)/S + var(I')/S2 + se_ref^2), R the
reuse sequence, I the initial-path sampler of the same seed, I' disjoint seeds; normal
under H0, family-wise ALPHA = 0.01 by Šidák over the blocks), over 4 frames of temporal
+ spatial reuse, whose spatial pass mutates every borrowed path with the receiver's own
chain. Negative control rejected by the same statistic: constant MIS weights with
on-read mutation on (wrong where supports differ). (The mixed-target chain,
CLR_PT_TEST_READ_MIXED_TARGET, is too small a bias for this statistic, max |z| 2.5 at 768
seeds, whose variance is dominated by the independent term; the paired test of
tests/pt/test_pt_on_read.py rejects it.)
"""

import numpy as np
import pytest

from test_restir_pt_vs_reference import Case, _assert_accepts, _assert_rejects
from test_restir_pt_vs_reference import diffuse_all, diffuse_indirect  # noqa: F401  (the same module fixtures)

ON_READ = dict(mutations=1, mutation_placement="on-read")


def test_on_read_indirect_matches_the_reference(diffuse_indirect):
    _assert_accepts(diffuse_indirect, **ON_READ)


def test_on_read_all_paths_matches_the_reference(diffuse_all):
    _assert_accepts(diffuse_all, **ON_READ)


def test_on_read_all_many_steps_matches_the_reference(diffuse_all):
    """on-read-all (the canonical path mutated too), 4 steps, half independence moves."""
    _assert_accepts(diffuse_all, mutations=4, mutation_placement="on-read-all", mutation_independent_prob=0.5)


def test_on_read_rejects_constant_mis(diffuse_all):
    _assert_rejects(diffuse_all, "constant MIS with on-read mutation", mis="constant", **ON_READ)


@pytest.mark.slow
@pytest.mark.parametrize("roughness,depth,indirect_only", [(0.3, 3, True), (0.3, 3, False), (0.3, 4, True)],
                         ids=["glossy-indirect-d3", "glossy-all-d3", "glossy-indirect-d4"])
@pytest.mark.parametrize("placement", ["on-read", "on-read-all"])
def test_on_read_matches_the_reference_slow(device, roughness, depth, indirect_only, placement):
    case = Case(device, roughness, depth, indirect_only)
    _assert_accepts(case, mutations=4, mutation_placement=placement, mutation_independent_prob=0.5)
    z, crit = case.z(mutations=1, mutation_placement=placement)
    assert np.abs(z).max() < crit, f"k = 1: max |z| {np.abs(z).max():.2f} >= {crit:.2f}"
