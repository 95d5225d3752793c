"""The one definition of every struct shared between Python and OpenCL C.

Each struct is declared once here as a list of fields with explicit padding; from it
we derive the numpy dtype used on the host and the C declaration used by the kernels
(``clr_layout.h``, generated when a program is built and never committed).
``tests/host/test_layout.py`` checks every struct against the device's own ``sizeof`` and
``offsetof``.

Only 4-byte scalars, ``float4``/``uint4``/``int4`` and fixed arrays of 4-byte scalars
are allowed (no ``bool``, enums, ``size_t`` or ``float3``: their sizes are
compiler-defined, and ``float3`` is 16 bytes in buffers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# scalar C type -> (numpy base type, lanes)
_TYPES = {
    "float": (np.float32, 1),
    "int": (np.int32, 1),
    "uint": (np.uint32, 1),
    "float2": (np.float32, 2),
    "int2": (np.int32, 2),
    "uint2": (np.uint32, 2),
    "float4": (np.float32, 4),
    "int4": (np.int32, 4),
    "uint4": (np.uint32, 4),
}


def _comment(text: str, where: str) -> str:
    """A doc string as the body of a C block comment: "/*" inside one makes every
    driver warn on every build, and "*/" would end it early."""
    if "/*" in text or "*/" in text:
        raise ValueError(f"layout doc of {where} contains a C comment delimiter: {text!r}")
    return text


@dataclass(frozen=True)
class Field:
    name: str
    ctype: str
    doc: str
    count: int = 1  # fixed array length for scalar types


@dataclass(frozen=True)
class Struct:
    name: str
    doc: str
    fields: tuple[Field, ...]

    @property
    def dtype(self) -> np.dtype:
        names, formats, offsets = [], [], []
        off = 0
        for f in self.fields:
            base, lanes = _TYPES[f.ctype]
            size = 4 * lanes
            # OpenCL vector types are aligned to their size (float2: 8, float4: 16).
            align = size if lanes > 1 else 4
            if off % align:
                raise ValueError(f"{self.name}.{f.name} is misaligned; add explicit padding")
            shape = (lanes,) if lanes > 1 else ()
            if f.count > 1:
                if lanes > 1:
                    shape = (f.count, lanes)
                else:
                    shape = (f.count,)
            names.append(f.name)
            formats.append((base, shape) if shape else base)
            offsets.append(off)
            off += size * f.count
        max_align = max((4 * _TYPES[f.ctype][1] if _TYPES[f.ctype][1] > 1 else 4) for f in self.fields)
        if off % max_align:
            raise ValueError(f"{self.name} size {off} is not a multiple of {max_align}; pad it")
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})

    def c_declaration(self) -> str:
        lines = [f"/* {_comment(self.doc, self.name)} */", "typedef struct {"]
        for f in self.fields:
            arr = f"[{f.count}]" if f.count > 1 else ""
            lines.append(f"    {f.ctype} {f.name}{arr}; /* {_comment(f.doc, f'{self.name}.{f.name}')} */")
        lines.append(f"}} {self.name};")
        return "\n".join(lines)

    def zeros(self, n: int) -> np.ndarray:
        return np.zeros(n, dtype=self.dtype)


def _s(name, doc, *fields):
    return Struct(name, doc, tuple(Field(*f) for f in fields))


# --------------------------------------------------------------------------------------
# Geometry
TRIANGLE = _s(
    "Triangle",
    "World-space triangle for intersection, in BVH leaf order.",
    ("v0", "float4", "vertex 0, w unused"),
    ("v1", "float4", "vertex 1, w unused"),
    ("v2", "float4", "vertex 2, w unused"),
)

TRIANGLE_SHADING = _s(
    "TriangleShading",
    "Per-triangle shading data, same order as Triangle.",
    ("n0", "float4", "shading normal at vertex 0 (unit), w unused"),
    ("n1", "float4", "shading normal at vertex 1"),
    ("n2", "float4", "shading normal at vertex 2"),
    ("uv01", "float4", "texture coordinates of vertices 0 and 1 (u0, v0, u1, v1)"),
    ("uv2", "float2", "texture coordinates of vertex 2"),
    ("material", "int", "index into the Material buffer"),
    ("light", "int", "index into the Light buffer if the triangle emits, else -1"),
)

BVH_NODE = _s(
    "BvhNode",
    "BVH2 node holding both children's bounds (80 bytes). A child "
    "index >= 0 is an inner node; a negative one encodes a leaf as ~first with the "
    "triangle count in the matching *_count field.",
    ("lmin", "float4", "left child bounds min; w unused"),
    ("lmax", "float4", "left child bounds max; w unused"),
    ("rmin", "float4", "right child bounds min; w unused"),
    ("rmax", "float4", "right child bounds max; w unused"),
    ("left", "int", "left child node index, or ~first_triangle for a leaf"),
    ("right", "int", "right child node index, or ~first_triangle for a leaf"),
    ("left_count", "uint", "triangles in the left leaf (0 for an inner child)"),
    ("right_count", "uint", "triangles in the right leaf (0 for an inner child)"),
)

BVH8_NODE = _s(
    "Bvh8Node",
    "BVH8 node (kernels/scene/bvh8.h; 256 bytes, read there as float8/int8 lanes): lane i "
    "of every 8-vector is child i. An empty lane has child -1, count 0 and an empty box.",
    ("bounds", "float4", "children's min x, min y, min z, max x, max y, max z, two float4 (lanes 0-3, 4-7) each", 12),
    ("child", "int4", ">= 0 inner node index, < 0 a leaf as ~first Triangle4 block (lanes 0-3, 4-7)", 2),
    ("count", "uint4", "leaf: Triangle4 block count; inner: prefetch hint (first leaf block of the child << 4) | "
     "min(its leaf block count, 15); empty: 0 (lanes 0-3, 4-7)", 2),
)

TRIANGLE4 = _s(
    "Triangle4",
    "Four leaf triangles of a BVH8 (kernels/scene/bvh8.h) as vector lanes, for the 4-wide "
    "watertight test without a transpose. Lanes not in use repeat lane 0 and have id -1.",
    ("p", "float4", "p[3 * v + a]: coordinate a (x, y, z) of vertex v (0, 1, 2) of the four triangles", 9),
    ("id", "int4", "BVH-order triangle index of each lane (as in Triangle), -1 for an unused lane"),
)

# --------------------------------------------------------------------------------------
# Materials and lights
MATERIAL = _s(
    "Material",
    "One material: its BSDF (kernels/scene/bsdf.h), emission and texture.",
    ("base_color", "float4", "linear RGB base colour (albedo), w unused"),
    ("emission", "float4", "emitted radiance, W/(m^2 sr) per RGB channel, strength applied; w unused"),
    ("metallic", "float", "0 dielectric .. 1 metal (CLR_BSDF_METALLIC_ROUGHNESS; 0 for Lambert)"),
    ("roughness", "float", "perceptual roughness; GGX alpha = roughness^2, clamped in the kernel (1 for Lambert)"),
    ("base_color_texture", "int", "index into the texture table, -1 if none"),
    ("flags", "uint", "CLR_MATERIAL_* bits"),
    ("bsdf", "uint", "CLR_BSDF_LAMBERT or CLR_BSDF_METALLIC_ROUGHNESS: fixed by the material alone"),
    ("pad0", "uint", "padding"),
    ("pad1", "uint", "padding"),
    ("pad2", "uint", "padding"),
)

LIGHT = _s(
    "Light",
    "One emitter: an emissive triangle, a point light or a spot light.",
    ("p0", "float4", "triangle vertex 0, w = unit normal x | point/spot position"),
    ("p1", "float4", "triangle vertex 1, w = unit normal y | spot axis (unit, direction of emission), w = cos(outer cone)"),
    ("p2", "float4", "triangle vertex 2, w = unit normal z | spot: w = cos(inner cone)"),
    ("emission", "float4", "triangle: radiance W/(m^2 sr); point/spot: intensity W/sr; per RGB channel"),
    ("kind", "uint", "CLR_LIGHT_TRIANGLE, CLR_LIGHT_POINT or CLR_LIGHT_SPOT"),
    ("triangle", "int", "triangle index (BVH order) of an emissive triangle, else -1"),
    ("flags", "uint", "CLR_LIGHT_DOUBLE_SIDED"),
    ("area", "float", "triangle area in m^2 (0 for punctual lights)"),
)

ALIAS_ENTRY = _s(
    "AliasEntry",
    "Per-light sampling tables: the Walker/Vose alias table over lights, proportional to emitted "
    "power (column i: threshold, alias), light i's power pmf and its path in the light BVH.",
    ("threshold", "float", "keep this entry if u < threshold, else take alias"),
    ("alias", "uint", "alternative light index"),
    ("pmf", "float", "probability of picking this light (counting measure)"),
    ("bvh_path", "uint", "light_sampler bvh: this light's lanes from the light BVH's root, 2 bits per level from bit 0, under a leading 1 bit that marks the end"),
)

LIGHT_BVH_NODE = _s(
    "LightBvhNode",
    "An internal node of the 4-wide light-bounds BVH (light_sampler bvh; "
    "clrestir.lights.build_light_bvh, kernels/scene/light_bvh.h), its four children's "
    "bounds in lanes x, y, z, w (structure of arrays: one float4 operation bounds all "
    "four). The root is node 0. An unused lane has phi 0.",
    ("cx", "float4", "children's bounding-sphere centres, x"),
    ("cy", "float4", "children's bounding-sphere centres, y"),
    ("cz", "float4", "children's bounding-sphere centres, z"),
    ("radius", "float4", "children's bounding-sphere radii (rounded up)"),
    ("phi", "float4", "children's importance scale: summed luminance intensity (W/sr), normalised to 1 at the root"),
    ("ax", "float4", "children's normal-cone axes (unit), x"),
    ("ay", "float4", "children's normal-cone axes, y"),
    ("az", "float4", "children's normal-cone axes, z"),
    ("cos_o", "float4", "cos(theta_o), the normal cones' half-angles"),
    ("sin_o", "float4", "sin(theta_o)"),
    ("cos_e", "float4", "cos(theta_e), the emission spread beyond the cone"),
    ("child", "int4", ">= 0: internal node index; < 0: the leaf of light -1 - child"),
    ("flags", "uint4", "CLR_LIGHT_BVH_TWO_SIDED: the cone is mirrored too (a double-sided emitter below)"),
)

MUTATION_STATS = _s(
    "MutationStats",
    "The mutation pass's per-frame counts as 64-bit numbers in two uint words each "
    "(OpenCL 1.2 has no portable 64-bit atomics; kernels/passes/di/mutate.cl carries "
    "into the high word): 2^32 proposals are only 1024^2 pixels x 4096 mutations.",
    ("proposals_lo", "uint", "Metropolis-Hastings proposals, low 32 bits"),
    ("proposals_hi", "uint", "high 32 bits"),
    ("accepts_lo", "uint", "accepted proposals, low 32 bits"),
    ("accepts_hi", "uint", "high 32 bits"),
)

# --------------------------------------------------------------------------------------
# Per-pixel buffers
SURFACE = _s(
    "Surface",
    "G-buffer entry: the primary hit of a pixel. shading_normal.w = the material's bsdf (CLR_BSDF_*) as a float.",
    ("position", "float4", "render-space hit point (world minus Renderer.world_origin); w = hit distance t along the primary ray"),
    ("geo_normal", "float4", "geometric normal (unit), facing the camera ray; w: ray origin offset (bvh_hit_point)"),
    ("shading_normal", "float4", "interpolated shading normal (unit), same hemisphere as geo_normal"),
    ("base_color", "float4", "linear RGB albedo; w = metallic"),
    ("emission", "float4", "emitted radiance towards the camera W/(m^2 sr); w = perceptual roughness"),
    ("motion", "float2", "offset from this pixel's centre to the previous frame's pixel for history (centre filter: to the point's projection; box: to the centre of the pixel whose jittered sample is nearest it), px"),
    ("depth", "float", "view-space depth along the camera axis, scene units"),
    ("triangle", "int", "hit triangle (BVH order), -1 for a miss"),
)

RESERVOIR = _s(
    "Reservoir",
    "One reservoir sample: a light point (light, u, v) with its weights (32 bytes).",
    ("light", "int", "light index, -1 for an empty reservoir"),
    ("u", "float", "first coordinate in the emitter's unit square (square-root warp), [0,1)"),
    ("v", "float", "second coordinate in the emitter's unit square, [0,1)"),
    ("target", "float", "p-hat of the sample at the owning pixel, per unit area of the emitter (counting measure for punctual lights)"),
    ("weight_sum", "float", "sum of resampling weights streamed into this reservoir"),
    ("ucw", "float", "unbiased contribution weight W of the sample, per unit area (1/area measure)"),
    ("confidence", "float", "confidence weight M (effective sample count), capped"),
    ("flags", "uint", "CLR_RES_VISIBLE: `target` includes visibility (the sample was seen unoccluded from the owning pixel)"),
)

# ReSTIR PT (kernels/restir/pt/, docs/restir-pt.md). float3 quantities are float[3]
# arrays (float3 is 16 bytes in buffers): the struct stays at 96 bytes per pixel.
PATH_RESERVOIR = _s(
    "PathReservoir",
    "One ReSTIR PT reservoir sample: a path x_1 .. x_n of the owning pixel, stored as its "
    "random-replay seed (prefix) plus its reconnection vertex x_k and what follows it "
    "(kernels/restir/pt/path.h; 96 bytes).",
    ("seed", "uint", "random-replay key: u(b, d) = hash(seed, bounce b, dimension d) regenerates every "
     "primary-sample-space number of the path (kernels/restir/pt/path.h pt_u)"),
    ("flags", "uint", "bits 0-3 path length n (vertices after the camera, Mitsuba's depth), bits 4-7 "
     "reconnection index k (0: none, pure random replay), CLR_PT_NEE: the path ends with next-event "
     "estimation at x_(n-1), CLR_PT_DELTA_LIGHT: that light is punctual"),
    ("rc_triangle", "int", "triangle (BVH order) of the reconnection vertex x_k, -1 if none"),
    ("rc_b1", "float", "barycentric b1 of x_k on rc_triangle (full precision)"),
    ("rc_b2", "float", "barycentric b2 of x_k"),
    ("rc_wi", "float", "unit direction leaving x_k: to x_(k+1) or to the NEE light point (unused when k = n)", 3),
    ("rc_radiance", "float", "RGB radiance cached after x_k, MIS weight at x_k divided out "
     "(restir/pt/path.h: the suffix's contribution, Le / p_light for NEE from x_k, Le for a hit)", 3),
    ("light_pdf", "float", "k = n-1: the light's solid-angle pdf at x_k (pmf for a punctual light); k = n: "
     "the emitter's area pdf at x_k, re-projected at every new x_(k-1)"),
    ("pdf_prev", "float", "solid-angle BSDF pdf at x_(k-1) of the direction to x_k (the path's own x_(k-1))"),
    ("geo", "float", "|cos(n_g(x_k), x_(k-1) - x_k)| / |x_k - x_(k-1)|^2 of the path's own x_(k-1)"),
    ("pdf_rc", "float", "solid-angle BSDF pdf at x_k of rc_wi given the path's own incident direction"),
    ("integrand", "float", "RGB path contribution F (primary-sample-space integrand) at the owning pixel", 3),
    ("target", "float", "p-hat = luminance(integrand)"),
    ("weight_sum", "float", "sum of resampling weights streamed into this reservoir"),
    ("confidence", "float", "confidence weight M, capped"),
    ("ucw", "float", "unbiased contribution weight W (inverse primary-sample-space measure)"),
    ("pss", "float", "the two direction numbers u(1, BSDF).xy of the path's first bounce (at x_1), stored "
     "explicitly so that the mutation pass can move them in primary sample space (kernels/restir/pt/mutation.h); "
     "every other number comes from `seed`", 2),
)

PT_PARAMS = _s(
    "PtParams",
    "What only the ReSTIR PT passes read (kernel argument `pt_params`; the .cl files in passes/pt): the "
    "frame (image, cameras, seed, lights) is in FrameParams (`params`), temporal and spatial "
    "reuse's knobs in TemporalParams and SpatialParams, as for DI.",
    ("max_depth", "uint", "longest path, vertices after the camera (Mitsuba: 1 emitters seen, 2 direct, 3 one "
     "indirect bounce)"),
    ("min_depth", "uint", "shortest path counted: 1, or 3 for indirect-only"),
    ("rc_roughness", "float", "a vertex is rough (reconnectible) if Lambert or perceptual roughness > this"),
    ("rc_min_distance", "float", "reconnection needs |x_k - x_(k-1)| >= this, scene units"),
    ("test_flags", "uint", "CLR_PT_TEST_* bits: deliberately wrong variants for negative controls"),
)

# --------------------------------------------------------------------------------------
# Parameters
def _camera_fields(prefix: str, what: str):
    return [
        (f"{prefix}origin", "float4", f"{what} camera eye; w unused"),
        (f"{prefix}forward", "float4", f"{what} camera unit forward; w unused"),
        (f"{prefix}right", "float4", f"{what} camera right * aspect * tan(fov/2); w unused"),
        (f"{prefix}up", "float4", f"{what} camera up * tan(fov/2); w unused"),
    ]


FRAME_PARAMS = _s(
    "FrameParams",
    "What every pass of a frame reads (kernel argument `params`); runtime values, changing "
    "them never rebuilds a kernel. Each stage's own knobs are in its stage struct below.",
    *_camera_fields("cam_", "current"),
    *_camera_fields("prev_cam_", "previous frame's"),
    ("width", "uint", "image width, px"),
    ("height", "uint", "image height, px"),
    ("frame", "uint", "frame index in the sequence (the reference: the launch index)"),
    ("seed", "uint", "user seed; hashed with pixel, frame, pass and dimension"),
    ("light_count", "uint", "number of entries in the Light buffer"),
    ("samples_per_pixel", "uint", "R: reservoir samples per pixel (work item = sample * pixels + pixel)"),
    ("test_flags", "uint", "CLR_TEST_* bits: deliberately wrong variants for negative-control tests"),
    ("pixel_filter", "uint", "CLR_PIXEL_FILTER_BOX (jittered primary rays) or CLR_PIXEL_FILTER_CENTRE"),
    ("jitter", "float2", "box filter: this frame's Halton point in [0,1)^2, rotated per pixel into its ray's offset (scene/camera.h)"),
    ("prev_jitter", "float2", "box filter: the previous frame's Halton point (its G-buffer's offsets)"),
    ("light_sampler", "uint", "CLR_LIGHT_SAMPLER_POWER (alias table) or CLR_LIGHT_SAMPLER_BVH (light-bounds BVH)"),
    ("pad0", "uint", "padding"),
    ("pad1", "uint", "padding"),
    ("pad2", "uint", "padding"),
)

# Per-stage structs (RTXDI's ReSTIRDIParameters.h has one per stage): each pass kernel
# takes `params` and its own stage's struct, under the argument name PARAMS gives it,
# so a stage's knobs are read only where they are meant. Filled from the knob table
# (clrestir/knobs.py), whose rows name "argument.field".
INITIAL_PARAMS = _s(
    "InitialParams",
    "Initial candidates (passes/di/initial.cl; kernel argument `initial`).",
    ("light_candidates", "uint", "N_L: light-sampled candidates per pixel"),
    ("bsdf_candidates", "uint", "N_B: BSDF-sampled candidates per pixel (0 without triangle emitters)"),
    ("visibility_reuse", "uint", "1: trace a shadow ray to the initial pick and drop it if occluded"),
    ("candidate_visibility", "uint", "1: a shadow ray per candidate, resampled with target p-hat * V"),
    ("disocclusion_light_candidates", "uint", "N_L of a pixel whose temporal reuse finds no history this frame "
     "(used when > light_candidates; passes/di/initial.cl)"),
    ("temporal", "uint", "1: temporal reuse runs (from frame 1 on), so the disocclusion test applies"),
)

TEMPORAL_PARAMS = _s(
    "TemporalParams",
    "Temporal reuse (passes/di/temporal.cl; kernel argument `temporal`).",
    ("cap", "float", "H: previous confidence capped at H * current confidence"),
    ("mis", "uint", "CLR_MIS_CONSTANT, _BALANCE, _PAIRWISE or _DEFENSIVE_PAIRWISE"),
    ("normal_threshold", "float", "history rejected if dot(n_q, n_r) < this"),
    ("depth_threshold", "float", "history rejected if |d_q - d_r| > this * d_q"),
    ("visibility", "uint", "1: temporal reuse's targets (resampling and MIS) include visibility (kernels/restir/di/gris.h)"),
)

SPATIAL_PARAMS = _s(
    "SpatialParams",
    "Spatial reuse (passes/di/spatial.cl; kernel argument `spatial`).",
    ("neighbors", "uint", "n: spatial neighbours per pixel (0 disables spatial reuse)"),
    ("radius", "float", "r: radius of the neighbour disk, px"),
    ("mis", "uint", "CLR_MIS_CONSTANT, _BALANCE, _PAIRWISE or _DEFENSIVE_PAIRWISE"),
    ("normal_threshold", "float", "neighbour rejected if dot(n_q, n_r) < this"),
    ("depth_threshold", "float", "neighbour rejected if |d_q - d_r| > this * d_q"),
    ("round", "uint", "which spatial reuse round this launch is (0 .. spatial_rounds-1): keys its random streams"),
    ("visibility", "uint", "1: spatial reuse's targets (resampling and MIS) include visibility (kernels/restir/di/gris.h)"),
)

MUTATION_PARAMS = _s(
    "MutationParams",
    "MCMC mutations (passes/di/mutate.cl, and the on-read chains of spatial_reuse_mutate; "
    "kernel argument `mutation`; kernels/restir/di/mutation.h).",
    ("steps", "uint", "k: Metropolis-Hastings steps per reservoir sample"),
    ("step", "float", "fixed random-walk scale: in the emitter's (u,v) square (DI), in primary sample space (PT)"),
    ("adaptive_step", "float", "adaptive random walk (DI): angular step in units of the BSDF lobe's width "
     "(kernels/restir/di/mutation.h mutation_walk_scale)"),
    ("independent_prob", "float", "probability of an independence move (fresh light sample)"),
    ("hop_prob", "float", "probability of a triangle hop: same (u,v) on a uniformly chosen emissive triangle"),
    ("visibility", "uint", "1: the mutation target includes visibility (one shadow ray per step)"),
    ("step_kernel", "uint", "CLR_STEP_GAUSSIAN or CLR_STEP_EXPONENTIAL"),
    ("read_target", "uint", "on-read mutation: CLR_READ_TARGET_NEIGHBOR or _RECEIVER, | CLR_READ_CANONICAL"),
    ("step_mode", "uint", "CLR_STEP_MODE_FIXED (walk scale = step) or CLR_STEP_MODE_ADAPTIVE (scale from adaptive_step; "
     "kernels/restir/di/mutation.h)"),
)

PATH_PARAMS = _s(
    "PathParams",
    "The path reference (passes/path/reference.cl; kernel argument `path`).",
    ("spp", "uint", "samples per pixel in this launch"),
    ("hide_emitters", "uint", "1 leaves out the emission seen at the primary hit (paths of 1 segment)"),
    ("max_depth", "uint", "longest path in segments (Mitsuba's max_depth: 1 emitters seen, 2 direct, ...)"),
    ("indirect_only", "uint", "1 drops the paths of 1 and 2 segments (emission seen and direct light)"),
    ("rr_depth", "uint", "Russian roulette from the vertex this many segments from the eye on; 0 off"),
    ("pad0", "uint", "padding"),
)

REFERENCE_PARAMS = _s(
    "ReferenceParams",
    "The reference estimator (passes/reference.cl; kernel argument `reference`).",
    ("spp", "uint", "samples per pixel in this launch"),
    ("hide_emitters", "uint", "1 leaves out the emission seen at the primary hit"),
)

#: The parameter structs by the kernel argument that carries them (clrestir/passes.py
#: lists each pass's). A new integrator adds its own stage structs here (ReSTIR PT:
#: its own, beside DI's), and knob rows name them by these keys.
PARAMS: dict[str, Struct] = {
    "params": FRAME_PARAMS,
    "initial": INITIAL_PARAMS,
    "temporal": TEMPORAL_PARAMS,
    "spatial": SPATIAL_PARAMS,
    "mutation": MUTATION_PARAMS,
    "reference": REFERENCE_PARAMS,
    "pt_params": PT_PARAMS,  # ReSTIR PT's own knobs (clrestir.integrators.pt)
    "path": PATH_PARAMS,  # the path reference (clrestir.integrators.path)
}

# Anomaly counters in the device error buffer (one uint each, atomically incremented).
ERRORS = (
    "STACK_OVERFLOW",  # BVH traversal stack full: the ray may have missed geometry
    "NAN_DROP",  # a reservoir with non-finite weight was dropped on load
    "NEGATIVE_DROP",  # a reservoir with negative weight was dropped on load
    "NAN_RADIANCE",  # a non-finite pixel value was replaced by 0
    "BAD_LIGHT",  # a light index outside the light table was read
)

# Ray counters, after the anomaly counters in the same buffer: written only by programs
# built with -D CLR_COUNT_RAYS (``PassHost(count_rays=True)``, an instrument for the
# benchmarks' Embree anchors), one atomic increment per traversal query.
RAY_COUNTERS = (
    "CLOSEST",  # closest-hit queries (P_intersect), every tree: the scene's and the emitters'
    "OCCLUDED",  # any-hit queries (P_occluded, P_visible): shadow and visibility rays
    "EMITTER",  # the closest-hit queries of CLOSEST made against the emitter-only tree
)

STRUCTS: tuple[Struct, ...] = (
    TRIANGLE,
    TRIANGLE_SHADING,
    BVH_NODE,
    BVH8_NODE,
    TRIANGLE4,
    MATERIAL,
    LIGHT,
    ALIAS_ENTRY,
    LIGHT_BVH_NODE,
    MUTATION_STATS,
    SURFACE,
    RESERVOIR,
    *PARAMS.values(),
    PATH_RESERVOIR,
)

#: Counter-based RNG stream ids, one per stage (kernels/common/rng.h): distinct, so no
#: two stages ever draw the same numbers, and below 16, since rng_init_sub packs
#: pass | (sub << 4) (tests/host/test_layout.py checks both).
RNG_STREAMS = {
    "CLR_PASS_INITIAL": 1,
    "CLR_PASS_TEMPORAL": 2,
    "CLR_PASS_MUTATION": 3,
    "CLR_PASS_SPATIAL": 4,
    "CLR_PASS_SHADE": 5,
    "CLR_PASS_REFERENCE": 6,
    "CLR_PASS_TEST": 7,
    "CLR_PASS_PIXEL": 8,  # box filter, a ray's point in its pixel: sub 0 the reference's samples, sub 1 the G-buffer's rotation
    "CLR_PASS_READ_MUTATION": 9,  # on-read mutation chains inside spatial reuse
    "CLR_PASS_PT_PATH": 10,  # ReSTIR PT: a path's replayable primary-sample-space numbers
    "CLR_PASS_PT_RESAMPLE": 11,  # ReSTIR PT: resampling coin flips (never the path's own numbers)
    "CLR_PASS_PT_MUTATION": 12,  # ReSTIR PT: the mutation pass's chains (passes/pt/mutate.cl)
    "CLR_PASS_PATH_REFERENCE": 15,  # the path tracer (passes/path/reference.cl): sub = the sample's index in its launch
}

#: Bits of CLR_LIGHT_KINDS (which kinds of light a scene has; clrestir.lights.light_kinds_mask).
LIGHT_KIND_BITS = {"CLR_LIGHT_KIND_TRIANGLES": 1, "CLR_LIGHT_KIND_POINTS": 2, "CLR_LIGHT_KIND_SPOTS": 4}

# Constants shared by both sides.
CONSTANTS = {
    **RNG_STREAMS,
    **LIGHT_KIND_BITS,
    # spatial neighbours per pixel (the spatial_neighbors knob's limit, clrestir.knobs)
    "CLR_MAX_NEIGHBORS": 16,
    "CLR_LIGHT_TRIANGLE": 0,
    "CLR_LIGHT_POINT": 1,
    "CLR_LIGHT_SPOT": 2,
    "CLR_LIGHT_DOUBLE_SIDED": 1,
    # light_sampler knob (FrameParams.light_sampler) and LightBvhNode.flags
    "CLR_LIGHT_SAMPLER_POWER": 0,
    "CLR_LIGHT_SAMPLER_BVH": 1,
    "CLR_LIGHT_BVH_TWO_SIDED": 256,
    "CLR_MATERIAL_DOUBLE_SIDED": 1,
    # BSDF kinds (Material.bsdf). The kernels are built with CLR_BSDF_KINDS, the bit
    # mask sum(1 << kind) of the kinds the scene's materials use.
    "CLR_BSDF_LAMBERT": 0,
    "CLR_BSDF_METALLIC_ROUGHNESS": 1,
    "CLR_MIS_CONSTANT": 0,
    "CLR_MIS_BALANCE": 1,
    "CLR_MIS_PAIRWISE": 2,
    "CLR_MIS_DEFENSIVE_PAIRWISE": 3,
    "CLR_STEP_GAUSSIAN": 0,
    "CLR_STEP_EXPONENTIAL": 1,
    "CLR_STEP_MODE_FIXED": 0,
    "CLR_STEP_MODE_ADAPTIVE": 1,
    "CLR_PIXEL_FILTER_CENTRE": 0,
    "CLR_PIXEL_FILTER_BOX": 1,
    "CLR_TEST_NO_HASTINGS": 1,
    "CLR_TEST_NO_AREA_JACOBIAN": 2,
    "CLR_TEST_CLAMP_WALK": 4,
    "CLR_TEST_SHARED_JITTER": 8,  # box filter: pixel 0's ray offset for every pixel (one offset per frame)
    "CLR_TEST_READ_MIXED_TARGET": 16,  # on-read chain: accept with one pixel's p-hat, update W with the other's
    "CLR_TEST_READ_NO_RESTRICT": 32,  # on-read-receiver chain without the indicator 1[p-hat_i > 0]
    "CLR_TEST_ADAPTIVE_AT_STATE": 64,  # adaptive walk scale from the current point, without the Hastings ratio
    "CLR_TEST_PATH_NO_MIS": 1 << 12,  # path reference: light and BSDF strategies both weighted 1 (direct light counted twice)
    "CLR_TEST_PATH_EXTRA_NEE": 1 << 13,  # path reference: NEE also at the last vertex (paths of max_depth + 1 segments)
    "CLR_TEST_VIS_TARGET_ONLY": 128,
    "CLR_TEST_CANDVIS_SUM_WITHOUT_V": 1 << 14,  # candidate_visibility: occluded candidates' p-hat still in sum(w)
    "CLR_TEST_BOOST_ON_EMPTY": 1 << 15,  # disocclusion boost decided by the candidates: more only where N_L found none
    "CLR_TEST_BVH_POWER_PDF": 1 << 10,  # light_sampler bvh: light_sampler_pdf reports light_at's power pdf (MIS and Hastings ratios wrong)
    "CLR_LIGHT_SAMPLER_BVH_POWER_PDF": 2,  # the sampler code of that negative control (kernels/scene/light_bvh.h)  # visibility-aware GRIS: V in the receiver's target, not in the MIS weights
    "CLR_RES_VISIBLE": 1,  # Reservoir.flags bit: `target` is p-hat * V at the owner (V = 1 was traced)
    "CLR_READ_TARGET_NEIGHBOR": 0,
    "CLR_READ_TARGET_RECEIVER": 1,
    "CLR_READ_CANONICAL": 2,  # bit of MutationParams.read_target: mutate the receiver's own sample too
    "CLR_BVH_STACK_SIZE": 64,
    # ReSTIR PT (PathReservoir.flags, PtParams.test_flags)
    "CLR_PT_MAX_DEPTH": 15,  # path length fits the 4 bits of PathReservoir.flags
    "CLR_PT_NEE": 256,
    "CLR_PT_DELTA_LIGHT": 512,
    "CLR_PT_TEST_READ_MIXED_TARGET": 1 << 10,  # on-read path chain: accept with p-hat_i, update W with the receiver's p-hat_c
    "CLR_PT_TEST_READ_SHARED_CHAIN": 1 << 11,  # on-read path chains keyed by the neighbour: one chain for all its receivers
    "CLR_PT_TEST_NO_JACOBIAN": 1,  # reconnection weights without |J| (biased)
    "CLR_PT_TEST_RC_NO_ROUGH": 2,  # the shift reconnects at a near-specular y_(k-1) the sampler would not (biased)
    "CLR_PT_TEST_NO_NEE_MIS": 4,  # path sampler: NEE and BSDF hits both with weight 1 (counts direct light twice)
    "CLR_PT_TEST_MUT_NO_HASTINGS": 8,  # path mutation: independence move accepted with p-hat(y)/p-hat(x) alone
    "CLR_PT_TEST_MUT_NO_JACOBIAN": 16,  # path mutation: small step's ratio in path space (PSS Jacobian dropped)
    "CLR_PT_TEST_MUT_STALE_RECORD": 32,  # path mutation: the accepted path keeps the old path's cached integrand
    "CLR_PT_TEST_MUT_NO_X2_JACOBIAN": 64,  # path mutation: the k = 2 direction move's ratio without |du/dz| (biased)
    # Work-group size of every pass kernel (reqd_work_group_size): fixed, because PoCL
    # compiles a kernel once per local size and specialises its work-item loops to it.
    "CLR_LOCAL_SIZE": 64,
    **{f"CLR_ERR_{name}": i for i, name in enumerate(ERRORS)},
    "CLR_ERR_COUNT": len(ERRORS),
    **{f"CLR_RAYS_{name}": len(ERRORS) + i for i, name in enumerate(RAY_COUNTERS)},
    "CLR_ERR_SLOTS": len(ERRORS) + len(RAY_COUNTERS),  # the error buffer's length in uints
}

# Material.bsdf names (clrestir.scene.model, the scene files) -> CLR_BSDF_* values.
BSDF_KINDS = {
    "lambert": CONSTANTS["CLR_BSDF_LAMBERT"],
    "metallic-roughness": CONSTANTS["CLR_BSDF_METALLIC_ROUGHNESS"],
}

MIS_MODES = {
    "constant": CONSTANTS["CLR_MIS_CONSTANT"],
    "balance": CONSTANTS["CLR_MIS_BALANCE"],
    "pairwise": CONSTANTS["CLR_MIS_PAIRWISE"],
    "defensive-pairwise": CONSTANTS["CLR_MIS_DEFENSIVE_PAIRWISE"],
}

PIXEL_FILTERS = {
    "box": CONSTANTS["CLR_PIXEL_FILTER_BOX"],
    "centre": CONSTANTS["CLR_PIXEL_FILTER_CENTRE"],
}


def mutation_counts(stats: np.ndarray) -> tuple[int, int]:
    """(proposals, accepts) as Python ints from one ``MUTATION_STATS`` record."""
    s = stats.reshape(-1)[0]
    return (int(s["proposals_hi"]) << 32 | int(s["proposals_lo"]),
            int(s["accepts_hi"]) << 32 | int(s["accepts_lo"]))


def c_header() -> str:
    """The generated ``clr_layout.h``: every shared struct and constant."""
    out = [
        "/* Generated by clrestir/layout.py at program build time. Do not edit. */",
        "#ifndef CLR_LAYOUT_H",
        "#define CLR_LAYOUT_H",
        "",
    ]
    for k, v in CONSTANTS.items():
        out.append(f"#define {k} {v}")
    out.append("")
    for s in STRUCTS:
        out.append(s.c_declaration())
        # The host's size of the struct, checked by the compiler of whatever driver
        # builds this (a negative array size fails the build, naming the struct).
        out.append(f"typedef char clr_sizeof_{s.name}_matches_layout_py"
                   f"[(sizeof({s.name}) == {s.dtype.itemsize}) ? 1 : -1];")
        out.append("")
    out.append("#endif")
    return "\n".join(out) + "\n"


def pack_float4(xyz, w=0.0) -> np.ndarray:
    """(..., 3) array -> (..., 4) float32 with w."""
    xyz = np.asarray(xyz, dtype=np.float32)
    out = np.empty(xyz.shape[:-1] + (4,), dtype=np.float32)
    out[..., :3] = xyz
    out[..., 3] = w
    return out
