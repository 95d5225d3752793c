"""The adaptive random-walk scale (mutation_step_mode = adaptive,
kernels/restir/di/mutation.h "random walk"): s = step * w(sp) / theta_i(sp), a function
of the shading point and the emitter triangle only, so the walk (which keeps the
triangle) stays symmetric and its acceptance ratio stays p-hat(y) / p-hat(x).

1. MH stationarity on tests/test_mutation.py's toy (production ``mutate`` kernel, 120 k
   chains started from exact samples of p-hat at one Lambertian shading point below
   three emitters whose solid angles differ by 4x, so the scale differs per triangle):
   after 4 walk steps the states are still distributed by p-hat, chi-square over 192
   (triangle, u, v) cells. Negative control CLR_TEST_ADAPTIVE_AT_STATE: the scale taken
   at the current point (its own distance and cosine instead of the centroid's), with no
   Hastings factor for the now asymmetric proposal; the same test must reject it
   (measured at step 0.1: chi2 = 657 on 191 dof, p ~ 1e-52; the correct chain: p = 0.28).
   Family-wise alpha = 0.01 over this module's chi-square decisions (Šidák): per test
   ALPHA below. With 120 k samples and ~600 per cell the test detects a cell deviating
   by ~4.1 standard errors, i.e. ~17 % in a single cell or a few % spread over many.
2. Scene level: the block t-test of tests/test_restir_unbiased.py (2x2 blocks, 128 seeds,
   Šidák over 144 blocks at family-wise alpha = 0.01, |t| > 4.1, a detectable bias of
   ~2.6 % of a lit block's mean; see tests/test_mutation_on_read.py) with the adaptive
   walk in the mutation pass and in on-read chains, on the shadow-edge scene (glossy
   floor: the GGX lobe width enters the scale).
"""

import numpy as np
import pytest

from clrestir.layout import CONSTANTS as C
from stat_tools import sidak
from mutation_toy import start, toy  # noqa: F401  (fixtures)
from test_mutation import _stationarity
from test_restir_unbiased import _rejected_blocks, setup  # noqa: F401  (setup is a fixture)

#: chi-square decisions in this module: 2 kernels x (correct, control)
ALPHA = sidak(0.01, 4)
#: walk only (independence moves would hide a wrong walk), 4 steps, step 0.1: the
#: adaptive scale is then 0.16-0.31 in uv on the toy's triangles, below the 0.5 cap
WALK = dict(step=0.1, adaptive=True, independent_prob=0.0, hop_prob=0.0)


@pytest.mark.parametrize("exponential", [False, True], ids=["gaussian", "exponential"])
def test_adaptive_walk_stationarity_chi2(toy, start, exponential):
    good, acc = _stationarity(toy, start, 4, exponential=exponential, **WALK)
    assert good.p_value > ALPHA, f"adaptive walk: {good}"
    assert 0.05 < acc < 1.0, f"acceptance rate {acc}"
    bad, _ = _stationarity(toy, start, 4, exponential=exponential, test_flags=C["CLR_TEST_ADAPTIVE_AT_STATE"],
                           **WALK)
    assert bad.p_value < ALPHA, f"the state-dependent scale without its Hastings factor was not rejected: {bad}"


def test_adaptive_scale_differs_from_fixed(toy, start):
    """The adaptive mode does change the walk: with the same `step`, the adaptive scale
    on the toy is 1.6-3x the fixed one, so one step moves accepted states further.
    Compared on the same chains (same seed): mean torus distance moved in (u, v)."""
    light, u, v = start

    def moved(**knobs):
        res, _ = toy.run(light, u, v, np.ones(light.size, np.float32), 1, **{**WALK, **knobs})
        du = np.abs(res["u"] - u)
        dv = np.abs(res["v"] - v)
        du, dv = np.minimum(du, 1 - du), np.minimum(dv, 1 - dv)
        return float(np.mean(np.hypot(du, dv)))

    fixed, adaptive = moved(adaptive=False), moved()
    assert adaptive > 1.3 * fixed, f"mean move: fixed {fixed:.4f}, adaptive {adaptive:.4f}"


ADAPTIVE_CHAIN = dict(mutations=3, mutation_step_mode="adaptive", mutation_adaptive_step=0.5, mutation_independent_prob=0.3)


@pytest.mark.parametrize("placement", ["after-temporal", "on-read"])
def test_adaptive_walk_unbiased_in_scene(setup, placement):  # noqa: F811
    r, base, ref, ref_se = setup
    rejected, pmin = _rejected_blocks(r, base, ref, ref_se, mis="pairwise", mutation_placement=placement,
                                      **ADAPTIVE_CHAIN)
    assert rejected == 0, f"adaptive walk, {placement}: {rejected} blocks reject (min p {pmin:.2e})"
