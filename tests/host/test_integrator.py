"""The integrator interface (clrestir/integrator.py): ReSTIR DI offers it, so the
instruments and the CLI can drive any integrator the same way."""

import numpy as np

import toy_scenes
from clrestir.integrator import FrameResult, Integrator
from clrestir.pipeline import Renderer
from clrestir.settings import RenderSettings


def test_restir_di_is_an_integrator(device):
    r = Renderer(toy_scenes.shadow_edge_scene(), RenderSettings(resolution=(4, 4), frames=2), device)
    assert isinstance(r, Integrator)
    out = r.render()
    assert isinstance(out, FrameResult) and out.image.shape == (4, 4, 3) and out.frame == 1
    mean, stderr = r.reference(4)
    assert mean.shape == stderr.shape == (4, 4, 3) and np.all(stderr >= 0)


def test_an_object_without_the_methods_is_not_an_integrator():
    class Half:
        settings = None
        frame = 0

        def render_frame(self):
            return None

    assert not isinstance(Half(), Integrator)
