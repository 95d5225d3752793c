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


def test_integrator_defaults_follow_the_settings_integrator(tmp_path):
    """A knob with Knob.integrator_defaults takes the default of the settings' own
    integrator, however the settings were made (constructor, replace, scene file, CLI),
    and a value set explicitly is kept. The control: dataclasses.replace, which does
    not re-resolve, carries di's defaults into pt settings (the reason the CLI uses
    replace())."""
    import dataclasses

    from click.testing import CliRunner

    from clrestir.cli.main import cli
    from clrestir.settings import settings_from_dict

    by_integrator = [k for k in knobs.KNOBS if k.integrator_defaults]
    assert {k.name for k in by_integrator} >= {"mutation_step_mode", "mutation_independent_prob"}
    for k in by_integrator:
        di, pt = k.default_for("di"), k.default_for("pt")
        assert di != pt, k.name
        assert getattr(RenderSettings(), k.name) == di
        assert getattr(RenderSettings(integrator="pt"), k.name) == pt
        assert getattr(RenderSettings().replace(integrator="pt"), k.name) == pt
        assert getattr(RenderSettings(integrator="pt").replace(integrator="di"), k.name) == di
        assert getattr(settings_from_dict({"integrator": "pt"}), k.name) == pt
        # negative control: dataclasses.replace keeps the resolved di value
        assert getattr(dataclasses.replace(RenderSettings(), integrator="pt"), k.name) == di
    # explicit values survive a change of integrator
    s = RenderSettings(mutation_independent_prob=0.3).replace(integrator="pt")
    assert s.mutation_independent_prob == 0.3 and s.mutation_step_mode == "fixed"
    # the CLI: pt with the default mutation knobs renders (di's adaptive walk would be refused)
    out = tmp_path / "pt.exr"
    res = CliRunner().invoke(cli, ["render", "cornell-box", "--integrator", "pt", "--frames", "1",
                                   "--resolution", "8x8", "-o", str(out)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, ["render", "cornell-box", "--integrator", "pt", "--frames", "1",
                                   "--resolution", "8x8", "--mutation-step-mode", "adaptive", "-o", str(out)])
    assert res.exit_code == 2 and "mutation-step-mode" in res.output
