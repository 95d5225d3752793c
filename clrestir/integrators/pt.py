"""ReSTIR PT (``PathRenderer``): path reuse with the hybrid shift, over the same scene,
G-buffer and interface as ReSTIR DI (``clrestir.pipeline.Renderer``, whose G-buffer,
parameter and error-buffer plumbing it inherits).

Pass order per frame (kernels/passes/pt/; docs/restir-pt.md):

    gbuffer -> pt_initial -> pt_temporal (if temporal, from frame 1) -> pt_spatial (if
    spatial_neighbors > 0) -> pt_shade

Reservoir ring: ``work`` holds the initial paths and is updated in place by temporal
reuse; spatial reuse reads it at neighbours and writes this frame's ``final`` buffer
(without spatial reuse ``work`` is copied there), which the next frame's temporal reuse
reads while this frame writes the other one. G-buffers alternate the same way.

Each frame's estimate is unbiased for the pixel's radiance carried by paths of
``max_depth`` vertices or fewer after the camera (Mitsuba's convention), without
lengths 1 and 2 when ``indirect_only``: from initial samples alone it is a path tracer
with NEE and MIS (kernels/restir/pt/path.h); temporal reuse (generalised balance
heuristic) and spatial reuse (pairwise MIS) keep it unbiased (kernels/restir/pt/reuse.h).
"""

from __future__ import annotations

import time

import numpy as np
import pyopencl as cl

from .. import layout, passes, program
from ..device import Device
from ..errors import ClrestirError
from ..integrator import FrameResult
from ..pipeline import LOCAL_SIZE, MF, Renderer, camera_vectors
from ..scene.model import Scene
from ..settings import RenderSettings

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


