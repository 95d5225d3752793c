"""The in-memory scene every loader produces and the renderer consumes.

Units: positions in scene units (metres for our own scenes); emission is radiance in
W/(m^2 sr) per linear RGB channel with any emissive strength already applied;
punctual intensities are W/sr per channel. Everything is in world space: node
transforms and instances are already applied by the loader.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


BSDFS = ("lambert", "metallic-roughness")  # Material.bsdf values (kernels/scene/bsdf.h)


@dataclass
class Material:
    """One material with exactly one BSDF, fixed by the material alone (never by the
    other materials of the scene):

    - ``"lambert"``: f_r = base_color / pi; ``metallic`` and ``roughness`` unused.
    - ``"metallic-roughness"``: the glTF 2.0 core model (Fresnel-weighted diffuse plus
      a GGX lobe, F0 = mix(0.04, base_color, metallic)), at any roughness.

    ``bsdf=None`` picks by the parameters: Lambert when metallic == 0 and roughness == 1
    (the defaults), else metallic-roughness. Loaders set it explicitly (a glTF
    material is metallic-roughness even at metallic 0, roughness 1);
    docs/scene-format.md lists each format's mapping.
    """

    name: str = "default"
    base_color: tuple = (0.8, 0.8, 0.8)  # linear RGB albedo
    metallic: float = 0.0
    roughness: float = 1.0  # perceptual; GGX alpha = roughness^2
    emission: tuple = (0.0, 0.0, 0.0)  # radiance W/(m^2 sr), strength applied
    double_sided: bool = False  # emitters: emit from both faces
    base_color_texture: int = -1  # index into Scene.textures
    bsdf: str | None = None  # one of BSDFS; None: inferred as described above

    def __post_init__(self):
        if self.bsdf is None:
            self.bsdf = "lambert" if (self.metallic == 0.0 and self.roughness == 1.0) else "metallic-roughness"
        if self.bsdf not in BSDFS:
            raise ValueError(f"material {self.name!r}: bsdf must be one of {', '.join(BSDFS)}, got {self.bsdf!r}")

    @property
    def is_emissive(self) -> bool:
        return max(self.emission) > 0.0

    @property
    def is_glossy(self) -> bool:
        """True when the material has a GGX lobe (the metallic-roughness model)."""
        return self.bsdf == "metallic-roughness"


@dataclass
class PunctualLight:
    """A point or spot light (``KHR_lights_punctual`` or the settings file)."""

    kind: str  # "point" or "spot"
    position: tuple
    intensity: tuple  # W/sr per linear RGB channel (colour * intensity)
    direction: tuple = (0.0, 0.0, -1.0)  # spot axis, unit, direction of emission
    inner_cone: float = 0.0  # radians
    outer_cone: float = np.pi / 4  # radians
    name: str = ""


@dataclass
class Camera:
    """Pinhole camera; ``fov`` is the vertical field of view in degrees."""

    origin: tuple = (0.0, 0.0, 5.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov: float = 45.0


@dataclass
class Scene:
    """Triangles, materials, lights and camera, all in world space."""

    positions: np.ndarray  # (V, 3) float32
    indices: np.ndarray  # (T, 3) int32 into positions
    material_ids: np.ndarray  # (T,) int32 into materials
    materials: list  # list[Material]
    normals: np.ndarray | None = None  # (V, 3) float32 shading normals, None = flat
    uvs: np.ndarray | None = None  # (V, 2) float32
    textures: list = field(default_factory=list)  # list of (H, W, 3) float32 linear RGB
    lights: list = field(default_factory=list)  # list[PunctualLight]
    camera: Camera | None = None
    camera_path: object | None = None  # CameraPath: .at(frame) -> Camera
    resolution: tuple | None = None  # (width, height)
    frames: int | None = None  # default frame count of the sequence
    render_settings: dict = field(default_factory=dict)  # knobs from a settings file's [render]
    description: str = ""
    source: str = ""  # file it came from
    stats: dict = field(default_factory=dict)  # e.g. {"dropped_degenerate": 3}

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])

    @property
    def emissive_triangle_count(self) -> int:
        em = np.array([m.is_emissive for m in self.materials], dtype=bool)
        return int(em[self.material_ids].sum()) if len(self.materials) else 0

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        used = self.positions[np.unique(self.indices)] if self.indices.size else self.positions
        return used.min(axis=0), used.max(axis=0)

    def camera_at(self, frame: int) -> Camera:
        if self.camera_path is not None:
            return self.camera_path.at(frame)
        return self.camera if self.camera is not None else default_camera(self)

    def translated(self, offset) -> "Scene":
        """This scene moved by ``offset`` (float64 arithmetic, rounded once to float32):
        positions, punctual lights and every frame's camera. Directions, normals and
        everything else are shared, not copied."""
        off = np.asarray(offset, dtype=np.float64)
        if not off.any():
            return self
        cam = self.camera_at(0) if self.camera_path is None else None
        return replace(
            self,
            positions=(self.positions.astype(np.float64) + off).astype(np.float32),
            lights=[replace(L, position=tuple((np.asarray(L.position, np.float64) + off).tolist()))
                    for L in self.lights],
            camera=_moved(cam, off) if cam is not None else None,
            camera_path=_MovedPath(self.camera_path, off) if self.camera_path is not None else None,
        )


def _moved(cam: Camera, off: np.ndarray) -> Camera:
    o = (np.asarray(cam.origin, np.float64) + off).tolist()
    t = (np.asarray(cam.target, np.float64) + off).tolist()
    return Camera(tuple(o), tuple(t), tuple(cam.up), cam.fov)


class _MovedPath:
    """A camera path seen from a moved scene: ``at(frame)`` moved by ``offset``."""

    def __init__(self, path, offset: np.ndarray):
        self.path, self.offset = path, offset

    def at(self, frame) -> Camera:
        return _moved(self.path.at(frame), self.offset)


def default_camera(scene: Scene, fov: float = 45.0) -> Camera:
    """Frame the scene's bounding box from +z, looking at its centre."""
    lo, hi = scene.bounds()
    center = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2 or 1.0
    dist = radius / np.tan(np.radians(fov) / 2) * 1.1
    origin = center + np.array([0.0, 0.0, dist])
    return Camera(tuple(origin.tolist()), tuple(center.tolist()), (0.0, 1.0, 0.0), fov)
