"""The `clrestir` command line on bad values, unwritable outputs, unexpected
errors and Ctrl-C.

Each case runs ``python -m clrestir.cli.main`` in a subprocess (what a user runs):
errors a user can act on print exactly one line on stderr and exit 2 before
rendering; an unexpected exception (OpenCL's included) prints one line and exits 1,
with the traceback only under ``--debug``; success prints only the "wrote" line;
Ctrl-C exits 130 without a traceback and leaves no partial output file.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli_tools import clrestir
from cli_tools import one_line_error as _one_line_error
from conftest import ROOT

SCENE = "cornell-box"  # shipped scene name
SMALL = ["--resolution", "8x8", "--frames", "2"]


def _outputs(folder: Path):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("args,words", [
    (["--frames", "-1"], ["frames", ">= 1"]),
    (["--mutations", "-3"], ["mutations"]),
    (["--spatial-neighbors", "-2"], ["spatial-neighbors"]),
    (["--initial-light-candidates", "-1"], ["initial-light-candidates"]),
    (["--seed", "-5"], ["seed"]),
    (["--temporal-cap", "-1"], ["temporal-cap"]),
    (["--resolution", "0x8"], ["resolution"]),
    (["--resolution", "axb"], ["resolution"]),
    (["--mis", "foo"], ["--mis", "foo", "pairwise"]),
    (["--no-such-option"], ["--no-such-option"]),
])
def test_cli_bad_value_one_line_exit_2_no_output(tmp_path, args, words):
    out = tmp_path / "img.exr"
    small = SMALL if "--resolution" not in args else ["--frames", "2"]
    p = clrestir("render", SCENE, "-o", str(out), *small, *args)
    _one_line_error(p, *words)
    assert _outputs(tmp_path) == []


def test_cli_unknown_mis_mode(tmp_path):
    p = clrestir("render", SCENE, "-o", str(tmp_path / "a.exr"), *SMALL, "--mis", "bogus")
    _one_line_error(p, "--mis", "bogus")
    assert _outputs(tmp_path) == []


def _kernel_cache_files(cache):
    """Built programs in a PoCL kernel cache (program.bc per program; PoCL leaves a
    tempfile_* probe in the folder at start-up, which is not a build)."""
    return list((cache / "clrestir" / "pocl").rglob("program.bc"))


def test_cli_resolution_beyond_device_memory_fails_fast(tmp_path):
    """Device memory is checked before any expensive work: with an empty kernel cache,
    the refused render leaves it empty (no kernel was built). Control: a render that
    succeeds with another empty cache fills it, so the probe sees builds."""
    env = {k: v for k, v in os.environ.items() if k != "POCL_CACHE_DIR"}
    out = tmp_path / "out"
    out.mkdir()
    p = clrestir("render", SCENE, "-o", str(out / "a.exr"), "--resolution", "300000x300000", "--frames", "1",
                 env={**env, "XDG_CACHE_HOME": str(tmp_path / "cold")})
    _one_line_error(p, "300000x300000", "device memory")
    assert _outputs(out) == []
    assert _kernel_cache_files(tmp_path / "cold") == [], "kernels were built before the memory check"
    ok = clrestir("render", SCENE, "-o", str(out / "b.exr"), *SMALL, env={**env, "XDG_CACHE_HOME": str(tmp_path / "warm")})
    assert ok.returncode == 0, ok.stderr
    assert _kernel_cache_files(tmp_path / "warm")


@pytest.mark.parametrize("where", ["missing-folder", "parent-is-file", "bad-suffix"])
def test_cli_unwritable_output(tmp_path, where):
    if where == "missing-folder":
        out = tmp_path / "no" / "such" / "dir" / "a.exr"
    elif where == "parent-is-file":
        (tmp_path / "file").write_text("x")
        out = tmp_path / "file" / "a.exr"
    else:
        out = tmp_path / "a.tiff"
    p = clrestir("render", SCENE, "-o", str(out), *SMALL)
    _one_line_error(p, str(out.parent) if where != "bad-suffix" else "a.tiff")
    assert not out.exists() and not out.with_suffix(".png").exists()
    leftovers = [n for n in _outputs(tmp_path) if n != "file"]
    assert leftovers == [], leftovers


def _proc_is_read_only():
    try:
        fd, name = __import__("tempfile").mkstemp(dir="/proc")
    except OSError:
        return True
    os.close(fd)
    os.unlink(name)
    return False


@pytest.mark.parametrize("where", ["output-is-folder", "png-is-folder", "output-is-fifo", "proc"])
def test_cli_output_location_checked_before_any_work(tmp_path, where):
    """A location that cannot take the output fails in one line before rendering:
    20000 frames would take minutes, the check must answer in seconds."""
    out = tmp_path / "a.exr"
    if where == "output-is-folder":
        out.mkdir()
        expect = "is a folder"
    elif where == "png-is-folder":
        (tmp_path / "a.png").mkdir()
        expect = "is a folder"
    elif where == "output-is-fifo":
        os.mkfifo(out)
        expect = "not a regular file"
    else:
        if not Path("/proc").is_dir() or not _proc_is_read_only():
            pytest.skip("needs Linux's /proc (a folder that refuses new files, even to root)")
        out = Path("/proc/clrestir-test.exr")
        expect = "cannot create files in /proc"
    before = _outputs(tmp_path)
    cold = tmp_path.with_name(tmp_path.name + "-cache")  # beside tmp_path: its listing is compared
    env = {**{k: v for k, v in os.environ.items() if k != "POCL_CACHE_DIR"}, "XDG_CACHE_HOME": str(cold)}
    p = clrestir("render", SCENE, "-o", str(out), "--resolution", "8x8", "--frames", "20000", env=env)
    _one_line_error(p, str(out.with_suffix(".png") if where == "png-is-folder" else out), expect)
    # checked before any work: not a kernel was built (the control that a build shows
    # in the cache is in test_cli_resolution_beyond_device_memory_fails_fast)
    assert _kernel_cache_files(cold) == [], "the output was checked after rendering started"
    assert _outputs(tmp_path) == before


@pytest.mark.parametrize("command", [["reference", "--spp", "100000"], ["sweep", "--grid", "mis=constant,pairwise"],
                                     ["covariance", "--seeds", "2"]])
def test_cli_other_commands_check_output_first(tmp_path, command):
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / ("r.exr" if command[0] == "reference" else "dir")
    p = clrestir(command[0], SCENE, *command[1:], "-o", str(out), "--resolution", "8x8")
    _one_line_error(p, str(out), "is not a folder")
    assert _outputs(tmp_path) == ["file"]


_OPENCL_FAILS = """
import sys
import pyopencl as cl
from clrestir import pipeline

