"""Optional third-party native libraries (Mitsuba 3, Intel OIDN, Embree), probed once.

Why a subprocess: these libraries load or JIT-compile CPU- and system-specific native
code at first use, and a failure there is often not a Python exception but a dead
process. Mitsuba's ``llvm_*`` variants, for example, JIT-compile through whatever
libLLVM drjit finds; Debian 12's libLLVM 15 aborts (SIGABRT) in instruction
selection, libLLVM 14 is refused, libLLVM 19 works. So each library is first used by
a child Python that runs a tiny render / denoise / trace; the parent imports the
library only after the child succeeded, and a crash or a missing library becomes an
:class:`Unavailable` error whose message names the fix. Results are cached per
process (one child per library and variant).

The child inherits the environment, so ``DRJIT_LIBLLVM_PATH`` (which libLLVM drjit
loads) is honoured by the probe exactly as by the parent afterwards.
"""

from __future__ import annotations

import functools
import importlib
import os
import signal
import subprocess
import sys
from dataclasses import dataclass

from .errors import ClrestirError

#: Mitsuba variants in order of preference: the vectorised LLVM JIT, then the
#: scalar C++ variant (slower, no JIT, works wherever mitsuba imports).
MITSUBA_VARIANTS = ("llvm_ad_rgb", "scalar_rgb")

#: Seconds a probe may take (a cold LLVM JIT of the tiny scene takes ~1 s; the
#: machine may be busy).
PROBE_TIMEOUT_S = 180.0

LLVM_FIX = "apt-get install libllvm19, or set DRJIT_LIBLLVM_PATH to a libLLVM >= 16"


class Unavailable(ClrestirError):
    """An optional library cannot be used here; the message names the fix."""


@dataclass(frozen=True)
class Probe:
    """Outcome of one probe: ``ok``, or why not (``reason``, one line naming the fix)."""

    name: str
    ok: bool
    reason: str = ""


# Each child prints "probe-ok" as its last line on success. Anything else (an
# exception's last line, a signal) is turned into a reason by _reason().
_MITSUBA_CHILD = r"""
import sys
import mitsuba as mi
mi.set_variant(sys.argv[1])
# which libLLVM drjit loaded (Linux): named in the reason if the JIT crashes below
try:
    libs = sorted({l.split()[-1] for l in open("/proc/self/maps") if "libLLVM" in l})
    print("libllvm=" + ",".join(libs), flush=True)
except OSError:
    pass
sc = mi.load_dict({
    "type": "scene", "integrator": {"type": "direct"},
    "sensor": {"type": "perspective",
               "film": {"type": "hdrfilm", "width": 4, "height": 4, "rfilter": {"type": "box"}},
               "sampler": {"type": "independent", "sample_count": 2}},
    "light": {"type": "constant"},
    "ball": {"type": "sphere", "center": [0, 0, 5], "bsdf": {"type": "diffuse"}},
})
import numpy as np
img = np.array(mi.render(sc, spp=2))
assert img.shape[:2] == (4, 4) and np.isfinite(img).all() and img.mean() > 0, img
print("probe-ok", flush=True)
"""

_OIDN_CHILD = r"""
import numpy as np
import pyoidn
img = np.random.default_rng(0).random((16, 16, 3), dtype=np.float32)
out = np.asarray(pyoidn.denoise(img, hdr=True, quality="high"))
assert out.shape == img.shape and np.isfinite(out).all(), out.shape
print("probe-ok", flush=True)
"""

_EMBREE_CHILD = r"""
import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
s = rtcore_scene.EmbreeScene()
TriangleMesh(s, np.array([[[0, 0, 1], [1, 0, 1], [0, 1, 1]]], np.float32))
hit = s.run(np.array([[0.1, 0.1, 0], [2, 2, 0]], np.float32), np.array([[0, 0, 1], [0, 0, 1]], np.float32))
assert list(hit) == [0, -1], hit
print("probe-ok", flush=True)
"""


def _signal_name(rc: int) -> str:
    try:
        return signal.Signals(-rc).name
    except ValueError:
        return f"signal {-rc}"


def _run_child(code: str, *args: str) -> tuple[int | None, str, str]:
    """Run ``code`` in a fresh interpreter; (returncode or None on timeout, stdout, stderr)."""
    try:
        p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                           timeout=PROBE_TIMEOUT_S, env=os.environ.copy(), stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return None, "", ""
    return p.returncode, p.stdout, p.stderr


