"""The ``.toml`` scene/settings file (docs/scene-format.md) -> ``Scene``.

Takes a TOML path, produces one world-space ``Scene``: the union of ``[generator]``
output, ``[[meshes]]`` (loaded by ``loaders.load_mesh_file`` and transformed) and
``[[shapes]]`` (``shapes.make``), with ``[[materials]]``, ``[[material_overrides]]``,
``[[lights]]``, ``[render]``, ``[camera]`` and ``[camera.path]`` applied. Every key
is checked against the schema below; an unknown key, a wrong type or a bad reference
is a ``SceneError`` naming the file and the key path (``materials[2].roughnes: unknown key``).

Camera precedence: ``[camera]`` if present, else the first mesh file's glTF camera,
else the generator's camera, else ``None`` (``Scene.camera_at`` frames the bounds).
``[camera.path]`` animates that camera (``CameraPath``).
Merging parts: when some parts have shading normals and others not, the flat parts are
unwelded and get their exact face normals; missing uvs become (0, 0).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from ..errors import ClrestirError, SceneError
from .camera_path import KINDS as PATH_KINDS
from .camera_path import CameraPath
from .model import BSDFS, Camera, Material, PunctualLight, Scene

_MATERIAL_FIELDS = ("bsdf", "base_color", "metallic", "roughness", "emission", "emission_strength", "double_sided")
_SCHEMA = {
    "": {"description", "render", "camera", "materials", "meshes", "shapes", "material_overrides", "lights", "generator"},
    # [render] takes every runtime knob of clrestir.settings.RenderSettings, by the
    # same name as the API and the CLI.
    "render": set(__import__("clrestir.settings", fromlist=["KNOBS"]).KNOBS),
    "camera": {"origin", "target", "up", "fov", "path"},
    "camera.path": {"kind", "degrees_per_frame", "axis", "center", "to", "frames", "keys"},
    "camera.path.keys": {"frame", "origin", "target", "up", "fov"},
    "materials": {"name", *_MATERIAL_FIELDS},
    "meshes": {"file", "translate", "scale", "rotate", "material"},
    "material_overrides": {"match", *_MATERIAL_FIELDS},
    "lights": {"kind", "position", "color", "intensity", "direction", "inner_cone", "outer_cone"},
    "generator": {"name", "params"},
}


class _Ctx:
    """Error helpers that prefix the settings file and a key path."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, problem: str):
        raise SceneError(self.path, f"{where}: {problem}" if where else problem)

    def table(self, value, where: str, schema: str) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"must be a table, got {type(value).__name__}")
        for k in value:
            if k not in _SCHEMA[schema]:
                self.fail(f"{where}.{k}" if where else k, "unknown key")
        return value

    def array_of_tables(self, doc: dict, key: str) -> list[dict]:
        items = doc.get(key, [])
        if not isinstance(items, list):
            self.fail(key, "must be an array of tables ([[%s]])" % key)
        return [self.table(t, f"{key}[{i}]", key) for i, t in enumerate(items)]

    def vec3(self, value, where: str) -> tuple:
        if (
            not isinstance(value, (list, tuple))
            or len(value) != 3
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in value)
        ):
            self.fail(where, f"must be a list of 3 finite numbers, got {value!r}")
        return tuple(float(c) for c in value)

    def number(self, value, where: str, lo=-math.inf, hi=math.inf) -> float:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or not lo <= value <= hi:
            self.fail(where, f"must be a finite number in [{lo}, {hi}], got {value!r}")
        return float(value)

    def integer(self, value, where: str, lo: int = 1) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or value < lo:
            self.fail(where, f"must be an integer >= {lo}, got {value!r}")
        return value

    def string(self, value, where: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, f"must be a non-empty string, got {value!r}")
        return value

    def boolean(self, value, where: str) -> bool:
        if not isinstance(value, bool):
            self.fail(where, f"must be true or false, got {value!r}")
        return value


