"""The mutation toy: the production ``mutate`` kernel on many independent chains that
share one hand-made shading point (a 1-row "image" whose every pixel holds the same
surface) below three emitter triangles of different areas, radiances and
orientations. The target there is known in closed form on the host (Lambert,
``toy_target``), so exact samples of p-hat can be drawn by rejection
(``exact_samples``) and histogrammed against its integral per cell
(``histogram``, ``expected_cells``). Used by tests/di/test_mutation.py and
tests/di/test_mutation_visibility.py."""

import numpy as np
import pyopencl as cl
import pytest

from clrestir import layout, passes
from clrestir.accel import build_bvh, collapse8, leaf_blocks
from clrestir.lights import build_light_bvh, build_lights
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.scene.model import Material
from probes import DeclaredPass, upload
from stat_tools import integrate_cells

C = layout.CONSTANTS
MF = cl.mem_flags
LOCAL = 64

# --------------------------------------------------------------------------------------
# Toy: shading point at the origin, normal +z, grey Lambert albedo; three one-sided
# emitters above it facing down. Areas 2, 0.125 and ~0.56; radiances differ so that
# the power-proportional light sampler is far from p-hat.
ALBEDO = 0.5
SP = np.zeros(3)
NX = np.array([0.0, 0.0, 1.0])
TRIS = np.array(
    [
        [[-1.5, -1.0, 2.0], [0.5, -1.0, 2.0], [-1.5, 1.0, 2.0]],  # area 2, far, dim
        [[0.3, 0.2, 0.8], [0.8, 0.2, 0.8], [0.3, 0.7, 0.8]],  # area 0.125, near, bright
        [[0.8, -0.8, 1.2], [1.8, -0.5, 1.8], [1.0, 0.4, 1.4]],  # tilted
    ],
    np.float64,
)
RADIANCE = [(1.0, 1.0, 1.0), (8.0, 6.0, 4.0), (0.5, 2.0, 1.0)]
UV_BINS = 8


def _orient_down(t):
    t = t.copy()
    for i in range(len(t)):
        n = np.cross(t[i, 1] - t[i, 0], t[i, 2] - t[i, 0])
        if np.dot(n, SP - t[i, 0]) < 0:  # emit towards the shading point
            t[i, [1, 2]] = t[i, [2, 1]]
    return t


TRIS = _orient_down(TRIS)


def lum(rgb):
    return float(np.dot(rgb, LUMINANCE_WEIGHTS))


def warp(i, u, v):
    """Square-root warp of lights.h: (u, v) -> point on triangle i."""
    p0, p1, p2 = TRIS[i]
    s = np.sqrt(u)
    b1 = v * s
    b2 = s - b1
    return p0 + b1[:, None] * (p1 - p0) + b2[:, None] * (p2 - p0)


AREAS = np.array([0.5 * np.linalg.norm(np.cross(t[1] - t[0], t[2] - t[0])) for t in TRIS])
NORMALS = np.array([np.cross(t[1] - t[0], t[2] - t[0]) / (2 * a) for t, a in zip(TRIS, AREAS)])
LE = np.array([lum(r) for r in RADIANCE])


def toy_target(i, u, v):
    """p-hat per unit area of triangle i at (u, v): lum(Le) albedo/pi cos_x cos_y / d^2."""
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    p = warp(i, u, v)
    d = p - SP
    d2 = np.sum(d * d, axis=1)
    wi = d / np.sqrt(d2)[:, None]
    cx = wi @ NX
    cy = -(wi @ NORMALS[i])  # emitter faces the shading point
    ok = (cx > 0) & (cy > 0)
    return np.where(ok, LE[i] * ALBEDO / np.pi * np.maximum(cx, 0) * np.maximum(cy, 0) / d2, 0.0)


def toy_target_uv(i, u, v):
    """p-hat per unit (u, v) of triangle i: p-hat_A * A_i (warp Jacobian)."""
    return toy_target(i, u, v) * AREAS[i]