def fail(*a, **k):
    raise cl.RuntimeError("clEnqueueNDRangeKernel failed: OUT_OF_RESOURCES")

pipeline.Renderer.render = fail
from clrestir.cli.main import main
sys.argv = ["clrestir", *sys.argv[1:]]
main()
"""


def test_cli_unexpected_opencl_error_is_one_line_traceback_with_debug(tmp_path):
    out = tmp_path / "a.exr"
    run = [sys.executable, "-c", _OPENCL_FAILS]
    p = subprocess.run([*run, "render", SCENE, "-o", str(out), *SMALL], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    line = _one_line_error(p, "render", "OpenCL error", "OUT_OF_RESOURCES", "--debug", code=1)
    assert "clEnqueueNDRangeKernel" in line
    assert _outputs(tmp_path) == []
    p = subprocess.run([*run, "--debug", "render", SCENE, "-o", str(out), *SMALL], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode != 0 and "Traceback" in p.stderr and "OUT_OF_RESOURCES" in p.stderr
    assert _outputs(tmp_path) == []


def test_cli_ok_writes_both_files_and_prints_one_line(tmp_path):
    """Control for the cases above: the same command with good values succeeds, and
    prints only the "wrote" line, even when every kernel is built cold (an empty
    cache folder): compiler warnings go to build.log there, shown with --verbose."""
    out = tmp_path / "a.exr"
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"), POCL_CACHE_DIR="")
    env.pop("POCL_CACHE_DIR")
    env.pop("CLRESTIR_VERBOSE", None)
    p = clrestir("render", SCENE, "-o", str(out), *SMALL, "--seed", "1", env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    assert re.fullmatch(rf"wrote {re.escape(str(out))} and {re.escape(str(out.with_suffix('.png')))} "
                        r"\(8x8, 2 frames, last frame \d+ ms\)\n", p.stderr), p.stderr
    assert p.stdout == ""
    assert _outputs(tmp_path) == ["a.exr", "a.png", "cache"]
    log = tmp_path / "cache" / "clrestir" / "build.log"
    p = clrestir("--verbose", "render", SCENE, "-o", str(out), *SMALL, "--seed", "1", env=env)
    assert p.returncode == 0, p.stderr
    assert any(ln.startswith("device: ") for ln in p.stderr.splitlines()), p.stderr
    if log.is_file():  # the compiler said something: --verbose shows it too
        assert "== " in log.read_text() and "== " in p.stderr


def test_cli_reference_at_frame_hits(tmp_path, device):
    """`clrestir reference --at-frame-hits --frame F --seed S` is the host API's
    reference at frame F's primary hits of a render with seed S (the seed rotates the
    sub-pixel offsets); the same call with the render seed 0 is a different image (so
    the comparison can fail). The path integrator refuses the option in one line."""
    from clrestir.imageio import read_exr
    from clrestir.pipeline import Renderer
    from clrestir.scene import load_scene
    from clrestir.scene.catalog import shipped_scenes
    from clrestir.settings import RenderSettings

    out = tmp_path / "hits.exr"
    p = clrestir("reference", SCENE, "--spp", "16", "--resolution", "16x16", "--frame", "2", "--seed", "3",
                 "--at-frame-hits", "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert "at frame 2's primary hits" in p.stderr
    ch = read_exr(out)
    cli_mean = np.stack([ch["R"], ch["G"], ch["B"]], -1).astype(np.float64)
    path = next(s.path for s in shipped_scenes() if s.name == SCENE)
    api = {}
    for render_seed in (3, 0):
        r = Renderer(load_scene(path), RenderSettings(resolution=(16, 16), mutations=0, seed=render_seed), device)
        api[render_seed], _ = r.reference(16, seed=3, frame=2, at_frame_hits=True)
    scale = cli_mean.max()
    assert np.abs(cli_mean - api[3]).max() <= 1e-4 * scale
    assert np.abs(cli_mean - api[0]).max() > 1e-2 * scale
    _one_line_error(clrestir("reference", SCENE, "--integrator", "path", "--at-frame-hits", "--spp", "2",
                             "--resolution", "8x8", "-o", str(tmp_path / "p.exr")),
                    "--at-frame-hits", "direct")
    assert not (tmp_path / "p.exr").exists()


def test_cli_ctrl_c_exit_130_no_partial_output(tmp_path):
    out = tmp_path / "a.exr"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "clrestir.cli.main", "render", SCENE, "-o", str(out),
                             "--resolution", "48x48", "--frames", "100000", "--every-frame"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        # wait until frames are being written (the render loop is running)
        deadline = time.time() + 120
        while time.time() < deadline and not any(n.startswith("a.0002") for n in os.listdir(tmp_path)):
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert "interrupted" in err
    names = _outputs(tmp_path)
    assert "a.exr" not in names and "a.png" not in names, names
    # per-frame files are complete or absent: no temporary (".a.*") files left behind
    assert not [n for n in names if n.startswith(".")], names
