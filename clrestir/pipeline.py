"""The per-frame ReSTIR DI pipeline: scene upload, pass order, reservoir ring.

Pass order per frame (ALGORITHM.md §2), each a separate enqueue because every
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
import warnings
from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from . import layout, program
from .accel import build_bvh, collapse8, leaf_blocks
from .device import Device, get_device
from .errors import ClrestirError
from .lights import build_lights, light_kinds_mask
from .scene.model import Camera, Scene
from .settings import RenderSettings

LOCAL_SIZE = layout.CONSTANTS["CLR_LOCAL_SIZE"]  # fixed: PoCL compiles a kernel once per local size
MF = cl.mem_flags

PASS_FILES = (
    "passes/gbuffer.cl",
    "passes/initial.cl",
    "passes/temporal.cl",
    "passes/spatial.cl",
    "passes/shade.cl",
    "passes/reference.cl",
)
MUTATION_FILE = "passes/mutate.cl"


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


@dataclass
class FrameResult:
    """One rendered frame: linear RGB (H, W, 3), per-stage ms from profiling events."""

    image: np.ndarray
    frame: int
    stage_ms: dict = field(default_factory=dict)
    wall_ms: float = 0.0
    errors: dict = field(default_factory=dict)
    acceptance_rate: float | None = None


class SceneData:
    """The scene on the device: triangles in BVH order, shading data, materials,
    lights with their alias table, and a BVH over the emitters alone."""

    def __init__(self, device: Device, scene: Scene):
        self.device = device
        self.scene = scene
        ctx = device.context
        tri = scene.positions[scene.indices].astype(np.float32)  # (T, 3, 3)
        if tri.shape[0] == 0:
            raise ClrestirError(f"{scene.source or 'scene'}: no triangles")
        t0 = time.perf_counter()
        # Host trees are locals: once uploaded only the device copies are used (PoCL's
        # CPU buffers are host memory too, so keeping both doubled the scene's footprint).
        bvh = build_bvh(tri[:, 0], tri[:, 1], tri[:, 2])
        # The passes traverse an 8-wide tree collapsed from the binary SAH build (same
        # triangle order; leaves as Triangle4 blocks; benchmarks/bench_bvh8.py).
        bvh8 = collapse8(bvh)
        blocks = leaf_blocks(bvh8, tri[:, 0], tri[:, 1], tri[:, 2])
        self.bvh_build_s = time.perf_counter() - t0
        order = bvh.order
        tri = tri[order]
        mat_ids = scene.material_ids[order].astype(np.int32)
        idx = scene.indices[order]
        self.triangle_count = tri.shape[0]

        tris = layout.TRIANGLE.zeros(len(tri))
        tris["v0"], tris["v1"], tris["v2"] = (layout.pack_float4(tri[:, i]) for i in range(3))

        shading = layout.TRIANGLE_SHADING.zeros(len(tri))
        if scene.normals is not None:
            n = scene.normals[idx].astype(np.float32)
        else:
            ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-30)
            n = np.repeat(ng[:, None, :], 3, axis=1)
        for i in range(3):
            shading[f"n{i}"] = layout.pack_float4(n[:, i])
        if scene.uvs is not None:
            uv = scene.uvs[idx].astype(np.float32)
            shading["uv01"][:, :2], shading["uv01"][:, 2:] = uv[:, 0], uv[:, 1]
            shading["uv2"] = uv[:, 2]
        shading["material"] = mat_ids

        lights, alias, tri_light = build_lights(tri[:, 0], tri[:, 1], tri[:, 2], mat_ids, scene.materials, scene.lights)
        shading["light"] = tri_light
        self.lights_host, self.alias_host = lights, alias
        self.light_count = len(lights)
        if self.light_count == 0:
            warnings.warn(f"{scene.source or 'scene'}: the scene has no emitters; the image will be black")

        mats = layout.MATERIAL.zeros(max(len(scene.materials), 1))
        for i, m in enumerate(scene.materials):
            mats[i]["base_color"] = (*m.base_color, 1.0)
            mats[i]["emission"] = (*m.emission, 0.0)
            mats[i]["metallic"] = m.metallic
            mats[i]["roughness"] = m.roughness
            mats[i]["base_color_texture"] = m.base_color_texture if m.base_color_texture < len(scene.textures) else -1
            mats[i]["flags"] = layout.CONSTANTS["CLR_MATERIAL_DOUBLE_SIDED"] if m.double_sided else 0

        # Emitter-only BVH for BSDF candidates (see passes/initial.cl for why).
        emissive = np.nonzero(tri_light >= 0)[0]
        if len(emissive):
            lb = build_bvh(tri[emissive, 0], tri[emissive, 1], tri[emissive, 2])
            sel = emissive[lb.order]
            lb8 = collapse8(lb)
            light_nodes = lb8.nodes
            light_blocks = leaf_blocks(lb8, tri[emissive, 0], tri[emissive, 1], tri[emissive, 2])
            light_tri_light = tri_light[sel].astype(np.int32)
        else:
            # never traversed: without triangle lights the BSDF candidates are compiled out
            e = np.zeros((0, 3), np.float32)
            lb8 = collapse8(build_bvh(e, e, e))
            light_nodes, light_blocks = lb8.nodes, leaf_blocks(lb8, e, e, e)
            light_tri_light = np.full(1, -1, np.int32)

        # Features from the materials triangles actually use: a scene file may define
        # materials it never assigns, and they must not switch on code paths.
        used = [scene.materials[i] for i in np.unique(mat_ids)]
        textured = any(m.base_color_texture >= 0 for m in used) and len(scene.textures) > 0
        self.features = {
            "CLR_GGX": int(any(m.is_glossy for m in used)),
            "CLR_LIGHT_KINDS": light_kinds_mask(lights),
        }
        if textured:
            self.features["CLR_TEXTURES"] = 1
            offsets, texels = [], []
            off = 0
            for t in scene.textures:
                h, w = t.shape[:2]
                offsets.append((off, w, h, 0))
                texels.append(layout.pack_float4(t.reshape(-1, 3)[:, :3], 1.0))
                off += w * h
            self.texels = self._buf(np.concatenate(texels))
            self.tex_info = self._buf(np.array(offsets, np.int32))

        def up(a):
            return cl.Buffer(ctx, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a)) if a.nbytes else (
                cl.Buffer(ctx, MF.READ_ONLY, 16))

        self.nodes8 = up(bvh8.nodes)
        self.blocks = up(blocks)
        self.tris = up(tris)
        self.shading = up(shading)
        self.materials = up(mats)
        self.lights = up(lights if len(lights) else layout.LIGHT.zeros(1))
        self.alias = up(alias if len(alias) else layout.ALIAS_ENTRY.zeros(1))
        self.light_nodes = up(light_nodes)
        self.light_blocks = up(light_blocks)
        self.light_tri_light = up(light_tri_light)

    def _buf(self, a):
        return cl.Buffer(self.device.context, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    @property
    def texture_args(self) -> tuple:
        return (self.texels, self.tex_info) if "CLR_TEXTURES" in self.features else ()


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
    (radiance, W/(m^2 sr) per linear RGB channel) when ``mis`` is ``balance``,
    ``pairwise`` or ``defensive-pairwise`` and visibility reuse is off; see
    kernels/restir/gris.h for the conditions of each MIS mode.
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
        files = list(PASS_FILES)
        if (program.KERNEL_DIR / MUTATION_FILE).is_file():
            files.append(MUTATION_FILE)
        self.program = program.build(self.device, files, self.data.features)
        self.build_s = time.perf_counter() - t0
        self.has_mutation = MUTATION_FILE in files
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
        from .layout import CONSTANTS, MIS_MODES

        vals = dict(
            width=self.width,
            height=self.height,
            frame=cam_frame,
            seed=s.seed,
            light_count=self.data.light_count,
            initial_light_candidates=s.initial_light_candidates,
            initial_bsdf_candidates=s.initial_bsdf_candidates if self.data.features["CLR_LIGHT_KINDS"] & 1 else 0,
            visibility_reuse=int(s.visibility_reuse),
            temporal=int(s.temporal),
            temporal_cap=s.temporal_cap,
            spatial_neighbors=s.spatial_neighbors,
            spatial_radius=s.spatial_radius,
            mis=MIS_MODES[s.mis],
            mutations=s.mutations,
            mutation_step=s.mutation_step,
            mutation_independent_prob=s.mutation_independent_prob,
            mutation_hop_prob=s.mutation_hop_prob,
            mutation_visibility=int(s.mutation_visibility),
            mutation_kernel=CONSTANTS["CLR_STEP_GAUSSIAN"] if s.mutation_kernel == "gaussian" else CONSTANTS["CLR_STEP_EXPONENTIAL"],
            samples_per_pixel=s.samples_per_pixel,
            sample_index=0,
            spp=1,
            normal_threshold=s.normal_threshold,
            depth_threshold=s.depth_threshold,
            test_flags=self.test_flags,
            mutation_read_target=(CONSTANTS["CLR_READ_TARGET_RECEIVER" if s.mutation_placement == "on-read-receiver"
                                            else "CLR_READ_TARGET_NEIGHBOR"]
                                  | (CONSTANTS["CLR_READ_CANONICAL"] if s.mutation_placement == "on-read-all" else 0)),
        )
        vals.update(extra)
        for k, v in vals.items():
            p[k] = v
        cl.enqueue_copy(self.device.queue, self._params, p)

    def _launch(self, name: str, n: int, *args) -> cl.Event:
        k = self.program.kernel(name)
        gsize = ((n + LOCAL_SIZE - 1) // LOCAL_SIZE) * LOCAL_SIZE
        return k(self.device.queue, (gsize,), (LOCAL_SIZE,), *args, self._errors, self._params)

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
        d = self.data
        return self._launch("gbuffer", self.pixels, d.nodes8, d.blocks, d.tris, d.shading, d.materials, *d.texture_args,
                            surf)

    def _mutate(self, surf, res, events):
        s = self.settings
        if s.mutations == 0:
            return
        if not self.has_mutation:
            raise ClrestirError("mutations requested but the mutation kernel (kernels/passes/mutate.cl) is missing")
        d = self.data
        events["mutation"] = self._launch(
            "mutate", self.pixels * s.samples_per_pixel, d.nodes8, d.blocks, d.lights, d.alias, surf, res, self._mut_stats
        )

    def render_frame(self) -> FrameResult:
        """Render the next frame of the sequence; returns its image and timings."""
        s, d, q = self.settings, self.data, self.device.queue
        t0 = time.perf_counter()
        f = self.frame
        cur, prev = f % 2, (f + 1) % 2
        n_items = self.pixels * s.samples_per_pixel
        self._write_params(f)
        self._clear_errors()
        cl.enqueue_fill_buffer(q, self._mut_stats, np.uint32(0), 0, layout.MUTATION_STATS.dtype.itemsize)
        ev = {}
        ev["gbuffer"] = self._gbuffer(self.surfaces[cur])
        ev["initial"] = self._launch(
            "initial_candidates", n_items, d.nodes8, d.blocks, d.light_nodes, d.light_blocks, d.light_tri_light,
            d.lights, d.alias, self.surfaces[cur], self.work,
        )
        if s.mutation_placement == "before-temporal":
            self._mutate(self.surfaces[cur], self.work, ev)
        if s.temporal and f > 0:
            ev["temporal"] = self._launch(
                "temporal_reuse", n_items, d.lights, d.alias, self.surfaces[cur], self.surfaces[prev],
                self.final[prev], self.work,
            )
        if s.mutation_placement == "after-temporal":
            self._mutate(self.surfaces[cur], self.work, ev)
        on_read = s.mutation_placement.startswith("on-read") and s.mutations > 0
        if on_read:  # every borrowed copy mutated by the receiver's chain (restir/mutation.h)
            ev["spatial"] = self._launch(
                "spatial_reuse_mutate", n_items, d.nodes8, d.blocks, d.lights, d.alias, self.surfaces[cur], self.work,
                self.final[cur], self._mut_stats,
            )
        else:
            ev["spatial"] = self._launch(
                "spatial_reuse", n_items, d.lights, d.alias, self.surfaces[cur], self.work, self.final[cur]
            )
        if s.mutation_placement == "after-spatial":
            self._mutate(self.surfaces[cur], self.final[cur], ev)
        ev["shade"] = self._launch(
            "shade", self.pixels, d.nodes8, d.blocks, d.lights, d.alias, self.surfaces[cur], self.final[cur], self.image
        )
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

    def reference(self, spp: int, seed: int = 0, frame: int = 0, batch: int = 64, on_batch=None):
        """Reference estimator (no reuse): per-pixel mean and standard error (H, W, 3)
        of emitted + direct radiance over ``spp`` independent light+BSDF MIS samples."""
        if spp < 1:
            raise ClrestirError(f"spp: must be >= 1, got {spp}")
        d, q = self.data, self.device.queue
        ctx = self.device.context
        sum_buf = cl.Buffer(ctx, MF.READ_WRITE, self.pixels * 16)
        sq_buf = cl.Buffer(ctx, MF.READ_WRITE, self.pixels * 16)
        cl.enqueue_fill_buffer(q, sum_buf, np.float32(0), 0, self.pixels * 16)
        cl.enqueue_fill_buffer(q, sq_buf, np.float32(0), 0, self.pixels * 16)
        self._write_params(frame)
        self._clear_errors()
        self._gbuffer(self.surfaces[0])
        done, launch = 0, 0
        while done < spp:
            n = min(batch, spp - done)
            self._write_params(frame, seed=seed, frame=launch, spp=n)
            self._launch("reference", self.pixels, d.nodes8, d.blocks, d.shading, d.lights, d.alias,
                         self.surfaces[0], sum_buf, sq_buf)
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
