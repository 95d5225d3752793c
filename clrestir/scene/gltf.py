"""glTF 2.0 loader (.gltf with external/data-URI buffers, and .glb): JSON + numpy.

Takes a file path, produces a world-space ``Scene``. We parse accessors ourselves
instead of going through trimesh because trimesh drops ``KHR_materials_emissive_strength``,
``KHR_lights_punctual`` and cameras, and instancing a shared mesh ~100x through its scene
graph is slow; reading each primitive once and transforming it per instance with one
matrix product keeps MetalRoughSpheresNoTextures (~1.04 M triangles) well under a second.

Reduction to our model (``clrestir.scene.model``):
- materials: every glTF material gets the metallic-roughness BSDF (its core
  factors; metallic 0, roughness 1 included: that is not Lambert); a primitive
  without a material gets clrestir's default (Lambert, base colour 0.8); ``emission = emissiveFactor *
  KHR_materials_emissive_strength.emissiveStrength`` (radiance, W/(m^2 sr));
  ``baseColorTexture`` decoded sRGB -> linear float RGB (H, W, 3) into ``scene.textures``
  (TEXCOORD_0 goes to ``scene.uvs``); other textures (normal, emissive, metallic-roughness,
  transmission) are ignored.
- ``KHR_lights_punctual``: point and spot lights; ``intensity * color`` is taken as W/sr
  per channel (the file's candela are used as radiometric units, no 683 lm/W factor);
  position and spot direction (node -z) come from the node's world transform; spot cone
  angles are radians as in the file. Directional lights are skipped with a warning.
- cameras: the perspective camera with the lowest index that a node instances becomes
  ``scene.camera`` (origin = node origin, looking down node -z, up = node +y,
  fov = degrees(yfov)); orthographic cameras are skipped with a warning.
- primitives: modes 4 (triangles), 5 (strip), 6 (fan); points and lines are skipped.
"""

from __future__ import annotations

import base64
import json
import struct
import warnings
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .model import Camera, Material, PunctualLight, Scene

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC = 0x46546C67  # "glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942


def read_container(path: Path) -> tuple[dict, bytes | None]:
    """Return (glTF JSON, GLB BIN chunk or None) for a .gltf or .glb file."""
    data = path.read_bytes()
    if data[:4] == b"glTF":
        return _read_glb(path, data)
    try:
        return json.loads(data.decode("utf-8-sig")), None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SceneError(path, f"not valid glTF JSON ({err})") from None


def _read_glb(path: Path, data: bytes) -> tuple[dict, bytes | None]:
    if len(data) < 20:
        raise SceneError(path, f"truncated GLB: {len(data)} bytes, header needs 20")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if version != 2:
        raise SceneError(path, f"GLB version {version} is not supported (need 2)")
    if length > len(data):
        raise SceneError(path, f"truncated GLB: header says {length} bytes, file has {len(data)}")
    off, gjson, gbin = 12, None, None
    while off + 8 <= length:
        clen, ctype = struct.unpack_from("<II", data, off)
        off += 8
        if off + clen > length:
            raise SceneError(path, f"truncated GLB: chunk at byte {off - 8} needs {clen} bytes")
        chunk = data[off : off + clen]
        off += clen
        if ctype == _CHUNK_JSON and gjson is None:
            try:
                gjson = json.loads(chunk.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as err:
                raise SceneError(path, f"GLB JSON chunk is not valid JSON ({err})") from None
        elif ctype == _CHUNK_BIN and gbin is None:
            gbin = chunk
    if gjson is None:
        raise SceneError(path, "GLB has no JSON chunk")
    return gjson, gbin


def _node_matrix(node: dict) -> np.ndarray:
    """Local 4x4 transform of a node: ``matrix`` (column-major) or T * R * S."""
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    m = np.eye(4)
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m[:3, :3] = r * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)[None, :]
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


