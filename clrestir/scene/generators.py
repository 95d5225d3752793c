"""Procedural scenes: each public function returns a complete, world-space ``Scene``.

A settings file selects one with ``[generator] name = "...", params = {...}``; the
loader calls ``GENERATORS[name](**params)``. Bad parameter values raise
``GeneratorParamError`` (a ``ValueError`` with ``.key`` and ``.problem``); the
loader reports unknown parameter names (the call's ``TypeError``). Each generator
sets a camera and a ``CameraPath``; a scene.toml's ``[camera]`` / ``[camera.path]``
replace them.

Units: metres, radiance W/(m^2 sr) in linear sRGB. All randomness comes from
``numpy.random.default_rng(seed)``: the same seed gives the same scene bits.
"""

from __future__ import annotations

import colorsys
import math

import numpy as np

from clrestir.scene import shapes
from clrestir.scene.camera_path import CameraPath
from clrestir.scene.model import Camera, Material, Scene


class GeneratorParamError(ValueError):
    """A generator parameter with a bad value; ``key`` names it, ``problem`` says why.

    The settings loader turns it into ``SceneError(file, "generator.params.<key>: <problem>")``."""

    def __init__(self, key: str, problem: str):
        self.key, self.problem = key, problem
        super().__init__(f"{key}: {problem}")