def exact_samples(n, rng):
    """n exact samples (light, u, v) of p-hat by rejection from uniform (index, u, v)."""
    s = np.linspace(0, 1, 401)
    grid_u, grid_v = np.meshgrid(s**2, s, indexing="ij")
    bound = 1.1 * max(toy_target_uv(i, grid_u.ravel(), grid_v.ravel()).max() for i in range(3))
    out_l, out_u, out_v = [], [], []
    got = 0
    while got < n:
        m = 4 * n
        li = rng.integers(0, 3, m)
        u, v = rng.random(m), rng.random(m)
        t = np.empty(m)
        for i in range(3):
            sel = li == i
            t[sel] = toy_target_uv(i, u[sel], v[sel])
        assert t.max() <= bound, "rejection bound too small"
        keep = rng.random(m) * bound < t
        out_l.append(li[keep]), out_u.append(u[keep]), out_v.append(v[keep])
        got += int(keep.sum())
    return np.concatenate(out_l)[:n], np.concatenate(out_u)[:n], np.concatenate(out_v)[:n]


def expected_cells(n):
    """Expected counts over (triangle, u bin, v bin) of n samples of p-hat (uv measure)."""
    edges = np.linspace(0, 1, UV_BINS + 1)
    cells = np.stack([integrate_cells(lambda u, v, i=i: toy_target_uv(i, u, v), edges, edges, order=8) for i in range(3)])
    return cells / cells.sum() * n


def histogram(light, u, v):
    b = lambda x: np.minimum((x * UV_BINS).astype(int), UV_BINS - 1)  # noqa: E731
    idx = (light * UV_BINS + b(u)) * UV_BINS + b(v)
    return np.bincount(idx, minlength=3 * UV_BINS * UV_BINS).astype(np.float64)


