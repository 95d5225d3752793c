"""Build OpenCL programs from ``kernels/`` with compile-time features from the scene.

Sources are assembled on the host: ``#include "x.h"`` lines are resolved against the
kernels folder (each header once), with ``#line`` markers so that the compiler's
messages name the real file and line. The generated ``clr_layout.h`` (from
``clrestir.layout``) is included the same way. Assembling ourselves makes the text
that PoCL hashes for its binary cache contain every header, so an edited header can
never hit a stale cache entry, and it needs no ``-I`` support from a GPU driver.

Features are ``-D CLR_<NAME>=<value>`` options; every program is built with
``-cl-std=CL1.2`` and never with fast-math options (they delete NaN/Inf guards).

Build output is quiet: the compiler's log (warnings included) is appended to
``build.log`` in the cache folder (``$XDG_CACHE_HOME/clrestir``) and printed to stderr
only with ``CLRESTIR_VERBOSE=1`` (the CLI's ``--verbose``). A failed build raises
KernelBuildError naming the first error's file:line; its ``log`` holds all of it.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import time
import warnings
from importlib import resources
from pathlib import Path

import pyopencl as cl

from . import layout
from .errors import KernelBuildError

KERNEL_DIR = Path(str(resources.files("clrestir.kernels")))
LAYOUT_NAME = "clr_layout.h"

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
#: Options that let the compiler drop isnan/isinf checks, signed zeros or rounding
#: (the device error buffer counts NaN/Inf, and the estimators' tests compare bits):
#: the set pyopencl.characterize.get_fast_inaccurate_build_options offers, and more.
_FORBIDDEN = ("-cl-fast-relaxed-math", "-cl-finite-math-only", "-cl-unsafe-math-optimizations",
              "-cl-mad-enable", "-cl-no-signed-zeros")


def _resolve(name: str, including: Path | None, search: list[Path]) -> Path:
    cands = []
    if including is not None:
        cands.append(including.parent / name)
    cands += [d / name for d in search]
    for c in cands:
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(f"{including or '<program>'}: cannot find #include \"{name}\"")


def assemble(files: list[Path], search: list[Path] | None = None) -> str:
    """Concatenate ``files`` with their includes resolved once each, with #line markers."""
    search = [KERNEL_DIR] + list(search or [])
    seen: set[str] = set()
    out: list[str] = []

    def emit(path: Path):
        key = str(path)
        if key in seen:
            return
        seen.add(key)
        text = path.read_text()
        out.append(f'#line 1 "{path}"')
        for lineno, line in enumerate(text.splitlines(), start=1):
            m = _INCLUDE.match(line)
            if m and m.group(1) == LAYOUT_NAME:
                if LAYOUT_NAME not in seen:
                    seen.add(LAYOUT_NAME)
                    out.append(f'#line 1 "{LAYOUT_NAME}"')
                    out.append(layout.c_header())
                out.append(f'#line {lineno + 1} "{path}"')
            elif m:
                emit(_resolve(m.group(1), path, search))
                out.append(f'#line {lineno + 1} "{path}"')
            else:
                out.append(line)

    for f in files:
        emit(Path(f).resolve() if Path(f).is_absolute() else _resolve(str(f), None, search))
    return "\n".join(out) + "\n"


def options_for(defines: dict | None) -> list[str]:
    # kernel argument info: clrestir.passes checks every pass's declared arguments against it
    opts = ["-cl-std=CL1.2", "-cl-kernel-arg-info"]
    for k, v in sorted((defines or {}).items()):
        if not re.fullmatch(r"CLR_[A-Z0-9_]+", k):
            raise ValueError(f"feature define {k!r} must be named CLR_*")
        opts.append(f"-D{k}={int(v) if isinstance(v, bool) else v}")
    for o in opts:
        if any(f in o for f in _FORBIDDEN):
            raise ValueError(f"forbidden build option {o}")
    return opts


