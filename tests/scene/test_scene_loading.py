"""Mesh-file loaders (glTF/GLB, OBJ+MTL, PLY) against the third-party scenes and bad input.

Expected values are read from the files themselves (JSON, OBJ text) by independent
code in this test, not copied from the loader's output.
"""

import json
import re
import warnings

import numpy as np
import pytest

from clrestir.errors import SceneError
from clrestir.scene import load_scene
from conftest import MCGUIRE_CORNELL

EMISSIVE = "gltf/EmissiveStrengthTest/glTF/EmissiveStrengthTest.gltf"
EMISSIVE_GLB = "gltf/EmissiveStrengthTest/glTF-Binary/EmissiveStrengthTest.glb"
LAMP = "gltf/LightsPunctualLamp/glTF/LightsPunctualLamp.gltf"
CAMERAS = "gltf/Cameras/glTF/Cameras.gltf"
SPHERES = "gltf/MetalRoughSpheresNoTextures/glTF/MetalRoughSpheresNoTextures.gltf"
SPHERES_GLB = "gltf/MetalRoughSpheresNoTextures/glTF-Binary/MetalRoughSpheresNoTextures.glb"


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the orthographic camera in Cameras.gltf
        return load_scene(path)


@pytest.fixture(scope="module")
def spheres(shared_scenes):
    return _load(shared_scenes / SPHERES)  # load time: benchmarks/bench_host_timings.py


# --- every shared file -------------------------------------------------------------


def test_scene_loading_every_shared_file(shared_scenes):
    files = sorted(p for p in shared_scenes.rglob("*") if p.suffix.lower() in (".gltf", ".glb", ".obj", ".ply"))
    assert len(files) == 8  # 1 OBJ + 7 glTF/GLB (README table)
    for f in files:
        s = _load(f)
        assert s.triangle_count > 0, f
        assert np.isfinite(s.positions).all(), f
        assert s.indices.max() < len(s.positions) and s.indices.min() >= 0, f
        assert len(s.material_ids) == s.triangle_count and s.material_ids.max() < len(s.materials), f
        if s.normals is not None:
            assert s.normals.shape == s.positions.shape
            np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-4, err_msg=str(f))
        if s.uvs is not None:
            assert s.uvs.shape == (len(s.positions), 2)
        for m in s.materials:
            if m.base_color_texture >= 0:
                tex = s.textures[m.base_color_texture]
                assert tex.ndim == 3 and tex.shape[2] == 3 and tex.dtype == np.float32
                assert 0.0 <= tex.min() and tex.max() <= 1.0


# --- Cornell box (OBJ with TABs and negative indices) --------------------------------


def _cornell_bounds_ok(lo, hi) -> bool:
    want_lo, want_hi = np.array([-1.02, 0.0, -1.04]), np.array([1.00, 1.99, 0.99])
    return bool(np.allclose(lo, want_lo, atol=0.01) and np.allclose(hi, want_hi, atol=0.01))


def _obj_triangle_count(path) -> int:
    """Independent count: a polygon with n corners fans into n - 2 triangles."""
    return sum(len(line.split()) - 3 for line in path.read_text().splitlines() if line.split()[:1] == ["f"])


