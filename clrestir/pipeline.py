"""ReSTIR DI (``Renderer``): the per-frame pass order and the reservoir ring, over the
scene on the device (``clrestir.scene_data.SceneData``), behind the interface every
integrator offers (``clrestir.integrator.Integrator``).

Pass order per frame (docs/algorithm.md §2; the passes are declared in passes.py), each a separate enqueue because every
arrow that reads a neighbour's result is a global barrier:

    gbuffer -> initial_candidates -> temporal_reuse -> mutate -> spatial_reuse -> shade

(``mutation_placement`` moves the mutate pass; ``on-read`` replaces it by chains run
inside spatial reuse on every borrowed copy, kernel ``spatial_reuse_mutate``.)

Reservoir ring (RTXDI-style, three buffers): ``work`` holds the initial
candidates and is updated in place by temporal reuse and the mutation pass (both
read only their own pixel there); spatial reuse reads ``work`` at neighbours and
writes this frame's ``final`` buffer, which the next frame's temporal reuse reads
while spatial reuse writes the other ``final`` buffer. G-buffers alternate the same
way (the temporal input's target needs the previous frame's surface).
"""

from __future__ import annotations

import math
import time
import numpy as np
import pyopencl as cl

from . import knobs, layout, passes, program
from .device import Device, get_device
from .errors import ClrestirError
from .scene.model import Camera, Scene
from .integrator import FrameResult
from .scene_data import SceneData
from .settings import RenderSettings

LOCAL_SIZE = layout.CONSTANTS["CLR_LOCAL_SIZE"]  # fixed: PoCL compiles a kernel once per local size
MF = cl.mem_flags



def camera_vectors(cam: Camera, width: int, height: int) -> dict[str, np.ndarray]:
    """FrameParams camera fields: forward, right and up scaled by the half-angle tangents."""
    origin = np.asarray(cam.origin, np.float64)
    fwd = np.asarray(cam.target, np.float64) - origin
    if not np.linalg.norm(fwd) > 0:
        raise ClrestirError("camera: origin and target coincide")
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(cam.up, np.float64))
    if not np.linalg.norm(right) > 1e-12:
        raise ClrestirError("camera: up vector is parallel to the viewing direction")
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    if not (0.0 < cam.fov < 180.0):
        raise ClrestirError(f"camera: fov must be in (0, 180) degrees, got {cam.fov}")
    tan_half = math.tan(math.radians(cam.fov) / 2)
    aspect = width / height
    return {
        "origin": layout.pack_float4(origin),
        "forward": layout.pack_float4(fwd),
        "right": layout.pack_float4(right * tan_half * aspect),
        "up": layout.pack_float4(up * tan_half),
    }


def _halton(index: int, base: int) -> float:
    """Radical inverse of ``index`` in ``base`` (van der Corput), in [0, 1)."""
    out, f = 0.0, 1.0
    while index > 0:
        f /= base
        index, digit = divmod(index, base)
        out += digit * f
    return out


def halton_point(frame: int) -> tuple[float, float]:
    """FrameParams.jitter of ReSTIR frame ``frame`` with the box filter: the (2, 3)
    Halton point H(frame + 1) in [0, 1)^2, which kernels/scene/camera.h rotates by a
    uniform per pixel and seed into that pixel's ray offset o_f(k) = frac(H(f+1) + r_k) - 1/2.

    Why this keeps ReSTIR unbiased for the box-filtered pixel integral I = ∫_pixel L
    (pixel area 1): the resampling's random numbers are independent of the offsets, and
    the GRIS weights are evaluated on the surfaces actually stored (the previous frame's
    jittered hit for temporal history, the neighbour's for spatial reuse), so
    conditional on every frame's offsets the frame-f estimate of pixel k has mean
    L(centre_k + o_f(k)) (the conditions of restir/di/gris.h). Rotated by a uniform r_k,
    o_f(k) is itself uniform on the pixel for every f, so the unconditional mean is I;
    a pixel's consecutive frames stay stratified by the Halton points. (Without the
    rotation, as in TAA, every frame's mean would be a point sample at H(f), unbiased
    only in the limit of many frames.)

    Why one rotation per pixel, not one offset per frame for all pixels (TAA's choice,
    equally unbiased): a shared offset is a random number common to every pixel, so the
    errors of all pixels correlate even without any reuse (measured: mean neighbour
    correlation 0.163 +- 0.024 without spatial reuse in tests/test_covariance.py, where
    independent pixels must give ~0), which would mix into every correlation this
    project measures. Per-pixel offsets keep pixels without reuse independent; motion
    vectors then pick the previous pixel whose jittered sample is nearest
    (passes/gbuffer.cl history_motion), using the previous frame's offsets.
    """
    return _halton(frame + 1, 2), _halton(frame + 1, 3)


