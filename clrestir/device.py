"""Choose an OpenCL platform and device, and make a profiling queue.

Default: PoCL's CPU device. ``PYOPENCL_CTX`` (PyOpenCL's own ``platform:device``
syntax) and an explicit ``device`` string (``"0:0"``, or a case-insensitive
substring of the platform or device name) override it. When two PoCL platforms
appear (pip's ``pocl-binary-distribution`` and Debian's ``pocl-opencl-icd``) we take
the one with the newest version string, deterministically, and say so.

Kernel binaries are cached by PoCL in ``POCL_CACHE_DIR``; we point it at a per-user
folder (``$XDG_CACHE_HOME/clrestir/pocl``) before the platform is first queried.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ClrestirError


#: Kernel build logs (clrestir.program appends to it) inside cache_dir().
BUILD_LOG_NAME = "build.log"


def cache_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "clrestir"


def _setup_pocl_cache() -> Path:
    # PoCL reads this when the platform initialises: set it before importing pyopencl
    # touches any platform. A user's own POCL_CACHE_DIR wins.
    path = Path(os.environ.get("POCL_CACHE_DIR") or cache_dir() / "pocl")
    path.mkdir(parents=True, exist_ok=True)
    os.environ["POCL_CACHE_DIR"] = str(path)
    # PyOpenCL's own binary cache does not apply to PoCL and only costs time.
    os.environ.setdefault("PYOPENCL_NO_CACHE", "1")
    return path


POCL_CACHE = _setup_pocl_cache()

import pyopencl as cl  # noqa: E402  (after the cache variables are set)

INSTALL_HINT = (
    'install PoCL\'s CPU device with `pip install "pyopencl[pocl]"` '
    "(or Debian's `apt-get install pocl-opencl-icd`), or a GPU vendor's OpenCL driver"
)


def _version_key(version: str) -> tuple:
    """Numbers in a version string, for ordering ("OpenCL 3.0 PoCL 6.0+debian")."""
    m = re.search(r"PoCL\s+([0-9][0-9.]*)", version, re.I)
    text = m.group(1) if m else version
    return tuple(int(x) for x in re.findall(r"\d+", text))


def is_pocl_platform(platform: cl.Platform) -> bool:
    """Is this OpenCL platform PoCL (pip's wheel or Debian's ICD)?"""
    return "portable computing language" in platform.name.lower() or "pocl" in platform.version.lower()


@dataclass
class Device:
    """A chosen OpenCL device with its context and an in-order profiling queue."""

    platform: cl.Platform
    device: cl.Device
    context: cl.Context
    queue: cl.CommandQueue
    note: str = ""
    _kernels: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return f"{self.platform.name.strip()} / {self.device.name.strip()}"

    @property
    def is_pocl(self) -> bool:
        return is_pocl_platform(self.platform)

    def describe(self) -> str:
        return f"{self.name} ({self.platform.version.strip()}; {self.device.max_compute_units} compute units)"


def _all_devices():
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # pyopencl raises LogicError when no ICD loader finds a platform
        platforms = []
    out = []
    for pi, p in enumerate(platforms):
        try:
            devs = p.get_devices()
        except cl.Error:
            devs = []
        for di, d in enumerate(devs):
            out.append((pi, di, p, d))
    return platforms, out


def _pick(spec: str | None):
    platforms, devs = _all_devices()
    if not devs:
        searched = ", ".join(p.name for p in platforms) or "no OpenCL platform (ICD loader found none)"
        raise ClrestirError(f"no OpenCL device found (searched: {searched}); {INSTALL_HINT}")
    if spec:
        m = re.fullmatch(r"(\d+)(?::(\d+))?", spec.strip())
        if m:
            pi, di = int(m.group(1)), int(m.group(2) or 0)
            for cand in devs:
                if cand[0] == pi and cand[1] == di:
                    return cand, f"device {pi}:{di} as requested"
            raise ClrestirError(f"OpenCL device {spec!r} does not exist; `clrestir info` lists devices")
        s = spec.lower()
        hits = [c for c in devs if s in c[2].name.lower() or s in c[3].name.lower()]
        if not hits:
            raise ClrestirError(f"no OpenCL device matches {spec!r}; `clrestir info` lists devices")
        hits.sort(key=lambda c: _version_key(c[2].version), reverse=True)
        return hits[0], f"first device matching {spec!r}"
    pocl_cpu = [
        c
        for c in devs
        if "portable computing language" in c[2].name.lower() and c[3].type & cl.device_type.CPU
    ]
    if pocl_cpu:
        pocl_cpu.sort(key=lambda c: (_version_key(c[2].version), -c[0]), reverse=True)
        note = ""
        if len({c[0] for c in pocl_cpu}) > 1:
            note = (
                f"{len({c[0] for c in pocl_cpu})} PoCL platforms found; using the newest: "
                f"{pocl_cpu[0][2].version.strip()}"
            )
        return pocl_cpu[0], note
    return devs[0], "PoCL CPU device not found; using the first OpenCL device"


def get_device(spec: str | None = None) -> Device:
    """Open a device. ``spec`` overrides ``PYOPENCL_CTX``, which overrides the default."""
    spec = spec or os.environ.get("PYOPENCL_CTX") or None
    (pi, di, platform, device), note = _pick(spec)
    ctx = cl.Context([device])
    queue = cl.CommandQueue(ctx, properties=cl.command_queue_properties.PROFILING_ENABLE)
    return Device(platform, device, ctx, queue, note)


def info_lines() -> list[str]:
    """Human-readable list of every platform and device, for `clrestir info`."""
    platforms, devs = _all_devices()
    lines = [f"kernel cache (POCL_CACHE_DIR): {POCL_CACHE}",
             f"kernel build log: {cache_dir() / BUILD_LOG_NAME} (printed with --verbose)"]
    if not platforms:
        lines.append(f"no OpenCL platform found; {INSTALL_HINT}")
        return lines
    for pi, p in enumerate(platforms):
        lines.append(f"platform {pi}: {p.name.strip()} | {p.version.strip()} | vendor {p.vendor.strip()}")
        for qi, qd, _, d in devs:
            if qi != pi:
                continue
            lines.append(
                f"  device {pi}:{qd}: {d.name.strip()} | {cl.device_type.to_string(d.type)} | "
                f"{d.version.strip()} | {d.opencl_c_version.strip()} | driver {d.driver_version.strip()} | "
                f"{d.max_compute_units} compute units | {d.global_mem_size // 2**20} MiB global | "
                f"max work-group {d.max_work_group_size}"
            )
    return lines