class PathRenderer(Renderer):
    """ReSTIR PT over a frame sequence (module docstring). ``test_flags`` takes the
    ``CLR_PT_TEST_*`` bits (negative controls only)."""

    def __init__(self, scene: Scene, settings: RenderSettings | None = None, device: Device | None = None):
        from ..device import get_device
        from ..scene_data import SceneData

        self.settings = (settings or RenderSettings()).validate()
        if self.settings.samples_per_pixel != 1:
            raise ClrestirError("samples-per-pixel: the pt integrator supports 1")
        self.device = device or get_device(self.settings.device)
        self.scene = scene
        t0 = time.perf_counter()
        self.data = SceneData(self.device, scene)
        self.upload_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        files = ["passes/gbuffer.cl", *dict.fromkeys(p.file for p in PT_PASSES)]
        self.program = program.build(self.device, files, self.data.features)
        self._signatures = {p: p.signature(self.program.kernel(p.kernel)) for p in (passes.GBUFFER, *PT_PASSES)}
        self.build_s = time.perf_counter() - t0
        ctx = self.device.context
        self._params_host = layout.FRAME_PARAMS.zeros(1)
        self._params = cl.Buffer(ctx, MF.READ_ONLY, self._params_host.nbytes)
        self._pt_host = layout.PT_PARAMS.zeros(1)
        self._pt_params = cl.Buffer(ctx, MF.READ_ONLY, self._pt_host.nbytes)
        self._errors = cl.Buffer(ctx, MF.READ_WRITE, 4 * layout.CONSTANTS["CLR_ERR_COUNT"])
        self._alloc()
        self.frame = 0
        self.error_totals = {name: 0 for name in layout.ERRORS}
        self.test_flags = 0  # FrameParams (DI) bits; unused by the PT passes
        self.pt_test_flags = 0  # CLR_PT_TEST_* bits
        self.rc_roughness = RC_ROUGHNESS
        self.rc_min_distance = RC_MIN_DISTANCE

    def _alloc(self):
        s = self.settings
        w, h = s.resolution
        self.width, self.height = w, h
        self.pixels = w * h
        need = pt_frame_bytes(s)
        if need > 0.8 * self.device.device.global_mem_size:
            raise ClrestirError(f"resolution {w}x{h} needs {need / 2**20:.0f} MiB of device memory; "
                                f"{self.device.device.name.strip()} has "
                                f"{self.device.device.global_mem_size / 2**20:.0f} MiB")
        ctx = self.device.context
        rb = self.pixels * layout.PATH_RESERVOIR.dtype.itemsize
        self.surfaces = [cl.Buffer(ctx, MF.READ_WRITE, self.pixels * layout.SURFACE.dtype.itemsize) for _ in range(2)]
        self.work = cl.Buffer(ctx, MF.READ_WRITE, rb)
        self.final = [cl.Buffer(ctx, MF.READ_WRITE, rb) for _ in range(2)]
        self.image = cl.Buffer(ctx, MF.READ_WRITE, self.pixels * 16)
        self._last = self.final[0]  # the buffer shade read last (reservoirs())
        self._alloc_key = (w, h, s.samples_per_pixel)

    def set_settings(self, settings: RenderSettings) -> None:
        if settings.samples_per_pixel != 1:
            raise ClrestirError("samples-per-pixel: the pt integrator supports 1")
        super().set_settings(settings)

    def _write_pt_params(self, frame: int) -> None:
        s = self.settings
        p = self._pt_host
        p["cam_origin"] = camera_vectors(self.scene.camera_at(frame), self.width, self.height)["origin"]
        p["prev_cam_origin"] = camera_vectors(self.scene.camera_at(max(frame - 1, 0)), self.width, self.height)["origin"]
        vals = dict(width=self.width, height=self.height, frame=frame, seed=s.seed, light_count=self.data.light_count,
                    max_depth=s.max_depth, min_depth=3 if s.indirect_only else 1,
                    spatial_neighbors=s.spatial_neighbors, spatial_radius=s.spatial_radius,
                    normal_threshold=s.normal_threshold, depth_threshold=s.depth_threshold,
                    confidence_cap=np.inf, temporal=int(s.temporal and frame > 0), temporal_cap=s.temporal_cap,
                    rc_roughness=self.rc_roughness, rc_min_distance=self.rc_min_distance,
                    mis=layout.MIS_MODES[s.mis], test_flags=self.pt_test_flags)
        if s.mis not in ("pairwise", "constant"):
            raise ClrestirError(f"mis: the pt integrator supports pairwise (and constant, biased), got {s.mis!r}")
        for k, v in vals.items():
            p[k] = v
        cl.enqueue_copy(self.device.queue, self._pt_params, p)

    def _run_pt(self, p: passes.Pass, n: int, **frame_buffers) -> cl.Event:
        bufs = {**self.data.buffers, **frame_buffers, "errors": self._errors, "pt_params": self._pt_params}
        names = self._signatures[p]
        gsize = ((n + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE
        args = p.arguments(names, {k: v for k, v in bufs.items() if k in p.args})
        return self.program.kernel(p.kernel)(self.device.queue, (gsize,), (LOCAL_SIZE,), *args)

    def render_frame(self) -> FrameResult:
        """Render the next frame; returns its image (radiance, linear RGB) and timings."""
        s, q = self.settings, self.device.queue
        t0 = time.perf_counter()
        f = self.frame
        cur, prev = f % 2, (f + 1) % 2
        self._write_params(f)
        self._write_pt_params(f)
        self._clear_errors()
        ev = {"gbuffer": self._gbuffer(self.surfaces[cur])}
        ev["initial"] = self._run_pt(passes.PT_INITIAL, self.pixels, surfaces=self.surfaces[cur], reservoirs=self.work)
        if s.temporal and f > 0:
            ev["temporal"] = self._run_pt(passes.PT_TEMPORAL, self.pixels, surfaces=self.surfaces[cur],
                                          prev_surfaces=self.surfaces[prev], prev_reservoirs=self.final[prev],
                                          reservoirs=self.work)
        out = self.final[cur]
        if s.spatial_neighbors > 0:
            ev["spatial"] = self._run_pt(passes.PT_SPATIAL, self.pixels, surfaces=self.surfaces[cur],
                                         reservoirs=self.work, out=out)
        else:
            cl.enqueue_copy(q, out, self.work)
        self._last = out
        ev["shade"] = self._run_pt(passes.PT_SHADE, self.pixels, surfaces=self.surfaces[cur], reservoirs=out,
                                   image=self.image)
        img = np.empty((self.pixels, 4), np.float32)
        cl.enqueue_copy(q, img, self.image)
        errors = self._read_errors()
        stage_ms = {k: (e.profile.end - e.profile.start) * 1e-6 for k, e in ev.items()}
        self.frame += 1
        return FrameResult(image=img[:, :3].reshape(self.height, self.width, 3), frame=f, stage_ms=stage_ms,
                           wall_ms=(time.perf_counter() - t0) * 1e3, errors=errors)

    def reservoirs(self, final: bool = True) -> np.ndarray:
        """The last frame's path reservoirs (H, W) of layout.PATH_RESERVOIR (final: after
        all reuse; else after temporal reuse, before spatial)."""
        out = layout.PATH_RESERVOIR.zeros(self.pixels)
        cl.enqueue_copy(self.device.queue, out, self._last if final else self.work)
        return out.reshape(self.height, self.width)

    def reference(self, *args, **kwargs):
        raise ClrestirError("reference: the pt integrator's reference is the path tracer "
                            "(`clrestir reference --integrator path`)")
