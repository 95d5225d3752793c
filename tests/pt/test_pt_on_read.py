"""On-read mutation of path samples in ReSTIR PT spatial reuse (mutation_placement =
on-read / on-read-all; kernels/restir/pt/reuse.h, "On-read mutation").

(a) Unbiasedness, paired by seed as tests/pt/test_pt_mutation.py (b) (its scene, tiles
and projections; tests/pt/test_restir_pt_reuse.py's _paired_rejects): spatial reuse whose
every borrowed path first gets the receiver's own chain, against the
initial-sampling-only estimator of the same seed. Per seed s the difference d_s of the
two images' 6x6-pixel tile means, for luminance and red minus blue: under
unbiasedness E[d_s] = 0, so t = mean(d) / (sd(d) / sqrt(S)) is Student-t with S - 1
degrees of freedom; a tile rejects when its two-sided p is below the Šidák level for
the 32 tests (family-wise ALPHA per test function). Why chroma: a chain leaves p-hat(X)
W of its own input unchanged, but here the mutated copy is then shifted into another
pixel, whose estimate f_c(T Y) W' follows Y's distribution (red box, blue wall).
Floors: diffuse (paths reconnect at x_2: k = 2, moved by independence moves only) and
near-specular (roughness 0.1: k = 0 and k = 3, the small step replays the prefix and
re-reconnects). Spatial reuse alone (1 frame, one step, indirect light, 512 seeds) and
temporal + on-read spatial (4 frames, so the chains also see temporal history), for
on-read and on-read-all; and 8 steps (half independence moves), direct + indirect light,
1024 seeds, the configuration of the negative control, rejected by the same test:
CLR_PT_TEST_READ_MIXED_TARGET, the chain accepts with the neighbour's p-hat but updates
W with the receiver's (W' = W p-hat_c(T X) / p-hat_c(T Y)).

(b) The chains are the receiver's. A path created inside an on-read chain (an accepted
independence move draws a fresh seed from the chain's stream) can then be held by one
pixel only: every other final path comes from the pre-spatial buffer, or from another
receiver's chain, whose stream differs. Exact (up to 32-bit seed collisions): zero
chain-created seeds held by two pixels. Negative control: CLR_PT_TEST_READ_SHARED_CHAIN
(one chain per neighbour, shared by its receivers) must produce such duplicates.

(c) No device errors, NaN or Inf at the extremes of the knobs; (d) mutations = 0 with
placement on-read is bit-identical to PT with mutations = 0 (no chain, the plain spatial
kernel), and mutations > 0 changes frames and reports an acceptance rate; (e) the
placements PT does not run are refused with a one-line error naming the knob and value.
"""

import numpy as np
import pytest

from test_pt_mutation import TILE, WEIGHTS, _colour_renderer
from test_restir_pt_reuse import _paired_rejects, _renderer
from clrestir import layout
from clrestir.errors import ClrestirError

C = layout.CONSTANTS
MIXED_TARGET = C["CLR_PT_TEST_READ_MIXED_TARGET"]
SHARED_CHAIN = C["CLR_PT_TEST_READ_SHARED_CHAIN"]
ON_READ = dict(spatial_neighbors=4, temporal=False, mutations=1, mutation_placement="on-read")
SEEDS = 512  # unbiasedness, one step (a frame at 24^2 is a few ms)
#: the mixed-target control, and the unbiasedness test with the same power: 8 steps, half
#: of them independence moves, direct + indirect light (min p 7e-16 for the control, 0.04
#: for the correct chain at 1536 seeds; indirect-only the control's bias is too small)
CONTROL_SEEDS = 1024
MANY_STEPS = dict(ON_READ, mutations=8)


@pytest.fixture(scope="module", params=[1.0, 0.1], ids=["diffuse", "near-specular"])
def floor(device, request):
    return _colour_renderer(device, request.param)


