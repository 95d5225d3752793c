"""kernels/common/builtins.h: the inline stand-ins for dot, normalize, length, sqrt,
rsqrt, fmax, fmin, clamp, fabs, floor, rint, isnan, isinf, vload3 and the integer
min and max (there because the pip wheel's PoCL 3.0 calls every builtin out of
line) against the device's own builtins, on random inputs spread over the whole
float range and on the special values (0, -0, subnormals, FLT_MIN, FLT_MAX, +-inf,
NaN, rounding ties).

Exact operations must agree bit for bit (NaN with NaN); dot, length and normalize
within a few rounding errors of the sum of products (the builtin may contract to
fma or sum in another order); rsqrt within the 2 ulp OpenCL allows it, sqrt within 3.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from clrestir import program

from conftest import TEST_KERNELS
from probes import upload

N_OUT = 47
INT_COLS = list(range(27, 47))  # min / max of int, uint, int8: bit patterns
EXACT = [5, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 24, 25, 26]  # sqrt checked exact too, see below
EPS = np.finfo(np.float32).eps


def _inputs(rng, n):
    def wide(shape):
        mag = 10.0 ** rng.uniform(-44, 38, shape)
        return (rng.choice([-1.0, 1.0], shape) * mag).astype(np.float32)

    special = np.array([0.0, -0.0, 1e-45, -1e-45, 1.1754944e-38, 3.4028235e38, -3.4028235e38, np.inf, -np.inf,
                        np.nan, 0.5, 1.5, 2.5, -2.5, -0.5, 1.0, -1.0, 1e-20, 1e20, 1e-25, 1e25], np.float32)
    a, b = wide((n, 3)), wide((n, 3))
    s, t = wide(n), wide(n)
    m = len(special)
    # every pair of specials for (s, t); specials in a's and b's components
    s[: m * m] = np.repeat(special, m)
    t[: m * m] = np.tile(special, m)
    a[: m * m] = special[rng.integers(0, m, (m * m, 3))]
    b[: m * m] = special[rng.integers(0, m, (m * m, 3))]
    # moderate vectors too: most of normalize's inputs in a renderer
    k = n // 4
    a[m * m : m * m + k] = rng.standard_normal((k, 3)).astype(np.float32)
    b[m * m : m * m + k] = rng.standard_normal((k, 3)).astype(np.float32)
    # uniformly scaled tiny and huge vectors: dot(v, v) under- or overflows
    a[m * m + k : m * m + k + 64] = rng.standard_normal((64, 3)).astype(np.float32) * np.float32(1e-25)
    a[m * m + k + 64 : m * m + k + 128] = rng.standard_normal((64, 3)).astype(np.float32) * np.float32(1e25)
    return a, b, s, t


@pytest.fixture(scope="module")
def results(device):
    prog = program.build(device, [TEST_KERNELS / "builtins_probe.cl"], {})
    rng = np.random.default_rng(5)
    n = 20_000
    a, b, s, t = _inputs(rng, n)
    ctx, q = device.context, device.queue
    mf = cl.mem_flags
    bufs = [upload(device, x) for x in (a, b, s, t)]
    outs = {}
    for name in ("builtins_ref", "builtins_clr"):
        ob = cl.Buffer(ctx, mf.WRITE_ONLY, n * N_OUT * 4)
        prog.kernel(name)(q, (n,), None, *bufs, ob)
        h = np.empty((n, N_OUT), np.float32)
        cl.enqueue_copy(q, h, ob)
        outs[name] = h
    return (a, b, s, t), outs["builtins_ref"], outs["builtins_clr"]


def test_replacements_are_in_effect_on_pocl(device):
    """Otherwise every comparison below would compare the builtins with themselves."""
    prog = program.build(device, [TEST_KERNELS / "builtins_probe.cl"], {})
    out = np.zeros(1, np.int32)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, 4)
    prog.kernel("builtins_active")(device.queue, (1,), None, buf)
    cl.enqueue_copy(device.queue, out, buf)
    if device.is_pocl:
        assert out[0] == 1


def _same(x, y):
    return (x.view(np.uint32) == y.view(np.uint32)) | (np.isnan(x) & np.isnan(y))


def _equal(x, y):
    """Equal values (+0 == -0: IEEE maxNum / minNum may return either zero), NaN with NaN."""
    return (x == y) | (np.isnan(x) & np.isnan(y))


def test_exact_builtins_agree_bit_for_bit(results):
    _, ref, clr = results
    names = {5: "sqrt", 7: "fmax", 8: "fmin", 9: "clamp", 10: "fabs", 11: "floor", 12: "rint", 13: "isnan",
             14: "isinf", 15: "clamp2.x", 16: "clamp2.y", 17: "clamp3.x", 18: "clamp3.z", 19: "fabs4.y",
             20: "fabs4.w", 21: "fabs3.z", 24: "vload3.x", 25: "vload3.y", 26: "vload3.z"}
    for col in EXACT:
        if col == 5:
            continue
        # fmax, fmin and the clamps built on them: the sign of a zero is unspecified
        ok = (_equal if col in (7, 8, 9, 15, 16, 17, 18) else _same)(ref[:, col], clr[:, col])
        assert ok.all(), (names[col], np.flatnonzero(~ok)[:5])
    # sqrt: ours is correctly rounded; OpenCL allows the builtin 3 ulp
    r, c = ref[:, 5].astype(np.float64), clr[:, 5].astype(np.float64)
    fin = np.isfinite(r) & (r > 0)
    assert (_same(ref[:, 5], clr[:, 5]) | fin).all()
    assert np.all(np.abs(r[fin] - c[fin]) <= 3 * np.spacing(ref[:, 5][fin]).astype(np.float64))


def test_integer_min_max_agree_bit_for_bit(results):
    (_, _, s, t), ref, clr = results
    r, c = ref[:, INT_COLS].view(np.uint32), clr[:, INT_COLS].view(np.uint32)
    assert (r == c).all(), np.argwhere(r != c)[:5]
    # the builtins' answers are what min and max mean (so the pair is not wrong alike)
    si, ti = s.view(np.int32), t.view(np.int32)
    assert (ref[:, 27].view(np.int32) == np.minimum(si, ti)).all()
    assert (ref[:, 30].view(np.uint32) == np.maximum(s.view(np.uint32), t.view(np.uint32))).all()


def test_rsqrt_within_the_builtins_bound(results):
    _, ref, clr = results
    r, c = ref[:, 6], clr[:, 6]
    fin = np.isfinite(r) & np.isfinite(c) & (r != 0)
    assert _same(r[~fin], c[~fin]).all()
    assert np.all(np.abs(r[fin].astype(np.float64) - c[fin]) <= 2 * np.spacing(np.abs(r[fin])).astype(np.float64))


def test_dot_length_normalize_within_rounding(results):
    (a, b, s, t), ref, clr = results
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    np_err = np.seterr(all="ignore")  # inf * 0 in the reference scales
    cases = {
        "dot3": (0, np.abs(a64 * b64).sum(1)),
        "length": (1, np.sqrt((a64 * a64).sum(1))),
        "dot2": (22, np.abs(np.stack([s, t], 1).astype(np.float64) * a64[:, :2]).sum(1)),
        "dot4": (23, np.abs(a64 * b64).sum(1) + np.abs(s.astype(np.float64) * t)),
    }
    np.seterr(**np_err)
    with np.errstate(all="ignore"):
        for name, (col, scale) in cases.items():
            r, c = ref[:, col].astype(np.float64), clr[:, col].astype(np.float64)
            fin = np.isfinite(r) & np.isfinite(c) & np.isfinite(scale) & (scale < 3e38)
            assert _same(ref[~fin, col], clr[~fin, col]).all(), name
            # 4 rounding errors of the sum of |products| (plus the subnormal floor)
            tol = 4 * EPS * scale[fin] + 4 * 1.4e-45
            assert np.all(np.abs(r[fin] - c[fin]) <= tol), name
        # normalize: a unit vector in the same direction, componentwise within a few ulp
        rn, cn = ref[:, 2:5].astype(np.float64), clr[:, 2:5].astype(np.float64)
        fin = np.isfinite(rn).all(1) & np.isfinite(cn).all(1)
        assert np.all(np.abs(rn[fin] - cn[fin]) <= 4 * EPS), "normalize"
        assert _same(ref[~fin, 2:5], clr[~fin, 2:5]).all(), "normalize specials: the builtin's own answers"
    # the inputs do reach every branch: plain, rescaled (tiny / huge) and special
    d = (a64 * a64).sum(1)
    assert (d < np.finfo(np.float32).tiny).sum() > 50 and (d > 3.4e38).sum() > 50
