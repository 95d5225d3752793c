"""Resampling (restir/di/reservoir.h): the streaming pick is distributed exactly ∝ w
(χ²), and f(Y)·W is unbiased on a 1-D toy domain (z-test), each with negative
controls that the same tests must reject. α = 0.01, Šidák over the module's tests."""

import numpy as np
import pyopencl as cl
import pytest

from clrestir import program
from conftest import TEST_KERNELS
from probes import upload
from stat_tools import chi2_gof, sidak, z_test_mean

N_TESTS = 6
ALPHA = sidak(0.01, N_TESTS)
N = 1 << 17


@pytest.fixture(scope="module")
def prog(device):
    return program.build(device, [TEST_KERNELS / "ris_probe.cl"], {})


def _pick(device, prog, w, wrong):
    mf = cl.mem_flags
    wbuf = upload(device, np.asarray(w, np.float32))
    out = np.empty(N, np.int32)
    obuf = cl.Buffer(device.context, mf.WRITE_ONLY, out.nbytes)
    prog.kernel("ris_pick")(device.queue, (N,), (64,), wbuf, np.uint32(len(w)), np.uint32(7), np.uint32(wrong), obuf)
    cl.enqueue_copy(device.queue, out, obuf)
    return out


WEIGHTS = [0.5, 3.0, 0.0, 1.25, 7.0, 0.01, 2.0, 0.0, 4.5]


def test_ris_pick_is_proportional_to_weight(device, prog):
    picked = _pick(device, prog, WEIGHTS, wrong=0)
    w = np.array(WEIGHTS)
    counts = np.bincount(picked, minlength=len(w))
    zero = counts[w == 0].sum()
    res = chi2_gof(counts, N * w / w.sum(), zero_pdf_samples=int(zero))
    assert res.p_value > ALPHA, res


def test_ris_pick_negative_control_rejected(device, prog):
    picked = _pick(device, prog, WEIGHTS, wrong=1)
    w = np.array(WEIGHTS)
    counts = np.bincount(picked, minlength=len(w))
    res = chi2_gof(counts, N * w / w.sum(), zero_pdf_samples=int(counts[w == 0].sum()))
    assert res.p_value < ALPHA


def _toy(device, prog, variant, m=8):
    out = np.empty(N, np.float32)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prog.kernel("ris_toy")(device.queue, (N,), (64,), np.uint32(m), np.uint32(11), np.uint32(variant), buf)
    cl.enqueue_copy(device.queue, out, buf)
    return out.astype(np.float64)


EXACT = 1.0 / 6.0 + 0.05  # ∫_0^1 x(1-x) + 0.05 dx


@pytest.mark.parametrize("m", [1, 8])
def test_ris_toy_unbiased(device, prog, m):
    z, p = z_test_mean(_toy(device, prog, 0, m), EXACT)
    assert p > ALPHA, (z, p)


@pytest.mark.parametrize("variant", [1, 2])
def test_ris_toy_negative_controls_rejected(device, prog, variant):
    z, p = z_test_mean(_toy(device, prog, variant), EXACT)
    assert p < ALPHA, (z, p)
