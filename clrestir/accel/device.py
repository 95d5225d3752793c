"""Trees on the device: upload a BVH2 or BVH8 and trace buffers of rays through it.

``DeviceBvh`` (binary tree, ``kernels/scene/bvh2.h``) and ``DeviceBvh8`` (the 8-wide
tree the render passes traverse, ``kernels/scene/bvh8.h``) hold read-only node and
triangle buffers. ``trace`` (closest hit) and ``occluded`` (any hit) run either tree's
``passes/trace*_closest.cl`` / ``trace*_occluded.cl`` kernel through one launcher;
both kernels take the rays as the host holds them. The render passes do not use these:
they traverse the BVH8 inside their own kernels. Tests and benchmarks do.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from .. import layout, program
from ..errors import ClrestirError
from .build import Bvh
from .bvh8 import Bvh8, leaf_blocks

#: Work-group size of the trace passes (fixed: PoCL compiles once per local size).
TRACE_LOCAL_SIZE = 64


def triangles(v0, v1, v2, order=None) -> np.ndarray:
    """``layout.TRIANGLE`` array of the triangles, permuted into BVH order if given."""
    v = [np.asarray(x, np.float32).reshape(-1, 3) for x in (v0, v1, v2)]
    if order is not None:
        v = [x[order] for x in v]
    tris = layout.TRIANGLE.zeros(len(v[0]))
    for name, x in zip(("v0", "v1", "v2"), v):
        tris[name] = layout.pack_float4(x)
    return tris


class TraversalError(ClrestirError):
    """A trace reported anomalies (e.g. stack overflow) in the device error buffer."""

    def __init__(self, errors: np.ndarray):
        self.errors = errors
        names = [f"{name}={errors[i]}" for i, name in enumerate(layout.ERRORS) if errors[i]]
        super().__init__("BVH traversal reported errors: " + ", ".join(names))


class _DeviceTree:
    """Read-only node and triangle buffers of one tree, and its two trace kernels
    (``closest_kernel`` / ``occluded_kernel``: file and kernel name), built once per
    set of defines."""

    closest_kernel: tuple
    occluded_kernel: tuple

    def __init__(self, device, nodes: np.ndarray, tris: np.ndarray):
        mf = cl.mem_flags
        self.device = device
        self.tris = tris
        self.nodes_buf = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=nodes)
        self.tris_buf = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=tris)
        self._kernels = {}

    def kernel(self, which, defines=None):
        """The trace kernel ``which`` ("closest" / "occluded"), built once per defines."""
        key = (which, tuple(sorted((defines or {}).items())))
        k = self._kernels.get(key)
        if k is None:
            path, name = self.closest_kernel if which == "closest" else self.occluded_kernel
            k = self._kernels[key] = program.build(self.device, [path], defines or {}).kernel(name)
        return k


class DeviceBvh(_DeviceTree):
    """A BVH2's nodes and its BVH-ordered ``Triangle`` records on a device."""

    closest_kernel = ("passes/trace/trace_closest.cl", "trace_closest")
    occluded_kernel = ("passes/trace/trace_occluded.cl", "trace_occluded")

    def __init__(self, device, bvh: Bvh, v0, v1, v2):
        self.bvh = bvh
        tris = triangles(v0, v1, v2, bvh.order)
        if len(tris) == 0:  # OpenCL has no empty buffers; the root's leaves are empty
            tris = layout.TRIANGLE.zeros(1)
        super().__init__(device, bvh.nodes, tris)


class DeviceBvh8(_DeviceTree):
    """A BVH8's nodes and its ``Triangle4`` leaf blocks on a device."""

    closest_kernel = ("passes/trace/trace8_closest.cl", "trace8_closest")
    occluded_kernel = ("passes/trace/trace8_occluded.cl", "trace8_occluded")

    def __init__(self, device, b8: Bvh8, v0, v1, v2):
        self.bvh8 = b8
        super().__init__(device, b8.nodes, leaf_blocks(b8, v0, v1, v2))