def test_scene_loading_cornell_bounds_light_and_walls(shared_scenes):
    import trimesh

    path = shared_scenes / MCGUIRE_CORNELL
    s = load_scene(path)
    assert _cornell_bounds_ok(*s.bounds())
    # Negative control: trimesh collapses the walls, and the bounds check notices.
    assert not _cornell_bounds_ok(*trimesh.load(path, force="mesh").bounds)
    assert s.triangle_count == _obj_triangle_count(path) == 36
    assert s.stats["dropped_degenerate"] == 0
    by_name = {m.name: i for i, m in enumerate(s.materials)}
    light = s.materials[by_name["light"]]
    assert light.emission == (17.0, 12.0, 4.0)
    assert [m.name for m in s.materials if m.is_emissive] == ["light"]
    assert s.emissive_triangle_count == 2

    def verts(name):
        return s.positions[s.indices[s.material_ids == by_name[name]]].reshape(-1, 3)

    np.testing.assert_allclose(verts("floor")[:, 1], 0.0)
    np.testing.assert_allclose(verts("ceiling")[:, 1], 1.99)
    np.testing.assert_allclose(verts("light")[:, 1], 1.98)
    np.testing.assert_allclose(verts("backWall")[:, 2], -1.04)
    np.testing.assert_allclose(verts("rightWall")[:, 0], 1.0)
    assert verts("leftWall")[:, 0].max() <= -0.99
    np.testing.assert_allclose(s.materials[by_name["leftWall"]].base_color, (0.63, 0.065, 0.05))
    np.testing.assert_allclose(s.materials[by_name["rightWall"]].base_color, (0.14, 0.45, 0.091))
    for name in ("floor", "ceiling", "backWall", "rightWall", "leftWall", "light"):
        assert (s.material_ids == by_name[name]).sum() == 2, name
    # Ks = 0 everywhere: diffuse-only by the documented MTL heuristic.
    assert all(m.roughness == 1.0 and m.metallic == 0.0 for m in s.materials)


# --- glTF ---------------------------------------------------------------------------


def test_scene_loading_emissive_strength(shared_scenes):
    doc = json.loads((shared_scenes / EMISSIVE).read_text())
    s = load_scene(shared_scenes / EMISSIVE)
    emissive = [m for m in s.materials if m.is_emissive]
    assert len(emissive) == 5
    strengths = sorted(round(m.emission[2] / 0.9, 6) for m in emissive)
    assert strengths == [1.0, 2.0, 4.0, 8.0, 16.0]
    for m in emissive:
        np.testing.assert_allclose(np.array(m.emission) / (m.emission[2] / 0.9), (0.1, 0.5, 0.9), rtol=1e-6)
    # Each cube node carries its strength in the name ("Cube8") and sits at its translation.
    for node in doc["nodes"]:
        k = re.fullmatch(r"Cube(\d+)", node["name"])
        if not k:
            continue
        x = node.get("translation", [0, 0, 0])[0]
        mids = {i for i, m in enumerate(s.materials) if m.is_emissive and abs(m.emission[2] - 0.9 * int(k[1])) < 1e-5}
        tri = np.isin(s.material_ids, list(mids))
        assert tri.sum() == 12
        np.testing.assert_allclose(s.positions[s.indices[tri]].reshape(-1, 3)[:, 0].mean(), x, atol=1e-3)


def test_scene_loading_gltf_and_glb_identical(shared_scenes):
    for a, b in ((EMISSIVE, EMISSIVE_GLB), (SPHERES, SPHERES_GLB)):
        sa, sb = _load(shared_scenes / a), _load(shared_scenes / b)
        np.testing.assert_array_equal(sa.positions, sb.positions)
        np.testing.assert_array_equal(sa.indices, sb.indices)
        np.testing.assert_array_equal(sa.material_ids, sb.material_ids)
        assert sa.materials == sb.materials


def test_scene_loading_punctual_lights(shared_scenes):
    doc = json.loads((shared_scenes / LAMP).read_text())
    defs = doc["extensions"]["KHR_lights_punctual"]["lights"]
    want = {}
    for node in doc["nodes"]:
        li = node.get("extensions", {}).get("KHR_lights_punctual", {}).get("light")
        if li is not None:  # these nodes are roots with a column-major matrix
            col = np.asarray(defs[li].get("color", [1, 1, 1]))
            want[defs[li]["name"]] = (np.asarray(node["matrix"][12:15]), col * defs[li]["intensity"])
    s = load_scene(shared_scenes / LAMP)
    assert len(want) == 5 and len(s.lights) == 5
    for li in s.lights:
        assert li.kind == "point"
        pos, inten = want[li.name]
        np.testing.assert_allclose(li.position, pos, atol=1e-6)
        np.testing.assert_allclose(li.intensity, inten, rtol=1e-6)