def _material_fields(ctx: _Ctx, t: dict, where: str) -> dict:
    """Validated material fields of a [[materials]] / [[material_overrides]] table."""
    out = {}
    for k in ("base_color", "emission"):
        if k in t:
            out[k] = ctx.vec3(t[k], f"{where}.{k}")
            if min(out[k]) < 0:
                ctx.fail(f"{where}.{k}", "must be >= 0")
    for k in ("metallic", "roughness"):
        if k in t:
            out[k] = ctx.number(t[k], f"{where}.{k}", 0.0, 1.0)
    # The BSDF (docs/scene-format.md): `bsdf` if given; else metallic or roughness
    # given means the metallic-roughness model; else the table leaves it as it was
    # (a new [[materials]] entry: Lambert).
    if "bsdf" in t:
        if t["bsdf"] not in BSDFS:
            ctx.fail(f"{where}.bsdf", f"must be one of {', '.join(repr(b) for b in BSDFS)}, got {t['bsdf']!r}")
        out["bsdf"] = t["bsdf"]
        if t["bsdf"] == "lambert":
            for k in ("metallic", "roughness"):
                if k in t:
                    ctx.fail(f"{where}.{k}", "not used by bsdf = 'lambert' (remove it, or use 'metallic-roughness')")
    elif "metallic" in out or "roughness" in out:
        out["bsdf"] = "metallic-roughness"
    if "emission_strength" in t:
        out["emission_strength"] = ctx.number(t["emission_strength"], f"{where}.emission_strength", 0.0)
    if "double_sided" in t:
        out["double_sided"] = ctx.boolean(t["double_sided"], f"{where}.double_sided")
    return out


def _apply_fields(m: Material, f: dict) -> Material:
    """A copy of ``m`` with fields ``f``; emission_strength scales the (new) emission."""
    d = dict(m.__dict__)
    strength = f.get("emission_strength", 1.0)
    d.update({k: v for k, v in f.items() if k != "emission_strength"})
    d["emission"] = tuple(float(c) * strength for c in d["emission"])
    return Material(**d)


def _euler(degrees_xyz) -> np.ndarray:
    """Rotation applying x, then y, then z (degrees): R = Rz @ Ry @ Rx."""
    ax, ay, az = np.radians(np.asarray(degrees_xyz, dtype=np.float64))
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _transform(scene: Scene, lin: np.ndarray, t: np.ndarray) -> None:
    """Apply p -> lin @ p + t to geometry, normals, lights and camera, in place."""
    scene.positions = (scene.positions.astype(np.float64) @ lin.T + t).astype(np.float32)
    if np.linalg.det(lin) < 0:  # mirroring: keep the winding (and one-sided faces) outward
        scene.indices = scene.indices[:, [0, 2, 1]].copy()
    if scene.normals is not None:
        n = scene.normals.astype(np.float64) @ np.linalg.inv(lin)
        scene.normals = (n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)).astype(np.float32)

    def pt(p):
        return tuple((lin @ np.asarray(p, float) + t).tolist())

    def dr(d):
        v = lin @ np.asarray(d, float)
        return tuple((v / (np.linalg.norm(v) or 1.0)).tolist())

    for li in scene.lights:
        li.position, li.direction = pt(li.position), dr(li.direction)
    if scene.camera is not None:
        c = scene.camera
        scene.camera = Camera(pt(c.origin), pt(c.target), dr(c.up), c.fov)


