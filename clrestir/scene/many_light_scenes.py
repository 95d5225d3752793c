"""Procedural many-light scenes, where ReSTIR DI is meant to beat independent sampling:
thousands of small emitters whose contribution to a shading point varies by orders of
magnitude with distance, orientation and occlusion, so that a light pmf that knows
only each emitter's power (``clrestir.lights``, power-proportional alias table)
spends most of its samples on lights that contribute little.

- ``lamp_hall``: a long hall with pillars, side bays behind partition walls and
  about 1,500 lamps (over 10,000 emissive triangles): shaded pendants over the nave,
  bare bulbs on strings in the bays, up-facing sconces on the pillars.
- ``city_block``: about 1 M triangles and 100 k emissive triangles: a grid of
  buildings instanced from a few templates (windows with sills), lit windows chosen
  per instance.

Both are registered in ``clrestir.scene.generators.GENERATORS`` (a scene file names
them with ``[generator] name = "lamp_hall"``). Units: metres, radiance W/(m^2 sr) in
linear sRGB. All randomness comes from ``numpy.random.default_rng(seed)``; everything
is built with whole-array numpy operations (both load in well under a few seconds;
``benchmarks/sweep_report.py``'s doc lists the measured times).
"""

from __future__ import annotations

import math

import numpy as np

from clrestir.scene.camera_path import CameraPath
from clrestir.scene.generators import _float_param, _int_param, luminance
from clrestir.scene.model import Camera, Material, Scene

# --------------------------------------------------------------------------- batched primitives
# Each returns (positions (V, 3) float64, indices (T, 3) int64) for N primitives at once.

# Unit cube corners (bit i of the index selects max on axis i) and 12 outward
# triangles, as in clrestir.scene.shapes.box.
_CUBE = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)
_CUBE_TRI = np.array([[0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5], [0, 1, 5], [0, 5, 4],
                      [2, 6, 7], [2, 7, 3], [0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6]], dtype=np.int64)
# Octahedron of unit "radius": 6 vertices, 8 outward triangles.
_OCTA = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
_OCTA_TRI = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                      [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], dtype=np.int64)


def _instances(verts, tris, offsets, scales=None):
    """Copies of one mesh, scaled (per copy: scalar or (3,)) and translated."""
    offsets = np.asarray(offsets, np.float64)
    n = len(offsets)
    s = np.ones((n, 1, 3)) if scales is None else np.broadcast_to(
        np.asarray(scales, np.float64).reshape(n, 1, -1), (n, 1, 3))
    pos = (verts[None] * s + offsets[:, None, :]).reshape(-1, 3)
    idx = (tris[None] + len(verts) * np.arange(n)[:, None, None]).reshape(-1, 3)
    return pos, idx


