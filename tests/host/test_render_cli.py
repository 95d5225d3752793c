"""`clrestir render` and `clrestir reference` end to end: named EXR channels, AOVs
that match the API, every-frame output, a mesh file without a settings file, and
the scene's [render] knobs overridden by the CLI."""

import numpy as np
import pytest
from click.testing import CliRunner

from clrestir.cli.main import cli
from clrestir.imageio import read_exr
from conftest import MCGUIRE_CORNELL, SHARED_SCENES

CORNELL = SHARED_SCENES / MCGUIRE_CORNELL
CAM = ["--camera-origin", "0,1,6.8", "--camera-target", "0,1,0", "--fov", "19.5"]




@pytest.fixture(autouse=True)
def _needs_cornell_obj(shared_scenes):
    """Every test here renders McGuire's Cornell box OBJ (a third-party scene)."""


def _run(args):
    res = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res


def test_render_mesh_file_with_aovs(tmp_path):
    out = tmp_path / "cb.exr"
    _run(["render", str(CORNELL), "-o", str(out), "--resolution", "48x48", "--frames", "2", "--aov", "all", *CAM])
    ch = read_exr(out)
    for name in ("R", "G", "B", "albedo.R", "normal.X", "normal.Z", "depth.Y", "motion.X", "position.Y"):
        assert name in ch, sorted(ch)
    assert ch["R"].shape == (48, 48)
    assert np.isfinite(ch["R"]).all() and ch["R"].max() > 0
    # pixels that see the light show the MTL's HDR Ke (17, 12, 4) in the emission AOV
    # and in the image (a planar emitter does not light itself)
    lit = ch["emission.R"] > 0
    assert lit.sum() >= 2
    assert np.allclose(ch["emission.R"][lit], 17.0) and np.allclose(ch["B"][lit], 4.0, rtol=1e-5)
    # normals are unit vectors wherever the primary ray hit something
    n = np.stack([ch["normal.X"], ch["normal.Y"], ch["normal.Z"]], -1)
    hit = ch["triangle.Y"] >= 0
    assert np.allclose(np.linalg.norm(n[hit], axis=-1), 1.0, atol=1e-4)
    assert (tmp_path / "cb.png").is_file()


def test_render_every_frame_and_default_framing(tmp_path):
    out = tmp_path / "f.exr"
    _run(["render", str(CORNELL), "-o", str(out), "--resolution", "8x8", "--frames", "3", "--every-frame"])
    for i in range(3):
        assert (tmp_path / f"f.{i:04d}.exr").is_file() and (tmp_path / f"f.{i:04d}.png").is_file()
    # without a camera the default framing must see the whole box: no pixel misses
    assert np.isfinite(read_exr(out)["R"]).all()


def test_render_settings_file_knobs_and_cli_override(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(
        f'[[meshes]]\nfile = "{CORNELL}"\n[camera]\norigin = [0, 1, 6.8]\ntarget = [0, 1, 0]\nfov = 19.5\n'
        '[render]\nresolution = [10, 6]\nframes = 2\nmis = "balance"\nspatial_neighbors = 2\n'
    )
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[[meshes]]\nfile = "{CORNELL}"\n[render]\nmutation_step = 7.0\n')
    res = CliRunner().invoke(cli, ["render", str(bad), "-o", str(tmp_path / "b.exr")])
    assert res.exit_code == 2 and "render.mutation_step" in res.output and str(bad) in res.output
    from clrestir.cli.main import load_scene_and_settings

    _, _, s = load_scene_and_settings(str(scene), {"spatial_neighbors": 5})
    assert s.mis == "balance" and s.spatial_neighbors == 5 and s.resolution == (10, 6) and s.frames == 2
    _run(["render", str(scene), "-o", str(tmp_path / "s.exr")])
    assert read_exr(tmp_path / "s.exr")["R"].shape == (6, 10)


def test_reference_command_writes_mean_and_stderr(tmp_path):
    out = tmp_path / "ref.exr"
    _run(["reference", str(CORNELL), "--spp", "16", "-o", str(out), "--resolution", "8x8", *CAM])
    ch = read_exr(out)
    assert {"R", "G", "B", "stderr.R", "stderr.G", "stderr.B"} <= set(ch)
    assert (ch["stderr.R"] >= 0).all() and ch["R"].max() > 0