def test_scene_loading_gltf_camera(shared_scenes):
    doc = json.loads((shared_scenes / CAMERAS).read_text())
    yfov = doc["cameras"][0]["perspective"]["yfov"]
    node = next(n for n in doc["nodes"] if n.get("camera") == 0)
    with pytest.warns(UserWarning, match="orthographic"):
        s = load_scene(shared_scenes / CAMERAS)
    c = s.camera
    assert c is not None
    np.testing.assert_allclose(c.fov, np.degrees(yfov))
    np.testing.assert_allclose(c.origin, node["translation"])
    # The node has no rotation: the camera looks down -z with +y up.
    np.testing.assert_allclose(np.subtract(c.target, c.origin), (0, 0, -1), atol=1e-12)
    np.testing.assert_allclose(c.up, (0, 1, 0), atol=1e-12)
    assert s.camera_at(5) == c


def test_scene_loading_instanced_spheres(shared_scenes, spheres):
    s = spheres
    doc = json.loads((shared_scenes / SPHERES).read_text())
    acc = doc["accessors"]
    sphere_pos = doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    mesh_nodes = [n for n in doc["nodes"] if "mesh" in n]
    sphere_nodes = [n for n in mesh_nodes if doc["meshes"][n["mesh"]]["primitives"][0]["attributes"]["POSITION"] == sphere_pos]
    assert len(sphere_nodes) == 98  # 7 x 7 x 2 sweep
    want_tris = sum(acc[p["indices"]]["count"] // 3 for n in mesh_nodes for p in doc["meshes"][n["mesh"]]["primitives"])
    # The sphere mesh itself has triangles with two coincident corners (exact zero
    # area); read its accessors directly to count them.
    bin_ = (shared_scenes / SPHERES).with_suffix(".bin").read_bytes()

    def raw(i, dt, nc):
        a, v = acc[i], doc["bufferViews"][acc[i]["bufferView"]]
        return np.frombuffer(bin_, dt, a["count"] * (nc if a["type"] == "VEC3" else 1), v.get("byteOffset", 0) + a.get("byteOffset", 0)).reshape(-1, nc)

    prim = doc["meshes"][0]["primitives"][0]
    assert doc["bufferViews"][acc[sphere_pos]["bufferView"]]["byteStride"] == 12  # tightly packed
    pos = raw(sphere_pos, np.float32, 3).astype(np.float64)
    tri = raw(prim["indices"], {5123: np.uint16, 5125: np.uint32}[acc[prim["indices"]]["componentType"]], 3)
    zero = int((np.linalg.norm(np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]]), axis=1) == 0).sum())
    assert zero == 2
    assert s.stats["dropped_degenerate"] == 98 * zero
    assert s.triangle_count == want_tris - 98 * zero
    assert 1_000_000 < s.triangle_count < 1_100_000
    assert s.stats["mesh_instances"] == len(mesh_nodes)
    # Node names "m<metal>%_r<rough>%": the instance's material follows its name.
    names = [n["name"] for n in sphere_nodes]
    by_name = {m.name: m for m in s.materials}
    seen = set()
    for n in sphere_nodes:
        mm = re.fullmatch(r"(g_)?m(\d+)%_r(\d+)%", n["name"])  # g_ = the golden set
        assert mm, names
        gm = doc["materials"][doc["meshes"][n["mesh"]]["primitives"][0]["material"]]
        m = by_name[gm["name"]]
        # Names round the sixths to whole percent: 1/6 -> "16%", so allow 0.01.
        assert abs(m.metallic - int(mm[2]) / 100) <= 0.01 and abs(m.roughness - int(mm[3]) / 100) <= 0.01
        assert (m.base_color[2] < 0.1) == bool(mm[1])  # golden: low blue
        seen.add((bool(mm[1]), round(m.metallic * 6), round(m.roughness * 6)))
    assert seen == {(g, a, b) for g in (False, True) for a in range(7) for b in range(7)}


