"""Running the `clrestir` command line as a user does, for every test that does."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT


def clrestir(*args, cwd=None, timeout=120, env=None):
    """``python -m clrestir.cli.main ARGS`` in a subprocess (captured, text)."""
    return subprocess.run([sys.executable, "-m", "clrestir.cli.main", *args], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env)


def one_line_error(p, *words, code=2):
    """``p`` failed with ``code`` and exactly one stderr line "clrestir: error: ..."
    containing every one of ``words``; returns that line."""
    assert p.returncode == code, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    # exactly one line: no usage block, no "Try --help", no device notes, no compiler output
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("clrestir: error: "), p.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]