def srgb_to_linear(img: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding of [0, 1] sRGB values to linear RGB."""
    return np.where(img <= 0.04045, img / 12.92, ((img + 0.055) / 1.055) ** 2.4).astype(np.float32)


class _Reader:
    """Accessor, buffer and image access for one glTF document."""

    def __init__(self, path: Path, doc: dict, glb_bin: bytes | None):
        self.path, self.doc, self.glb_bin = path, doc, glb_bin
        self._buffers: dict[int, bytes] = {}
        self._accessors: dict[int, np.ndarray] = {}

    def err(self, problem: str) -> SceneError:
        return SceneError(self.path, problem)

    def _get(self, key: str, i) -> dict:
        items = self.doc.get(key, [])
        if not isinstance(i, int) or not 0 <= i < len(items):
            raise self.err(f"{key}[{i}] does not exist (file has {len(items)})")
        return items[i]

    def buffer(self, i: int) -> bytes:
        if i not in self._buffers:
            b = self._get("buffers", i)
            uri = b.get("uri")
            if uri is None:
                if self.glb_bin is None:
                    raise self.err(f"buffers[{i}] has no uri and there is no GLB BIN chunk")
                data = self.glb_bin
            else:
                data = self._uri_bytes(uri, f"buffers[{i}]")
            if len(data) < b.get("byteLength", 0):
                raise self.err(f"buffers[{i}] has {len(data)} bytes, byteLength says {b['byteLength']} (truncated?)")
            self._buffers[i] = data
        return self._buffers[i]

    def _uri_bytes(self, uri: str, what: str) -> bytes:
        if uri.startswith("data:"):
            try:
                return base64.b64decode(uri.split(",", 1)[1])
            except (IndexError, ValueError):
                raise self.err(f"{what}: malformed data URI") from None
        from urllib.parse import unquote

        f = self.path.parent / unquote(uri)
        try:
            return f.read_bytes()
        except OSError as e:
            raise self.err(f"{what}: cannot read '{uri}' ({e.strerror})") from None

    def view_bytes(self, i: int) -> tuple[bytes, int, int | None]:
        v = self._get("bufferViews", i)
        data = self.buffer(v.get("buffer", -1))
        start, length = v.get("byteOffset", 0), v.get("byteLength", 0)
        if start + length > len(data):
            raise self.err(f"bufferViews[{i}] runs past the end of its buffer")
        return data, start, length, v.get("byteStride")

    def accessor(self, i: int) -> np.ndarray:
        """Accessor ``i`` as a (count, ncomp) array (float32 when normalized/float)."""
        if i in self._accessors:
            return self._accessors[i]
        a = self._get("accessors", i)
        ctype, atype, count = a.get("componentType"), a.get("type"), a.get("count", 0)
        if ctype not in _COMPONENT or atype not in _NCOMP:
            raise self.err(f"accessors[{i}]: unsupported componentType {ctype} / type {atype}")
        dt, nc = np.dtype(_COMPONENT[ctype]), _NCOMP[atype]
        if "bufferView" in a:
            data, start, length, stride = self.view_bytes(a["bufferView"])
            start += a.get("byteOffset", 0)
            elem = dt.itemsize * nc
            stride = stride or elem
            need = (count - 1) * stride + elem if count else 0
            if a.get("byteOffset", 0) + need > length:
                raise self.err(f"accessors[{i}] runs past the end of bufferViews[{a['bufferView']}]")
            raw = np.frombuffer(data, dtype=np.uint8, count=need, offset=start)
            if stride == elem:
                arr = raw.view(dt).reshape(count, nc)
            else:
                # Interleaved vertex data: gather each element's bytes, then reinterpret.
                rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
                arr = np.ascontiguousarray(rows).view(dt).reshape(count, nc)
        else:
            arr = np.zeros((count, nc), dtype=dt)
        if "sparse" in a:
            sp = a["sparse"]
            n = sp["count"]
            idx = self._raw(sp["indices"], _COMPONENT[sp["indices"]["componentType"]], n, 1, i)[:, 0]
            val = self._raw(sp["values"], dt, n, nc, i)
            arr = arr.copy()
            if idx.size and idx.max() >= count:
                raise self.err(f"accessors[{i}]: sparse index out of range")
            arr[idx.astype(np.int64)] = val
        if a.get("normalized") and dt.kind in "iu":
            # glTF normalized integers: unsigned c / max, signed max(c / max, -1).
            arr = np.maximum(arr.astype(np.float32) / np.iinfo(dt).max, -1.0)
        self._accessors[i] = arr
        return arr

    def _raw(self, ref: dict, dt, n: int, nc: int, i: int) -> np.ndarray:
        data, start, length, _ = self.view_bytes(ref["bufferView"])
        start += ref.get("byteOffset", 0)
        need = np.dtype(dt).itemsize * nc * n
        if ref.get("byteOffset", 0) + need > length:
            raise self.err(f"accessors[{i}].sparse runs past its bufferView")
        return np.frombuffer(data, dtype=dt, count=n * nc, offset=start).reshape(n, nc)

    def image(self, i: int) -> np.ndarray:
        """Image ``i`` decoded to linear float RGB (H, W, 3)."""
        import io

        from PIL import Image

        img = self._get("images", i)
        if "uri" in img:
            data = self._uri_bytes(img["uri"], f"images[{i}]")
        elif "bufferView" in img:
            buf, start, length, _ = self.view_bytes(img["bufferView"])
            data = buf[start : start + length]
        else:
            raise self.err(f"images[{i}] has neither uri nor bufferView")
        try:
            with Image.open(io.BytesIO(data)) as im:
                rgb = np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0
        except Exception as e:  # PIL raises many types for undecodable data
            raise self.err(f"images[{i}]: cannot decode ({e})") from None
        # baseColorTexture is sRGB-encoded by the glTF spec.
        return srgb_to_linear(rgb)


def _triangles(mode: int, idx: np.ndarray) -> np.ndarray | None:
    """Flat index list -> (T, 3) for triangle modes; None for points/lines."""
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == 5:  # strip: flip every other triangle to keep a consistent winding
        n = len(idx) - 2
        if n <= 0:
            return np.zeros((0, 3), idx.dtype)
        k = np.arange(n)
        even = (k % 2) == 0
        a = idx[k]
        b = np.where(even, idx[k + 1], idx[k + 2])
        c = np.where(even, idx[k + 2], idx[k + 1])
        return np.stack([a, b, c], axis=1)
    if mode == 6:  # fan around the first vertex
        n = len(idx) - 2
        if n <= 0:
            return np.zeros((0, 3), idx.dtype)
        k = np.arange(1, n + 1)
        return np.stack([np.full(n, idx[0]), idx[k], idx[k + 1]], axis=1)
    return None


def _material(doc: dict, i: int, tex_of_image) -> Material:
    m = doc["materials"][i]
    pbr = m.get("pbrMetallicRoughness", {})
    bc = pbr.get("baseColorFactor", (1.0, 1.0, 1.0, 1.0))
    strength = m.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    em = [float(c) * float(strength) for c in m.get("emissiveFactor", (0.0, 0.0, 0.0))]
    tex = -1
    if "baseColorTexture" in pbr:
        t = doc.get("textures", [])[pbr["baseColorTexture"]["index"]]
        if "source" in t:
            tex = tex_of_image(t["source"])
    return Material(
        name=m.get("name", f"material{i}"),
        base_color=tuple(float(c) for c in bc[:3]),
        metallic=float(pbr.get("metallicFactor", 1.0)),
        roughness=float(pbr.get("roughnessFactor", 1.0)),
        emission=tuple(em),
        double_sided=bool(m.get("doubleSided", False)),
        base_color_texture=tex,
        bsdf="metallic-roughness",  # the glTF model at every metallic and roughness
    )


def _vertex_normals(pos: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, for primitives that lack NORMAL."""
    fn = np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]])
    n = np.zeros_like(pos)
    for k in range(3):
        np.add.at(n, tri[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 0, n / np.where(ln > 0, ln, 1), np.array([0, 0, 1.0], pos.dtype))


def load_gltf(path) -> Scene:
    """Load a .gltf or .glb file into a world-space ``Scene`` (see module docstring)."""
    path = Path(path)
    doc, glb_bin = read_container(path)
    try:
        return _load(path, doc, glb_bin)
    except SceneError:
        raise
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise SceneError(path, f"malformed glTF ({type(e).__name__}: {e})") from None


def _load(path: Path, doc: dict, glb_bin) -> Scene:
    rd = _Reader(path, doc, glb_bin)
    if not str(doc.get("asset", {}).get("version", "2")).startswith("2"):
        raise rd.err(f"glTF version {doc['asset'].get('version')} is not supported (need 2.0)")
    nodes = doc.get("nodes", [])
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:  # no scene: every node that is nobody's child is a root
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]

    # Walk the node graph once: world matrices of mesh, camera and light instances.
    mesh_inst: list[tuple[int, np.ndarray]] = []
    cam_inst: list[tuple[int, np.ndarray]] = []
    light_inst: list[tuple[int, np.ndarray]] = []
    stack = [(r, np.eye(4), 0) for r in reversed(roots)]
    while stack:
        ni, parent, depth = stack.pop()
        if depth > 256:
            raise rd.err("node hierarchy deeper than 256 (cycle?)")
        node = rd._get("nodes", ni)
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            mesh_inst.append((node["mesh"], world))
        if "camera" in node:
            cam_inst.append((node["camera"], world))
        lp = node.get("extensions", {}).get("KHR_lights_punctual")
        if lp is not None:
            light_inst.append((lp["light"], world))
        for c in reversed(node.get("children", [])):
            stack.append((c, world, depth + 1))

    # Materials and textures (only the used ones get decoded).
    textures: list[np.ndarray] = []
    tex_index: dict[int, int] = {}

    def tex_of_image(img: int) -> int:
        if img not in tex_index:
            tex_index[img] = len(textures)
            textures.append(rd.image(img))
        return tex_index[img]

    gmats = doc.get("materials", [])
    mat_cache: dict[int, int] = {}
    materials: list[Material] = []

    def mat_id(i) -> int:
        key = -1 if i is None else i
        if key not in mat_cache:
            mat_cache[key] = len(materials)
            if i is None:
                materials.append(Material(name="default"))
            else:
                if not 0 <= i < len(gmats):
                    raise rd.err(f"materials[{i}] does not exist")
                materials.append(_material(doc, i, tex_of_image))
        return mat_cache[key]

    # Primitive data is read once per primitive and reused by every instance.
    prim_cache: dict[tuple[int, int], tuple] = {}
    parts = []
    skipped_modes = set()
    for mi, world in mesh_inst:
        mesh = rd._get("meshes", mi)
        for pi, prim in enumerate(mesh.get("primitives", [])):
            key = (mi, pi)
            if key not in prim_cache:
                attrs = prim.get("attributes", {})
                if "POSITION" not in attrs:
                    raise rd.err(f"meshes[{mi}].primitives[{pi}] has no POSITION")
                pos = rd.accessor(attrs["POSITION"]).astype(np.float64)
                if pos.shape[1] != 3:
                    raise rd.err(f"meshes[{mi}].primitives[{pi}].POSITION is not VEC3")
                if "indices" in prim:
                    flat = rd.accessor(prim["indices"])[:, 0].astype(np.int64)
                else:
                    flat = np.arange(len(pos), dtype=np.int64)
                mode = prim.get("mode", 4)
                tri = _triangles(mode, flat)
                if tri is None:
                    skipped_modes.add(mode)
                    prim_cache[key] = None
                    continue
                if tri.size and (tri.min() < 0 or tri.max() >= len(pos)):
                    raise rd.err(f"meshes[{mi}].primitives[{pi}]: index {int(tri.max())} out of range ({len(pos)} vertices)")
                nrm = rd.accessor(attrs["NORMAL"]).astype(np.float64) if "NORMAL" in attrs else None
                uv = rd.accessor(attrs["TEXCOORD_0"]).astype(np.float32) if "TEXCOORD_0" in attrs else None
                for name, arr in (("NORMAL", nrm), ("TEXCOORD_0", uv)):
                    if arr is not None and len(arr) != len(pos):
                        raise rd.err(f"meshes[{mi}].primitives[{pi}].{name} count differs from POSITION")
                prim_cache[key] = (pos, tri, nrm, uv, mat_id(prim.get("material")))
            if prim_cache[key] is not None:
                parts.append((prim_cache[key], world))
    if skipped_modes:
        warnings.warn(f"{path}: skipped non-triangle primitives (modes {sorted(skipped_modes)})", stacklevel=3)

    any_normals = any(p[0][2] is not None for p in parts)
    any_uvs = any(p[0][3] is not None for p in parts)
    P, I, N, U, M = [], [], [], [], []
    base = 0
    for (pos, tri, nrm, uv, mid), world in parts:
        lin = world[:3, :3]
        P.append(pos @ lin.T + world[:3, 3])
        # A mirroring transform flips the winding; swap two corners to keep faces outward.
        t = tri[:, [0, 2, 1]] if np.linalg.det(lin) < 0 else tri
        I.append(t + base)
        M.append(np.full(len(tri), mid, dtype=np.int32))
        if any_normals:
            n = nrm if nrm is not None else _vertex_normals(pos, tri)
            # Normals transform with the inverse transpose of the linear part.
            n = n @ np.linalg.inv(lin)
            ln = np.linalg.norm(n, axis=1, keepdims=True)
            N.append(n / np.where(ln > 0, ln, 1.0))
        if any_uvs:
            U.append(uv if uv is not None else np.zeros((len(pos), 2), np.float32))
        base += len(pos)

    positions = np.concatenate(P).astype(np.float32) if P else np.zeros((0, 3), np.float32)
    indices = np.concatenate(I).astype(np.int32) if I else np.zeros((0, 3), np.int32)
    scene = Scene(
        positions=positions,
        indices=indices,
        material_ids=np.concatenate(M) if M else np.zeros(0, np.int32),
        materials=materials,
        normals=np.concatenate(N).astype(np.float32) if any_normals else None,
        uvs=np.concatenate(U).astype(np.float32) if any_uvs else None,
        textures=textures,
        source=str(path),
    )
    scene.stats["mesh_instances"] = len(mesh_inst)
    scene.lights = _lights(rd, light_inst)
    scene.camera = _camera(rd, cam_inst)
    return scene