def _launch(device, tree: _DeviceTree, which, origins, dirs, tmax, defines, outs):
    """Run ``tree``'s trace kernel ``which`` on rays as given: float32 (N, 3) origins and
    dirs are used in place (no repacking: the buffers wrap the host arrays) and a scalar
    tmax is passed once (stride 0). Returns (host outputs of dtypes ``outs``, errors)."""
    o = np.ascontiguousarray(np.asarray(origins, np.float32).reshape(-1, 3))
    d = np.ascontiguousarray(np.asarray(dirs, np.float32).reshape(-1, 3))
    if len(o) != len(d):
        raise ValueError("origins and dirs must have the same length")
    n = len(o)
    t = np.asarray(tmax, np.float32)
    stride = 0 if t.size == 1 else 1
    t = np.ascontiguousarray(t.reshape(1) if stride == 0 else np.broadcast_to(t, (n,)))
    mf = cl.mem_flags
    ctx, q = device.context, device.queue
    errors = np.zeros(layout.CONSTANTS["CLR_ERR_COUNT"], np.uint32)
    host_outs = [np.empty(n, dt) for dt in outs]
    if n == 0:
        return host_outs, errors
    k = tree.kernel(which, defines)
    # Outputs and errors wrap the host arrays too, and are read back by mapping them:
    # on a CPU device the kernel writes the arrays themselves and a map copies
    # nothing (random rays at 99 k triangles: 1.1-1.3 ms of copies -> 0.4 ms of
    # maps, of a 40 ms call); a GPU driver copies at the map.
    err_buf = cl.Buffer(ctx, mf.READ_WRITE | mf.USE_HOST_PTR, hostbuf=errors)
    ins = [cl.Buffer(ctx, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=x) for x in (o, d, t)]
    out_bufs = [cl.Buffer(ctx, mf.WRITE_ONLY | mf.USE_HOST_PTR, hostbuf=h) for h in host_outs]
    gsize = (n + TRACE_LOCAL_SIZE - 1) // TRACE_LOCAL_SIZE * TRACE_LOCAL_SIZE
    k(q, (gsize,), (TRACE_LOCAL_SIZE,), tree.nodes_buf, tree.tris_buf, *ins, err_buf, *out_bufs,
      np.uint32(stride), np.uint32(n))
    for h, b in zip(host_outs + [errors], out_bufs + [err_buf]):
        m, _ = cl.enqueue_map_buffer(q, b, cl.map_flags.READ, 0, h.shape, h.dtype)
        if m.__array_interface__["data"][0] != h.__array_interface__["data"][0]:
            h[...] = m  # the driver mapped a copy: take the values from it
        m.base.release(q)
    q.finish()
    return host_outs, errors


def _checked(res, errors, return_errors):
    if return_errors:
        return res, errors
    if errors.any():
        raise TraversalError(errors)
    return res


def trace(device, tree: _DeviceTree, origins, dirs, tmax, *, defines=None, return_errors=False):
    """Closest hits of rays origin + t*dir with t in (0, tmax) (t in units of |dir|)
    through a ``DeviceBvh`` or ``DeviceBvh8``.

    Returns ``(t, triangle, b1, b2)``: float32 t (inf on a miss), int32 triangle in
    BVH order (-1 on a miss; the BVH8 keeps its BVH2's order, so both trees name the
    same triangles), barycentrics of v1 and v2. With ``return_errors`` the device
    error buffer is returned as a second value; otherwise a non-zero count raises
    ``TraversalError``. ``defines`` are extra ``CLR_*`` build defines (tests).
    """
    (t, b1, b2, tri), errors = _launch(device, tree, "closest", origins, dirs, tmax, defines,
                                       [np.float32, np.float32, np.float32, np.int32])
    return _checked((t, tri, b1, b2), errors, return_errors)


def occluded(device, tree: _DeviceTree, origins, dirs, tmax, *, defines=None, return_errors=False):
    """True where the ray hits any triangle with t in (0, tmax). See ``trace``."""
    (occ,), errors = _launch(device, tree, "occluded", origins, dirs, tmax, defines, [np.uint8])
    return _checked(occ.view(bool), errors, return_errors)
