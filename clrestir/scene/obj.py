"""Wavefront OBJ + MTL loader, written for files as users bring them.

Takes an .obj path, produces a ``Scene``. Our own parser because trimesh skips
TAB-separated ``v`` lines and misreads relative (negative) face indices (it collapses
the McGuire Cornell box). Supported: ``v``/``vt``/``vn`` (any whitespace), ``f`` with
``v``, ``v/vt``, ``v//vn``, ``v/vt/vn``, negative indices, polygons (fan triangulation
from the first corner), ``usemtl``, ``mtllib``; ``o``/``g``/``s``/``l``/``p`` are ignored.
Text is UTF-8 (BOM allowed) or UTF-16 with a BOM; other bytes fall back to Latin-1.

Shading normals: kept only when every face corner has a ``vn``; otherwise the mesh is
flat-shaded (``normals = None``). UVs are kept when any corner has a ``vt``; corners
without one get (0, 0).

MTL -> BSDF (documented heuristics, not a physical conversion; docs/scene-format.md):
- Lambert when the material has no ``Pr``, no ``Pm`` and a black (or no) ``Ks``:
  a ``Kd``-only material is diffuse. ``illum`` is ignored.
- otherwise the metallic-roughness model, with
  - roughness: ``Pr`` if present; else 1 if ``Ks`` is black; else from the Phong
    exponent, alpha = sqrt(2 / (Ns + 2)) (Walter et al. 2007, Phong <-> Beckmann), and
    since our roughness is perceptual (alpha = roughness^2), roughness = (2 / (Ns + 2))^(1/4);
  - metallic: ``Pm`` if present; else 1 when ``Kd`` is black and ``Ks`` is not (a pure
    specular material, base_color = Ks), else 0.
- ``Kd`` -> base_color; ``map_Kd`` -> base_color_texture (sRGB decoded to linear).
- ``Ke`` -> emission, as HDR radiance W/(m^2 sr) (``Ke 17 12 4`` stays 17, 12, 4).
A missing MTL file or unknown material name warns and uses the default material.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .model import Material, Scene


def read_text(path: Path) -> str:
    """Decode an OBJ/MTL file: UTF-8 (BOM ok), UTF-16 with BOM, else Latin-1."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(path, f"cannot read file ({e.strerror})") from None
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError:
            raise SceneError(path, "invalid UTF-16 text") from None
    if b"\x00" in data[:4096]:
        raise SceneError(path, "contains NUL bytes: binary file or UTF-16 without a byte-order mark")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _floats(path: Path, lineno: int, toks: list[str], n: int, what: str) -> list[float]:
    if len(toks) < n:
        raise SceneError(path, f"line {lineno}: '{what}' needs {n} numbers, got {len(toks)}")
    try:
        return [float(t) for t in toks[:n]]
    except ValueError:
        raise SceneError(path, f"line {lineno}: '{what}' has a non-numeric value in {' '.join(toks[:n])!r}") from None


def parse_mtl(path: Path) -> dict[str, tuple[Material, str | None]]:
    """Materials of an MTL file by name, each with its ``map_Kd`` path (or None)."""
    out: dict[str, tuple[Material, str | None]] = {}
    cur: dict | None = None

    def finish():
        if cur is None:
            return
        kd = cur.get("Kd", [0.8, 0.8, 0.8])
        ks = cur.get("Ks", [0.0, 0.0, 0.0])
        metallic = cur.get("Pm")
        base = kd
        if metallic is None:
            metallic = 1.0 if (max(kd) == 0.0 and max(ks) > 0.0) else 0.0
            if metallic == 1.0:
                base = ks
        rough = cur.get("Pr")
        lambert = rough is None and cur.get("Pm") is None and max(ks) == 0.0
        if rough is None:
            if max(ks) == 0.0 and metallic == 0.0:
                rough = 1.0
            else:
                ns = max(cur.get("Ns", 0.0), 0.0)
                rough = (2.0 / (ns + 2.0)) ** 0.25
        m = Material(
            name=cur["name"],
            base_color=tuple(float(c) for c in base),
            metallic=float(np.clip(metallic, 0.0, 1.0)),
            roughness=float(np.clip(rough, 0.0, 1.0)),
            emission=tuple(float(c) for c in cur.get("Ke", [0.0, 0.0, 0.0])),
            bsdf="lambert" if lambert else "metallic-roughness",
        )
        out[cur["name"]] = (m, cur.get("map_Kd"))

    for lineno, line in enumerate(read_text(path).splitlines(), 1):
        toks = line.split("#", 1)[0].split()
        if not toks:
            continue
        key, args = toks[0], toks[1:]
        if key == "newmtl":
            finish()
            cur = {"name": " ".join(args) if args else f"unnamed{lineno}"}
            continue
        if cur is None:
            continue
        if key in ("Kd", "Ks", "Ke"):
            vals = _floats(path, lineno, args, 1, key)
            cur[key] = vals * 3 if len(args) < 3 else _floats(path, lineno, args, 3, key)
        elif key in ("Ns", "Pr", "Pm"):
            cur[key] = _floats(path, lineno, args, 1, key)[0]
        elif key == "map_Kd" and args:
            cur["map_Kd"] = args[-1]  # options (-s, -o, ...) come before the file name
    finish()
    return out


