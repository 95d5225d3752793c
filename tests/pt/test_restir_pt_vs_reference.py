"""ReSTIR PT with temporal and spatial reuse against the independent path reference
(kernels/passes/path/reference.cl, clrestir.integrators.path), at depth >= 3.

Estimand: per 4 x 4-pixel block, the luminance of the pixel integral of the radiance
carried by paths of 1 .. max_depth segments (indirect-only: 3 .. max_depth), box
filter. ReSTIR PT's frame estimate is claimed unbiased for it; the path reference is a
different sampler (its own kernel, RNG streams and MIS) of the same integral.

Why not a plain two-sample test of the two image means: at 1 spp the indirect light
of these scenes is heavy-tailed (per-seed block values reach 100-1000x their mean at
silhouettes and near lights; excess kurtosis up to ~1500 measured at 24^2), so the
sample standard error of a few hundred seeds underestimates the spread and a correct
estimator is rejected (max |z| 3.8 over 36 blocks at 2048 seeds, 2.1 at 16384, on
d0a511d). Instead the test uses a control variate with the same estimand:

    E[R] - ref = E[R - I] + E[I] - ref

where R is the ReSTIR PT sequence and I the initial-path sampler run with the same
seed (the same initial paths, no reuse: a path tracer with NEE and MIS). mean_S(R_s -
I_s) over S paired seeds has a small variance (the reuse only redistributes the same
paths), and E[I] is estimated by S2 further, disjoint seeds. The statistic per block

    z = (mean_S(R - I) + mean_S2(I') - ref) / sqrt(var(R - I)/S + var(I')/S2 + se_ref^2)

is normal under H0 for S >= 192 (terms independent: disjoint seeds, the reference's own
streams); family-wise ALPHA, Sidak over the blocks. The bias of a wrong reuse lives in
E[R - I] and is measured there with the paired test's power; a wrong path sampler or
reference shows in E[I'] - ref.

The same with ``pixel_jitter = "fixed"`` (each pixel's sub-pixel offset of frame 0 in
every frame: still unbiased for the box integral per frame), with constant MIS as its
negative control.

Negative controls the same statistic must reject: constant MIS weights (wrong where
supports differ), the reference of one bounce more (a wrong reference: the statistic
is not blind to it); and, slow (4x the seeds), the shift's Jacobian dropped
(CLR_PT_TEST_NO_JACOBIAN). Reconnection at a near-specular vertex
(CLR_PT_TEST_RC_NO_ROUGH) is not rejected here (max |z| 1.6 at 768 seeds, d0a511d):
its bias lives on single tile pairs of the checker floor and 4 x 4 blocks under
4 frames of temporal reuse average it away; the paired spatial-only test of
tests/pt/test_restir_pt_reuse.py (2 x 2 blocks) rejects it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from clrestir import layout
from clrestir.integrators.path import PathReference
from clrestir.integrators.pt import PathRenderer
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.settings import RenderSettings
from stat_tools import block_means, sidak
from test_restir_pt_reuse import floor_scene

ALPHA = 0.01
RES, BLOCK, FRAMES = 16, 4, 4
SEEDS, INDEPENDENT_SEEDS, REF_SPP = 192, 768, 16384
#: the dropped Jacobian's bias is small at this size (paired z ~4.5 at 192 seeds, measured
#: at d0a511d): 4x the seeds for the terms of the statistic, so its expected z is ~7
CONTROL_SEEDS = 4 * SEEDS
#: first seed of the independent initial-only runs: disjoint from every paired seed
INDEPENDENT_SEED0 = 100_000
INITIAL = dict(spatial_neighbors=0, temporal=False)  # the initial-path sampler alone
NO_JACOBIAN = layout.CONSTANTS["CLR_PT_TEST_NO_JACOBIAN"]


class Case:
    """One scene and depth: the renderer, and the parts of the statistic that every
    reuse variant shares (the paired initial-only images, the independent ones, the
    reference), computed once."""

    def __init__(self, device, roughness, depth, indirect_only, checker=False, independent_seeds=INDEPENDENT_SEEDS,
                 ref_spp=REF_SPP, pixel_jitter="frame"):
        self.base = RenderSettings(integrator="pt", resolution=(RES, RES), spatial_neighbors=4, spatial_radius=12.0,
                                   temporal=True, mutations=0, max_depth=depth, indirect_only=indirect_only,
                                   pixel_jitter=pixel_jitter)
        self.r = PathRenderer(floor_scene(roughness, checker), self.base, device)
        self.paired = []
        self.initial(SEEDS)
        indep = np.array([self.sequence(INDEPENDENT_SEED0 + s, **INITIAL) for s in range(independent_seeds)])
        self.indep_mean = indep.mean(0)
        self.indep_var = indep.var(0, ddof=1) / independent_seeds
        self.ref_spp = ref_spp
        self.ref = self.reference(depth)

    def initial(self, seeds):
        """The initial-only sequences of paired seeds 1..seeds (extended as needed)."""
        while len(self.paired) < seeds:
            self.paired.append(self.sequence(len(self.paired) + 1, **INITIAL))
        return np.array(self.paired[:seeds])

    def sequence(self, seed, flags=0, **knobs):
        """Block means (luminance) of frames 0..FRAMES-1 of one seed, averaged."""
        self.r.integrator.test_flags = flags
        try:
            self.r.set_settings(self.base.replace(seed=seed, **knobs))
            self.r.reset()
            img = 0.0
            for _ in range(FRAMES):
                res = self.r.render_frame()
                assert not any(res.errors.values()), res.errors
                img = img + res.image
        finally:
            self.r.integrator.test_flags = 0
        return block_means((img / FRAMES) @ LUMINANCE_WEIGHTS, BLOCK)

    def reference(self, depth):
        """(mean, squared standard error) per block of the path reference at ``depth``."""
        ref = PathReference(self.r.scene, self.base.replace(max_depth=depth), self.r.device, data=self.r.data,
                            recentre=False)
        mean, se = ref.reference(self.ref_spp, seed=7)
        assert not any(ref.error_totals.values()), ref.error_totals
        # pixels are independent: the block mean's variance is the sum of the pixels' / n^2
        var = block_means((se**2) @ LUMINANCE_WEIGHTS**2, BLOCK) / BLOCK**2
        return block_means(mean @ LUMINANCE_WEIGHTS, BLOCK), var

    def z(self, flags=0, ref=None, seeds=SEEDS, **knobs):
        """The module docstring's z per block for the reuse run (``knobs`` over the
        base: temporal + spatial) over ``seeds`` paired seeds, and the Sidak critical
        value for the blocks."""
        d = np.array([self.sequence(s + 1, flags, **knobs) for s in range(seeds)]) - self.initial(seeds)
        ref_mean, ref_var = ref or self.ref
        est = d.mean(0) + self.indep_mean
        var = d.var(0, ddof=1) / seeds + self.indep_var + ref_var
        lit = var > 0  # blocks that see no light in any estimate: exactly 0 everywhere
        assert lit.sum() >= 8, "the scene must light most blocks"
        z = (est[lit] - ref_mean[lit]) / np.sqrt(var[lit])
        crit = stats.norm.isf(sidak(ALPHA, z.size) / 2)
        return z, crit


@pytest.fixture(scope="module")
def diffuse_all(device):
    return Case(device, 1.0, 3, False)


@pytest.fixture(scope="module")
def diffuse_indirect(device):
    return Case(device, 1.0, 3, True)


@pytest.fixture(scope="module")
def diffuse_all_fixed_jitter(device):
    """Every run (paired, independent, reuse) with pixel_jitter fixed: frame 0's
    sub-pixel offsets in every frame (clrestir.pipeline.jitter_frame)."""
    return Case(device, 1.0, 3, False, pixel_jitter="fixed")


def _assert_accepts(case, **knobs):
    z, crit = case.z(**knobs)
    assert np.abs(z).max() < crit, f"max |z| {np.abs(z).max():.2f} >= {crit:.2f}: {np.round(z, 1)}"


def _assert_rejects(case, what, **knobs):
    z, crit = case.z(**knobs)
    assert np.abs(z).max() >= crit, f"{what} not detected: max |z| {np.abs(z).max():.2f} < {crit:.2f}"


def test_all_paths_match_the_reference(diffuse_all):
    _assert_accepts(diffuse_all)


def test_indirect_only_matches_the_reference(diffuse_indirect):
    _assert_accepts(diffuse_indirect)


def test_rejects_constant_mis(diffuse_all):
    _assert_rejects(diffuse_all, "constant MIS", mis="constant")


def test_fixed_jitter_matches_the_reference(diffuse_all_fixed_jitter):
    """Each frame of a sequence whose pixels keep one uniform offset is unbiased for the
    box integral: the frame average of the statistic (4 frames at one offset per seed)
    against the box-filtered reference."""
    _assert_accepts(diffuse_all_fixed_jitter)


def test_fixed_jitter_rejects_constant_mis(diffuse_all_fixed_jitter):
    """The same statistic keeps its power under the fixed jitter (its negative control)."""
    _assert_rejects(diffuse_all_fixed_jitter, "constant MIS", mis="constant")


def test_rejects_a_reference_one_bounce_longer(diffuse_indirect):
    """The statistic must see a wrong reference too: depth 4's indirect light adds the
    second bounce (about a third more light on this floor)."""
    z, crit = diffuse_indirect.z(ref=diffuse_indirect.reference(4))
    assert np.abs(z).max() >= crit, f"depth 3 against the depth-4 reference: max |z| {np.abs(z).max():.2f}"


@pytest.mark.slow
@pytest.mark.parametrize("roughness,depth,indirect_only", [(0.3, 3, False), (0.3, 3, True), (1.0, 4, False),
                                                           (0.3, 4, True)],
                         ids=["glossy-all-d3", "glossy-indirect-d3", "diffuse-all-d4", "glossy-indirect-d4"])
def test_matches_the_reference_slow(device, roughness, depth, indirect_only):
    _assert_accepts(Case(device, roughness, depth, indirect_only))


@pytest.mark.slow
def test_rejects_dropped_jacobian(device):
    """(In the fast suite tests/pt/test_restir_pt_reuse.py rejects it by the paired
    test alone, E[R - I] = 0, which has no E[I'] term to pay for.)"""
    case = Case(device, 1.0, 3, True, independent_seeds=4 * INDEPENDENT_SEEDS, ref_spp=4 * REF_SPP)
    _assert_rejects(case, "the shift's Jacobian dropped", flags=NO_JACOBIAN, seeds=CONTROL_SEEDS)


@pytest.mark.slow
def test_checker_floor_matches_the_reference(device):
    """Checker floor of Lambert and roughness-0.1 tiles (tests/pt/test_restir_pt_reuse.py):
    reconnection is refused from the near-specular tiles."""
    _assert_accepts(Case(device, 0.1, 3, True, checker=True))
