"""The `clrestir` command line on bad values, unwritable outputs and Ctrl-C.

Each case runs ``python -m clrestir.cli.main`` in a subprocess (what a user runs):
errors a user can act on print one line and exit 2 before rendering; Ctrl-C exits 130
without a traceback and leaves no partial output file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT

SCENE = "cornell-box"  # shipped scene name
SMALL = ["--resolution", "8x8", "--frames", "2"]


def clrestir(*args, cwd=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "clrestir.cli.main", *args], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _one_line_error(p, *words):
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    errs = [ln for ln in lines if ln.startswith("clrestir: error:")]
    assert len(errs) == 1, p.stderr
    # nothing else but informational notes (no usage block, no "Try --help" line)
    assert not [ln for ln in lines if ln.startswith(("Usage:", "Try ", "Error:"))], p.stderr
    for w in words:
        assert w in errs[0], (w, errs[0])
    return errs[0]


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


def test_cli_resolution_beyond_device_memory_fails_fast(tmp_path):
    t0 = time.perf_counter()
    p = clrestir("render", SCENE, "-o", str(tmp_path / "a.exr"), "--resolution", "300000x300000", "--frames", "1")
    elapsed = time.perf_counter() - t0
    _one_line_error(p, "300000x300000", "device memory")
    assert _outputs(tmp_path) == []
    assert elapsed < 60, f"took {elapsed:.0f} s: memory is checked after expensive work"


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


def test_cli_ok_writes_both_files(tmp_path):
    """Control for the cases above: the same command with good values succeeds."""
    out = tmp_path / "a.exr"
    p = clrestir("render", SCENE, "-o", str(out), *SMALL, "--seed", "1")
    assert p.returncode == 0, p.stderr
    assert _outputs(tmp_path) == ["a.exr", "a.png"]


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
