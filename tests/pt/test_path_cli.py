"""`clrestir reference --integrator path`: the EXR holds the path reference's mean and
standard error (the same numbers as the API for the same seed), --indirect-only and
--max-depth reach the kernel, the default integrator is unchanged, and the path-only
options are refused with --integrator direct (one line, exit 2, nothing written)."""

import numpy as np
from click.testing import CliRunner

from clrestir.cli.main import cli
from clrestir.imageio import read_exr
from clrestir.integrators.path import PathReference
from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings

CORNELL = next(s.path for s in shipped_scenes() if s.name == "cornell-box")


def _run(args, code=0):
    res = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert res.exit_code == code, res.output
    return res


def _rgb(ch, prefix=""):
    return np.stack([ch[f"{prefix}{c}"] for c in "RGB"], axis=-1)


def test_path_reference_command_matches_the_api(tmp_path, device):
    out = tmp_path / "p.exr"
    res = _run(["reference", "cornell-box", "--integrator", "path", "--max-depth", "3", "--spp", "8", "--seed", "3",
                "--resolution", "8x8", "-o", str(out)])
    assert "max depth 3" in res.output
    ch = read_exr(out)
    r = PathReference(load_scene(CORNELL), RenderSettings(resolution=(8, 8), max_depth=3), device)
    mean, se = r.reference(8, seed=3)
    np.testing.assert_allclose(_rgb(ch), mean, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(_rgb(ch, "stderr."), se, rtol=1e-5, atol=1e-7)
    # --indirect-only reaches the kernel: the image changes, and depth 2 has nothing left
    ind = tmp_path / "i.exr"
    _run(["reference", "cornell-box", "--integrator", "path", "--max-depth", "2", "--indirect-only", "--spp", "4",
          "--resolution", "8x8", "-o", str(ind)])
    assert np.all(_rgb(read_exr(ind)) == 0)


def test_default_integrator_is_the_di_reference(tmp_path, device):
    out = tmp_path / "d.exr"
    _run(["reference", "cornell-box", "--spp", "8", "--seed", "3", "--resolution", "8x8", "-o", str(out)])
    mean, _ = Renderer(load_scene(CORNELL), RenderSettings(resolution=(8, 8), mutations=0), device).reference(8, seed=3)
    np.testing.assert_array_equal(_rgb(read_exr(out)), mean.astype(np.float32))


def test_path_options_refused_with_direct(tmp_path):
    for extra in (["--max-depth", "3"], ["--indirect-only"], ["--rr-depth", "2"]):
        out = tmp_path / "x.exr"
        res = CliRunner().invoke(cli, ["reference", "cornell-box", "--spp", "4", "-o", str(out), *extra])
        assert res.exit_code == 2, res.output
        assert res.output.strip().splitlines() == [f"clrestir: error: {extra[0]}: only with --integrator path"]
        assert not out.exists()
