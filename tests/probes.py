"""Host side of the test-only kernels in tests/kernels/: buffer uploads, float4
packing and the launchers that more than one test module uses.

``upload`` is the one way the tests copy a host array to the device; ``f4`` packs
xyz (+ w) rows into the 16-byte float4 the kernels read (``float3`` is 16 bytes in
buffers too, so it packs those as well)."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from clrestir import layout, program
from conftest import TEST_KERNELS

MF = cl.mem_flags
ORACLE_KERNEL = TEST_KERNELS / "oracle_probe.cl"


def upload(device, a, flags=MF.READ_ONLY):
    """A device buffer initialised with a copy of ``a`` (made C-contiguous)."""
    return cl.Buffer(device.context, flags | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))


def f4(a, w=0.0):
    """Rows of ``a`` (..., 3) as float4 with fourth component ``w``."""
    return layout.pack_float4(np.asarray(a, np.float64), w)


def oracle_program(device, ggx):
    """tests/kernels/oracle_probe.cl built for one BSDF kind (GGX or Lambert), every light kind."""
    kind = layout.CONSTANTS["CLR_BSDF_METALLIC_ROUGHNESS" if ggx else "CLR_BSDF_LAMBERT"]
    return program.build(device, [ORACLE_KERNEL], {"CLR_BSDF_KINDS": 1 << kind, "CLR_LIGHT_KINDS": 7})


def probe_target(device, ggx, lights, alias, surf, eye, sel):
    """``probe_target`` of oracle_probe.cl at every surface row, for the light sample
    ``sel`` (light index, u, v): float64 arrays (target_rgb, light_at's pdf),
    (bsdf_pdf_area, light_pdf_solid_angle, target_of, delta) and the light point."""
    prog = oracle_program(device, ggx)
    m = len(surf)
    outs = [np.empty((m, 4), np.float32) for _ in range(3)]
    bufs = [cl.Buffer(device.context, MF.WRITE_ONLY, o.nbytes) for o in outs]
    prog.kernel("probe_target")(device.queue, (m,), None, upload(device, lights), upload(device, alias),
                                upload(device, surf), upload(device, f4(eye)),
                                upload(device, sel.astype(np.float32)), *bufs)
    for o, b in zip(outs, bufs):
        cl.enqueue_copy(device.queue, o, b)
    return [o.astype(np.float64) for o in outs]