def _unweld_flat(s: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Per-triangle copies of the vertices, with exact face normals (for flat parts)."""
    p = s.positions[s.indices.reshape(-1)]
    tri = p.reshape(-1, 3, 3).astype(np.float64)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    n = np.repeat(fn, 3, axis=0).astype(np.float32)
    uv = s.uvs[s.indices.reshape(-1)] if s.uvs is not None else None
    return p, np.arange(len(p), dtype=np.int32).reshape(-1, 3), n, uv


def merge(parts: list[Scene]) -> Scene:
    """Union of scenes: concatenated geometry, materials, textures and lights."""
    any_n = any(s.normals is not None for s in parts)
    any_uv = any(s.uvs is not None for s in parts)
    P, I, N, U, M, mats, texs, lights = [], [], [], [], [], [], [], []
    stats: dict = {}
    base = 0
    for s in parts:
        if any_n and s.normals is None:
            pos, idx, nrm, uv = _unweld_flat(s)
        else:
            pos, idx, nrm, uv = s.positions, s.indices, s.normals, s.uvs
        P.append(pos)
        I.append(idx + base)
        if any_n:
            N.append(nrm)
        if any_uv:
            U.append(uv if uv is not None else np.zeros((len(pos), 2), np.float32))
        M.append(s.material_ids + len(mats))
        toff = len(texs)
        for m in s.materials:
            d = dict(m.__dict__)
            if d["base_color_texture"] >= 0:
                d["base_color_texture"] += toff
            mats.append(Material(**d))
        texs.extend(s.textures)
        lights.extend(s.lights)
        for k, v in s.stats.items():
            if isinstance(v, (int, float)):
                stats[k] = stats.get(k, 0) + v
        base += len(pos)
    return Scene(
        positions=np.concatenate(P).astype(np.float32),
        indices=np.concatenate(I).astype(np.int32),
        material_ids=np.concatenate(M).astype(np.int32),
        materials=mats,
        normals=np.concatenate(N).astype(np.float32) if any_n else None,
        uvs=np.concatenate(U).astype(np.float32) if any_uv else None,
        textures=texs,
        lights=lights,
        stats=stats,
    )


def load_settings(path) -> Scene:
    """Load a ``.toml`` scene/settings file (see module docstring)."""
    from . import shapes as shapes_mod
    from .loaders import MESH_EXTENSIONS, load_mesh_file, validate

    path = Path(path)
    ctx = _Ctx(path)
    try:
        text = path.read_bytes().decode("utf-8")
        doc = tomllib.loads(text)
    except OSError as e:
        raise SceneError(path, f"cannot read file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise SceneError(path, "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(path, f"invalid TOML ({e})") from None
    ctx.table(doc, "", "")
    _check_keys(ctx, doc)  # every unknown key is reported before any file is loaded
    render = doc.get("render", {})
    resolution = frames = None
    if "resolution" in render:
        r = render["resolution"]
        if not (isinstance(r, list) and len(r) == 2):
            ctx.fail("render.resolution", f"must be [width, height], got {r!r}")
        resolution = (ctx.integer(r[0], "render.resolution[0]"), ctx.integer(r[1], "render.resolution[1]"))
    if "frames" in render:
        frames = ctx.integer(render["frames"], "render.frames")
    # every other [render] key is a runtime knob: validated here (a bad value names its
    # key), applied by whoever renders the scene (Scene.render_settings)
    knobs = {k: v for k, v in render.items() if k not in ("resolution", "frames")}
    if knobs:
        from ..settings import settings_from_dict

        try:
            settings_from_dict(knobs, "render")
        except ClrestirError as err:
            key, _, problem = str(err).partition(": ")  # "mutation-step: must be ..."
            ctx.fail(f"render.{key.replace('-', '_')}" if problem else "render", problem or str(err))

    # [[materials]]: named, for shapes, meshes and generator overrides.
    named: dict[str, Material] = {}
    for i, t in enumerate(ctx.array_of_tables(doc, "materials")):
        w = f"materials[{i}]"
        if "name" not in t:
            ctx.fail(f"{w}.name", "required")
        name = ctx.string(t["name"], f"{w}.name")
        if name in named:
            ctx.fail(f"{w}.name", f"duplicate material name '{name}'")
        named[name] = _apply_fields(Material(name=name), _material_fields(ctx, t, w))

    def named_material(value, where) -> Material:
        name = ctx.string(value, where)
        if name not in named:
            ctx.fail(where, f"no [[materials]] named '{name}' (have: {', '.join(named) or 'none'})")
        return named[name]

    parts: list[Scene] = []
    gen_camera = mesh_camera = gen = None

    # [generator]
    if "generator" in doc:
        g = ctx.table(doc["generator"], "generator", "generator")
        if "name" not in g:
            ctx.fail("generator.name", "required")
        gname = ctx.string(g["name"], "generator.name")
        params = g.get("params", {})
        if not isinstance(params, dict):
            ctx.fail("generator.params", "must be a table")
        try:
            from . import generators
        except ImportError as e:
            ctx.fail("generator", f"clrestir.scene.generators is not available ({e})")
        table = getattr(generators, "GENERATORS", None)
        fn = table.get(gname) if isinstance(table, dict) else getattr(generators, gname, None)
        if gname.startswith("_") or not callable(fn):
            have = ", ".join(sorted(table)) if isinstance(table, dict) else "see clrestir.scene.generators"
            ctx.fail("generator.name", f"no generator '{gname}' (have: {have})")
        import inspect

        sig = inspect.signature(fn)
        if not any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
            for k in params:
                if k not in sig.parameters:
                    ctx.fail(f"generator.params.{k}", f"unknown key (expected one of {', '.join(sig.parameters)})")
        try:
            gs = fn(**params)
        except ClrestirError as e:
            ctx.fail("generator", str(e))
        except ValueError as e:  # generators.GeneratorParamError carries .key/.problem
            key = getattr(e, "key", None)
            ctx.fail(f"generator.params.{key}" if key else "generator.params", getattr(e, "problem", str(e)))
        except TypeError as e:
            ctx.fail("generator.params", str(e))
        gen, gen_camera = gs, gs.camera
        parts.append(gs)

    # [[meshes]]
    for i, t in enumerate(ctx.array_of_tables(doc, "meshes")):
        w = f"meshes[{i}]"
        if "file" not in t:
            ctx.fail(f"{w}.file", "required")
        f = path.parent / ctx.string(t["file"], f"{w}.file")
        if f.suffix.lower() not in MESH_EXTENSIONS:
            ctx.fail(f"{w}.file", f"'{t['file']}' is not a mesh file ({', '.join(MESH_EXTENSIONS)})")
        ms = load_mesh_file(f)
        sc = t.get("scale", 1.0)
        if isinstance(sc, list):
            sv = np.asarray(ctx.vec3(sc, f"{w}.scale"))
        else:
            sv = np.full(3, ctx.number(sc, f"{w}.scale"))
        if not (sv != 0).all():
            ctx.fail(f"{w}.scale", "must be non-zero")
        rot = _euler(ctx.vec3(t.get("rotate", [0, 0, 0]), f"{w}.rotate"))
        tr = np.asarray(ctx.vec3(t.get("translate", [0, 0, 0]), f"{w}.translate"))
        _transform(ms, rot @ np.diag(sv), tr)
        if "material" in t:
            ms.materials = [named_material(t["material"], f"{w}.material")]
            ms.material_ids = np.zeros(ms.triangle_count, np.int32)
            ms.textures = []
            ms.uvs = None
        if mesh_camera is None:
            mesh_camera = ms.camera
        parts.append(ms)

    # [[material_overrides]] apply to what mesh files and the generator brought.
    for i, t in enumerate(ctx.array_of_tables(doc, "material_overrides")):
        w = f"material_overrides[{i}]"
        if "match" not in t:
            ctx.fail(f"{w}.match", "required")
        match = ctx.string(t["match"], f"{w}.match")
        fields = _material_fields(ctx, t, w)
        hit = 0
        for s in parts:
            for j, m in enumerate(s.materials):
                if match == "*" or m.name == match:
                    s.materials[j] = _apply_fields(m, fields)
                    hit += 1
        if not hit:
            have = sorted({m.name for s in parts for m in s.materials})
            ctx.fail(f"{w}.match", f"no loaded material named '{match}' (have: {', '.join(have) or 'none'})")

    # [[shapes]]
    # Shape parameters are validated by shapes.make (it knows each kind's keys).
    shape_tables = doc.get("shapes", [])
    if not isinstance(shape_tables, list):
        ctx.fail("shapes", "must be an array of tables ([[shapes]])")
    for i, t in enumerate(shape_tables):
        w = f"shapes[{i}]"
        if not isinstance(t, dict):
            ctx.fail(w, "must be a table")
        if "kind" not in t:
            ctx.fail(f"{w}.kind", "required")
        if "material" not in t:
            ctx.fail(f"{w}.material", "required")
        mat = named_material(t["material"], f"{w}.material")
        params = {k: v for k, v in t.items() if k not in ("kind", "material")}
        pos, idx, nrm = shapes_mod.make(t["kind"], params, f"{path}: {w}")
        parts.append(
            Scene(
                positions=np.asarray(pos, np.float32),
                indices=np.asarray(idx, np.int32),
                material_ids=np.zeros(len(idx), np.int32),
                materials=[mat],
                normals=None if nrm is None else np.asarray(nrm, np.float32),
            )
        )

    if not parts:
        ctx.fail("", "empty scene: no [generator], [[meshes]] or [[shapes]]")
    scene = merge(parts)
    scene.source = str(path)
    if gen is not None:  # the generator's own settings are defaults the file can override
        scene.resolution, scene.frames = gen.resolution, gen.frames
        scene.description, scene.camera_path = gen.description, gen.camera_path

    # [[lights]]
    for i, t in enumerate(ctx.array_of_tables(doc, "lights")):
        w = f"lights[{i}]"
        kind = t.get("kind", "point")
        if kind not in ("point", "spot"):
            ctx.fail(f"{w}.kind", f"must be 'point' or 'spot', got {kind!r}")
        color = np.asarray(ctx.vec3(t.get("color", [1, 1, 1]), f"{w}.color"))
        intensity = ctx.number(t.get("intensity", 1.0), f"{w}.intensity", 0.0)
        if "position" not in t:
            ctx.fail(f"{w}.position", "required")
        d = np.asarray(ctx.vec3(t.get("direction", [0, -1, 0]), f"{w}.direction"))
        if not np.linalg.norm(d) > 0:
            ctx.fail(f"{w}.direction", "must be non-zero")
        inner = ctx.number(t.get("inner_cone", 0.0), f"{w}.inner_cone", 0.0, 90.0)
        outer = ctx.number(t.get("outer_cone", 45.0), f"{w}.outer_cone", 0.0, 90.0)
        if inner > outer:
            ctx.fail(f"{w}.inner_cone", f"must not exceed outer_cone ({inner} > {outer})")
        scene.lights.append(
            PunctualLight(
                kind=kind,
                position=ctx.vec3(t["position"], f"{w}.position"),
                intensity=tuple((color * intensity).tolist()),
                direction=tuple((d / np.linalg.norm(d)).tolist()),
                inner_cone=math.radians(inner),
                outer_cone=math.radians(outer),
                name=w,
            )
        )

    # description, [render]
    if "description" in doc:
        scene.description = ctx.string(doc["description"], "description")
    scene.render_settings = knobs
    if resolution is not None:
        scene.resolution = resolution
    if frames is not None:
        scene.frames = frames

    # [camera] and [camera.path]
    cam_t = ctx.table(doc.get("camera", {}), "camera", "camera")
    if any(k in cam_t for k in ("origin", "target", "up", "fov")):
        d = Camera()
        scene.camera = Camera(
            ctx.vec3(cam_t.get("origin", list(d.origin)), "camera.origin"),
            ctx.vec3(cam_t.get("target", list(d.target)), "camera.target"),
            ctx.vec3(cam_t.get("up", list(d.up)), "camera.up"),
            ctx.number(cam_t.get("fov", d.fov), "camera.fov", 1e-3, 179.0),
        )
        scene.camera_path = None  # a generator's path animated the generator's camera
        if scene.camera.origin == scene.camera.target:
            ctx.fail("camera.target", "must differ from camera.origin")
    else:
        scene.camera = mesh_camera or gen_camera
    if "path" in cam_t:
        scene.camera_path = _camera_path(ctx, cam_t["path"], scene)
    return validate(scene, path)


def _check_keys(ctx: _Ctx, doc: dict) -> None:
    """Schema pass: tables are tables and carry only known keys (shapes: shapes.make)."""
    for key in ("render", "generator"):
        if key in doc:
            ctx.table(doc[key], key, key)
    cam = ctx.table(doc.get("camera", {}), "camera", "camera")
    if "path" in cam:
        path = ctx.table(cam["path"], "camera.path", "camera.path")
        keys = path.get("keys", [])
        if not isinstance(keys, list):
            ctx.fail("camera.path.keys", "must be an array of tables")
        for i, k in enumerate(keys):
            ctx.table(k, f"camera.path.keys[{i}]", "camera.path.keys")
    for key in ("materials", "meshes", "material_overrides", "lights"):
        ctx.array_of_tables(doc, key)


def _camera_path(ctx: _Ctx, t, scene: Scene) -> CameraPath:
    from .model import default_camera

    w = "camera.path"
    ctx.table(t, w, "camera.path")
    kind = t.get("kind", "static")
    if kind not in PATH_KINDS:
        ctx.fail(f"{w}.kind", f"must be one of {', '.join(PATH_KINDS)}, got {kind!r}")
    base = scene.camera if scene.camera is not None else default_camera(scene)
    kw = {}
    if "degrees_per_frame" in t:
        kw["degrees_per_frame"] = ctx.number(t["degrees_per_frame"], f"{w}.degrees_per_frame")
    for k in ("axis", "center", "to"):
        if k in t:
            kw[k] = ctx.vec3(t[k], f"{w}.{k}")
    frames = t.get("frames", scene.frames)
    if frames is not None:
        kw["frames"] = ctx.integer(frames, f"{w}.frames" if "frames" in t else "render.frames")
    if kind == "dolly":
        if "to" not in t:
            ctx.fail(f"{w}.to", "required for a dolly")
        if "frames" not in kw:
            ctx.fail(f"{w}.frames", "required for a dolly when render.frames is not set")
    keys = []
    if "keys" in t:
        if not isinstance(t["keys"], list):
            ctx.fail(f"{w}.keys", "must be an array of tables")
        for i, k in enumerate(t["keys"]):
            kw_ = f"{w}.keys[{i}]"
            ctx.table(k, kw_, "camera.path.keys")
            if "frame" not in k:
                ctx.fail(f"{kw_}.frame", "required")
            key = {"frame": ctx.integer(k["frame"], f"{kw_}.frame", 0)}
            for f in ("origin", "target", "up"):
                if f in k:
                    key[f] = ctx.vec3(k[f], f"{kw_}.{f}")
            if "fov" in k:
                key["fov"] = ctx.number(k["fov"], f"{kw_}.fov", 1e-3, 179.0)
            keys.append(key)
    if kind == "keyframes" and not keys:
        ctx.fail(f"{w}.keys", "required (at least one key) for keyframes")
    try:
        return CameraPath(kind, base, keys=keys, **kw)
    except ClrestirError as e:
        ctx.fail(w, str(e))
