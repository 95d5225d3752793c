"""The .toml settings file (docs/scene-format.md): schema errors, merging, transforms,
materials, lights, camera paths, generators and load_scene overrides."""

import math
import sys
import types

import numpy as np
import pytest

from clrestir.errors import SceneError
from clrestir.scene import Camera, CameraPath, load_scene
from clrestir.scene.model import Material, Scene
from conftest import MCGUIRE_CORNELL, ROOT

CAMERAS = "gltf/Cameras/glTF/Cameras.gltf"
QUAD = 'kind = "quad"\nmaterial = "white"\ncorner = [0, 0, 0]\nedge_u = [1, 0, 0]\nedge_v = [0, 0, 1]\n'
MATS = '[[materials]]\nname = "white"\n[[materials]]\nname = "light"\nemission = [2, 1, 0.5]\nemission_strength = 4.0\n'


def _write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _err(path, contains):
    with pytest.raises(SceneError) as ei:
        load_scene(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    assert contains in msg, msg
    return msg


def test_scene_settings_unknown_keys_name_their_path(tmp_path):
    cases = {
        "materials[2].roughnes: unknown key": MATS + '[[materials]]\nname = "x"\nroughnes = 0.5\n',
        "render.resolutoin: unknown key": "[render]\nresolutoin = [1, 2]\n",
        "camera.path.kindd: unknown key": "[camera.path]\nkindd = 'orbit'\n",
        "camera.path.keys[1].fvo: unknown key": "[camera.path]\nkind='keyframes'\nkeys=[{frame=0}, {frame=2, fvo=3}]\n",
        "meshes[0].scal: unknown key": '[[meshes]]\nfile = "a.obj"\nscal = 2\n',
        "lights[0].power: unknown key": "[[lights]]\nposition=[0,0,0]\npower = 3\n",
        "material_overrides[0].name: unknown key": "[[material_overrides]]\nmatch='*'\nname='x'\n",
        "generator.parms: unknown key": "[generator]\nname='x'\nparms={}\n",
        "lightz: unknown key": "[lightz]\n",
    }
    for i, (want, text) in enumerate(cases.items()):
        msg = _err(_write(tmp_path, text, f"s{i}.toml"), want)
        assert msg.endswith(want), msg


def test_scene_settings_value_errors(tmp_path, shared_scenes):
    cornell = shared_scenes / MCGUIRE_CORNELL
    cases = {
        "invalid TOML": "[render\n",
        "render.resolution: must be [width, height]": "[render]\nresolution = 512\n",
        "render.frames: must be an integer >= 1": "[render]\nframes = 0\n",
        "render.mutations: at most 1048576 per frame": "[render]\nmutations = 1048577\n",
        "materials[0].roughness: must be a finite number in [0.0, 1.0]": "[[materials]]\nname='a'\nroughness=2\n",
        "materials[0].base_color: must be a list of 3 finite numbers": "[[materials]]\nname='a'\nbase_color=[1,2]\n",
        "materials[1].name: duplicate material name 'a'": "[[materials]]\nname='a'\n[[materials]]\nname='a'\n",
        "shapes[0].material: no [[materials]] named 'white'": "[[shapes]]\n" + QUAD,
        "meshes[0].file: 'x.png' is not a mesh file": "[[meshes]]\nfile='x.png'\n",
        "material_overrides[0].match: no loaded material named 'flor'": f"[[meshes]]\nfile='{cornell}'\n[[material_overrides]]\nmatch='flor'\n",
        "empty scene": "description = 'nothing'\n",
        "camera.path.to: required for a dolly": MATS + "[[shapes]]\n" + QUAD + "[camera.path]\nkind='dolly'\n",
        "camera.path.kind: must be one of": MATS + "[[shapes]]\n" + QUAD + "[camera.path]\nkind='spin'\n",
        "lights[0].inner_cone: must not exceed outer_cone": MATS + "[[shapes]]\n" + QUAD + "[[lights]]\nkind='spot'\nposition=[0,0,0]\ninner_cone=40\nouter_cone=30\n",
    }
    for i, (want, text) in enumerate(cases.items()):
        _err(_write(tmp_path, text, f"v{i}.toml"), want)
    # Errors inside a referenced mesh file name that file, not the settings file.
    (tmp_path / "bad.obj").write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(SceneError, match=r"bad\.obj: line 2: vertex index 2 out of range"):
        load_scene(_write(tmp_path, "[[meshes]]\nfile='bad.obj'\n", "m.toml"))
    # shapes.make reports with our "file: shapes[i]" prefix.
    with pytest.raises(SceneError) as ei:
        load_scene(_write(tmp_path, MATS + '[[shapes]]\nkind="quad"\nmaterial="white"\ncorner=[0,0,0]\nedge_u=[1,0,0]\nedge_v=[1,0,0]\n', "q.toml"))
    assert str(ei.value).startswith(f"{tmp_path / 'q.toml'}: shapes[0]"), str(ei.value)


def test_scene_settings_full_file(tmp_path, shared_scenes):
    p = _write(
        tmp_path,
        f"""description = "test scene"
[render]
resolution = [64, 32]
frames = 4
[camera]
origin = [0, 1, 6.8]
target = [0, 1, 0]
fov = 19.5
{MATS}
[[meshes]]
file = "{shared_scenes / MCGUIRE_CORNELL}"
scale = 2.0
rotate = [0, 90, 0]
translate = [10, 0, 0]
[[material_overrides]]
match = "floor"
roughness = 0.2
metallic = 0.5
[[shapes]]
{QUAD}
[[shapes]]
kind = "quad"
material = "light"
corner = [0, 3, 0]
edge_u = [1, 0, 0]
edge_v = [0, 0, 1]
[[lights]]
kind = "spot"
position = [0, 1.5, 0]
color = [1, 0.5, 0.25]
intensity = 10.0
direction = [0, -2, 0]
inner_cone = 20.0
outer_cone = 30.0
""",
    )
    s = load_scene(p)
    ref = load_scene(shared_scenes / MCGUIRE_CORNELL)
    assert s.description == "test scene" and s.resolution == (64, 32) and s.frames == 4
    assert s.triangle_count == ref.triangle_count + 4
    assert s.camera == Camera((0.0, 1.0, 6.8), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), 19.5)
    # Transform: p' = Ry(90) (2 p) + (10, 0, 0); Ry(90) maps (x, y, z) -> (z, y, -x).
    m = s.positions[s.indices[: ref.triangle_count]].reshape(-1, 3)
    r = ref.positions[ref.indices].reshape(-1, 3).astype(np.float64) * 2
    want = np.stack([r[:, 2], r[:, 1], -r[:, 0]], axis=1) + [10, 0, 0]
    np.testing.assert_allclose(m, want, atol=1e-5)
    names = [x.name for x in s.materials]
    floor = s.materials[names.index("floor")]
    assert (floor.roughness, floor.metallic) == (0.2, 0.5)
    assert s.materials[names.index("ceiling")].roughness == 1.0  # only the match changed
    light = [x for x in s.materials if x.name == "light" and x.emission[0] == 8.0]
    assert len(light) == 1 and light[0].emission == (8.0, 4.0, 2.0)  # emission * strength
    assert s.materials[names.index("light")].emission == (17.0, 12.0, 4.0)  # the OBJ's own light
    (li,) = s.lights
    assert li.kind == "spot" and li.intensity == (10.0, 5.0, 2.5) and li.direction == (0.0, -1.0, 0.0)
    assert math.isclose(li.inner_cone, math.radians(20)) and math.isclose(li.outer_cone, math.radians(30))