def _resolve_index(path, lineno, tok: str, n: int, what: str) -> int:
    try:
        i = int(tok)
    except ValueError:
        raise SceneError(path, f"line {lineno}: bad {what} index {tok!r}") from None
    j = i - 1 if i > 0 else n + i  # negative: relative to the elements read so far
    if i == 0 or not 0 <= j < n:
        raise SceneError(path, f"line {lineno}: {what} index {i} out of range ({n} defined)")
    return j


def load_obj(path) -> Scene:
    """Load an OBJ (+ MTL) file into a ``Scene`` (see module docstring)."""
    path = Path(path)
    text = read_text(path)
    v: list[list[float]] = []
    vt: list[list[float]] = []
    vn: list[list[float]] = []
    corners: list[tuple[int, int, int]] = []  # (v, vt, vn), -1 = absent
    tris: list[tuple[int, int, int]] = []
    tri_mat: list[int] = []
    mtl: dict[str, tuple[Material, str | None]] = {}
    mat_names: list[str] = []
    mat_of: dict[str, int] = {}
    cur_mat = -1
    cache: dict[tuple[int, int, int], int] = {}

    for lineno, line in enumerate(text.splitlines(), 1):
        toks = line.split("#", 1)[0].split()
        if not toks:
            continue
        key = toks[0]
        if key == "v":
            v.append(_floats(path, lineno, toks[1:], 3, "v"))
        elif key == "vt":
            uv = _floats(path, lineno, toks[1:3], min(len(toks) - 1, 2) or 1, "vt")
            vt.append((uv + [0.0])[:2])  # v defaults to 0; a 3rd (w) coordinate is dropped
        elif key == "vn":
            vn.append(_floats(path, lineno, toks[1:], 3, "vn"))
        elif key == "f":
            if len(toks) < 4:
                raise SceneError(path, f"line {lineno}: face with {len(toks) - 1} vertices (need 3)")
            ids = []
            for c in toks[1:]:
                parts = c.split("/")
                if len(parts) > 3:
                    raise SceneError(path, f"line {lineno}: bad face corner {c!r}")
                vi = _resolve_index(path, lineno, parts[0], len(v), "vertex")
                ti = _resolve_index(path, lineno, parts[1], len(vt), "texcoord") if len(parts) > 1 and parts[1] else -1
                ni = _resolve_index(path, lineno, parts[2], len(vn), "normal") if len(parts) > 2 and parts[2] else -1
                k = (vi, ti, ni)
                if k not in cache:
                    cache[k] = len(corners)
                    corners.append(k)
                ids.append(cache[k])
            for a in range(1, len(ids) - 1):
                tris.append((ids[0], ids[a], ids[a + 1]))
                tri_mat.append(cur_mat)
        elif key == "usemtl":
            name = " ".join(toks[1:])
            if name not in mat_of:
                mat_of[name] = len(mat_names)
                mat_names.append(name)
            cur_mat = mat_of[name]
        elif key == "mtllib":
            for lib in toks[1:]:
                f = path.parent / lib
                if f.is_file():
                    mtl.update(parse_mtl(f))
                else:
                    warnings.warn(f"{path}: material library '{lib}' not found; using default materials", stacklevel=2)

    if not tris:
        raise SceneError(path, "no faces (empty scene)")

    # Materials: usemtl names in order of first use, then a default for faces before any.
    materials: list[Material] = []
    textures: list[np.ndarray] = []
    tex_cache: dict[Path, int] = {}
    missing = []
    for name in mat_names:
        if name in mtl:
            m, tex = mtl[name]
            m = Material(**{**m.__dict__})
            if tex is not None:
                m.base_color_texture = _texture(path, tex, textures, tex_cache)
            materials.append(m)
        else:
            missing.append(name)
            materials.append(Material(name=name))
    if missing and mtl:
        warnings.warn(f"{path}: materials {missing} not in any MTL; using defaults", stacklevel=2)
    tm = np.asarray(tri_mat, dtype=np.int32)
    if (tm < 0).any():
        tm[tm < 0] = len(materials)
        materials.append(Material(name="default"))

    c = np.asarray(corners, dtype=np.int64)
    positions = np.asarray(v, dtype=np.float32)[c[:, 0]]
    normals = uvs = None
    if vn and (c[:, 2] >= 0).all():
        normals = np.asarray(vn, dtype=np.float32)[c[:, 2]]
        ln = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = normals / np.where(ln > 0, ln, 1.0)
    if vt and (c[:, 1] >= 0).any():
        table = np.vstack([np.asarray(vt, dtype=np.float32), np.zeros((1, 2), np.float32)])
        uvs = table[c[:, 1]]  # index -1 picks the appended (0, 0) row
    return Scene(
        positions=positions,
        indices=np.asarray(tris, dtype=np.int32),
        material_ids=tm,
        materials=materials,
        normals=normals,
        uvs=uvs,
        textures=textures,
        source=str(path),
    )


def _texture(path: Path, name: str, textures: list, cache: dict) -> int:
    from PIL import Image

    from .gltf import srgb_to_linear

    f = (path.parent / name).resolve()
    if f not in cache:
        try:
            with Image.open(f) as im:
                rgb = np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0
        except Exception as e:  # missing or undecodable: keep the flat colour
            warnings.warn(f"{path}: texture '{name}' not loaded ({e}); using Kd", stacklevel=3)
            return -1
        cache[f] = len(textures)
        textures.append(srgb_to_linear(rgb))
    return cache[f]
