"""The reference estimator: independent light + BSDF MIS samples per pixel, no reuse
(kernels/passes/reference.cl), launched in batches over the renderer's scene."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from .. import layout, passes
from ..errors import ClrestirError

MF = cl.mem_flags


class Reference:
    """Per-pixel mean and standard error of emitted + direct radiance over ``spp``
    independent samples, on ``host``'s scene (a ``clrestir.pipeline.Renderer``)."""

    def __init__(self, host):
        self.host = host

    def estimate(self, spp: int, seed: int = 0, frame: int = 0, batch: int = 64, on_batch=None,
                 hide_emitters: bool = False, at_frame_hits: bool = False):
        """(mean, stderr), each (H, W, 3), over ``spp`` samples in launches of ``batch``
        (``Renderer.reference`` says what is estimated)."""
        if spp < 1:
            raise ClrestirError(f"spp: must be >= 1, got {spp}")
        h = self.host
        h._write_params(frame)
        h._clear_errors()
        centre = h.settings.pixel_filter == "centre"
        if centre or at_frame_hits:
            # the G-buffer of `frame` as the renderer traces it (box: that frame's
            # sub-pixel offsets); box without at_frame_hits: the kernel traces every
            # sample's own primary ray instead
            h._gbuffer(h.surfaces[0])
        # the kernel reads the G-buffer when it is told the centre filter (a no-op for centre)
        use_gbuffer = {"params.pixel_filter": layout.CONSTANTS["CLR_PIXEL_FILTER_CENTRE"]} if at_frame_hits else {}
        return sample_batches(h, passes.REFERENCE, spp, seed, frame, batch, on_batch,
                              lambda n: {"reference.spp": n, "reference.hide_emitters": int(hide_emitters),
                                         **use_gbuffer},
                              surfaces=h.surfaces[0])


def sample_batches(host, p, spp: int, seed: int, frame: int, batch: int, on_batch, fields, **buffers):
    """(mean, standard error of the mean), each (H, W, 3) float64, of ``spp``
    independent samples per pixel of the reference pass ``p`` on ``host`` (a
    ``clrestir.pipeline.PassHost``), launched in batches of at most ``batch`` samples
    into per-pixel RGBA float32 sums ``sum`` and ``sum_sq``. ``fields(n)``: the pass's
    own parameter fields for a launch of ``n`` samples; ``on_batch(done)`` after each
    launch. The error counters are read at the end (the caller clears them)."""
    q, ctx = host.device.queue, host.device.context
    sum_buf = cl.Buffer(ctx, MF.READ_WRITE, host.pixels * 16)
    sq_buf = cl.Buffer(ctx, MF.READ_WRITE, host.pixels * 16)
    cl.enqueue_fill_buffer(q, sum_buf, np.float32(0), 0, host.pixels * 16)
    cl.enqueue_fill_buffer(q, sq_buf, np.float32(0), 0, host.pixels * 16)
    done, launch = 0, 0
    while done < spp:
        n = min(batch, spp - done)
        # the launch index keeps the streams of launches apart (kernels/common/rng.h)
        host._write_params(frame, {"params.seed": seed, "params.frame": launch, **fields(n)})
        host._run(p, host.pixels, sum=sum_buf, sum_sq=sq_buf, **buffers)
        done += n
        launch += 1
        if on_batch is not None:
            q.finish()
            on_batch(done)
    s = np.empty((host.pixels, 4), np.float32)
    s2 = np.empty((host.pixels, 4), np.float32)
    cl.enqueue_copy(q, s, sum_buf)
    cl.enqueue_copy(q, s2, sq_buf)
    host._read_errors()
    s, s2 = s[:, :3].astype(np.float64), s2[:, :3].astype(np.float64)
    mean = s / spp
    # unbiased sample variance of one sample, then the standard error of the mean
    var = np.maximum(s2 / spp - mean**2, 0.0) * (spp / max(spp - 1, 1))
    stderr = np.sqrt(var / spp)
    shape = (host.height, host.width, 3)
    return mean.reshape(shape), stderr.reshape(shape)