def test_scene_settings_mesh_material_replacement_and_gltf_camera(tmp_path, shared_scenes):
    p = _write(tmp_path, f'{MATS}[[meshes]]\nfile = "{shared_scenes / CAMERAS}"\nmaterial = "light"\ntranslate = [1, 2, 3]\n')
    with pytest.warns(UserWarning, match="orthographic"):
        s = load_scene(p)
    assert [m.name for m in s.materials] == ["light"] and set(s.material_ids) == {0}
    # The glTF camera comes along, moved with its mesh.
    np.testing.assert_allclose(s.camera.origin, (1.5, 2.5, 6.0))
    np.testing.assert_allclose(np.subtract(s.camera.target, s.camera.origin), (0, 0, -1), atol=1e-12)


def test_scene_settings_mixed_normals_merge(tmp_path):
    # A smooth sphere (normals) and a flat quad (none): the quad gets its face normal.
    p = _write(tmp_path, MATS + "[[shapes]]\n" + QUAD + '[[shapes]]\nkind="sphere"\nmaterial="white"\ncenter=[0,5,0]\nradius=1\nsubdivisions=1\n')
    s = load_scene(p)
    assert s.normals is not None and s.normals.shape == s.positions.shape
    quad = s.normals[s.indices[s.material_ids == 0]].reshape(-1, 3)[:6]
    # cross(edge_u, edge_v) = cross(x, z) = -y: the documented facing of a one-sided quad.
    np.testing.assert_allclose(quad, [[0, -1, 0]] * 6, atol=1e-6)