def _last_error_line(stderr: str) -> str:
    lines = [line.strip() for line in stderr.strip().splitlines() if line.strip()]
    for line in reversed(lines):  # the exception line of a traceback, else the last line
        if line.split(":")[0].endswith(("Error", "Exception")):
            return line
    return lines[-1] if lines else "no output"


def _reason(what: str, rc, out: str, err: str, package: str, fix: str = "") -> str:
    """One line: what failed, how, and the fix."""
    if rc is None:
        return f"{what}: the probe did not finish in {PROBE_TIMEOUT_S:.0f} s"
    if f"No module named '{package}'" in err:
        return f"{what}: {package} is not installed (pip install {package})"
    how = (f"crashed ({_signal_name(rc)})" if rc < 0 else f"failed ({_last_error_line(err)[:200]})")
    return f"{what} {how}" + (f": {fix}" if fix else "")


@functools.cache
def probe_mitsuba_variant(variant: str) -> Probe:
    """Render a 4x4 image with Mitsuba ``variant`` in a child process."""
    rc, out, err = _run_child(_MITSUBA_CHILD, variant)
    if rc == 0 and out.strip().endswith("probe-ok"):
        return Probe(variant, True)
    if variant.startswith("llvm"):
        libs = [line[len("libllvm="):] for line in out.splitlines() if line.startswith("libllvm=")]
        if rc is not None and rc < 0:
            # the JIT itself died: name the library it used
            where = f" JIT-compiling with {libs[0]}" if libs and libs[0] else ""
            return Probe(variant, False, f"Mitsuba {variant} crashed ({_signal_name(rc)}){where}: {LLVM_FIX}")
        if "LLVM" in err:
            return Probe(variant, False, f"Mitsuba {variant}: drjit found no usable libLLVM: {LLVM_FIX}")
        fix = LLVM_FIX
    else:
        fix = "reinstall mitsuba (pip install --force-reinstall mitsuba drjit)"
    return Probe(variant, False, _reason(f"Mitsuba {variant}", rc, out, err, "mitsuba", fix))


def mitsuba_variant(variants=MITSUBA_VARIANTS) -> tuple[str, str]:
    """The first variant of ``variants`` that works here, and a note on the ones
    skipped before it ("" when the first works). Raises :class:`Unavailable`
    naming every failure and its fix."""
    reasons = []
    for v in variants:
        p = probe_mitsuba_variant(v)
        if p.ok:
            return v, "; ".join(reasons)
        reasons.append(p.reason)
        if "is not installed" in p.reason:
            break  # no other variant can work
    raise Unavailable("; ".join(reasons))


def import_mitsuba(variants=MITSUBA_VARIANTS):
    """``mitsuba`` with the first working variant of ``variants`` set."""
    v, _ = mitsuba_variant(variants)
    import mitsuba as mi

    mi.set_variant(v)
    return mi


def _probe_child(name: str, child: str, what: str, package: str, fix: str) -> Probe:
    """Run probe script ``child``; the Probe of ``name``, with ``_reason``'s one line
    (``what`` failed, ``fix``) unless it printed probe-ok."""
    rc, out, err = _run_child(child)
    if rc == 0 and out.strip().endswith("probe-ok"):
        return Probe(name, True)
    return Probe(name, False, _reason(what, rc, out, err, package, fix))


def _import_probed(probe, module: str):
    """``module`` once ``probe()`` (a child process) found it working, else Unavailable."""
    p = probe()
    if not p.ok:
        raise Unavailable(p.reason)
    return importlib.import_module(module)


@functools.cache
def probe_oidn() -> Probe:
    """Denoise a 16x16 image with pyoidn (Intel Open Image Denoise) in a child process."""
    return _probe_child("oidn", _OIDN_CHILD, "OIDN (pyoidn)", "pyoidn",
                        "reinstall pyoidn (pip install --force-reinstall pyoidn); "
                        "OIDN needs an x86-64 CPU with SSE4.1 or an ARM64 CPU")


def import_oidn():
    """``pyoidn`` once a child process denoised an image with it."""
    return _import_probed(probe_oidn, "pyoidn")


@functools.cache
def probe_embree() -> Probe:
    """Trace two rays with Embree (embreex) in a child process."""
    return _probe_child("embree", _EMBREE_CHILD, "Embree (embreex)", "embreex",
                        "reinstall embreex (pip install --force-reinstall embreex)")


def import_embree():
    """``embreex`` once a child process traced rays with it."""
    return _import_probed(probe_embree, "embreex")
