"""ReSTIR PT (``ReSTIRPT``, ``integrator = "pt"``): path reuse with the hybrid shift,
launched over the scene, program, parameter structs and G-buffers of a
``clrestir.pipeline.Renderer``, like ReSTIR DI (``integrators/di.py``).
``PathRenderer`` is a Renderer that runs it (for code that wants the PT knobs below).

Pass order per frame (kernels/passes/pt/; docs/restir-pt.md):

    gbuffer -> pt_initial -> pt_temporal (if temporal, from frame 1) -> pt_mutate (if
    mutations > 0) -> pt_spatial (if spatial_neighbors > 0) -> pt_shade

With ``mutation_placement`` on-read (or on-read-all) there is no pt_mutate pass: spatial
reuse runs as ``pt_spatial_mutate``, where every receiver mutates its own copy of each
path it borrows, in the neighbour's domain, before shifting it (and, on-read-all, its
own canonical path too): kernels/restir/pt/reuse.h, "On-read mutation". Without spatial
reuse nothing is borrowed, so nothing is mutated.

Reservoir ring: ``work`` holds the initial paths and is updated in place by temporal
reuse; spatial reuse reads it at neighbours and writes this frame's ``final`` buffer
(without spatial reuse ``work`` is copied there), which the next frame's temporal reuse
reads while this frame writes the other one. G-buffers alternate the same way.

Each frame's estimate is unbiased for the pixel's radiance carried by paths of
``max_depth`` vertices or fewer after the camera (Mitsuba's convention), without
lengths 1 and 2 when ``indirect_only``: from initial samples alone it is a path tracer
with NEE and MIS (kernels/restir/pt/path.h); temporal reuse (generalised balance
heuristic) and spatial reuse (pairwise MIS) keep it unbiased (kernels/restir/pt/reuse.h),
and so do the mutations, in either placement (kernels/restir/pt/mutation.h, reuse.h).
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from .. import layout, passes
from . import pt_mutation
from ..errors import ClrestirError
from ..integrator import FrameResult
from ..settings import RenderSettings

MF = cl.mem_flags

#: Reconnection conditions of the hybrid shift (kernels/restir/pt/path.h): both ends of
#: the edge rough (Lambert, or perceptual roughness above RC_ROUGHNESS) and at least
#: RC_MIN_DISTANCE scene units apart: the values of the reference implementation.
RC_ROUGHNESS = 0.2
RC_MIN_DISTANCE = 0.1
PT_PASSES = passes.PT_PASSES


def pt_frame_bytes(settings: RenderSettings) -> int:
    """Device bytes of the per-pixel buffers: 2 G-buffers, 3 path reservoirs, the image."""
    w, h = settings.resolution
    return w * h * (2 * layout.SURFACE.dtype.itemsize + 3 * layout.PATH_RESERVOIR.dtype.itemsize + 16)


class ReSTIRPT:
    """The ReSTIR PT frame sequence on ``host`` (a ``clrestir.pipeline.Renderer``): owns
    the path-reservoir ring and the image. Its passes read the frame from FrameParams
    (``params``), reuse knobs from TemporalParams/SpatialParams, as DI's do, and their
    own from ``PtParams`` (kernel argument ``pt_params``: knob rows, plus the fields
    ``_pt_values`` gives the host's parameter upload). ``test_flags`` takes the
    ``CLR_PT_TEST_*`` bits (negative controls only); ``rc_roughness``/``rc_min_distance``
    are the reconnection conditions."""

    PASSES = PT_PASSES

    def __init__(self, host):
        self.host = host
        self.frame = 0
        self.test_flags = 0
        self.rc_roughness = RC_ROUGHNESS
        self.rc_min_distance = RC_MIN_DISTANCE
        self._read_stats = None  # the on-read chains' MutationStats (allocated on first use)
        self.alloc()

    def alloc(self) -> None:
        h = self.host
        s = h.settings
        if s.samples_per_pixel != 1:
            raise ClrestirError("samples-per-pixel: the pt integrator supports 1")
        if s.max_depth > layout.CONSTANTS["CLR_PT_MAX_DEPTH"]:  # the path length's 4 bits in PathReservoir.flags
            raise ClrestirError(f"max-depth: the pt integrator supports 1..{layout.CONSTANTS['CLR_PT_MAX_DEPTH']}, "
                                f"got {s.max_depth}")
        need = pt_frame_bytes(s)
        if need > 0.8 * h.device.device.global_mem_size:
            raise ClrestirError(f"resolution {h.width}x{h.height} needs {need / 2**20:.0f} MiB of device memory; "
                                f"{h.device.device.name.strip()} has "
                                f"{h.device.device.global_mem_size / 2**20:.0f} MiB")
        ctx = h.device.context
        rb = h.pixels * layout.PATH_RESERVOIR.dtype.itemsize
        self.work = cl.Buffer(ctx, MF.READ_WRITE, rb)
        self.final = [cl.Buffer(ctx, MF.READ_WRITE, rb) for _ in range(2)]
        self.image = cl.Buffer(ctx, MF.READ_WRITE, h.pixels * 16)
        self._last = self.final[0]  # the buffer shade read last (reservoirs())

    def _pt_values(self, frame: int) -> dict:
        """{"pt_params.field": value} on top of the knob table's (max_depth, min_depth
        from its rows; the frame, cameras and reuse knobs are FrameParams' and the stage
        structs', filled by the host): the reconnection conditions and test bits."""
        s = self.host.settings
        if s.mis not in ("pairwise", "constant"):
            raise ClrestirError(f"mis: the pt integrator supports pairwise (and constant, biased), got {s.mis!r}")
        return {"pt_params.rc_roughness": self.rc_roughness, "pt_params.rc_min_distance": self.rc_min_distance,
                "pt_params.test_flags": self.test_flags}

    def render_frame(self) -> FrameResult:
        """Render the next frame; returns its image (radiance, linear RGB) and timings."""
        h = self.host
        s, q = h.settings, h.device.queue
        f = self.frame
        t0, cur, prev, ev = h._start_frame(f, self._pt_values(f))
        ev["initial"] = h._run(passes.PT_INITIAL, h.pixels, surfaces=h.surfaces[cur], reservoirs=self.work)
        if s.temporal and f > 0:
            ev["temporal"] = h._run(passes.PT_TEMPORAL, h.pixels, surfaces=h.surfaces[cur],
                                    prev_surfaces=h.surfaces[prev], prev_reservoirs=self.final[prev],
                                    reservoirs=self.work)
        pt_mutation.check(s)
        on_read = s.mutations > 0 and s.mutation_placement.startswith("on-read")
        if s.mutations > 0 and not on_read:
            ev["mutation"] = pt_mutation.mutate(self, h.surfaces[cur], self.work)
        out = self.final[cur]
        acc = pt_mutation.acceptance_rate(self, ev)
        if s.spatial_neighbors > 0 and on_read:
            # every borrowed path mutated by the receiver's own chain (kernels/restir/pt/reuse.h)
            stats = self._read_stats_buffer()
            ev["spatial"] = h._run(passes.PT_SPATIAL_MUTATE, h.pixels, surfaces=h.surfaces[cur], reservoirs=self.work,
                                   out=out, stats=stats)
            st = layout.MUTATION_STATS.zeros(1)
            cl.enqueue_copy(q, st, stats)
            props, accs = layout.mutation_counts(st)
            acc = accs / props if props else None
        elif s.spatial_neighbors > 0:
            ev["spatial"] = h._run(passes.PT_SPATIAL, h.pixels, surfaces=h.surfaces[cur], reservoirs=self.work,
                                   out=out)
        else:  # (on-read without spatial reuse reads nothing: no chain runs)
            cl.enqueue_copy(q, out, self.work)
        self._last = out
        ev["shade"] = h._run(passes.PT_SHADE, h.pixels, surfaces=h.surfaces[cur], reservoirs=out, image=self.image)
        self.frame += 1
        return h._finish_frame(self.image, ev, f, t0, acc)

    def _read_stats_buffer(self) -> cl.Buffer:
        """The on-read chains' MutationStats, zeroed for this frame."""
        h = self.host
        n = layout.MUTATION_STATS.dtype.itemsize
        if self._read_stats is None:
            self._read_stats = cl.Buffer(h.device.context, MF.READ_WRITE, n)
        cl.enqueue_fill_buffer(h.device.queue, self._read_stats, np.uint32(0), 0, n)
        return self._read_stats

    def reservoirs(self, final: bool = True) -> np.ndarray:
        """The last frame's path reservoirs (H, W) of layout.PATH_RESERVOIR (final: after
        all reuse; else after temporal reuse, before spatial)."""
        h = self.host
        out = layout.PATH_RESERVOIR.zeros(h.pixels)
        cl.enqueue_copy(h.device.queue, out, self._last if final else self.work)
        return out.reshape(h.height, h.width)


def PathRenderer(scene, settings: RenderSettings | None = None, device=None, **kw):
    """A ``clrestir.pipeline.Renderer`` running ReSTIR PT (``settings.integrator`` set
    to ``pt``); its ``integrator`` is the ``ReSTIRPT``."""
    from ..pipeline import Renderer

    settings = (settings or RenderSettings()).replace(integrator="pt")
    return Renderer(scene, settings, device, **kw)
