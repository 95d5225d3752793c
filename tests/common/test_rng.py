"""Counter-based random numbers (kernels/common/rng.h): uniform, and independent
between consecutive draws, neighbouring pixels, frames and seeds — the property
every unbiasedness argument here leans on. χ² on 2-D histograms of paired draws,
α = 0.01 Šidák-corrected; the negative control (a stream paired with itself,
shifted by nothing) must be rejected."""

import numpy as np
import pyopencl as cl
import pytest

from clrestir import program
from conftest import TEST_KERNELS
from stat_tools import chi2_gof, sidak

PIXELS, FRAMES, DRAWS = 4096, 4, 8
ALPHA = sidak(0.01, 6)
BINS = 16


def _draws(device, seed, pass_id=1):
    prog = program.build(device, [TEST_KERNELS / "rng_probe.cl"], {})
    n = PIXELS * FRAMES
    out = np.empty(n * DRAWS, np.float32)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prog.kernel("rng_draws")(device.queue, (n,), (64,), np.uint32(seed), np.uint32(PIXELS), np.uint32(pass_id),
                             np.uint32(DRAWS), buf)
    cl.enqueue_copy(device.queue, out, buf)
    return out.reshape(FRAMES, PIXELS, DRAWS).astype(np.float64)


def _pair_p(a, b):
    h, _, _ = np.histogram2d(a.ravel(), b.ravel(), bins=BINS, range=[[0, 1], [0, 1]])
    return chi2_gof(h.ravel(), np.full(BINS * BINS, a.size / BINS**2)).p_value


@pytest.fixture(scope="module")
def d(device):
    return _draws(device, 1), _draws(device, 2), _draws(device, 1, pass_id=2)


def test_rng_uniform(d):
    x = d[0].ravel()
    assert x.min() >= 0 and x.max() < 1
    h, _ = np.histogram(x, bins=256, range=(0, 1))
    assert chi2_gof(h, np.full(256, x.size / 256)).p_value > ALPHA


@pytest.mark.parametrize(
    "pair",
    ["consecutive draws", "neighbouring pixels", "consecutive frames", "seeds", "passes"],
)
def test_rng_pairs_independent(d, pair):
    a, b, c = d
    if pair == "consecutive draws":
        p = _pair_p(a[..., :-1], a[..., 1:])
    elif pair == "neighbouring pixels":
        p = _pair_p(a[:, :-1], a[:, 1:])
    elif pair == "consecutive frames":
        p = _pair_p(a[:-1], a[1:])
    elif pair == "seeds":
        p = _pair_p(a, b)
    else:
        p = _pair_p(a, c)
    assert p > ALPHA, f"{pair}: p = {p:.3g}"


def test_rng_pair_test_rejects_dependent_streams(d):
    a = d[0]
    # negative control: a stream against a copy of itself nudged by a tiny offset
    assert _pair_p(a, np.mod(a + 0.01, 1.0)) < ALPHA


def test_host_rng_oracle_matches_the_device(device):
    """The host pcg4d reproduces rng.h bit for bit (tests/kernels/rng_probe.cl's draws)."""
    from oracles import rng_uniforms

    dev = _draws(device, 1)  # (frames, pixels, draws), rng_next per draw, pass 1, seed 1
    frames, pixels, draws = dev.shape
    for f in range(frames):
        host = np.stack([rng_uniforms(1, np.arange(pixels), f, 1, 0, k + 1)[:, 0] for k in range(draws)], axis=1)
        assert np.array_equal(host.astype(np.float64), dev[f])