# ---------------------------------------------------------------------------------- (a)
@pytest.mark.parametrize("placement", ["on-read", "on-read-all"])
def test_on_read_spatial_reuse_unbiased(floor, placement):
    r, base = floor
    rejected, pmin = _paired_rejects(r, base, SEEDS, frames=1, indirect_only=True,
                                     reuse=dict(ON_READ, mutation_placement=placement), weights=WEIGHTS, block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_temporal_then_on_read_spatial_unbiased(floor):
    """Frames 0..3: the borrowed paths are shifted temporal history too."""
    r, base = floor
    rejected, pmin = _paired_rejects(r, base, SEEDS // 4, frames=4, indirect_only=True,
                                     reuse=dict(ON_READ, temporal=True), weights=WEIGHTS, block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


@pytest.mark.parametrize("placement", ["on-read", pytest.param("on-read-all", marks=pytest.mark.slow)])
def test_on_read_many_steps_all_paths_unbiased(floor, placement):
    """Direct + indirect light, 8 steps with half of them independence moves: the
    chains move far from the borrowed paths. The control below, at the same power, is
    rejected."""
    r, base = floor
    rejected, pmin = _paired_rejects(r, base.replace(mutation_independent_prob=0.5), CONTROL_SEEDS, frames=1,
                                     reuse=dict(MANY_STEPS, mutation_placement=placement), weights=WEIGHTS, block=TILE)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


@pytest.mark.parametrize("roughness", [1.0, pytest.param(0.1, marks=pytest.mark.slow)],
                         ids=["diffuse", "near-specular"])
def test_rejects_mixed_target(device, roughness):
    """The chain accepts with p-hat_i and updates W with p-hat_c: E[f(Y) W'] integrates
    against p-hat_c∘T, which the chain does not leave invariant."""
    r, base = _colour_renderer(device, roughness)
    rejected, pmin = _paired_rejects(r, base.replace(mutation_independent_prob=0.5), CONTROL_SEEDS, flags=MIXED_TARGET,
                                     frames=1, reuse=MANY_STEPS, weights=WEIGHTS, block=TILE)
    assert rejected > 0, f"control not detected (min p {pmin:.2e})"


# ---------------------------------------------------------------------------------- (b)
def _chain_seed_duplicates(r, base, flags):
    """(chain-created seeds held by two or more pixels, pixels holding a chain-created
    seed) after one frame of on-read spatial reuse with independence moves only."""
    r.integrator.test_flags = flags
    try:
        r.set_settings(base.replace(**dict(ON_READ, mutations=16, mutation_independent_prob=1.0), seed=3))
        r.reset()
        res = r.render_frame()
        assert not any(res.errors.values()), res.errors
    finally:
        r.integrator.test_flags = 0
    before, final = r.reservoirs(final=False).ravel(), r.reservoirs().ravel()
    held = final[((final["flags"] & 15) >= 2) & (final["ucw"] > 0)]
    new = held["seed"][~np.isin(held["seed"], before["seed"])]
    _, counts = np.unique(new, return_counts=True)
    return int((counts > 1).sum()), int(new.size)


def test_each_receiver_runs_its_own_chain(device):
    r, base = _colour_renderer(device, 1.0)
    dup, n = _chain_seed_duplicates(r, base, 0)
    dup_c, n_c = _chain_seed_duplicates(r, base, SHARED_CHAIN)
    assert dup_c > 0, f"control (one chain per neighbour): no shared copies among {n_c}"
    # about as many chain-created paths as in the control, where copies are seen (18 of 110 measured)
    assert n >= n_c // 2, f"only {n} pixels hold a chain's path (control: {n_c}): vacuous"
    assert dup == 0, f"{dup} chain-created paths are held by several pixels"


# ---------------------------------------------------------------------------------- (c), (d), (e)
@pytest.mark.parametrize("placement", ["on-read", "on-read-all"])
@pytest.mark.parametrize("knobs", [dict(mutation_step=0.0), dict(mutation_step=1.0), dict(mutations=64),
                                   dict(mutation_kernel="exponential", mutation_step=1.0),
                                   dict(mutation_independent_prob=1.0)],
                         ids=["step0", "step1", "k64", "exp-step1", "independent-only"])
def test_extremes_finite(device, placement, knobs):
    r, base = _renderer(device, 0.1)
    r.set_settings(base.replace(resolution=(16, 16), temporal=True, max_depth=5, mutation_placement=placement,
                                **{"mutations": 4, **knobs}))
    r.reset()
    for _ in range(3):
        res = r.render_frame()
        assert not any(res.errors.values()), res.errors
        assert np.all(np.isfinite(res.image)) and np.all(res.image >= 0)
    rs = r.reservoirs()
    assert np.all(np.isfinite(rs["ucw"])) and np.all(rs["ucw"] >= 0)
    assert np.all((rs["pss"] >= 0) & (rs["pss"] < 1))


def test_zero_mutations_bit_identical(device):
    r, base = _renderer(device, 0.1)

    def frames(**kw):
        r.set_settings(base.replace(temporal=True, **kw))
        r.reset()
        return [r.render_frame() for _ in range(3)]

    plain = frames(mutations=0)
    zero = frames(mutations=0, mutation_placement="on-read")
    for a, b in zip(plain, zero):
        assert np.array_equal(a.image, b.image)
        assert "mutation" not in b.stage_ms and b.acceptance_rate is None
    for placement in ("on-read", "on-read-all"):
        moved = frames(mutations=1, mutation_placement=placement)
        assert not np.array_equal(plain[-1].image, moved[-1].image), f"{placement} changed nothing"
        assert "mutation" not in moved[-1].stage_ms  # no mutation pass: the chains run inside spatial reuse
        assert 0.0 < moved[-1].acceptance_rate < 1.0, moved[-1].acceptance_rate


@pytest.mark.parametrize("placement", ["before-temporal", "after-spatial", "on-read-receiver"])
def test_unsupported_placements_fail_clearly(device, placement):
    r, base = _renderer(device, 1.0)
    r.set_settings(base.replace(mutations=1, mutation_placement=placement))
    with pytest.raises(ClrestirError) as info:
        r.render_frame()
    msg = str(info.value)
    assert "\n" not in msg and "mutation-placement" in msg and placement in msg and "pt" in msg, msg
