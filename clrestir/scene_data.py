"""The scene on the device, shared by every integrator.

``SceneData`` takes a loaded ``Scene`` and uploads what the kernels read: the 8-wide
BVH (built and collapsed by ``clrestir.accel``) with its triangles in BVH order, the
per-triangle shading data, the materials (each with its own BSDF), the lights with
their power-proportional alias table, a BVH over the emitters alone (for BSDF-sampled
candidates), the textures, and the compile-time features the scene needs
(``features``: the ``CLR_*`` defines of "model only what a scene requires").
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pyopencl as cl

from . import layout
from .accel import build_bvh, collapse8, leaf_blocks
from .device import Device
from .errors import ClrestirError
from .lights import build_light_bvh, build_lights, light_kinds_mask
from .scene.model import Scene

MF = cl.mem_flags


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
            kind = layout.BSDF_KINDS[m.bsdf]
            mats[i]["bsdf"] = kind
            # A Lambert material's metallic and roughness are unused: 0 and 1 on the
            # device, so the metallic/roughness AOVs show what is evaluated.
            lambert = kind == layout.CONSTANTS["CLR_BSDF_LAMBERT"]
            mats[i]["metallic"] = 0.0 if lambert else m.metallic
            mats[i]["roughness"] = 1.0 if lambert else m.roughness
            mats[i]["base_color_texture"] = m.base_color_texture if m.base_color_texture < len(scene.textures) else -1
            mats[i]["flags"] = layout.CONSTANTS["CLR_MATERIAL_DOUBLE_SIDED"] if m.double_sided else 0

        # Emitter-only BVH for BSDF candidates (see passes/di/initial.cl for why).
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
        # materials it never assigns, and they must not switch on code paths. Features
        # only leave out code no material needs: CLR_BSDF_KINDS compiles the BSDF kinds
        # in use (each material keeps its own, Material.bsdf); with one kind the
        # per-material dispatch disappears.
        used = [scene.materials[i] for i in np.unique(mat_ids)]
        textured = any(m.base_color_texture >= 0 for m in used) and len(scene.textures) > 0
        self.features = {
            "CLR_BSDF_KINDS": sum(1 << k for k in sorted({layout.BSDF_KINDS[m.bsdf] for m in used})),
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
        # The light-bounds BVH of light_sampler bvh (kernels/scene/light_bvh.h), each
        # light's path in it kept in its AliasEntry: built for every scene (numpy, ~0.6 s
        # per 100 k lights), read only when the knob asks.
        t0 = time.perf_counter()
        self.light_tree_host, alias["bvh_path"] = build_light_bvh(lights)
        self.light_bvh_build_s = time.perf_counter() - t0
        self.light_tree = up(self.light_tree_host)
        self.alias = up(alias if len(alias) else layout.ALIAS_ENTRY.zeros(1))
        self.light_nodes = up(light_nodes)
        self.light_blocks = up(light_blocks)
        self.light_tri_light = up(light_tri_light)

    def _buf(self, a):
        return cl.Buffer(self.device.context, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    @property
    def buffers(self) -> dict:
        """The scene's device buffers by the names the pass kernels give them
        (clrestir/passes.py); the texture buffers only where the scene has textures."""
        b = {"nodes": self.nodes8, "blocks": self.blocks, "tris": self.tris, "shading": self.shading,
             "materials": self.materials, "lights": self.lights, "alias": self.alias, "light_nodes": self.light_nodes,
             "light_blocks": self.light_blocks, "light_tri_light": self.light_tri_light, "light_tree": self.light_tree}
        if "CLR_TEXTURES" in self.features:
            b.update(texels=self.texels, tex_info=self.tex_info)
        return b
