"""The renderer: the scene on the device (``clrestir.scene_data.SceneData``), the built
program, the parameter structs, the pass launcher, the G-buffer ring and its AOVs, and
the integrator that ``settings.integrator`` names (``clrestir.integrators``: ReSTIR DI,
``integrators/di.py``; the reference estimator, ``integrators/reference.py``), behind
the interface every integrator offers (``clrestir.integrator.Integrator``).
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
from .integrators import INTEGRATORS, Reference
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
    correlation 0.163 +- 0.024 without spatial reuse in tests/stats/test_covariance.py, where
    independent pixels must give ~0), which would mix into every correlation this
    project measures. Per-pixel offsets keep pixels without reuse independent; motion
    vectors then pick the previous pixel whose jittered sample is nearest
    (passes/gbuffer.cl history_motion), using the previous frame's offsets.
    """
    return _halton(frame + 1, 2), _halton(frame + 1, 3)


def jitter_frame(settings, frame: int) -> int:
    """The frame whose Halton point (``halton_point``) frame ``frame``'s G-buffer uses:
    ``frame`` itself, or 0 for every frame with ``pixel_jitter = "fixed"``.

    Why "fixed" stays unbiased for the box-filtered pixel integral I: pixel k's offset
    is then o(k) = frac(H(1) + r_k) - 1/2 in every frame, with r_k uniform per pixel and
    seed, so o(k) is uniform on the pixel and each frame's estimate, unbiased for L at
    its primary ray conditional on the offsets, has mean I (the argument of
    ``halton_point`` with one point). What it gives up: a pixel's frames are no longer
    stratified over its area, so an average of a static camera's frames converges to L
    at that one ray instead of I. What it buys (docs/speed-accuracy.md, "Equal time with
    ReSTIR PT"): for a static camera every temporal shift is between identical primary
    hits, so no shift fails only because the primary hit moved inside the pixel. A
    failed history shift gives the new path the whole MIS weight (W = 1 instead of about
    1 / (1 + temporal_cap)), and the history then carries that firefly for about
    temporal_cap frames (door-ajar, ReSTIR PT depth 3, 128x128: mean relMSE after 8
    frames 0.38 fixed against 7.97 frame)."""
    return 0 if settings.pixel_jitter == "fixed" else frame


def render_origin(scene: Scene) -> np.ndarray:
    """The world point the renderer moves to the origin (see ``Renderer.__init__``): the
    bounds' centre rounded to a multiple of G = 2^ceil(log2(diagonal)), in every
    coordinate where that centre is at least 2G from the origin (zero elsewhere).

    Why every subtraction x - o is then exact in float32: |x - o| <= diagonal/2 + G/2
    <= G, while |x| >= 2G - G/2 > G. o is a multiple of G and x of its own float32
    spacing u_x: if u_x <= G, x - o is a multiple of u_x smaller than |x|, so it has no
    more significant bits than x; if u_x > G, x - o is a multiple of G no larger than G.
    Representable either way."""
    if not scene.indices.size:
        return np.zeros(3)
    lo, hi = (b.astype(np.float64) for b in scene.bounds())
    g = 2.0 ** np.ceil(np.log2(max(float(np.linalg.norm(hi - lo)), 2.0**-60)))
    centre = (lo + hi) / 2
    return np.where(np.abs(centre) >= 2 * g, np.round(centre / g) * g, 0.0)


