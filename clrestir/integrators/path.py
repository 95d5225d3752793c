"""The path reference: a unidirectional path tracer with next-event estimation and
balance-heuristic MIS at every vertex (kernels/passes/path/reference.cl), no reuse.

It is the ground truth for path reuse: per pixel, the mean and standard error of
independent samples of the radiance carried by paths of 1 .. ``max_depth`` segments
(Mitsuba's ``max_depth`` convention: 1 = emitters seen directly, 2 = direct light,
3 = one indirect bounce, ...), filtered by ``settings.pixel_filter`` as the DI reference
(``clrestir.pipeline.Renderer.reference``) is: ``box`` averages over the pixel's area,
``centre`` takes the pixel centre. ``indirect_only`` leaves out the paths of 1 and 2
segments, ``hide_emitters`` those of 1 segment. The kernel's comment states the
integral in the product area measure and the MIS weights.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from .. import knobs, layout, passes, program
from ..device import Device, get_device
from ..errors import ClrestirError
from ..pipeline import LOCAL_SIZE, camera_vectors, render_origin
from ..scene.model import Scene
from ..scene_data import SceneData
from ..settings import RenderSettings

MF = cl.mem_flags


class PathReference:
    """Path-traced reference images of one scene on one device.

    ``settings`` supplies the resolution, ``pixel_filter``, ``max_depth`` and
    ``indirect_only`` (the ReSTIR knobs are unused). ``data``: the scene already on the
    device (a ``Renderer``'s ``data`` for the same scene and ``recentre``), else uploaded
    here. ``error_totals`` sums the device
    anomaly counters over every launch; ``test_flags`` (CLR_TEST_PATH_* bits) selects
    deliberately wrong kernel variants, for negative-control tests only.
    """

    def __init__(self, scene: Scene, settings: RenderSettings | None = None, device: Device | None = None,
                 data: SceneData | None = None, recentre: bool = True):
        self.settings = (settings or RenderSettings()).validate()
        self.device = device or get_device(self.settings.device)
        # Render space as clrestir.pipeline.Renderer's (a scene far from the origin moved
        # near it, exactly: pipeline.render_origin), so that ``data`` may be a Renderer's
        # SceneData of the same scene and both see the same bits.
        self.world_origin = render_origin(scene) if recentre else np.zeros(3)
        self.scene = scene.translated(-self.world_origin)
        self.data = data or SceneData(self.device, self.scene)
        self.program = program.build(self.device, [passes.PATH_REFERENCE.file], self.data.features)
        self._names = passes.PATH_REFERENCE.signature(self.program.kernel(passes.PATH_REFERENCE.kernel))
        self._params = {name: cl.Buffer(self.device.context, MF.READ_ONLY, layout.PARAMS[name].dtype.itemsize)
                        for name in ("params", "path")}
        self._errors = cl.Buffer(self.device.context, MF.READ_WRITE, 4 * layout.CONSTANTS["CLR_ERR_COUNT"])
        self.error_totals = {name: 0 for name in layout.ERRORS}
        self.test_flags = 0

    def set_settings(self, settings: RenderSettings) -> None:
        """Change knobs (resolution, pixel filter, depth, ...); never rebuilds the kernel."""
        self.settings = settings.validate()

    def _write_params(self, cam_frame: int, **vals) -> None:
        """FrameParams (camera, image, frame) and PathParams (``vals`` on top of the
        knob table's ``path.*`` fields) for one launch."""
        s = self.settings
        w, h = s.resolution
        host = {name: layout.PARAMS[name].zeros(1) for name in self._params}
        fields = {k: v for k, v in knobs.param_values(s, self.data.features).items() if k.split(".")[0] in host}
        cam = camera_vectors(self.scene.camera_at(cam_frame), w, h)
        for k in ("origin", "forward", "right", "up"):
            fields[f"params.cam_{k}"] = cam[k]
        fields.update({"params.width": w, "params.height": h, "params.light_count": self.data.light_count,
                       "params.test_flags": self.test_flags})
        for k in ("seed", "frame"):
            if k in vals:
                fields[f"params.{k}"] = vals.pop(k)
        fields.update({f"path.{k}": v for k, v in vals.items()})
        for key, v in fields.items():
            arg, _, name = key.partition(".")
            host[arg][name] = v
        for name, buf in self._params.items():
            cl.enqueue_copy(self.device.queue, buf, host[name])

    def reference(self, spp: int, seed: int = 0, frame: int = 0, batch: int = 64, on_batch=None,
                  hide_emitters: bool = False, rr_depth: int = 0):
        """Per-pixel mean and standard error (H, W, 3), float64, of ``spp`` independent
        path samples with the camera of ``frame``. ``rr_depth`` > 0 turns on Russian
        roulette from the vertex at that many segments from the eye (unbiased, noisier
        per sample; 0, the default, traces every path to ``max_depth``)."""
        if spp < 1:
            raise ClrestirError(f"spp: must be >= 1, got {spp}")
        if rr_depth < 0:
            raise ClrestirError(f"rr-depth: must be >= 0, got {rr_depth}")
        w, h = self.settings.resolution
        n_px = w * h
        q, ctx = self.device.queue, self.device.context
        sum_buf = cl.Buffer(ctx, MF.READ_WRITE, n_px * 16)
        sq_buf = cl.Buffer(ctx, MF.READ_WRITE, n_px * 16)
        cl.enqueue_fill_buffer(q, sum_buf, np.float32(0), 0, n_px * 16)
        cl.enqueue_fill_buffer(q, sq_buf, np.float32(0), 0, n_px * 16)
        cl.enqueue_fill_buffer(q, self._errors, np.uint32(0), 0, 4 * layout.CONSTANTS["CLR_ERR_COUNT"])
        bufs = {**self.data.buffers, "sum": sum_buf, "sum_sq": sq_buf, "errors": self._errors, **self._params}
        args = passes.PATH_REFERENCE.arguments(self._names, {k: v for k, v in bufs.items() if k in self._names})
        gsize = ((n_px + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE
        kernel = self.program.kernel(passes.PATH_REFERENCE.kernel)
        done, launch = 0, 0
        while done < spp:
            n = min(batch, spp - done)
            # the launch index keeps the streams of launches apart (kernels/common/rng.h)
            self._write_params(frame, seed=seed, frame=launch, spp=n, hide_emitters=int(hide_emitters),
                               rr_depth=rr_depth)
            kernel(q, (gsize,), (LOCAL_SIZE,), *args)
            done += n
            launch += 1
            if on_batch is not None:
                q.finish()
                on_batch(done)
        s = np.empty((n_px, 4), np.float32)
        s2 = np.empty((n_px, 4), np.float32)
        cl.enqueue_copy(q, s, sum_buf)
        cl.enqueue_copy(q, s2, sq_buf)
        e = np.zeros(layout.CONSTANTS["CLR_ERR_COUNT"], np.uint32)
        cl.enqueue_copy(q, e, self._errors)
        for i, name in enumerate(layout.ERRORS):
            self.error_totals[name] += int(e[i])
        s, s2 = s[:, :3].astype(np.float64), s2[:, :3].astype(np.float64)
        mean = s / spp
        var = np.maximum(s2 / spp - mean**2, 0.0) * (spp / max(spp - 1, 1))
        stderr = np.sqrt(var / spp)
        return mean.reshape(h, w, 3), stderr.reshape(h, w, 3)