class Toy:
    """The production mutate kernel on n chains at the toy shading point, launched
    through its declaration (passes.MUTATE) with buffers bound by name."""

    def __init__(self, device):
        self.device = device
        mats = [Material(emission=r) for r in RADIANCE]
        t32 = TRIS.astype(np.float32)
        self.lights, self.alias, _ = build_lights(t32[:, 0], t32[:, 1], t32[:, 2], np.arange(3), mats, [])
        self.light_tree, self.alias["bvh_path"] = build_light_bvh(self.lights)  # light_sampler bvh
        assert len(self.lights) == 3
        np.testing.assert_allclose(self.lights["area"], AREAS, rtol=1e-5)
        b8 = collapse8(build_bvh(t32[:, 0], t32[:, 1], t32[:, 2]))
        ctx = device.context
        # the passes' tree: BVH8 nodes and Triangle4 leaf blocks
        self.scene = {"nodes": upload(device, b8.nodes), "blocks": upload(device, leaf_blocks(b8, t32[:, 0], t32[:, 1], t32[:, 2])),
                      "lights": upload(device, self.lights), "alias": upload(device, self.alias),
                      "light_tree": upload(device, self.light_tree)}
        # Built like the pipeline, but with the Lambert-only BSDF (the CLR_BSDF_KINDS default).
        self.mutate = DeclaredPass(device, passes.MUTATE, {"CLR_LIGHT_KINDS": 1})
        self.errors = cl.Buffer(ctx, MF.READ_WRITE, 4 * C["CLR_ERR_COUNT"])
        self.stats = cl.Buffer(ctx, MF.READ_WRITE, layout.MUTATION_STATS.dtype.itemsize)

    def pdf_src(self, light, u, v):
        """Light sampler density at (light, u, v), area measure: pmf / A."""
        return self.alias["pmf"][light].astype(np.float64) / AREAS[light]

    def run(self, light, u, v, ucw, steps, seed=1, stats_start=(0, 0), **knobs):
        """Mutate reservoirs (light, u, v, ucw); returns (reservoirs, acceptance rate).
        The kernel adds to 64-bit counts starting at ``stats_start`` (proposals,
        accepts); the raw MutationStats record is kept in ``self.last_stats``."""
        n = light.size
        q = self.device.queue
        surf = layout.SURFACE.zeros(n)
        surf["position"] = (0.0, 0.0, 0.0, 1.0)
        surf["geo_normal"] = (*NX, 0.0)
        surf["shading_normal"] = (*NX, 0.0)
        surf["base_color"] = (ALBEDO, ALBEDO, ALBEDO, 0.0)
        surf["emission"] = (0.0, 0.0, 0.0, 1.0)
        surf["depth"] = 1.0
        surf["triangle"] = 0
        res = layout.RESERVOIR.zeros(n)
        res["light"], res["u"], res["v"], res["ucw"] = light, u, v, ucw
        t = np.zeros(n)
        for i in range(3):
            t[light == i] = toy_target(i, u[light == i], v[light == i])
        res["target"], res["weight_sum"], res["confidence"] = t, ucw * t, 1.0
        p = layout.FRAME_PARAMS.zeros(1)
        p["cam_origin"] = (0.3, 0.2, 5.0, 0.0)
        p["width"], p["height"], p["samples_per_pixel"] = n, 1, 1
        p["seed"], p["frame"], p["light_count"] = seed, 0, 3
        m = layout.MUTATION_PARAMS.zeros(1)
        m["steps"] = steps
        m["step"] = knobs.get("step", 0.1)
        m["adaptive_step"] = knobs.get("step", 0.1)  # "step" is the walk's scale in whichever mode the toy runs
        m["independent_prob"] = knobs.get("independent_prob", 0.0)
        m["hop_prob"] = knobs.get("hop_prob", 0.0)
        m["step_kernel"] = C["CLR_STEP_EXPONENTIAL"] if knobs.get("exponential") else C["CLR_STEP_GAUSSIAN"]
        m["step_mode"] = C["CLR_STEP_MODE_ADAPTIVE"] if knobs.get("adaptive") else C["CLR_STEP_MODE_FIXED"]
        p["test_flags"] = knobs.get("test_flags", 0)
        p["light_sampler"] = C["CLR_LIGHT_SAMPLER_BVH"] if knobs.get("light_sampler") == "bvh" else 0
        m["visibility"] = int(knobs.get("visibility", False))
        rbuf = upload(self.device, res, MF.READ_WRITE)
        cl.enqueue_fill_buffer(q, self.errors, np.uint32(0), 0, 4 * C["CLR_ERR_COUNT"])
        ms = layout.MUTATION_STATS.zeros(1)
        for name, v0 in zip(("proposals", "accepts"), stats_start):
            ms[f"{name}_lo"], ms[f"{name}_hi"] = v0 & 0xFFFFFFFF, v0 >> 32
        cl.enqueue_copy(q, self.stats, ms)
        g = (n + LOCAL - 1) // LOCAL * LOCAL
        self.mutate(g, LOCAL, **self.scene, surfaces=upload(self.device, surf), reservoirs=rbuf, stats=self.stats,
                    mutation=upload(self.device, m), errors=self.errors, params=upload(self.device, p))
        cl.enqueue_copy(q, res, rbuf)
        err = np.zeros(C["CLR_ERR_COUNT"], np.uint32)
        cl.enqueue_copy(q, ms, self.stats)
        self.last_stats = ms
        st = [c - c0 for c, c0 in zip(layout.mutation_counts(ms), stats_start)]
        cl.enqueue_copy(q, err, self.errors)
        assert not err.any(), dict(zip(layout.ERRORS, err))
        if knobs.get("visibility"):
            # with visibility, chains whose start the kernel finds occluded (host and
            # device disagree only for points grazing an occluder's edge) stay put
            assert st[0] >= 0.999 * steps * n and st[0] % steps == 0, st[0]
        else:
            assert st[0] == steps * n, "every chain with W > 0 and p-hat > 0 makes k proposals"
        return res, st[1] / st[0]


# The module-scoped fixtures of the toy's tests (tests/di/test_mutation*.py import them):
# the toy on the test device, and 120 k exact samples of its p-hat as the chains' start.
@pytest.fixture(scope="module")
def toy(device):
    return Toy(device)


@pytest.fixture(scope="module")
def start():
    return exact_samples(120_000, np.random.default_rng(11))