class Program:
    """A built program; ``kernel(name)`` returns one cached kernel object per name."""

    def __init__(self, context: cl.Context, source: str, options: list[str], label: str):
        self.source = source
        self.options = options
        self.label = label
        prog = cl.Program(context, source)
        failed = None
        with _stderr_to_text() as printed, warnings.catch_warnings():
            # pyopencl turns a non-empty log into a CompilerWarning: the log is recorded below
            warnings.simplefilter("ignore", cl.CompilerWarning)
            try:
                prog.build(options=options)
            except cl.RuntimeError as err:
                failed = err
        log = "\n".join(x for x in (_build_log(prog, context), printed[0].strip()) if x)
        log_path = _record_log(label, options, log, failed is not None)
        if failed is not None:
            raise KernelBuildError(f"OpenCL build of {label} failed ({' '.join(options)})", log or str(failed),
                                   log_path) from None
        self.program = prog
        self._kernels: dict[str, cl.Kernel] = {}

    def kernel(self, name: str) -> cl.Kernel:
        k = self._kernels.get(name)
        if k is None:
            k = self._kernels[name] = getattr(self.program, name)
        return k


def _build_log(prog: cl.Program, context: cl.Context) -> str:
    logs = []
    for dev in context.devices:
        try:
            logs.append(prog.get_build_info(dev, cl.program_build_info.LOG))
        except cl.Error:
            pass
    return "\n".join(x.strip() for x in logs if x and x.strip())


def verbose() -> bool:
    """``CLRESTIR_VERBOSE`` set to anything but "" or "0" (the CLI's ``--verbose``)."""
    return os.environ.get("CLRESTIR_VERBOSE", "") not in ("", "0")


def build_log_path() -> Path:
    from .device import BUILD_LOG_NAME, cache_dir

    return cache_dir() / BUILD_LOG_NAME


BUILD_LOG_MAX_BYTES = 4 << 20  # then build.log becomes build.log.1 (one old copy kept)


@contextlib.contextmanager
def _stderr_to_text():
    """Send file descriptor 2 to a temporary file while the OpenCL compiler runs;
    yields a list that holds the text afterwards. Why: PoCL's clang prints its
    diagnostics ("9 warnings generated.") straight to the process's stderr, past
    Python's ``sys.stderr``."""
    out = [""]
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no fd 2 (embedded interpreters): nothing to capture
        yield out
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out[0] = tmp.read().decode(errors="replace")


def _record_log(label: str, options: list[str], log: str, failed: bool) -> Path | None:
    """Append a non-empty build log to build.log (and stderr when verbose); returns
    the file's path, or None when nothing was written."""
    if not log.strip():
        return None
    head = f"== {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {'FAILED' if failed else 'built'} {label} ({' '.join(options)})"
    if verbose():
        print(f"{head}\n{log.strip()}", file=sys.stderr, flush=True)
    path = build_log_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_file() and path.stat().st_size > BUILD_LOG_MAX_BYTES:
            path.replace(path.with_name(path.name + ".1"))
        with open(path, "a", encoding="utf-8") as f:
            f.write(f"{head}\n{log.strip()}\n")
    except OSError:
        return None  # an unwritable cache folder must not fail a build
    return path


_CACHE: dict[tuple, Program] = {}


def build(device, files: list, defines: dict | None = None, search: list[Path] | None = None) -> Program:
    """Build (or fetch from the in-process cache) a program of ``files`` for ``device``.

    ``files`` are paths relative to ``kernels/`` (e.g. ``"passes/gbuffer.cl"``) or
    absolute paths (test kernels). ``defines`` maps ``CLR_*`` feature names to values.
    """
    source = assemble([Path(f) for f in files], search)
    options = options_for(defines)
    ctx = device.context if hasattr(device, "context") else device
    key = (id(ctx), source, tuple(options))
    prog = _CACHE.get(key)
    if prog is None:
        label = ", ".join(str(f) for f in files)
        prog = _CACHE[key] = Program(ctx, source, options, label)
    return prog
