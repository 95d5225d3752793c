"""ReSTIR PT at the extremes: no NaN or Inf anywhere (the device error buffer counts
dropped reservoirs and replaced pixel values, and the image must be finite), over floor
roughness 0 .. 1, depth 1 .. 8, emitted radiance x 1e-6 .. x 1e6 and history caps 0 .. inf,
with temporal and spatial reuse on."""

import dataclasses

import numpy as np
import pytest

from test_restir_pt_reuse import floor_scene
from clrestir.integrators.pt import PathRenderer
from clrestir.settings import RenderSettings


def _scene(roughness, scale):
    sc = floor_scene(roughness)
    sc.materials = [dataclasses.replace(m, emission=tuple(scale * e for e in m.emission)) for m in sc.materials]
    return sc


def _check(device, roughness, scale, depth, cap=20.0):
    base = RenderSettings(integrator="pt", resolution=(16, 16), spatial_neighbors=4, spatial_radius=5.0, mutations=0, max_depth=depth,
                          temporal=True, temporal_cap=cap, frames=3)
    r = PathRenderer(_scene(roughness, scale), base, device)
    for _ in range(3):
        res = r.render_frame()
        assert not any(res.errors.values()), (roughness, scale, depth, res.errors)
        assert np.isfinite(res.image).all()
    return res.image


@pytest.mark.parametrize("roughness", [0.0, 0.01, 0.2, 0.5, 1.0])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_roughness_and_radiance(device, roughness, scale):
    img = _check(device, roughness, scale, 8)
    assert img.max() > 0  # light arrived: the case was exercised


@pytest.mark.parametrize("depth", [1, 2, 5, 8])
@pytest.mark.parametrize("cap", [0.0, float("inf")])
def test_depths_and_caps(device, depth, cap):
    _check(device, 0.0, 1e6, depth, cap)
