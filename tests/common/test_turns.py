"""kernels/common/math.h's clr_sincos_turn: sin(2 pi u) and cos(2 pi u) for an azimuth
given in turns (every sampled azimuth: BSDF sampling, the spatial neighbours' spiral,
the mutations' tangent-plane rotations).

It computes sinpi / cospi of 2u inline (an exact reduction to a quarter turn and two
polynomials: the builtins are library calls in pip's PoCL 3.0), and is held to the bound
OpenCL 1.2 gives those builtins: 4 ulp of the exact value of sin(pi x), cos(pi x) at the
float x = 2u (doubling is exact). The reference here is that
exact value in float64, with the argument reduced exactly (x - round(x) has no rounding
error in float64), so the bound holds for every input, including the azimuths where the
result is near 0 (u near 0, 1/4, 1/2, 3/4, 1), where 4 ulp is a tiny absolute error.
Negative control: sin and cos of CLR_TWO_PI * u (the formulation it replaced) round the
product first, an absolute error of up to ~2^-22 that is many ulp of a result near 0:
the same bound must reject it.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from clrestir import program

from conftest import TEST_KERNELS
from probes import upload

ULP_BOUND = 4.0  # OpenCL 1.2, sinpi / cospi (table 7.1)


def _inputs() -> np.ndarray:
    rng = np.random.default_rng(11)
    f = np.float32
    quarter = np.arange(5, dtype=f) / f(4)  # 0, 1/4, 1/2, 3/4, 1
    eps = np.float32(2.0**-24)
    edges = np.concatenate([quarter, quarter + eps, quarter - eps, quarter + 7 * eps, [eps, 1 - eps, 0.125, 0.625]])
    edges = edges[(edges >= 0) & (edges < 1)]
    return np.concatenate([edges, rng.random(200_000, dtype=np.float32)]).astype(np.float32)


def _exact(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin(pi x), cos(pi x) at x = 2u in float64 with the argument reduced exactly."""
    x = 2.0 * u.astype(np.float64)
    n = np.rint(x)
    r = x - n  # exact, in [-1/2, 1/2]
    sign = np.where(n % 2 == 0, 1.0, -1.0)
    s = sign * np.sin(np.pi * r)
    c = sign * np.sin(np.pi * (0.5 - np.abs(r)))  # cos(pi r), exactly 0 at |r| = 1/2
    return s, c


def _ulp_error(got: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """|got - exact| in units of the float32 spacing at |exact| (smallest subnormal at 0)."""
    spacing = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    return np.abs(got.astype(np.float64) - exact) / spacing


@pytest.fixture(scope="module")
def probe(device):
    prog = program.build(device, [TEST_KERNELS / "turn_probe.cl"], {})
    u = _inputs()
    out = np.empty((u.size, 4), np.float32)
    ob = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prog.kernel("turn_probe")(device.queue, (u.size,), None, upload(device, u), ob)
    cl.enqueue_copy(device.queue, out, ob)
    return u, out


def test_sincos_turn_is_within_the_sinpi_bound(probe):
    u, out = probe
    s, c = _exact(u)
    es, ec = _ulp_error(out[:, 0], s), _ulp_error(out[:, 1], c)
    worst = int(np.argmax(np.maximum(es, ec)))
    assert max(es.max(), ec.max()) <= ULP_BOUND, (
        f"u = {u[worst]!r}: sin {out[worst, 0]!r} vs {s[worst]!r} ({es[worst]:.1f} ulp), "
        f"cos {out[worst, 1]!r} vs {c[worst]!r} ({ec[worst]:.1f} ulp)")
    # on the unit circle to a few roundings, and the quarter turns exact
    assert np.abs(out[:, 0].astype(np.float64) ** 2 + out[:, 1].astype(np.float64) ** 2 - 1).max() < 8 * 2.0**-24
    q = {0.0: (0.0, 1.0), 0.25: (1.0, 0.0), 0.5: (0.0, -1.0), 0.75: (-1.0, 0.0)}
    for uq, (sq, cq) in q.items():
        i = int(np.flatnonzero(u == np.float32(uq))[0])
        assert (out[i, 0], out[i, 1]) == (sq, cq), (uq, out[i, :2])


def test_rounded_product_formulation_is_rejected(probe):
    """Negative control: the same bound on sin / cos of CLR_TWO_PI * u."""
    u, out = probe
    s, c = _exact(u)
    worst = max(_ulp_error(out[:, 2], s).max(), _ulp_error(out[:, 3], c).max())
    assert worst > ULP_BOUND, f"sin/cos(CLR_TWO_PI * u) within {worst:.1f} ulp: the control cannot fail the bound"
