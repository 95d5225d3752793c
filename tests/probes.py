"""Host side of the device tests: buffer uploads, float4 packing, the launchers of
the test-only kernels in tests/kernels/ that more than one module uses (the oracle
probe, the BSDF probe ``Bsdf``) and ``DeclaredPass``, which launches a production
pass kernel through its declaration in clrestir/passes.py.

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


def bvh_order(scene):
    """Scene triangle index of each BVH-order triangle (what Surface.triangle counts)."""
    from clrestir.accel import build_bvh

    tri = scene.positions[scene.indices].astype(np.float32)
    return build_bvh(tri[:, 0], tri[:, 1], tri[:, 2]).order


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


# --------------------------------------------------------------------------------------
# tests/kernels/sampling_bsdf.cl: bsdf_sample and bsdf_eval_cos/bsdf_pdf of one build
BSDF_KERNEL = str(TEST_KERNELS / "sampling_bsdf.cl")
BSDF_SAMPLES = 200_000  # uniforms per Bsdf: every sample() call draws this many directions
Z = (0.0, 0.0, 1.0)  # the shading normal of every BSDF probe
LAMBERT = layout.CONSTANTS["CLR_BSDF_LAMBERT"]
METALLIC_ROUGHNESS = layout.CONSTANTS["CLR_BSDF_METALLIC_ROUGHNESS"]


def wo_at(theta_deg):
    """The outgoing direction at polar angle theta (degrees) from Z, in the xz plane."""
    t = np.radians(theta_deg)
    return (np.sin(t), 0.0, np.cos(t))


class Bsdf:
    """Runs the test kernels of one build with cached buffers: ``ggx`` False compiles
    Lambert only, True the metallic-roughness model only, ``kinds`` (a CLR_BSDF_KINDS
    mask) overrides both. ``kind`` is the material's CLR_BSDF_* (the build's own kind
    by default; it matters only in a build with both)."""

    def __init__(self, device, ggx, kinds=None, kind=None):
        self.d = device
        if kinds is None:
            kinds = 1 << (METALLIC_ROUGHNESS if ggx else LAMBERT)
        self.kind = np.uint32((METALLIC_ROUGHNESS if ggx else LAMBERT) if kind is None else kind)
        self.prog = program.build(device, [BSDF_KERNEL], {"CLR_BSDF_KINDS": kinds})
        self.k_sample = self.prog.kernel("test_bsdf_sample")
        self.k_eval = self.prog.kernel("test_bsdf_eval")
        rng = np.random.default_rng(31 + ggx)
        self.u = np.zeros((BSDF_SAMPLES, 4), np.float32)
        self.u[:, :3] = rng.random((BSDF_SAMPLES, 3), dtype=np.float32)
        self.u_buf = upload(device, self.u)
        self.out_dir = cl.Buffer(device.context, MF.WRITE_ONLY, BSDF_SAMPLES * 16)
        self.out_pdf = cl.Buffer(device.context, MF.WRITE_ONLY, BSDF_SAMPLES * 4)

    def _args(self, params, rough, n, wo):
        return (np.array(params, np.float32), np.float32(rough), self.kind,
                np.array([*n, 0], np.float32), np.array([*wo, 0], np.float32))

    def sample(self, params, rough, n, wo):
        """(wi with sampled pdf in w, bsdf_pdf(wi)) for the module's BSDF_SAMPLES uniforms."""
        self.k_sample(self.d.queue, (BSDF_SAMPLES,), None, self.u_buf, *self._args(params, rough, n, wo), self.out_dir, self.out_pdf)
        d, p = np.empty((BSDF_SAMPLES, 4), np.float32), np.empty(BSDF_SAMPLES, np.float32)
        cl.enqueue_copy(self.d.queue, d, self.out_dir)
        cl.enqueue_copy(self.d.queue, p, self.out_pdf)
        return d, p

    def eval(self, params, rough, n, wo, wi):
        """(bsdf_eval_cos rgb, bsdf_pdf) for directions wi (M, 3)."""
        wi4 = np.zeros((len(wi), 4), np.float32)
        wi4[:, :3] = wi
        ib = upload(self.d, wi4)
        ob = cl.Buffer(self.d.context, MF.WRITE_ONLY, wi4.nbytes)
        self.k_eval(self.d.queue, (len(wi),), None, ib, *self._args(params, rough, n, wo), ob)
        out = np.empty_like(wi4)
        cl.enqueue_copy(self.d.queue, out, ob)
        return out[:, :3].astype(np.float64), out[:, 3].astype(np.float64)

    def albedo(self, params, rough, theta):
        """Importance-sampled estimate of the directional albedo int f_r cos dw (mean, stderr)
        per RGB channel at wo_at(theta) about Z; failed samples contribute 0."""
        wo = wo_at(theta)
        d, _ = self.sample(params, rough, Z, wo)
        ok = d[:, 3] > 0
        f, _ = self.eval(params, rough, Z, wo, d[ok, :3])
        w = np.zeros((BSDF_SAMPLES, 3))
        w[ok] = f / d[ok, 3:4].astype(np.float64)
        return w.mean(axis=0), w.std(axis=0, ddof=1) / np.sqrt(BSDF_SAMPLES)


class DeclaredPass:
    """One production pass kernel (a ``clrestir.passes.Pass``) built on its own and
    launched as the renderer launches it: the declaration is checked against the
    kernel's argument names when it is built, and a launch binds buffers by name."""

    def __init__(self, device, p, features):
        self.device, self.p = device, p
        self.kernel = program.build(device, [p.file], features).kernel(p.kernel)
        self.names = p.signature(self.kernel)

    def __call__(self, global_size, local_size, **buffers):
        args = self.p.arguments(self.names, buffers)
        return self.kernel(self.device.queue, (global_size,), (local_size,), *args)