def boxes(lo, hi):
    """Axis-aligned boxes [lo_k, hi_k], 12 outward triangles each."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    return _instances(_CUBE, _CUBE_TRI, lo, hi - lo)


def octahedra(centre, radius):
    """Octahedra (8 outward triangles each) of circumradius ``radius``."""
    return _instances(_OCTA, _OCTA_TRI, centre, np.asarray(radius, np.float64)[:, None] * np.ones(3))


def quads(corner, u, v):
    """Parallelograms corner + s u + t v, facing along cross(u, v); 2 triangles each."""
    c, u, v = (np.asarray(a, np.float64) for a in (corner, u, v))
    pos = np.stack([c, c + u, c + u + v, c + v], 1).reshape(-1, 3)
    idx = (np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(len(c))[:, None, None]).reshape(-1, 3)
    return pos, idx


def open_shades(centre, half, height):
    """Lamp shades: an open-bottomed box (top and four sides, 10 triangles) around each
    centre, the top ``height`` above the lower rim; faces point outward (the inside
    still occludes: shadow rays test both faces)."""
    lo = np.asarray(centre, np.float64) - [half, 0, half]
    full_p, full_i = boxes(lo, lo + [2 * half, height, 2 * half])
    # Drop the two -y (bottom) triangles of every box: rows 4 and 5 of _CUBE_TRI.
    keep = np.tile(np.r_[np.ones(4, bool), np.zeros(2, bool), np.ones(6, bool)], len(lo))
    return full_p, full_i[keep]


class _Builder:
    """Accumulates (positions, indices, material id) parts into one triangle soup."""

    def __init__(self):
        self.p, self.i, self.m, self.n = [], [], [], 0

    def add(self, part, material):
        pos, idx = part
        self.p.append(np.asarray(pos, np.float64))
        self.i.append(np.asarray(idx, np.int64) + self.n)
        mat = np.asarray(material, np.int32)
        self.m.append(np.broadcast_to(mat, (len(idx),)) if mat.ndim == 0 else mat)
        self.n += len(pos)

    def arrays(self):
        return (np.concatenate(self.p).astype(np.float32), np.concatenate(self.i).astype(np.int32),
                np.concatenate(self.m).astype(np.int32))


def _palette(rng, count, lo, hi, prefix):
    """``count`` emissive materials warm -> cool, luminance log-uniform in [lo, hi]."""
    t = np.linspace(0, 1, count)
    warm, cool = np.array([1.0, 0.62, 0.32]), np.array([0.78, 0.88, 1.0])
    strength = np.exp(rng.uniform(math.log(lo), math.log(hi), count))
    out = []
    for k in range(count):
        rgb = (1 - t[k]) * warm + t[k] * cool
        out.append(Material(f"{prefix}_{k}", (0.8, 0.8, 0.8), emission=tuple((rgb / luminance(rgb) * strength[k]).tolist())))
    return out


# --------------------------------------------------------------------------- lamp hall


def lamp_hall(seed: int = 11, bays: int = 8, nave_rows: int = 6, bulbs_per_string: int = 20,
              decades: float = 2.5, frames: int = 16):
    """A hall 24 m wide, 12 m per bay long, 9 m high, lit by ~1,500 small lamps.

    Geometry (x across, y up, z along the hall; the hall is x in [-12, 12], z in
    [0, 12 bays]): floor, ceiling and walls facing in; two rows of 0.8 m pillars at
    x = +-5 every 3 m; partition walls 4.5 m high from each side wall to x = +-7.5 every
    12 m, so each side has ``bays`` bays seen from the nave only through their 2.5 m
    wide gap by the pillars.

    Lamps (each an emissive octahedron of 8 triangles, or a quad of 2):
    - nave pendants: ``nave_rows`` across x in [-3.5, 3.5], one every 1.5 m along z,
      octahedra of radius 6 cm at y = 5.5 inside an open-bottomed shade (80 cm wide,
      50 cm tall, rim 20 cm below the bulb's centre): half of each bulb faces into
      its own shade;
    - bay strings: in every bay on both sides, 3 strings along z at heights 2.8, 3.4
      and 4.0 m, ``bulbs_per_string`` bare bulbs of radius 4 cm each;
    - sconces: on every pillar face, a 20 x 10 cm quad at y = 3 on a 50 cm bracket,
      facing up (it lights the pillar above it and the ceiling, never the floor).
    Nothing emits closer than 25 cm to a surface it lights: the 1/d^2 peak of an
    emitter near a wall makes fireflies that dominate every error measure (with the
    sconces 2 cm, then 15 cm off the pillars, the pixels just above them held 74 %
    of the variance of the image mean at 64 x 36).
    Emission: one of 48 warm-to-cool materials, luminance log-uniform over
    ``decades`` decades, per lamp (so contribution varies by power as well as by
    distance, orientation and occlusion). ``scene.stats`` has the counts.
    """
    seed = _int_param("seed", seed, 0, 2**63 - 1)
    bays = _int_param("bays", bays, 1, 64)
    nave_rows = _int_param("nave_rows", nave_rows, 1, 16)
    bulbs_per_string = _int_param("bulbs_per_string", bulbs_per_string, 1, 200)
    decades = _float_param("decades", decades, 0.0, 8.0)
    frames = _int_param("frames", frames, 1, 1 << 20)
    rng = np.random.default_rng(seed)
    W, H, bay = 24.0, 9.0, 12.0
    L = bays * bay
    palette = 48
    materials = [Material("stone", (0.55, 0.52, 0.48)), Material("plaster", (0.7, 0.68, 0.64)),
                 Material("shade", (0.25, 0.22, 0.2)), Material("floor", (0.3, 0.28, 0.26), roughness=0.5)]
    first_lamp = len(materials)
    # Luminances log-uniform over `decades`, scaled so a typical lamp reads well at 5 m.
    materials += _palette(rng, palette, 12.0, 12.0 * 10**decades, "lamp")
    b = _Builder()
    hw = W / 2
    # Room: floor (up), ceiling (down), side and end walls (inward). quads() faces along cross(u, v).
    b.add(quads([[-hw, 0, 0]], [[0, 0, L]], [[W, 0, 0]]), 3)  # cross(z, x) = +y
    b.add(quads([[-hw, H, 0]], [[W, 0, 0]], [[0, 0, L]]), 1)  # cross(x, z) = -y
    b.add(quads([[-hw, 0, 0]], [[0, H, 0]], [[0, 0, L]]), 1)  # x = -hw, cross(y, z) = +x
    b.add(quads([[hw, 0, 0]], [[0, 0, L]], [[0, H, 0]]), 1)  # x = +hw, cross(z, y) = -x
    b.add(quads([[-hw, 0, 0]], [[W, 0, 0]], [[0, H, 0]]), 1)  # z = 0, cross(x, y) = +z
    b.add(quads([[-hw, 0, L]], [[0, H, 0]], [[W, 0, 0]]), 1)  # z = L, cross(y, x) = -z
    # Pillars every 3 m at x = +-5.
    pz = np.arange(1.5, L, 3.0)
    px = np.array([-5.0, 5.0])
    pc = np.array([[x, 0.0, z] for z in pz for x in px])
    b.add(boxes(pc - [0.4, 0, 0.4], pc + [0.4, H, 0.4]), 0)
    # Partition walls (0.2 m thick) between bays on both sides.
    wz = np.arange(0.0, L + 1e-9, bay)[1:-1]
    lo = np.concatenate([[[-hw, 0, z - 0.1] for z in wz], [[7.5, 0, z - 0.1] for z in wz]]) if len(wz) else np.zeros((0, 3))
    if len(lo):
        b.add(boxes(lo, lo + [hw - 7.5, 4.5, 0.2]), 1)

    def lamp_materials(n):
        return first_lamp + rng.integers(0, palette, n)

    # Nave pendants with shades.
    nz = np.arange(0.75, L, 1.5)
    nx = np.linspace(-3.5, 3.5, nave_rows)
    nc = np.array([[x, 5.5, z] for z in nz for x in nx])
    b.add(open_shades(nc - [0, 0.2, 0], 0.4, 0.5), 2)
    m = lamp_materials(len(nc))
    b.add(octahedra(nc, np.full(len(nc), 0.06)), np.repeat(m, 8))
    # Bay strings: bulbs along z inside each bay, both sides, 3 heights.
    bulbs = []
    for k in range(bays):
        z = k * bay + (np.arange(bulbs_per_string) + 0.5) * (bay - 1.0) / bulbs_per_string + 0.5
        for x in (-10.0, 10.0):
            for y in (2.8, 3.4, 4.0):
                bulbs.append(np.stack([np.full_like(z, x), np.full_like(z, y), z], 1))
    bulbs = np.concatenate(bulbs)
    m = lamp_materials(len(bulbs))
    b.add(octahedra(bulbs, np.full(len(bulbs), 0.04)), np.repeat(m, 8))
    # Sconces: up-facing quads on the 4 faces of every pillar, 50 cm off the face.
    corners, us, vs = [], [], []
    for c in pc:
        for nrm, across in [((1, 0, 0), (0, 0, 1)), ((-1, 0, 0), (0, 0, -1)), ((0, 0, 1), (-1, 0, 0)), ((0, 0, -1), (1, 0, 0))]:
            nrm, across = np.array(nrm, float), np.array(across, float)
            base = c + nrm * 0.9 + [0, 3.0, 0] - 0.1 * across
            # quad spans 0.2 m across and 0.1 m out from the face; facing cross(out, across) or its reverse: pick up.
            u, v = 0.2 * across, 0.1 * nrm
            if np.cross(u, v)[1] < 0:
                u, v = v, u
            corners.append(base)
            us.append(u)
            vs.append(v)
    m = lamp_materials(len(corners))
    b.add(quads(corners, us, vs), np.repeat(m, 2))
    positions, indices, mids = b.arrays()
    cam = Camera((0.0, 1.7, 1.0), (0.0, 3.0, L), (0.0, 1.0, 0.0), 60.0)
    to = (0.0, 1.7, 1.0 + min(L / 4, 12.0))
    n_lamps = len(nc) + len(bulbs) + len(corners)
    return _dolly_scene(
        positions, indices, mids, materials, cam, to, frames,
        description=f"lamp hall: {bays} bays, {n_lamps} lamps ({8 * (len(nc) + len(bulbs)) + 2 * len(corners)} "
                    f"emissive triangles), seed {seed}",
        stats={"bays": bays, "pillars": len(pc), "partitions": len(lo), "pendants": len(nc), "bulbs": len(bulbs),
               "sconces": len(corners), "lamps": n_lamps, "dolly_to": to},
    )


# --------------------------------------------------------------------------- city block


def _dolly_scene(positions, indices, mids, materials, cam, to, frames, description, stats) -> Scene:
    """The scene of these arrays (no shading normals) at 640x360, its camera moving from
    ``cam`` to the eye ``to`` over ``frames`` frames (a dolly)."""
    return Scene(
        positions=positions, indices=indices, material_ids=mids, materials=materials, normals=None,
        camera=cam, camera_path=CameraPath("dolly", cam, to=to, frames=frames), resolution=(640, 360),
        frames=frames, description=description, stats=stats,
    )


def _building_template(floors, cols, size, storey):
    """One building at the origin (footprint [0, size]^2, y up): its box, then per
    window a 1.4 x 1.6 m quad 2 cm in front of the facade (facing out) and a sill
    box (1.6 m wide, 0.3 m deep, 0.1 m thick) under it.
    Returns (box part, window part, sill part); windows are in facade order."""
    hgt = floors * storey
    body = boxes([[0, 0, 0]], [[size, hgt, size]])
    c = np.array([size / 2, 0, size / 2])
    wins, sills_lo, sills_hi = [], [], []
    for nrm, across in [((1, 0, 0), (0, 0, -1)), ((-1, 0, 0), (0, 0, 1)), ((0, 0, 1), (1, 0, 0)), ((0, 0, -1), (-1, 0, 0))]:
        nrm, across = np.array(nrm, float), np.array(across, float)
        face = c + nrm * size / 2
        u = (np.arange(cols) + 0.5) * (size / cols) - size / 2
        v = (np.arange(floors) + 0.5) * storey
        uu, vv = np.meshgrid(u, v, indexing="ij")
        centres = face + uu.reshape(-1, 1) * across + vv.reshape(-1, 1) * np.array([0, 1, 0])
        # across x up = outward normal on every facade, so (corner, 1.4 across, 1.6 up) faces out.
        corner = centres + 0.02 * nrm - 0.7 * across - [0, 0.8, 0]
        wins.append((corner, np.broadcast_to(1.4 * across, corner.shape), np.broadcast_to([0, 1.6, 0], corner.shape)))
        # Sill: from the facade 0.3 m out, under the window, 1.6 m wide.
        a = centres - 0.8 * np.abs(across) - [0, 0.9, 0] + np.minimum(nrm, 0) * 0.3
        sills_lo.append(a)
        sills_hi.append(a + 1.6 * np.abs(across) + [0, 0.1, 0] + np.abs(nrm) * 0.3)
    win = quads(np.concatenate([w[0] for w in wins]), np.concatenate([w[1] for w in wins]),
                np.concatenate([w[2] for w in wins]))
    sill = boxes(np.concatenate(sills_lo), np.concatenate(sills_hi))
    return body, win, sill


def city_block(seed: int = 5, blocks: int = 14, templates: int = 8, lit_fraction: float = 0.68,
               frames: int = 16):
    """About 1 M triangles and 100 k emissive triangles: ``blocks`` x ``blocks``
    buildings on a 24 m grid (16 m square footprints, 8 m streets), instanced from
    ``templates`` templates of 6..30 floors of 3.2 m with 6 window columns per facade.

    Each instance is a template turned by a multiple of 90 degrees about its centre
    and translated; each of its windows is lit with probability ``lit_fraction`` (one
    of 32 warm-to-cool materials, luminance log-uniform over 2 decades) or dark glass,
    drawn per instance. Triangles per building: 12 (box) + 14 per window (quad and
    sill). ``scene.stats`` has the counts. The camera dollies down the street x = 0
    for even ``blocks`` (x = pitch / 2 for odd: x = 0 is then a building column).
    """
    seed = _int_param("seed", seed, 0, 2**63 - 1)
    blocks = _int_param("blocks", blocks, 1, 64)
    templates = _int_param("templates", templates, 1, 64)
    lit_fraction = _float_param("lit_fraction", lit_fraction, 0.0, 1.0)
    frames = _int_param("frames", frames, 1, 1 << 20)
    rng = np.random.default_rng(seed)
    pitch, size, storey, cols = 24.0, 16.0, 3.2, 6
    palette = 32
    materials = [Material("asphalt", (0.08, 0.08, 0.08), roughness=0.9), Material("concrete", (0.45, 0.43, 0.4)),
                 Material("glass", (0.02, 0.02, 0.03), roughness=0.1), Material("stone", (0.6, 0.58, 0.55))]
    first = len(materials)
    materials += _palette(rng, palette, 0.3, 30.0, "window")
    t_floors = rng.integers(6, 31, templates)
    tmpl = [_building_template(int(f), cols, size, storey) for f in t_floors]
    which = rng.integers(0, templates, blocks * blocks)
    turns = rng.integers(0, 4, blocks * blocks)
    b = _Builder()
    extent = blocks * pitch
    b.add(quads([[-extent, 0, -extent]], [[0, 0, 2 * extent]], [[2 * extent, 0, 0]]), 0)
    centres = (np.arange(blocks) - (blocks - 1) / 2) * pitch
    street_x = 0.0 if blocks % 2 == 0 else pitch / 2
    n_windows = n_lit = 0
    for k in range(blocks * blocks):
        body, win, sill = tmpl[which[k]]
        ang = turns[k] * math.pi / 2
        rot = np.array([[math.cos(ang), 0, math.sin(ang)], [0, 1, 0], [-math.sin(ang), 0, math.cos(ang)]])
        off = np.array([centres[k // blocks], 0, centres[k % blocks]]) - [size / 2, 0, size / 2]
        centre = np.array([size / 2, 0, size / 2])

        def place(part):  # rotate about the footprint's centre, then translate; winding is kept (det R = 1)
            return (part[0] - centre) @ rot.T + centre + off, part[1]

        b.add(place(body), 1)
        b.add(place(sill), 3)
        nw = len(win[1]) // 2
        lit = rng.random(nw) < lit_fraction
        m = np.where(lit, first + rng.integers(0, palette, nw), 2)
        b.add(place(win), np.repeat(m, 2))
        n_windows += nw
        n_lit += int(lit.sum())
    positions, indices, mids = b.arrays()
    cam = Camera((street_x, 1.7, extent / 2 - 2.0), (street_x, 10.0, -extent / 2), (0.0, 1.0, 0.0), 60.0)
    to = (street_x, 1.7, extent / 2 - 2.0 - 2.0 * pitch)
    return _dolly_scene(
        positions, indices, mids, materials, cam, to, frames,
        description=f"city block: {blocks * blocks} buildings from {templates} templates, {n_lit} lit windows "
                    f"({len(indices)} triangles), seed {seed}",
        stats={"buildings": blocks * blocks, "windows": n_windows, "lit_windows": n_lit,
               "template_floors": [int(f) for f in t_floors], "dolly_to": to},
    )