# --- OBJ features and MTL mapping --------------------------------------------------


def test_scene_loading_obj_syntax(tmp_path):
    (tmp_path / "a.mtl").write_text(
        "newmtl glossy\nKd 0.5 0.5 0.5\nKs 0.04 0.04 0.04\nNs 98\n"
        "newmtl metal\nKd 0 0 0\nKs 0.9 0.6 0.3\nNs 0\n"
        "newmtl pbr\nKd 0.2 0.3 0.4\nPr 0.25\nPm 0.75\nKe 2.5 0 0\n"
    )
    (tmp_path / "a.obj").write_text(
        "mtllib a.mtl\no thing\ng group\n"
        "v\t0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 2\n"
        "usemtl glossy\nf 1/1/1 2/2/1 3/3/1 4/4/1\n"  # quad -> 2 triangles
        "usemtl metal\nf -4//1 -3//1 -2//1\n"  # relative indices
        "usemtl pbr\nf 1/1 3/3 4/4\n"
    )
    s = load_scene(tmp_path / "a.obj")
    assert s.triangle_count == 4
    np.testing.assert_array_equal(s.positions[s.indices[0]], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(s.positions[s.indices[1]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(s.positions[s.indices[2]], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    assert s.normals is None  # the last face has no vn: documented flat fallback
    np.testing.assert_array_equal(s.uvs[s.indices[3]], [[0, 0], [1, 1], [0, 1]])
    np.testing.assert_array_equal(s.uvs[s.indices[2]], [[0, 0], [0, 0], [0, 0]])  # v//vn corners
    m = {x.name: x for x in s.materials}
    np.testing.assert_allclose(m["glossy"].roughness, 0.02**0.25)
    assert m["glossy"].metallic == 0.0
    assert m["metal"].metallic == 1.0 and m["metal"].base_color == (0.9, 0.6, 0.3) and m["metal"].roughness == 1.0
    assert (m["pbr"].roughness, m["pbr"].metallic, m["pbr"].emission) == (0.25, 0.75, (2.5, 0.0, 0.0))
    assert list(s.material_ids) == [0, 0, 1, 2]


def test_scene_loading_obj_normals_and_texture(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((2, 3, 3), 188, np.uint8)).save(tmp_path / "t.png")
    (tmp_path / "b.mtl").write_text("newmtl tex\nKd 1 1 1\nmap_Kd -s 1 1 1 t.png\n")
    (tmp_path / "b.obj").write_text("mtllib b.mtl\nusemtl tex\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 3\nf 1//1 2//1 3//1\n")
    s = load_scene(tmp_path / "b.obj")
    np.testing.assert_allclose(s.normals, [[0, 0, 1]] * 3)
    tex = s.textures[s.materials[0].base_color_texture]
    assert tex.shape == (2, 3, 3)
    np.testing.assert_allclose(tex, ((188 / 255 + 0.055) / 1.055) ** 2.4, rtol=1e-5)  # sRGB decoded


def test_scene_loading_obj_utf16_same_as_utf8(shared_scenes, tmp_path):
    text = (shared_scenes / MCGUIRE_CORNELL).read_text()
    (tmp_path / "CornellBox-Original.mtl").write_bytes((shared_scenes / MCGUIRE_CORNELL).with_suffix(".mtl").read_bytes())
    (tmp_path / "u16.obj").write_text(text.replace("CornellBox-Original.mtl", "CornellBox-Original.mtl"), encoding="utf-16")
    a, b = load_scene(shared_scenes / MCGUIRE_CORNELL), load_scene(tmp_path / "u16.obj")
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.indices, b.indices)
    assert a.materials == b.materials


def test_scene_loading_obj_missing_mtl_warns(tmp_path):
    (tmp_path / "c.obj").write_text("mtllib nowhere.mtl\nusemtl red\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.warns(UserWarning, match="nowhere.mtl"):
        s = load_scene(tmp_path / "c.obj")
    assert s.triangle_count == 1 and s.materials[0].base_color == (0.8, 0.8, 0.8)


def test_scene_loading_degenerate_dropped(tmp_path):
    (tmp_path / "d.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 3\n")
    s = load_scene(tmp_path / "d.obj")
    assert s.triangle_count == 1 and s.stats["dropped_degenerate"] == 2
    np.testing.assert_array_equal(s.indices, [[0, 1, 2]])


def test_scene_loading_ply(tmp_path):
    (tmp_path / "p.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 255 0 0\n1 0 0 255 0 0\n1 1 0 255 0 0\n0 1 0 255 0 0\n3 0 1 2\n3 0 2 3\n"
    )
    s = load_scene(tmp_path / "p.ply")
    assert s.triangle_count == 2 and len(s.materials) == 1 and s.normals is None
    np.testing.assert_array_equal(s.positions[s.indices[1]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]])


# --- error paths: SceneError naming the file -----------------------------------------


def _err(path, contains):
    with pytest.raises(SceneError) as ei:
        load_scene(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: "), msg
    assert "\n" not in msg, msg
    assert contains in msg, msg
    return msg


#: (file name, its content (None: the file does not exist), what the one-line error says)
BAD_FILES = [
    ("missing.obj", None, "file not found"),
    ("missing.toml", None, "file not found"),
    ("x.fbx", "x", "unknown scene file extension"),
    ("bad.gltf", "{ not json", "not valid glTF JSON"),
    ("empty.obj", "# nothing\nv 0 0 0\n", "empty scene"),
    ("nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN/Inf"),
    ("inf.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n", "NaN/Inf"),
    ("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "line 4: vertex index 4 out of range (3 defined)"),
    ("neg.obj", "v 0 0 0\nv 1 0 0\nf -1 -2 -3\n", "vertex index -3 out of range"),
    ("word.obj", "v 0 zero 0\n", "line 1: 'v' has a non-numeric value"),
    ("bin.obj", b"v\x000 0 0\n", "NUL bytes"),
    ("onlydegenerate.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "empty scene"),
    ("bad.ply", "ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n", ""),
]


def test_scene_loading_errors_files(tmp_path):
    for name, content, says in BAD_FILES:
        if isinstance(content, bytes):
            (tmp_path / name).write_bytes(content)
        elif content is not None:
            (tmp_path / name).write_text(content)
        _err(tmp_path / name, says)


def test_scene_loading_errors_glb(shared_scenes, tmp_path):
    data = (shared_scenes / SPHERES_GLB).read_bytes()
    for n in (10, 100, len(data) // 2, len(data) - 1):
        (tmp_path / f"t{n}.glb").write_bytes(data[:n])
        _err(tmp_path / f"t{n}.glb", "truncated GLB")
    # Structural damage inside valid JSON: an accessor pointing past its buffer view.
    doc = json.loads((shared_scenes / EMISSIVE).read_text())
    doc["accessors"][0]["count"] *= 1000
    doc["buffers"][0]["uri"] = str(shared_scenes / EMISSIVE.replace(".gltf", ".bin"))
    (tmp_path / "acc.gltf").write_text(json.dumps(doc))
    _err(tmp_path / "acc.gltf", "accessors[0] runs past the end")
    doc = json.loads((shared_scenes / EMISSIVE).read_text())
    doc["buffers"][0]["uri"] = "gone.bin"
    (tmp_path / "buf.gltf").write_text(json.dumps(doc))
    _err(tmp_path / "buf.gltf", "cannot read 'gone.bin'")
