"""Determinism: the same seed on the same device gives bit-identical images (ReSTIR
with and without mutations, and the reference estimator); a different seed gives a
different image. Two separate Renderer instances, so no state is shared but the device."""

from __future__ import annotations

import numpy as np
import pytest

import extremes_table as E
from clrestir.pipeline import Renderer


def _render(device, seed, mutations=0, frames=4):
    st = E.RenderSettings(resolution=(13, 11), frames=frames, seed=seed, mutations=mutations, spatial_radius=3.0)
    return Renderer(E.build_scene(roughness=0.3), st, device).render(frames).image


@pytest.mark.parametrize("mutations", [0, 1])
def test_determinism_same_seed_bit_identical(device, mutations):
    a, b = _render(device, 11, mutations), _render(device, 11, mutations)
    assert a.tobytes() == b.tobytes()
    assert a.max() > 0


@pytest.mark.parametrize("mutations", [0, 1])
def test_determinism_different_seed_differs(device, mutations):
    a, b = _render(device, 11, mutations), _render(device, 12, mutations)
    assert a.tobytes() != b.tobytes()
    # not just one pixel: most lit pixels change
    lit = (a > 0) & (a < 4.9)
    assert np.mean(a[lit] != b[lit]) > 0.5


def test_determinism_rerender_same_instance(device):
    """render() restarts the sequence: two calls on one Renderer agree bit for bit."""
    st = E.RenderSettings(resolution=(9, 7), frames=3, seed=5, mutations=0, spatial_radius=3.0)
    r = Renderer(E.build_scene(), st, device)
    assert r.render(3).image.tobytes() == r.render(3).image.tobytes()


def test_determinism_reference(device):
    r = Renderer(E.build_scene(), E.RenderSettings(resolution=(9, 7), mutations=0), device)
    m1, s1 = r.reference(32, seed=4)
    m2, s2 = r.reference(32, seed=4)
    m3, _ = r.reference(32, seed=5)
    assert m1.tobytes() == m2.tobytes() and s1.tobytes() == s2.tobytes()
    assert m1.tobytes() != m3.tobytes()