def frame_bytes(settings: RenderSettings) -> int:
    """Device bytes of the per-pixel buffers: 2 G-buffers, 3 reservoir buffers of R
    samples, the image and the reference's two accumulators."""
    w, h = settings.resolution
    return w * h * (
        2 * layout.SURFACE.dtype.itemsize + 3 * settings.samples_per_pixel * layout.RESERVOIR.dtype.itemsize + 16 * 3
    )


def check_memory(settings: RenderSettings, device: Device) -> None:
    """Refuse, before any allocation, a resolution the device cannot hold."""
    need = frame_bytes(settings)
    limit = device.device.global_mem_size
    max_alloc = device.device.max_mem_alloc_size
    one = settings.resolution[0] * settings.resolution[1] * settings.samples_per_pixel * layout.RESERVOIR.dtype.itemsize
    if need > 0.8 * limit or one > max_alloc:
        w, h = settings.resolution
        raise ClrestirError(
            f"resolution {w}x{h} with {settings.samples_per_pixel} samples per pixel needs {need / 2**20:.0f} MiB "
            f"of device memory; {device.device.name.strip()} has {limit / 2**20:.0f} MiB "
            f"(largest buffer {max_alloc / 2**20:.0f} MiB)"
        )


class Renderer:
    """ReSTIR DI with MCMC mutations over a frame sequence.

    Each frame's estimate is unbiased for the pixels' emitted + direct light
    (radiance, W/(m^2 sr) per linear RGB channel; with ``pixel_filter="box"`` its
    box-filtered pixel integral, the mean over the pixel's area, through a per-pixel,
    per-frame sub-pixel jitter (``halton_point``); with ``"centre"`` the value at the pixel
    centre) when ``clrestir.knobs.bias_status(settings)`` is None (``mis`` is ``balance``,
    ``pairwise`` or ``defensive-pairwise``, and visibility, if used anywhere, is in every
    later combine's targets and in the mutation target); see kernels/restir/di/gris.h
    for the conditions of each MIS mode and of visibility-aware reuse.
    """

    def __init__(self, scene: Scene, settings: RenderSettings | None = None, device: Device | None = None):
        self.settings = (settings or RenderSettings()).validate()
        self.device = device or get_device(self.settings.device)
        check_memory(self.settings, self.device)
        self.scene = scene
        t0 = time.perf_counter()
        self.data = SceneData(self.device, scene)
        self.upload_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.program = program.build(self.device, list(dict.fromkeys(p.file for p in passes.DI_PASSES)),
                                     self.data.features)
        # every pass's declared arguments checked against its kernel's
        self._signatures = {p: p.signature(self.program.kernel(p.kernel)) for p in passes.DI_PASSES}
        self.build_s = time.perf_counter() - t0
        self._params_host = layout.FRAME_PARAMS.zeros(1)
        self._params = cl.Buffer(self.device.context, MF.READ_ONLY, self._params_host.nbytes)
        self._errors = cl.Buffer(self.device.context, MF.READ_WRITE, 4 * layout.CONSTANTS["CLR_ERR_COUNT"])
        self._mut_stats = cl.Buffer(self.device.context, MF.READ_WRITE, layout.MUTATION_STATS.dtype.itemsize)
        self._alloc()
        self.frame = 0
        self.error_totals = {name: 0 for name in layout.ERRORS}
        # CLR_TEST_* bits: deliberately wrong kernel variants, for negative-control tests only.
        self.test_flags = 0

    # ----------------------------------------------------------------- buffers
    def _alloc(self):
        s = self.settings
        w, h = s.resolution
        self.width, self.height = w, h
        self.pixels = w * h
        ctx = self.device.context
        check_memory(s, self.device)
        res_bytes = self.pixels * s.samples_per_pixel * layout.RESERVOIR.dtype.itemsize
        self.surfaces = [cl.Buffer(ctx, MF.READ_WRITE, self.pixels * layout.SURFACE.dtype.itemsize) for _ in range(2)]
        self.work = cl.Buffer(ctx, MF.READ_WRITE, res_bytes)
        self.final = [cl.Buffer(ctx, MF.READ_WRITE, res_bytes) for _ in range(2)]
        self.image = cl.Buffer(ctx, MF.READ_WRITE, self.pixels * 16)
        self._alloc_key = (w, h, s.samples_per_pixel)

    def set_settings(self, settings: RenderSettings) -> None:
        """Change runtime knobs; never rebuilds kernels. A new resolution or sample
        count reallocates the per-pixel buffers and restarts the sequence."""
        settings.validate()
        check_memory(settings, self.device)
        old = self.settings
        self.settings = settings
        if (settings.resolution[0], settings.resolution[1], settings.samples_per_pixel) != self._alloc_key:
            self._alloc()
            self.frame = 0
        elif settings.seed != old.seed:
            self.frame = 0

    def reset(self) -> None:
        """Start the frame sequence again (no temporal history)."""
        self.frame = 0

    # ----------------------------------------------------------------- params
    def _write_params(self, cam_frame: int, **extra) -> None:
        s = self.settings
        p = self._params_host
        cur = camera_vectors(self.scene.camera_at(cam_frame), self.width, self.height)
        prev = camera_vectors(self.scene.camera_at(max(cam_frame - 1, 0)), self.width, self.height)
        for k in ("origin", "forward", "right", "up"):
            p[f"cam_{k}"] = cur[k]
            p[f"prev_cam_{k}"] = prev[k]
        # the previous frame's G-buffer was traced with its own offsets (frame 0 is its
        # own "previous": no motion for a static camera)
        p["jitter"] = halton_point(cam_frame)
        p["prev_jitter"] = halton_point(max(cam_frame - 1, 0))
        vals = dict(
            knobs.frame_params(s),
            width=self.width,
            height=self.height,
            frame=cam_frame,
            light_count=self.data.light_count,
            # BSDF candidates can only find triangle emitters
            initial_bsdf_candidates=s.initial_bsdf_candidates if self.data.features["CLR_LIGHT_KINDS"] & 1 else 0,
            sample_index=0,
            spp=1,
            test_flags=self.test_flags,
            hide_emitters=0,
            mutation_read_target=(layout.CONSTANTS["CLR_READ_TARGET_RECEIVER" if s.mutation_placement == "on-read-receiver"
                                            else "CLR_READ_TARGET_NEIGHBOR"]
                                  | (layout.CONSTANTS["CLR_READ_CANONICAL"] if s.mutation_placement == "on-read-all" else 0)),
        )
        vals.update(extra)
        for k, v in vals.items():
            p[k] = v
        cl.enqueue_copy(self.device.queue, self._params, p)

    def _run(self, p: passes.Pass, n: int, **frame_buffers) -> cl.Event:
        """Launch pass ``p`` over ``n`` work items with the scene's buffers, the error
        buffer, the parameters and ``frame_buffers``, all bound by name."""
        bufs = {**self.data.buffers, **frame_buffers, "errors": self._errors, "params": self._params}
        names = self._signatures[p]
        gsize = ((n + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE
        args = p.arguments(names, {k: v for k, v in bufs.items() if k in names or k in frame_buffers})
        return self.program.kernel(p.kernel)(self.device.queue, (gsize,), (LOCAL_SIZE,), *args)

    def _clear_errors(self):
        cl.enqueue_fill_buffer(
            self.device.queue, self._errors, np.uint32(0), 0, 4 * layout.CONSTANTS["CLR_ERR_COUNT"]
        )

    def _read_errors(self) -> dict:
        e = np.zeros(layout.CONSTANTS["CLR_ERR_COUNT"], np.uint32)
        cl.enqueue_copy(self.device.queue, e, self._errors)
        out = {name: int(e[i]) for i, name in enumerate(layout.ERRORS)}
        for k, v in out.items():
            self.error_totals[k] += v
        return out

    def _read_mutation_stats(self) -> np.ndarray:
        st = layout.MUTATION_STATS.zeros(1)
        cl.enqueue_copy(self.device.queue, st, self._mut_stats)
        return st

    # ----------------------------------------------------------------- passes
    def _gbuffer(self, surf):
        return self._run(passes.GBUFFER, self.pixels, surfaces=surf)

    def _mutate(self, surf, res, events):
        s = self.settings
        if s.mutations == 0:
            return
        events["mutation"] = self._run(passes.MUTATE, self.pixels * s.samples_per_pixel, surfaces=surf,
                                       reservoirs=res, stats=self._mut_stats)

    def render_frame(self) -> FrameResult:
        """Render the next frame of the sequence; returns its image and timings."""
        s, q = self.settings, self.device.queue
        t0 = time.perf_counter()
        f = self.frame
        cur, prev = f % 2, (f + 1) % 2
        n_items = self.pixels * s.samples_per_pixel
        self._write_params(f)
        self._clear_errors()
        cl.enqueue_fill_buffer(q, self._mut_stats, np.uint32(0), 0, layout.MUTATION_STATS.dtype.itemsize)
        ev = {}
        ev["gbuffer"] = self._gbuffer(self.surfaces[cur])
        ev["initial"] = self._run(passes.INITIAL, n_items, surfaces=self.surfaces[cur], reservoirs=self.work)
        if s.mutation_placement == "before-temporal":
            self._mutate(self.surfaces[cur], self.work, ev)
        if s.temporal and f > 0:
            temporal = passes.TEMPORAL_VISIBLE if s.temporal_visibility else passes.TEMPORAL
            ev["temporal"] = self._run(temporal, n_items, surfaces=self.surfaces[cur],
                                       prev_surfaces=self.surfaces[prev], prev_reservoirs=self.final[prev],
                                       reservoirs=self.work)
        if s.mutation_placement == "after-temporal":
            self._mutate(self.surfaces[cur], self.work, ev)
        on_read = s.mutation_placement.startswith("on-read") and s.mutations > 0
        if on_read:  # every borrowed copy mutated by the receiver's chain (restir/di/mutation.h)
            ev["spatial"] = self._run(passes.SPATIAL_MUTATE, n_items, surfaces=self.surfaces[cur],
                                      reservoirs=self.work, out=self.final[cur], stats=self._mut_stats)
        else:
            ev["spatial"] = self._run(passes.SPATIAL_VISIBLE if s.spatial_visibility else passes.SPATIAL, n_items,
                                      surfaces=self.surfaces[cur], reservoirs=self.work, out=self.final[cur])
        if s.mutation_placement == "after-spatial":
            self._mutate(self.surfaces[cur], self.final[cur], ev)
        ev["shade"] = self._run(passes.SHADE, self.pixels, surfaces=self.surfaces[cur], reservoirs=self.final[cur],
                                image=self.image)
        img = np.empty((self.pixels, 4), np.float32)
        cl.enqueue_copy(q, img, self.image)
        errors = self._read_errors()
        acc = None
        if "mutation" in ev or on_read:
            props, accs = layout.mutation_counts(self._read_mutation_stats())
            acc = accs / props if props else 0.0
        stage_ms = {k: (e.profile.end - e.profile.start) * 1e-6 for k, e in ev.items()}
        self.frame += 1
        return FrameResult(
            image=img[:, :3].reshape(self.height, self.width, 3),
            frame=f,
            stage_ms=stage_ms,
            wall_ms=(time.perf_counter() - t0) * 1e3,
            errors=errors,
            acceptance_rate=acc,
        )

    def render(self, frames: int | None = None, on_frame=None) -> FrameResult:
        """Render ``frames`` frames (default settings.frames) from the start of the
        sequence; returns the last. ``on_frame(result)`` is called after each frame."""
        self.reset()
        last = None
        for _ in range(frames or self.settings.frames):
            last = self.render_frame()
            if on_frame is not None:
                on_frame(last)
        return last

    def reservoirs(self, final: bool = True) -> np.ndarray:
        """The last frame's reservoirs (R, H, W) of layout.RESERVOIR, for instruments/tests."""
        out = layout.RESERVOIR.zeros(self.pixels * self.settings.samples_per_pixel)
        buf = self.final[(self.frame - 1) % 2] if final else self.work
        cl.enqueue_copy(self.device.queue, out, buf)
        return out.reshape(self.settings.samples_per_pixel, self.height, self.width)

    # ----------------------------------------------------------------- G-buffer and reference
    def gbuffer(self, frame: int = 0) -> np.ndarray:
        """The Surface G-buffer (H, W) of ``frame``'s camera (structured array)."""
        self._write_params(frame)
        self._clear_errors()
        self._gbuffer(self.surfaces[0])
        out = layout.SURFACE.zeros(self.pixels)
        cl.enqueue_copy(self.device.queue, out, self.surfaces[0])
        self._read_errors()
        self.frame = 0  # the surfaces ring was overwritten: restart the sequence
        return out.reshape(self.height, self.width)

    def aovs(self, frame: int = 0) -> dict[str, np.ndarray]:
        """Named AOVs of the primary hits: arrays (H, W, C)."""
        g = self.gbuffer(frame)
        return {
            "position": g["position"][..., :3],
            "geo_normal": g["geo_normal"][..., :3],
            "normal": g["shading_normal"][..., :3],
            "albedo": g["base_color"][..., :3],
            "metallic": g["base_color"][..., 3:4],
            "roughness": g["emission"][..., 3:4],
            "emission": g["emission"][..., :3],
            "depth": g["depth"][..., None],
            "motion": g["motion"],
            "triangle": g["triangle"][..., None].astype(np.float32),
        }

    def reference(self, spp: int, seed: int = 0, frame: int = 0, batch: int = 64, on_batch=None,
                  hide_emitters: bool = False):
        """Reference estimator (no reuse): per-pixel mean and standard error (H, W, 3)
        of emitted + direct radiance over ``spp`` independent light+BSDF MIS samples,
        filtered by ``settings.pixel_filter``: ``box`` draws each sample's camera ray
        through a uniform point of the pixel (the mean estimates the box-filtered pixel
        integral, and the standard error includes the variation over the pixel),
        ``centre`` uses the pixel centre's G-buffer hit for every sample.
        ``hide_emitters`` leaves out the emission seen directly (reflected light only,
        like Mitsuba's ``hide_emitters``)."""
        if spp < 1:
            raise ClrestirError(f"spp: must be >= 1, got {spp}")
        q = self.device.queue
        ctx = self.device.context
        sum_buf = cl.Buffer(ctx, MF.READ_WRITE, self.pixels * 16)
        sq_buf = cl.Buffer(ctx, MF.READ_WRITE, self.pixels * 16)
        cl.enqueue_fill_buffer(q, sum_buf, np.float32(0), 0, self.pixels * 16)
        cl.enqueue_fill_buffer(q, sq_buf, np.float32(0), 0, self.pixels * 16)
        self._write_params(frame)
        self._clear_errors()
        if self.settings.pixel_filter == "centre":
            self._gbuffer(self.surfaces[0])  # box: the kernel traces every sample's own primary ray
        done, launch = 0, 0
        while done < spp:
            n = min(batch, spp - done)
            self._write_params(frame, seed=seed, frame=launch, spp=n, hide_emitters=int(hide_emitters))
            self._run(passes.REFERENCE, self.pixels, surfaces=self.surfaces[0], sum=sum_buf, sum_sq=sq_buf)
            done += n
            launch += 1
            if on_batch is not None:
                q.finish()
                on_batch(done)
        s = np.empty((self.pixels, 4), np.float32)
        s2 = np.empty((self.pixels, 4), np.float32)
        cl.enqueue_copy(q, s, sum_buf)
        cl.enqueue_copy(q, s2, sq_buf)
        self._read_errors()
        self.frame = 0
        s, s2 = s[:, :3].astype(np.float64), s2[:, :3].astype(np.float64)
        mean = s / spp
        var = np.maximum(s2 / spp - mean**2, 0.0) * (spp / max(spp - 1, 1))
        stderr = np.sqrt(var / spp)
        shape = (self.height, self.width, 3)
        return mean.reshape(shape), stderr.reshape(shape)