def frame_bytes(settings: RenderSettings) -> int:
    """Device bytes of the per-pixel buffers: 2 G-buffers, 3 reservoir buffers of R
    samples (4 with several spatial rounds), the image and the reference's two
    accumulators."""
    w, h = settings.resolution
    nres = 3 + (settings.spatial_rounds > 1)
    return w * h * (
        2 * layout.SURFACE.dtype.itemsize + nres * settings.samples_per_pixel * layout.RESERVOIR.dtype.itemsize
        + 16 * 3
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


class PassHost:
    """The scene on one device (``clrestir.scene_data.SceneData``) with the program of
    some declared passes (clrestir.passes), one buffer per parameter struct
    (``layout.PARAMS``), the launcher that binds buffers by name and the device error
    counters: what every integrator launches its passes through. ``Renderer`` is one
    (the G-buffer ring and a frame integrator on top); the path reference
    (``clrestir.integrators.path.PathReference``) is another.

    ``data``: the scene already on the device (another host's ``data`` for the same
    scene and ``recentre``), else uploaded here. ``test_flags`` (FrameParams.test_flags:
    CLR_TEST_* bits) selects deliberately wrong kernel variants, for negative-control
    tests only.
    """

    def __init__(self, scene: Scene, settings: RenderSettings | None = None, device: Device | None = None,
                 data: SceneData | None = None, recentre: bool = True, count_rays: bool = False):
        self.settings = (settings or RenderSettings()).validate()
        self.device = device or get_device(self.settings.device)
        # Render space: a scene far from the world origin relative to its size (a city
        # model in survey coordinates, the extremes scene at 1e5) is moved near it, so the
        # float32 arithmetic of intersection and shading keeps its precision: at 1e5 the
        # float32 spacing is 2^-7, and triangle edges, hence pixel coverage, moved by up to
        # that much (+0.13 % image mean, z = 6, on the extremes scene at 1e5). The offset,
        # world_origin, is the bounds' centre rounded to a multiple of a power of two
        # G >= the scene's diagonal, so every subtraction is exact (render_origin says
        # why), and a scene within 2G of the origin is not moved at all (its bits
        # unchanged). Positions returned to the caller (gbuffer, aovs) are world space
        # again. recentre=False keeps world space (tests of the kernels' far-from-origin
        # arithmetic).
        self.world_origin = render_origin(scene) if recentre else np.zeros(3)
        self.scene = scene.translated(-self.world_origin)
        t0 = time.perf_counter()
        self.data = data or SceneData(self.device, self.scene)
        self.upload_s = time.perf_counter() - t0
        self.build_s = 0.0
        self._passes = ()
        # one buffer per parameter struct, bound by its kernel argument name (layout.PARAMS)
        self._params = {name: cl.Buffer(self.device.context, MF.READ_ONLY, st.dtype.itemsize)
                        for name, st in layout.PARAMS.items()}
        self._errors = cl.Buffer(self.device.context, MF.READ_WRITE, 4 * layout.CONSTANTS["CLR_ERR_SLOTS"])
        self.error_totals = {name: 0 for name in layout.ERRORS}
        # count_rays: the program is built with CLR_COUNT_RAYS (scene/bvh.h), and every
        # FrameResult.rays holds the frame's traversal queries (layout.RAY_COUNTERS). An
        # instrument: the counting atomics cost time, so never time a counting renderer.
        self.count_rays = count_rays
        self._rays = None
        # CLR_TEST_* bits: deliberately wrong kernel variants, for negative-control tests only.
        self.test_flags = 0
        self._set_size()

    def _set_size(self) -> None:
        """width, height, pixels of the settings' resolution."""
        self.width, self.height = self.settings.resolution
        self.pixels = self.width * self.height

    def _build_passes(self, want: tuple) -> None:
        """Build the program of the passes ``want``, unless it is built already."""
        if want == self._passes:
            return
        t0 = time.perf_counter()
        defines = {**self.data.features, **({"CLR_COUNT_RAYS": 1} if self.count_rays else {})}
        self.program = program.build(self.device, list(dict.fromkeys(p.file for p in want)), defines)
        # every pass's declared arguments checked against its kernel's
        self._signatures = {p: p.signature(self.program.kernel(p.kernel)) for p in want}
        self._passes = want
        self.build_s += time.perf_counter() - t0

    # ----------------------------------------------------------------- params
    def _param_values(self, cam_frame: int) -> dict:
        """{"argument.field": value} of frame ``cam_frame``: the knob table's fields
        (clrestir.knobs), then what the frame itself fixes (cameras, image, jitter)."""
        cur, prev = self._camera(cam_frame), self._camera(max(cam_frame - 1, 0))
        vals = knobs.param_values(self.settings, self.data.features)
        for k in ("origin", "forward", "right", "up"):
            vals[f"params.cam_{k}"] = cur[k]
            vals[f"params.prev_cam_{k}"] = prev[k]
        vals.update({
            "params.width": self.width,
            "params.height": self.height,
            "params.frame": cam_frame,
            "params.light_count": self.data.light_count,
            "params.test_flags": self.test_flags,
            # the previous frame's G-buffer was traced with its own offsets (frame 0 is its
            # own "previous": no motion for a static camera)
            "params.jitter": halton_point(jitter_frame(self.settings, cam_frame)),
            "params.prev_jitter": halton_point(jitter_frame(self.settings, max(cam_frame - 1, 0))),
        })
        return vals

    def _camera(self, frame: int) -> dict:
        """camera_vectors of ``frame``'s camera (render space) for this image size."""
        return camera_vectors(self.scene.camera_at(frame), self.width, self.height)

    def _write_params(self, cam_frame: int, overrides: dict | None = None) -> None:
        """Fill every parameter struct for frame ``cam_frame`` (``overrides``:
        {"argument.field": value} on top) and upload them; fields nothing names are 0."""
        host = {name: st.zeros(1) for name, st in layout.PARAMS.items()}
        for key, v in {**self._param_values(cam_frame), **(overrides or {})}.items():
            arg, _, name = key.partition(".")
            host[arg][name] = v
        for name, h in host.items():
            cl.enqueue_copy(self.device.queue, self._params[name], h)

    def _run(self, p: passes.Pass, n: int, **frame_buffers) -> cl.Event:
        """Launch pass ``p`` over ``n`` work items with the scene's buffers, the error
        buffer, the parameters and ``frame_buffers``, all bound by name."""
        bufs = {**self.data.buffers, **frame_buffers, "errors": self._errors, **self._params}
        names = self._signatures[p]
        gsize = ((n + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE
        args = p.arguments(names, {k: v for k, v in bufs.items() if k in names or k in frame_buffers})
        return self.program.kernel(p.kernel)(self.device.queue, (gsize,), (LOCAL_SIZE,), *args)

    def _clear_errors(self):
        cl.enqueue_fill_buffer(
            self.device.queue, self._errors, np.uint32(0), 0, 4 * layout.CONSTANTS["CLR_ERR_SLOTS"]
        )

    def _read_errors(self) -> dict:
        e = np.zeros(layout.CONSTANTS["CLR_ERR_SLOTS"], np.uint32)
        cl.enqueue_copy(self.device.queue, e, self._errors)
        out = {name: int(e[i]) for i, name in enumerate(layout.ERRORS)}
        n = len(layout.ERRORS)
        self._rays = ({name: int(e[n + i]) for i, name in enumerate(layout.RAY_COUNTERS)}
                      if self.count_rays else None)
        for k, v in out.items():
            self.error_totals[k] += v
        return out


class Renderer(PassHost):
    """ReSTIR DI with MCMC mutations over a frame sequence (``settings.integrator``
    ``di``, the default; the integrator itself: ``clrestir.integrators.di``).

    Each frame's estimate is unbiased for the pixels' emitted + direct light
    (radiance, W/(m^2 sr) per linear RGB channel; with ``pixel_filter="box"`` its
    box-filtered pixel integral, the mean over the pixel's area, through a per-pixel,
    per-frame sub-pixel jitter (``halton_point``); with ``"centre"`` the value at the pixel
    centre) when ``clrestir.knobs.bias_status(settings)`` is None (``mis`` is ``balance``,
    ``pairwise`` or ``defensive-pairwise``, and visibility, if used anywhere, is in every
    later combine's targets and in the mutation target); see kernels/restir/di/gris.h
    for the conditions of each MIS mode and of visibility-aware reuse.
    """

    def __init__(self, scene: Scene, settings: RenderSettings | None = None, device: Device | None = None,
                 recentre: bool = True, count_rays: bool = False, data: SceneData | None = None):
        settings = (settings or RenderSettings()).validate()
        device = device or get_device(settings.device)
        check_memory(settings, device)  # before the scene's upload
        super().__init__(scene, settings, device, data=data, recentre=recentre, count_rays=count_rays)
        self._build(INTEGRATORS[self.settings.integrator])
        self._alloc_surfaces()
        self.integrator = INTEGRATORS[self.settings.integrator](self)
        self._reference = Reference(self)

    def _build(self, integrator_cls) -> None:
        """Build the program of the G-buffer pass, ``integrator_cls``'s passes and the
        reference, unless it is built already."""
        self._build_passes((passes.GBUFFER, *integrator_cls.PASSES, passes.REFERENCE))

    # ----------------------------------------------------------------- buffers
    def _alloc_surfaces(self):
        s = self.settings
        w, h = s.resolution
        self._set_size()
        check_memory(s, self.device)
        self.surfaces = [cl.Buffer(self.device.context, MF.READ_WRITE, self.pixels * layout.SURFACE.dtype.itemsize)
                         for _ in range(2)]
        self._alloc_key = (w, h, s.samples_per_pixel)

    # the integrator's frame counter and (ReSTIR DI) reservoir ring, as attributes of the renderer
    frame = property(lambda self: self.integrator.frame,
                     lambda self, f: setattr(self.integrator, "frame", f))
    work = property(lambda self: self.integrator.work)
    final = property(lambda self: self.integrator.final)
    image = property(lambda self: self.integrator.image)

    def set_settings(self, settings: RenderSettings) -> None:
        """Change runtime knobs; never rebuilds kernels (except for another
        integrator). A new resolution or sample count reallocates the per-pixel buffers
        and restarts the sequence."""
        settings.validate()
        check_memory(settings, self.device)
        old = self.settings
        self.settings = settings
        if settings.integrator != old.integrator:
            self._build(INTEGRATORS[settings.integrator])
            if (settings.resolution[0], settings.resolution[1], settings.samples_per_pixel) != self._alloc_key:
                self._alloc_surfaces()
            self.integrator = INTEGRATORS[settings.integrator](self)
        elif (settings.resolution[0], settings.resolution[1], settings.samples_per_pixel) != self._alloc_key:
            self._alloc_surfaces()
            self.integrator.alloc()
            self.frame = 0
        elif settings.seed != old.seed:
            self.frame = 0

    def reset(self) -> None:
        """Start the frame sequence again (no temporal history)."""
        self.frame = 0

    def _start_frame(self, frame: int, overrides: dict | None = None) -> tuple[float, int, int, dict]:
        """Begin an integrator's frame ``frame``: its parameters uploaded (``overrides``
        as in ``_write_params``), the error counters cleared and its G-buffer traced into
        ``surfaces[frame % 2]``. Returns (t0 for ``_finish_frame``, the current and the
        previous index into the G-buffer ring, the profiling events so far)."""
        t0 = time.perf_counter()
        cur, prev = frame % 2, (frame + 1) % 2
        self._write_params(frame, overrides)
        self._clear_errors()
        return t0, cur, prev, {"gbuffer": self._gbuffer(self.surfaces[cur])}

    def _finish_frame(self, image, events: dict, frame: int, t0: float, acceptance_rate=None) -> FrameResult:
        """The FrameResult of an integrator's frame: the image buffer (RGBA float32 per
        pixel) read back, the error counters, per-stage ms from the passes' profiling
        ``events`` and the wall time since ``t0`` (time.perf_counter)."""
        img = np.empty((self.pixels, 4), np.float32)
        cl.enqueue_copy(self.device.queue, img, image)
        errors = self._read_errors()
        return FrameResult(
            image=img[:, :3].reshape(self.height, self.width, 3),
            frame=frame,
            stage_ms={k: (e.profile.end - e.profile.start) * 1e-6 for k, e in events.items()},
            wall_ms=(time.perf_counter() - t0) * 1e3,
            errors=errors,
            acceptance_rate=acceptance_rate,
            rays=self._rays,
        )

    # ----------------------------------------------------------------- passes
    def _gbuffer(self, surf):
        return self._run(passes.GBUFFER, self.pixels, surfaces=surf)

    def render_frame(self) -> FrameResult:
        """Render the next frame of the sequence; returns its image and timings."""
        return self.integrator.render_frame()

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
        return self.integrator.reservoirs(final)

    # ----------------------------------------------------------------- G-buffer and reference
    def gbuffer(self, frame: int = 0) -> np.ndarray:
        """The Surface G-buffer (H, W) of ``frame``'s camera (structured array)."""
        self._write_params(frame)
        self._clear_errors()
        self._gbuffer(self.surfaces[0])
        out = layout.SURFACE.zeros(self.pixels)
        cl.enqueue_copy(self.device.queue, out, self.surfaces[0])
        hit = out["triangle"] >= 0  # world space for the caller (render space on the device)
        out["position"][hit, :3] = (out["position"][hit, :3].astype(np.float64) + self.world_origin).astype(np.float32)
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
                  hide_emitters: bool = False, at_frame_hits: bool = False):
        """Reference estimator (no reuse): per-pixel mean and standard error (H, W, 3)
        of emitted + direct radiance over ``spp`` independent light+BSDF MIS samples,
        filtered by ``settings.pixel_filter``: ``box`` draws each sample's camera ray
        through a uniform point of the pixel (the mean estimates the box-filtered pixel
        integral, and the standard error includes the variation over the pixel),
        ``centre`` uses the pixel centre's G-buffer hit for every sample.
        ``hide_emitters`` leaves out the emission seen directly (reflected light only,
        like Mitsuba's ``hide_emitters``). ``at_frame_hits``: every sample at the
        primary hit that frame ``frame`` of a render with these settings traces (with
        ``box``, that frame's sub-pixel offset): the mean estimates emitted + direct
        radiance at that surface point, conditioned on the pixel's one camera ray, which
        is what the lighting estimators of that frame estimate. Against it, a pixel
        whose ray landed on the unlit side of an edge is not black; against the box
        reference it is (coverage, which no reuse can fix). Same as without it for
        ``centre``."""
        out = self._reference.estimate(spp, seed=seed, frame=frame, batch=batch, on_batch=on_batch,
                                       hide_emitters=hide_emitters, at_frame_hits=at_frame_hits)
        self.frame = 0  # the surfaces ring was overwritten: restart the sequence
        return out