def _lights(rd: _Reader, light_inst) -> list[PunctualLight]:
    defs = rd.doc.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])
    out = []
    for li, world in light_inst:
        if not 0 <= li < len(defs):
            raise rd.err(f"KHR_lights_punctual light {li} does not exist")
        d = defs[li]
        kind = d.get("type")
        if kind not in ("point", "spot"):
            warnings.warn(f"{rd.path}: skipped KHR_lights_punctual {kind} light '{d.get('name', li)}' (only point/spot)", stacklevel=4)
            continue
        color = np.asarray(d.get("color", (1.0, 1.0, 1.0)), dtype=np.float64)
        axis = world[:3, :3] @ np.array([0.0, 0.0, -1.0])  # lights emit along node -z
        axis /= np.linalg.norm(axis) or 1.0
        spot = d.get("spot", {})
        out.append(
            PunctualLight(
                kind=kind,
                position=tuple(world[:3, 3].tolist()),
                intensity=tuple((color * float(d.get("intensity", 1.0))).tolist()),
                direction=tuple(axis.tolist()),
                inner_cone=float(spot.get("innerConeAngle", 0.0)),
                outer_cone=float(spot.get("outerConeAngle", np.pi / 4)),
                name=d.get("name", f"light{li}"),
            )
        )
    return out


def _camera(rd: _Reader, cam_inst) -> Camera | None:
    cams = rd.doc.get("cameras", [])
    best = None
    for ci, world in cam_inst:
        c = rd._get("cameras", ci)
        if c.get("type") != "perspective":
            warnings.warn(f"{rd.path}: skipped {c.get('type')} camera {ci} (only perspective is supported)", stacklevel=4)
            continue
        if best is None or ci < best[0]:
            best = (ci, world)
    if best is None:
        return None
    ci, world = best
    yfov = float(cams[ci]["perspective"]["yfov"])
    origin = world[:3, 3]
    fwd = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
    up = world[:3, :3] @ np.array([0.0, 1.0, 0.0])
    fwd /= np.linalg.norm(fwd)
    up /= np.linalg.norm(up)
    return Camera(tuple(origin.tolist()), tuple((origin + fwd).tolist()), tuple(up.tolist()), float(np.degrees(yfov)))
