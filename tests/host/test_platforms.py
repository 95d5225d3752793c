"""Two PoCL platforms compute the same estimator.

With root, CI installs Debian's PoCL beside the pip wheel's and every other test runs
on the newest one (clrestir picks it). This test keeps the wheel's PoCL, which users
without root get, honest: the same scene, settings and seed rendered on each PoCL CPU
platform must give the same image up to float rounding, for ReSTIR with a mutation
pass and for the reference estimator.

Why a tolerance and not bit equality: the RNG is integer-only, so both platforms draw
the same numbers, but another LLVM may round or contract differently, and a rounding
difference can flip a resampling decision at a pixel. So: at least 99 % of values
within 1e-4 relative. Negative control: the same criterion rejects a different seed
(about 24 % of values differ there). Skipped with one PoCL platform.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

import extremes_table as E
from clrestir.device import _all_devices, get_device
from clrestir.pipeline import Renderer

AGREE_REL = 1e-4
AGREE_FRACTION = 0.99


def _pocl_cpu_platforms():
    _, devs = _all_devices()
    seen = {}
    for pi, di, p, d in devs:
        if "portable computing language" in p.name.lower() and d.type & cl.device_type.CPU:
            seen.setdefault(pi, f"{pi}:{di}")
    return list(seen.values())


PLATFORMS = _pocl_cpu_platforms()
needs_two = pytest.mark.skipif(len(PLATFORMS) < 2, reason="one PoCL CPU platform installed (CI installs two)")


def _render(device, seed):
    st = E.RenderSettings(resolution=(24, 20), frames=4, seed=seed, mutations=1, spatial_radius=3.0)
    r = Renderer(E.build_scene(roughness=0.3), st, device)
    return r.render(4).image, r.reference(16, seed=seed)[0]


def _agree(a, b) -> float:
    rel = np.abs(a - b) / np.maximum(np.abs(a) + np.abs(b), 1e-6)
    return float(np.mean(rel <= AGREE_REL))


@pytest.fixture(scope="module")
def renders():
    devs = [get_device(spec) for spec in PLATFORMS[:2]]
    return {
        "a": _render(devs[0], 11),
        "b": _render(devs[1], 11),
        "a_other_seed": _render(devs[0], 12),
    }


@needs_two
@pytest.mark.parametrize("which", [0, 1], ids=["restir", "reference"])
def test_platforms_agree(renders, which):
    a, b = renders["a"][which], renders["b"][which]
    assert a.max() > 0
    assert _agree(a, b) >= AGREE_FRACTION


@needs_two
@pytest.mark.parametrize("which", [0, 1], ids=["restir", "reference"])
def test_platforms_criterion_rejects_other_seed(renders, which):
    assert _agree(renders["a"][which], renders["a_other_seed"][which]) < AGREE_FRACTION
