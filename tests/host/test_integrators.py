"""The renderer runs the integrator its settings name (clrestir.integrators), and the
knob table fills only parameter fields that exist (clrestir/knobs.py, layout.PARAMS)."""

import numpy as np
import pytest

from clrestir import knobs
from clrestir.errors import ClrestirError
from clrestir.integrator import FrameIntegrator, Integrator
from clrestir.integrators import INTEGRATORS, ReSTIRDI
from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings


def _cornell():
    return load_scene(next(s.path for s in shipped_scenes() if s.name == "cornell-box"))


def test_renderer_runs_the_integrator_its_settings_name(device):
    """The default integrator is ReSTIR DI; the renderer's frames are its frames (the
    same images as driving the integrator directly from frame 0). Control: a name the
    table does not hold is refused when the settings are validated."""
    settings = RenderSettings(resolution=(16, 16))
    r = Renderer(_cornell(), settings, device=device)
    assert type(r.integrator) is INTEGRATORS[settings.integrator] is ReSTIRDI
    assert isinstance(r, Integrator) and isinstance(r.integrator, FrameIntegrator)
    assert set(ReSTIRDI.PASSES) <= set(r._signatures)  # built and checked against the kernels
    a = r.render(frames=2).image
    assert r.frame == r.integrator.frame == 2
    direct = Renderer(_cornell(), settings, device=device).integrator
    b = [direct.render_frame() for _ in range(2)][-1].image
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ClrestirError, match="integrator: unknown 'restir-pt'"):
        settings.replace(integrator="restir-pt").validate()


def test_knob_rows_name_existing_parameter_fields(monkeypatch):
    """knobs._check_targets passes on the table as shipped and refuses a row naming a
    field no struct has, or one that another row fills already."""
    knobs._check_targets()
    bad = knobs.Knob("bogus", 1, "a row left from the one flat struct", param="spatial_radius")
    monkeypatch.setattr(knobs, "KNOBS", knobs.KNOBS + (bad,))
    with pytest.raises(ValueError, match="knob bogus: no parameter field 'spatial_radius'"):
        knobs._check_targets()
    twice = knobs.Knob("bogus", 1.0, "fills a field the radius row fills", param="spatial.radius")
    monkeypatch.setattr(knobs, "KNOBS", knobs.KNOBS[:-1] + (twice,))
    with pytest.raises(ValueError, match="knobs spatial_radius and bogus both fill spatial.radius"):
        knobs._check_targets()