def test_scene_settings_camera_paths():
    base = Camera((0.0, 1.0, 5.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), 30.0)
    assert CameraPath("static", base).at(7) == base
    orbit = CameraPath("orbit", base, degrees_per_frame=30.0)
    c = orbit.at(3)  # 90 degrees about +y through the target: +z -> +x
    np.testing.assert_allclose(c.origin, (5.0, 1.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(c.target, base.target, atol=1e-12)
    assert not np.allclose(orbit.at(1).origin, base.origin)
    dolly = CameraPath("dolly", base, to=(0.0, 1.0, 1.0), frames=4)
    np.testing.assert_allclose(dolly.at(1).origin, (0.0, 1.0, 4.0))
    np.testing.assert_allclose(dolly.at(9).origin, (0.0, 1.0, 1.0))
    keys = CameraPath("keyframes", base, keys=[{"frame": 10, "origin": (0, 0, 10)}, {"frame": 0, "fov": 60.0}])
    k = keys.at(5)  # frame 0 holds the base origin; frame 10 holds fov 60 from frame 0
    np.testing.assert_allclose(k.origin, (0.0, 0.5, 7.5))
    assert k.fov == 60.0 and keys.at(-3).origin == (0.0, 1.0, 5.0) and keys.at(99).origin == (0.0, 0.0, 10.0)


def test_scene_settings_camera_path_from_toml(tmp_path):
    p = _write(
        tmp_path,
        MATS + "[[shapes]]\n" + QUAD + "[render]\nframes = 8\n[camera]\norigin=[0,0,4]\ntarget=[0,0,0]\n"
        "[camera.path]\nkind='dolly'\nto=[0,0,2]\n",
    )
    s = load_scene(p)
    np.testing.assert_allclose(s.camera_at(4).origin, (0, 0, 3))  # frames defaults to render.frames
    np.testing.assert_allclose(s.camera_at(8).origin, (0, 0, 2))


def test_scene_settings_generator(tmp_path, monkeypatch):
    import clrestir.scene as pkg

    def tri(size: float = 1.0):
        if size <= 0:
            err = ValueError("size: must be > 0")
            err.key, err.problem = "size", "must be > 0"
            raise err
        return Scene(
            positions=np.array([[0, 0, 0], [size, 0, 0], [0, size, 0]], np.float32),
            indices=np.array([[0, 1, 2]], np.int32),
            material_ids=np.zeros(1, np.int32),
            materials=[Material(name="gen")],
            camera=Camera((0.0, 0.0, 3.0)),
            frames=5,
        )

    mod = types.ModuleType("clrestir.scene.generators")
    mod.GENERATORS = {"tri": tri}
    monkeypatch.setitem(sys.modules, "clrestir.scene.generators", mod)
    monkeypatch.setattr(pkg, "generators", mod, raising=False)
    s = load_scene(_write(tmp_path, MATS + "[generator]\nname='tri'\nparams={size=2.0}\n[[shapes]]\n" + QUAD + "[[material_overrides]]\nmatch='gen'\nroughness=0.5\n"))
    assert s.triangle_count == 3 and s.frames == 5 and s.camera.origin == (0.0, 0.0, 3.0)
    assert s.positions[s.indices[0]].max() == 2.0 and s.materials[0].roughness == 0.5
    _err(_write(tmp_path, "[generator]\nname='nope'\n", "g1.toml"), "generator.name: no generator 'nope' (have: tri)")
    _err(_write(tmp_path, "[generator]\nname='tri'\nparams={sise=1}\n", "g2.toml"), "generator.params.sise: unknown key")
    _err(_write(tmp_path, "[generator]\nname='tri'\nparams={size=-1}\n", "g3.toml"), "generator.params.size: must be > 0")


def test_scene_settings_overrides(shared_scenes, tmp_path):
    cam = Camera((0.0, 1.0, 6.8), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), 19.5)
    s = load_scene(shared_scenes / MCGUIRE_CORNELL, {"resolution": (32, 16), "frames": 3, "camera": cam})
    assert (s.resolution, s.frames, s.camera_at(2)) == ((32, 16), 3, cam)
    with pytest.raises(SceneError, match=r"overrides\.fps: unknown key"):
        load_scene(shared_scenes / MCGUIRE_CORNELL, {"fps": 3})
    with pytest.raises(SceneError, match=r"overrides\.frames: must be an int >= 1"):
        load_scene(shared_scenes / MCGUIRE_CORNELL, {"frames": 0})


def test_scene_settings_shipped_scenes_load():
    files = sorted((ROOT / "scenes").glob("*/scene.toml"))
    for f in files:
        s = load_scene(f)
        assert s.triangle_count > 0 and s.emissive_triangle_count + len(s.lights) > 0, f
        assert s.camera_at(1) is not None