def _int_param(key, value, lo, hi):
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or not lo <= value <= hi:
        raise GeneratorParamError(key, f"must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def _float_param(key, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise GeneratorParamError(key, f"must be a number in [{lo}, {hi}], got {value!r}")
    return float(value)


# --------------------------------------------------------------------------- helpers


def _quad4(corners, *, toward=None, away=None):
    """Two triangles over a planar quadrilateral (corners in order around it), wound so
    that the face normal points toward ``toward`` or away from ``away``."""
    p = np.asarray(corners, dtype=np.float64)
    i = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    n = np.cross(p[1] - p[0], p[2] - p[0])
    ref = (np.asarray(toward) - p.mean(0)) if toward is not None else (p.mean(0) - np.asarray(away))
    if n @ ref < 0:
        i = i[:, ::-1].copy()
    return p.astype(np.float32), i, None


def _scene(parts, materials, camera, path, resolution, frames, description, stats=None):
    positions, indices, normals, material_ids = shapes.merge(parts)
    return Scene(
        positions=positions, indices=indices, material_ids=material_ids, materials=materials,
        normals=normals, camera=camera, camera_path=path, resolution=tuple(resolution),
        frames=int(frames), description=description, stats=dict(stats or {}),
    )


def luminance(rgb) -> float:
    """Relative luminance Y of linear sRGB (Rec. 709 primaries)."""
    r, g, b = rgb
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


# --------------------------------------------------------------------------- Cornell box

# Linear sRGB values derived from the published spectra of the Cornell Program of
# Computer Graphics, "Cornell Box Data" (graphics.cornell.edu/online/box/data.html) by
# scenes/cornell-box/derive_rgb.py, which states the conversion: reflectances as the
# colour under CIE D65 (CIE 1931 2-degree observer, 400-700 nm, Y(rho=1) = 1, so a flat
# spectrum is grey), the light as the luminance-normalised XYZ of its spectrum
# (0, 8, 15.6, 18.4 at 400, 500, 600, 700 nm; a flat spectrum of c gives Y = c), both
# through the IEC 61966-2-1 XYZ -> linear sRGB matrix.
CORNELL_RGB = {
    "white": (0.7363, 0.7367, 0.7378),
    "green": (0.0679, 0.3987, 0.0863),
    "red": (0.4922, 0.0491, 0.0511),
    "light": (20.7286, 10.8607, 2.7723),  # radiance, W/(m^2 sr) on the data's scale
}
# Geometry in millimetres, exactly as published (x to the camera's left, y up, z away
# from the camera). Quads list their corners in order around the face.
_MM = 0.001
CORNELL_FLOOR = [(552.8, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 559.2), (549.6, 0.0, 559.2)]
CORNELL_CEILING = [(556.0, 548.8, 0.0), (556.0, 548.8, 559.2), (0.0, 548.8, 559.2), (0.0, 548.8, 0.0)]
CORNELL_BACK = [(549.6, 0.0, 559.2), (0.0, 0.0, 559.2), (0.0, 548.8, 559.2), (556.0, 548.8, 559.2)]
CORNELL_RIGHT_GREEN = [(0.0, 0.0, 559.2), (0.0, 0.0, 0.0), (0.0, 548.8, 0.0), (0.0, 548.8, 559.2)]
CORNELL_LEFT_RED = [(552.8, 0.0, 0.0), (549.6, 0.0, 559.2), (556.0, 548.8, 559.2), (556.0, 548.8, 0.0)]
CORNELL_LIGHT = [(343.0, 548.8, 227.0), (343.0, 548.8, 332.0), (213.0, 548.8, 332.0), (213.0, 548.8, 227.0)]
CORNELL_SHORT_TOP = [(130.0, 165.0, 65.0), (82.0, 165.0, 225.0), (240.0, 165.0, 272.0), (290.0, 165.0, 114.0)]
CORNELL_TALL_TOP = [(423.0, 330.0, 247.0), (265.0, 330.0, 296.0), (314.0, 330.0, 456.0), (472.0, 330.0, 406.0)]
CORNELL_CENTER_MM = (278.0, 274.4, 279.6)
# Camera: position (278, 273, -800) mm, direction +z, up +y, focal length 0.035 m on a
# 0.025 m square sensor -> vertical fov = 2 atan(0.0125 / 0.035) = 39.3077 degrees.
CORNELL_FOV = math.degrees(2 * math.atan(0.0125 / 0.035))


def cornell_camera() -> Camera:
    return Camera((0.278, 0.273, -0.8), (0.278, 0.273, 0.0), (0.0, 1.0, 0.0), CORNELL_FOV)


def _block(top_mm):
    """The published block: top face plus four sides down to the floor (the data lists
    no bottom face; it rests on the floor and is never seen). 10 triangles, outward."""
    top = np.asarray(top_mm, dtype=np.float64) * _MM
    bottom = top.copy()
    bottom[:, 1] = 0.0
    centre = (top.mean(0) + bottom.mean(0)) / 2
    parts = [_quad4(top, away=centre)]
    for k in range(4):
        j = (k + 1) % 4
        parts.append(_quad4([bottom[k], top[k], top[j], bottom[j]], away=centre))
    return parts


def _cornell_room(ceiling_hole: bool):
    """Walls, floor and ceiling (facing inward) as (mesh, material name) pairs."""
    c = np.asarray(CORNELL_CENTER_MM) * _MM
    mm = lambda q: np.asarray(q, dtype=np.float64) * _MM  # noqa: E731
    out = [(_quad4(mm(CORNELL_FLOOR), toward=c), "white"), (_quad4(mm(CORNELL_BACK), toward=c), "white"),
           (_quad4(mm(CORNELL_RIGHT_GREEN), toward=c), "green"), (_quad4(mm(CORNELL_LEFT_RED), toward=c), "red")]
    if not ceiling_hole:
        out.append((_quad4(mm(CORNELL_CEILING), toward=c), "white"))
        return out
    # The published light lies in the ceiling plane (y = 548.8). Rather than move it, cut
    # its rectangle out of the ceiling: four strips around x in [213, 343], z in [227, 332],
    # so no two surfaces are coplanar and overlapping.
    y = 548.8
    for x0, x1, z0, z1 in [(0, 556, 0, 227), (0, 556, 332, 559.2), (0, 213, 227, 332), (343, 556, 227, 332)]:
        q = mm([(x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)])
        out.append((_quad4(q, toward=c), "white"))
    return out


def cornell_box(tall_block: str = "diffuse", roughness: float = 0.2, frames: int = 16):
    """The Cornell box from its published measurements (metres).

    38 triangles: floor, back and side walls 2 each, ceiling 8 (around the light's
    hole), light 2, each block 10. ``tall_block = "metal"`` makes the tall block a GGX
    metal (metallic 1, ``roughness``), as in ``cornell-box-glossy``.
    """
    if tall_block not in ("diffuse", "metal"):
        raise GeneratorParamError("tall_block", f"must be 'diffuse' or 'metal', got {tall_block!r}")
    roughness = _float_param("roughness", roughness, 0.0, 1.0)
    frames = _int_param("frames", frames, 1, 1 << 20)
    materials = [
        Material("white", CORNELL_RGB["white"]),
        Material("red", CORNELL_RGB["red"]),
        Material("green", CORNELL_RGB["green"]),
        # The light's own reflectance is not published; take the white paint's.
        Material("light", CORNELL_RGB["white"], emission=CORNELL_RGB["light"]),
        # Polished aluminium-like base colour (linear), for the glossy variant.
        Material("metal", (0.91, 0.92, 0.92), metallic=1.0, roughness=roughness),
    ]
    ids = {m.name: k for k, m in enumerate(materials)}
    parts = [(*mesh, ids[name]) for mesh, name in _cornell_room(ceiling_hole=True)]
    light = np.asarray(CORNELL_LIGHT) * _MM
    parts.append((*_quad4(light, toward=light.mean(0) - (0, 1, 0)), ids["light"]))
    parts += [(*m, ids["white"]) for m in _block(CORNELL_SHORT_TOP)]
    tall = ids["metal"] if tall_block == "metal" else ids["white"]
    parts += [(*m, tall) for m in _block(CORNELL_TALL_TOP)]
    cam = cornell_camera()
    desc = "Cornell box from the published measurements" + (
        f", tall block in rough metal (roughness {roughness})" if tall_block == "metal" else "")
    return _scene(parts, materials, cam, CameraPath("static", cam), (512, 512), frames, desc)


def cornell_light_power() -> float:
    """Luminous-weighted power of the original light: pi * area * Y(radiance), watts on
    the data's scale (a one-sided Lambertian emitter of radiance L emits pi A L)."""
    return math.pi * (0.130 * 0.105) * luminance(CORNELL_RGB["light"])


def many_lights(n: int = 16, seed: int = 1, decades: float = 2.0, saturation: float = 0.7,
                coverage: float = 0.5, frames: int = 16):
    """The Cornell box lit by an n x n grid of small square ceiling emitters.

    The original light is removed (the ceiling is whole). Cell k of the grid over the
    ceiling's x in [0, 0.556], z in [0, 0.5592] holds a square of side ``coverage`` times
    the smaller cell pitch, 0.5 mm below the ceiling (not coplanar with it), facing
    down. Emitter k has hue ~ U[0, 1), the given HSV saturation, and a luminance
    log-uniform over ``decades`` decades; all are then scaled so that the total
    luminance-weighted power sum_k pi A_k Y(L_k) equals the original light's
    (``cornell_light_power``). Materials: white, red, green, then one per emitter
    ("light_<k>"). 2 + 2 + 2 + 2 + 20 + 2 n^2 triangles.
    """
    n = _int_param("n", n, 1, 64)
    seed = _int_param("seed", seed, 0, 2**63 - 1)
    decades = _float_param("decades", decades, 0.0, 12.0)
    saturation = _float_param("saturation", saturation, 0.0, 1.0)
    coverage = _float_param("coverage", coverage, 1e-3, 1.0)
    frames = _int_param("frames", frames, 1, 1 << 20)
    rng = np.random.default_rng(seed)
    hues = rng.random(n * n)
    lum = 10.0 ** (decades * rng.random(n * n))
    pitch_x, pitch_z = 0.556 / n, 0.5592 / n
    side = coverage * min(pitch_x, pitch_z)
    area = side * side
    colours = np.array([colorsys.hsv_to_rgb(h, saturation, 1.0) for h in hues])
    colours /= (colours @ [0.2126, 0.7152, 0.0722])[:, None]  # luminance 1 per colour
    scale = cornell_light_power() / (math.pi * area * lum.sum())
    radiance = colours * (lum * scale)[:, None]

    materials = [Material("white", CORNELL_RGB["white"]), Material("red", CORNELL_RGB["red"]),
                 Material("green", CORNELL_RGB["green"])]
    ids = {m.name: k for k, m in enumerate(materials)}
    parts = [(*mesh, ids[name]) for mesh, name in _cornell_room(ceiling_hole=False)]
    parts += [(*m, ids["white"]) for m in _block(CORNELL_SHORT_TOP)]
    parts += [(*m, ids["white"]) for m in _block(CORNELL_TALL_TOP)]

    # All n^2 emitter quads at once. Corners (x0,z0),(x1,z0),(x1,z1),(x0,z1): the first
    # triangle's normal is cross((dx,0,0), (dx,0,dz)) = (0, -dx dz, 0), facing down.
    ix, iz = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    cx, cz = ((ix + 0.5) * pitch_x).ravel(), ((iz + 0.5) * pitch_z).ravel()
    h, y = side / 2, 0.5488 - 0.0005
    corners = np.stack([np.stack([cx - h, cz - h], 1), np.stack([cx + h, cz - h], 1),
                        np.stack([cx + h, cz + h], 1), np.stack([cx - h, cz + h], 1)], 1)  # (n^2, 4, 2)
    pos = np.stack([corners[..., 0], np.full(corners.shape[:2], y), corners[..., 1]], -1).reshape(-1, 3)
    base = 4 * np.arange(n * n)[:, None, None]
    idx = (base + np.array([[0, 1, 2], [0, 2, 3]])).reshape(-1, 3)
    first = len(materials)
    for k in range(n * n):
        materials.append(Material(f"light_{k}", (0.8, 0.8, 0.8), emission=tuple(radiance[k].tolist())))
    positions, indices, normals, mids = shapes.merge(parts)
    lights_ids = np.repeat(first + np.arange(n * n), 2).astype(np.int32)
    cam = cornell_camera()
    return Scene(
        positions=np.concatenate([positions, pos.astype(np.float32)]),
        indices=np.concatenate([indices, (idx + len(positions)).astype(np.int32)]),
        material_ids=np.concatenate([mids, lights_ids]), materials=materials, normals=None,
        camera=cam, camera_path=CameraPath("static", cam), resolution=(512, 512), frames=frames,
        description=f"Cornell box lit by {n}x{n} small ceiling lights of log-uniform power over "
                    f"{decades:g} decades (seed {seed})",
        stats={"emitters": n * n, "emitter_area": area},
    )


# --------------------------------------------------------------------------- city


def city_lights(seed: int = 7, blocks: int = 8, lit_fraction: float = 0.55, frames: int = 32):
    """A grid of ``blocks`` x ``blocks`` buildings with lit windows: many small emitters
    behind many occluders.

    Buildings are 12 m square boxes on a 20 m grid (8 m streets) with 4..24 floors of
    3 m. Every facade has 4 window columns per floor; a window is a 1.4 x 1.6 m quad
    2 cm in front of the facade, facing out. Each is lit with probability
    ``lit_fraction`` (one of 32 warm-to-cool emissive materials of log-uniform radiance
    2..20) or dark glass. Triangles: 2 (ground) + 12 per building + 2 per window; the
    counts are in ``scene.stats``. The camera dollies down a street at eye height.
    """
    seed = _int_param("seed", seed, 0, 2**63 - 1)
    blocks = _int_param("blocks", blocks, 1, 64)
    lit_fraction = _float_param("lit_fraction", lit_fraction, 0.0, 1.0)
    frames = _int_param("frames", frames, 1, 1 << 20)
    rng = np.random.default_rng(seed)
    pitch, size, storey, cols = 20.0, 12.0, 3.0, 4
    # Building centres on a grid centred at the origin; the camera's street is x = 0
    # when that falls between two columns (even ``blocks``), else the next street.
    street_x = 0.0 if blocks % 2 == 0 else pitch / 2
    floors = rng.integers(4, 25, size=(blocks, blocks))

    palette = 32
    t = np.linspace(0, 1, palette)
    warm, cool = np.array([1.0, 0.62, 0.32]), np.array([0.78, 0.88, 1.0])
    strength = 10.0 ** rng.uniform(math.log10(2), math.log10(20), palette)
    materials = [Material("asphalt", (0.08, 0.08, 0.08), roughness=0.9),
                 Material("concrete", (0.45, 0.43, 0.4)),
                 Material("glass", (0.02, 0.02, 0.03), roughness=0.1)]
    for k in range(palette):
        rgb = (1 - t[k]) * warm + t[k] * cool
        rgb = rgb / luminance(rgb) * strength[k]
        materials.append(Material(f"window_{k}", (0.8, 0.8, 0.8), emission=tuple(rgb.tolist())))

    extent = blocks * pitch
    parts = [(*shapes.quad((-extent, 0, -extent), (0, 0, 2 * extent), (2 * extent, 0, 0)), 0)]
    win_p, win_m = [], []
    for bi in range(blocks):
        for bj in range(blocks):
            x0 = (bi - (blocks - 1) / 2) * pitch - size / 2
            z0 = (bj - (blocks - 1) / 2) * pitch - size / 2
            hgt = floors[bi, bj] * storey
            parts.append((*shapes.box((x0, 0, z0), (x0 + size, hgt, z0 + size)), 1))
            # Window cell centres on the four facades: (centre, outward normal, across).
            c = np.array([x0 + size / 2, 0, z0 + size / 2])
            for nrm, across in [((1, 0, 0), (0, 0, -1)), ((-1, 0, 0), (0, 0, 1)),
                                ((0, 0, 1), (1, 0, 0)), ((0, 0, -1), (-1, 0, 0))]:
                nrm, across = np.array(nrm, float), np.array(across, float)
                face = c + nrm * (size / 2 + 0.02)
                u = (np.arange(cols) + 0.5) * (size / cols) - size / 2
                v = (np.arange(floors[bi, bj]) + 0.5) * storey
                uu, vv = np.meshgrid(u, v, indexing="ij")
                centres = face + uu.reshape(-1, 1) * across + vv.reshape(-1, 1) * np.array([0, 1, 0])
                # across x up = outward normal for every facade above, so the quad
                # (corner, 1.4*across, 1.6*up) faces out.
                corner = centres - 0.7 * across - np.array([0, 0.8, 0])
                q = np.stack([corner, corner + 1.4 * across, corner + 1.4 * across + [0, 1.6, 0],
                              corner + [0, 1.6, 0]], 1)
                win_p.append(q)
    win_p = np.concatenate(win_p)
    nwin = len(win_p)
    lit = rng.random(nwin) < lit_fraction
    win_m = np.where(lit, 3 + rng.integers(0, palette, nwin), 2).astype(np.int32)
    positions, indices, normals, mids = shapes.merge(parts)
    wi = (4 * np.arange(nwin)[:, None, None] + np.array([[0, 1, 2], [0, 2, 3]])).reshape(-1, 3)
    cam = Camera((street_x, 1.7, extent / 2 - 2.0), (street_x, 8.0, -extent / 2), (0.0, 1.0, 0.0), 60.0)
    to = (street_x, 1.7, -extent / 2 + 30.0)
    return Scene(
        positions=np.concatenate([positions, win_p.reshape(-1, 3).astype(np.float32)]),
        indices=np.concatenate([indices, (wi + len(positions)).astype(np.int32)]),
        material_ids=np.concatenate([mids, np.repeat(win_m, 2)]), materials=materials, normals=None,
        camera=cam, camera_path=CameraPath("dolly", cam, to=to, frames=frames), resolution=(960, 540), frames=frames,
        description=f"city street at night: {blocks * blocks} buildings, {int(lit.sum())} lit windows "
                    f"(seed {seed})",
        stats={"buildings": blocks * blocks, "windows": nwin, "lit_windows": int(lit.sum()),
               "dolly_to": to},
    )


# --------------------------------------------------------------------------- large


def large(seed: int = 3, triangles: int = 1_000_000, emissive_fraction: float = 0.05,
          level: int = 3, frames: int = 32):
    """About ``triangles`` triangles: a field of icospheres on a ground plane.

    k = (triangles - 2) // (20 * 4^level) spheres with log-uniform radii 0.3..1.5 m rest
    on the ground at uniform random positions in a square of side 4 sqrt(k) m (they may
    intersect; that is fine for a renderer test). A ``emissive_fraction`` share of them,
    at least one, are emitters from an 8-colour palette; the rest use 16 diffuse, plastic
    and metal materials. Built with whole-array numpy operations. The camera orbits the
    field's centre at 0.25 degrees per frame.
    """
    seed = _int_param("seed", seed, 0, 2**63 - 1)
    level = _int_param("level", level, 0, 6)
    per = 20 * 4**level
    triangles = _int_param("triangles", triangles, per + 2, 50_000_000)
    emissive_fraction = _float_param("emissive_fraction", emissive_fraction, 0.0, 1.0)
    frames = _int_param("frames", frames, 1, 1 << 20)
    rng = np.random.default_rng(seed)
    k = (triangles - 2) // per
    side = 4.0 * math.sqrt(k)
    radius = np.exp(rng.uniform(math.log(0.3), math.log(1.5), k))
    centre = np.stack([rng.uniform(-side / 2, side / 2, k), radius, rng.uniform(-side / 2, side / 2, k)], 1)
    n_emit = max(1, int(round(emissive_fraction * k)))
    emissive = np.zeros(k, dtype=bool)
    emissive[rng.choice(k, n_emit, replace=False)] = True

    materials = [Material("ground", (0.5, 0.5, 0.5))]
    for j in range(16):
        rgb = colorsys.hsv_to_rgb(j / 16, 0.6, 0.8)
        materials.append(Material(f"surface_{j}", rgb, metallic=float(j % 4 == 3), roughness=[1.0, 0.4, 0.15, 0.3][j % 4]))
    for j in range(8):
        rgb = np.array(colorsys.hsv_to_rgb(j / 8, 0.5, 1.0))
        materials.append(Material(f"emitter_{j}", (0.8, 0.8, 0.8), emission=tuple((rgb / luminance(rgb) * 5.0).tolist())))
    sphere_mat = np.where(emissive, 17 + rng.integers(0, 8, k), 1 + rng.integers(0, 16, k))

    unit, faces = shapes.unit_icosphere(level)
    nv = len(unit)
    pos = (unit[None] * radius[:, None, None] + centre[:, None, :]).reshape(-1, 3).astype(np.float32)
    nrm = np.broadcast_to(unit.astype(np.float32), (k, nv, 3)).reshape(-1, 3)
    idx = (faces[None] + (4 + nv * np.arange(k))[:, None, None]).reshape(-1, 3)
    half = side / 2 + 2.0
    gp, gi, _ = shapes.quad((-half, 0, -half), (0, 0, 2 * half), (2 * half, 0, 0))
    cam = Camera((0.0, 0.35 * side, 0.75 * side), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 45.0)
    return Scene(
        positions=np.concatenate([gp, pos]),
        indices=np.concatenate([gi, idx]).astype(np.int32),
        material_ids=np.concatenate([np.zeros(2, np.int32), np.repeat(sphere_mat, per).astype(np.int32)]),
        materials=materials,
        normals=np.concatenate([np.tile(np.float32([0, 1, 0]), (4, 1)), nrm]),
        camera=cam, camera_path=CameraPath("orbit", cam, degrees_per_frame=0.25, center=(0.0, 0.0, 0.0)), resolution=(1280, 720), frames=frames,
        description=f"{k} spheres ({2 + k * per} triangles), {n_emit} of them emissive (seed {seed})",
        stats={"spheres": k, "emissive_spheres": n_emit, "triangles_per_sphere": per},
    )


GENERATORS = {
    "cornell_box": cornell_box,
    "many_lights": many_lights,
    "city_lights": city_lights,
    "large": large,
}

# The many-light scenes live in their own module (it imports the helpers above).
from clrestir.scene.many_light_scenes import city_block, lamp_hall  # noqa: E402

GENERATORS.update({"lamp_hall": lamp_hall, "city_block": city_block})
