"""The vector-lane light candidates of initial.cl (``initial_light_lanes``: triangle
lights, Lambert materials, power sampler, no candidate visibility) against the scalar
candidate loop they replace: the same reservoirs, bit for bit.

Both programs are built from the same kernels, one with ``CLR_INITIAL_SCALAR`` (the
define that keeps the scalar loop); with temporal reuse, spatial reuse and mutations off
the reservoir buffer after a frame holds exactly the initial candidates' reservoirs, and
the images are shaded from them. Any difference in a pick, a weight sum or a target (an
operation done in another order, a draw taken from the wrong stream position, a light
point read from the wrong record) shows as unequal bits. Deterministic: no statistics.
"""

import numpy as np
import pytest

from clrestir import layout
from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings


def _pair(device, name, **knobs):
    paths = {s.name: s.path for s in shipped_scenes()}
    scene = load_scene(paths[name])
    s = RenderSettings(resolution=(48, 40), temporal=False, spatial_neighbors=0, mutations=0, **knobs)
    lanes = Renderer(scene, s, device)
    feats = lanes.data.features
    # the lanes are compiled for exactly these builds; the scenes below are such builds
    assert feats["CLR_LIGHT_KINDS"] == layout.LIGHT_KIND_BITS["CLR_LIGHT_KIND_TRIANGLES"]
    assert feats["CLR_BSDF_KINDS"] == 1 << layout.BSDF_KINDS["lambert"]
    lanes.data.features = {**feats, "CLR_INITIAL_SCALAR": 1}
    try:
        scalar = Renderer(scene, s, device, data=lanes.data)
    finally:
        lanes.data.features = feats
    assert "initial_light_lanes" in lanes.program.source
    return lanes, scalar


@pytest.mark.parametrize("name,knobs", [
    ("cornell-box", {}),
    ("cornell-many-lights", {}),  # 256 emitters: the alias coin goes both ways
    ("cornell-many-lights", {"initial_light_candidates": 11}),  # a second, partial group of eight
])
def test_lanes_match_scalar_loop(device, name, knobs):
    lanes, scalar = _pair(device, name, **knobs)
    for _ in range(3):
        a, b = lanes.render_frame(), scalar.render_frame()
        ra, rb = lanes.reservoirs(final=False), scalar.reservoirs(final=False)
        assert (ra["light"] >= 0).mean() > 0.5  # the candidates found light: the comparison is not vacuous
        assert ra.tobytes() == rb.tobytes()
        assert np.array_equal(a.image, b.image)


def test_comparison_sees_a_different_stream(device):
    """Negative control: the same comparison between the lanes and the scalar loop with
    another seed must find unequal reservoirs, or the test above could pass on buffers
    that never hold the candidates (and the define must reach only the scalar build)."""
    lanes, scalar = _pair(device, "cornell-many-lights")
    assert "-DCLR_INITIAL_SCALAR=1" in scalar.program.options
    assert "-DCLR_INITIAL_SCALAR=1" not in lanes.program.options
    scalar.set_settings(scalar.settings.replace(seed=1))
    lanes.render_frame()
    scalar.render_frame()
    assert lanes.reservoirs(final=False).tobytes() != scalar.reservoirs(final=False).tobytes()
