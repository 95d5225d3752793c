"""A material looks the same in every scene (issue 19).

Each material has one BSDF, fixed by its own definition (``Material.bsdf``); the
kernels' feature flags only leave out the BSDF kinds no material uses. Here:

- the loaders' mapping (OBJ/MTL, glTF, TOML) gives each material the BSDF
  docs/scene-format.md says, bad ``bsdf`` keys name their path, and the shipped
  scenes' materials get the BSDF their authors intended;
- a Lambert wall rendered alone and beside an unrelated glossy object (behind the
  camera: out of view, occluding nothing, lighting nothing: direct light only) agrees
  by a block z-test of the reference estimator; the negative control, the old
  behaviour (the wall evaluated by the metallic-roughness model at metallic 0,
  roughness 1, as every material was once any material was glossy), is rejected.
"""

import json

import numpy as np
import pytest

import toy_scenes
from clrestir.errors import SceneError
from clrestir.layout import CONSTANTS as C
from clrestir.pipeline import Renderer
from clrestir.scene import load_scene, shapes
from clrestir.scene.catalog import shipped_scenes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings
from probes import bvh_order
from stat_tools import block_means, block_se, sidak_z

ALPHA = 0.01  # family-wise, per z-test decision (Sidak over blocks x channels)
BLOCK = 8  # block side in pixels: 8x8 pixel means pooled per block
RES = (32, 32)
SPP = 512
LAMBERT, GLTF = 1 << C["CLR_BSDF_LAMBERT"], 1 << C["CLR_BSDF_METALLIC_ROUGHNESS"]


# --------------------------------------------------------------------------- loaders
def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_obj_kd_only_is_lambert_and_specular_mtl_is_metallic_roughness(tmp_path):
    _write(tmp_path, "a.mtl",
           "newmtl kd\nKd 0.5 0.4 0.3\n"
           "newmtl kd_black_ks\nKd 0.5 0.4 0.3\nKs 0 0 0\nNs 50\n"
           "newmtl ks\nKd 0.5 0.4 0.3\nKs 0.04 0.04 0.04\nNs 98\n"
           "newmtl pr\nKd 0.5 0.4 0.3\nPr 1\n"
           "newmtl pm\nKd 0.5 0.4 0.3\nPm 0\n")
    faces = "".join(f"usemtl {m}\nf 1 2 3\n" for m in ("kd", "kd_black_ks", "ks", "pr", "pm"))
    obj = _write(tmp_path, "a.obj", "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n" + faces)
    got = {m.name: m.bsdf for m in load_scene(obj).materials}
    assert got == {"kd": "lambert", "kd_black_ks": "lambert", "ks": "metallic-roughness",
                   "pr": "metallic-roughness", "pm": "metallic-roughness"}


def test_gltf_material_is_metallic_roughness_even_at_metallic_0_roughness_1(tmp_path):
    import base64

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0}, {"mesh": 1}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "material": 0}]},
                   {"primitives": [{"attributes": {"POSITION": 0}}]}],
        "materials": [{"name": "rough", "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "buffers": [{"byteLength": len(pos), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(pos).decode()}],
        "bufferViews": [{"buffer": 0, "byteLength": len(pos)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]}],
    }
    s = load_scene(_write(tmp_path, "a.gltf", json.dumps(doc)))
    got = {m.name: m.bsdf for m in s.materials}
    # a primitive without a material gets clrestir's default material (Lambert)
    assert got == {"rough": "metallic-roughness", "default": "lambert"}


QUAD = "[[shapes]]\nkind='quad'\nmaterial='{}'\ncorner=[0,0,0]\nedge_u=[1,0,0]\nedge_v=[0,1,0]\n"


def _toml(tmp_path, materials, extra=""):
    names = [line.split("'")[1] for line in materials.splitlines() if line.startswith("name=")]
    return _write(tmp_path, "s.toml", materials + "".join(QUAD.format(n) for n in names) + extra)


def test_toml_bsdf_by_key_or_by_parameters(tmp_path):
    s = load_scene(_toml(tmp_path,
                         "[[materials]]\nname='plain'\nbase_color=[0.5,0.5,0.5]\n"
                         "[[materials]]\nname='lambert'\nbsdf='lambert'\n"
                         "[[materials]]\nname='rough'\nmetallic=0.0\nroughness=1.0\n"
                         "[[materials]]\nname='metal'\nmetallic=1.0\nroughness=0.3\n"
                         "[[materials]]\nname='gltf'\nbsdf='metallic-roughness'\n"))
    assert {m.name: m.bsdf for m in s.materials} == {
        "plain": "lambert", "lambert": "lambert", "rough": "metallic-roughness",
        "metal": "metallic-roughness", "gltf": "metallic-roughness"}


def test_toml_material_override_of_a_lambert_mesh_material(tmp_path):
    _write(tmp_path, "a.mtl", "newmtl wall\nKd 0.5 0.5 0.5\nnewmtl floor\nKd 0.5 0.5 0.5\n")
    _write(tmp_path, "a.obj", "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl wall\nf 1 2 3\nusemtl floor\nf 1 3 2\n")
    s = load_scene(_write(tmp_path, "s.toml", "[[meshes]]\nfile='a.obj'\n"
                          "[[material_overrides]]\nmatch='floor'\nroughness=0.2\n"))
    got = {m.name: (m.bsdf, m.roughness) for m in s.materials}
    assert got == {"wall": ("lambert", 1.0), "floor": ("metallic-roughness", 0.2)}


@pytest.mark.parametrize("table,where", [
    ("[[materials]]\nname='a'\nbsdf='phong'\n", "materials[0].bsdf: must be one of"),
    ("[[materials]]\nname='a'\nbsdf=1\n", "materials[0].bsdf: must be one of"),
    ("[[materials]]\nname='a'\nbsdf='lambert'\nroughness=0.5\n", "materials[0].roughness: not used by bsdf = 'lambert'"),
    ("[[materials]]\nname='a'\n[[materials]]\nname='b'\nbsdf='lambert'\nmetallic=1.0\n",
     "materials[1].metallic: not used by bsdf = 'lambert'"),
])
def test_toml_bad_bsdf_names_its_path(tmp_path, table, where):
    p = _toml(tmp_path, table)
    with pytest.raises(SceneError) as err:
        load_scene(p)
    assert str(p) in str(err.value) and where in str(err.value)


def test_python_material_rejects_an_unknown_bsdf():
    with pytest.raises(ValueError, match="bsdf"):
        Material("x", bsdf="glass")


# What the shipped scenes' authors meant: material name -> BSDF, for used materials.
SHIPPED = {
    "cornell-box": {"white": "lambert", "red": "lambert", "green": "lambert", "light": "lambert"},
    "cornell-box-glossy": {"white": "lambert", "red": "lambert", "green": "lambert", "light": "lambert",
                           "metal": "metallic-roughness"},
    "cornell-many-lights": {"white": "lambert", "red": "lambert", "green": "lambert"},
    "glossy-sweep": {"floor": "lambert", **{f"dielectric_{j}": "metallic-roughness" for j in range(8)},
                     **{f"metal_{j}": "metallic-roughness" for j in range(8)}},
    "veach-mis": {"diffuse": "lambert", **{f"plate_{j}": "metallic-roughness" for j in range(1, 5)}},
    "city-lights": {"asphalt": "metallic-roughness", "concrete": "lambert", "glass": "metallic-roughness"},
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_scene_materials_get_the_intended_bsdf(name):
    path = {s.name: s.path for s in shipped_scenes()}[name]
    s = load_scene(path)
    used = {s.materials[i].name: s.materials[i].bsdf for i in np.unique(s.material_ids)}
    for mat, bsdf in SHIPPED[name].items():
        assert used.get(mat) == bsdf, (name, mat, used.get(mat))
    # every other used material is an emitter, Lambert
    for mat, bsdf in used.items():
        if mat not in SHIPPED[name]:
            m = next(x for x in s.materials if x.name == mat)
            assert m.is_emissive and bsdf == "lambert", (name, mat, bsdf)


# --------------------------------------------------------------------------- rendering
WALL = Material("wall", (0.7, 0.6, 0.5))  # Lambert
WALL_AS_GLTF = Material("wall", (0.7, 0.6, 0.5), bsdf="metallic-roughness")  # metallic 0, roughness 1
GLOSSY = Material("teapot", (0.9, 0.6, 0.3), metallic=1.0, roughness=0.3)


def _wall_scene(wall: Material, glossy: bool):
    """A 4 x 4 wall at z = 0 filling the view of a camera at z = 3, lit by a panel
    between them (above the view, facing the wall). ``glossy`` adds a metal box behind
    the camera: outside the view and outside every wall-to-panel segment, so it can
    neither be seen nor shadow the wall (direct lighting: it reflects onto nothing)."""
    mats = [wall, Material("panel", (0, 0, 0), emission=(10.0, 10.0, 10.0)), GLOSSY]
    parts = [(*shapes.quad((-2, -2, 0), (4, 0, 0), (0, 4, 0)), 0),
             (*shapes.quad((-0.5, 1.9, 0.8), (1.0, 0, 0), (0, -0.2, 0.9)), 1)]
    if glossy:
        parts.append((*shapes.box((-0.3, -0.3, 4.0), (0.3, 0.3, 4.6)), 2))
    return toy_scenes.build(parts, mats, Camera((0, 0, 3), (0, 0, 0), (0, 1, 0), 50.0))


def _render(wall, glossy, seed, device):
    r = Renderer(_wall_scene(wall, glossy), RenderSettings(resolution=RES, mutations=0), device)
    g = r.gbuffer()
    assert (g["triangle"] >= 0).all()  # the wall fills the view
    # the wall (the first two scene triangles) and nothing else is seen
    wall_tris = np.isin(g["triangle"], np.nonzero(np.isin(bvh_order(r.scene), (0, 1)))[0])
    assert wall_tris.all()
    mean, se = r.reference(SPP, seed=seed)
    return r.data.features["CLR_BSDF_KINDS"], mean, se


def _block_z(a, b):
    """z of the difference of two independent renders' block means, per block and
    channel: block mean = mean of its pixels' means, its stderr from the pixels'
    (independent) standard errors."""
    (ma, sa), (mb, sb) = (tuple(np.moveaxis(x, -1, 0) for x in render) for render in (a, b))  # (C, H, W)
    se_a, se_b = block_se(sa, BLOCK), block_se(sb, BLOCK)
    return (block_means(ma, BLOCK) - block_means(mb, BLOCK)) / np.sqrt(se_a**2 + se_b**2)


@pytest.fixture(scope="module")
def alone(device):
    kinds, mean, se = _render(WALL, False, 1, device)
    assert kinds == LAMBERT
    return mean, se


def _z_crit(z):
    return sidak_z(ALPHA, z.size)  # two-sided, Sidak over blocks x channels


def test_lambert_wall_is_the_same_beside_a_glossy_object(device, alone):
    kinds, mean, se = _render(WALL, True, 2, device)
    assert kinds == LAMBERT | GLTF  # the glossy object compiled the metallic-roughness kind in
    z = _block_z(alone, (mean, se))
    assert np.abs(z).max() < _z_crit(z), f"max |z| {np.abs(z).max():.2f} >= {_z_crit(z):.2f}"


def test_negative_control_old_behaviour_is_rejected(device, alone):
    """The wall evaluated by the metallic-roughness model at metallic 0, roughness 1
    (what every material got once any material was glossy) is rejected by the same
    test: the dielectric layer's transmittance darkens it by ~7 %."""
    kinds, mean, se = _render(WALL_AS_GLTF, True, 2, device)
    z = _block_z(alone, (mean, se))
    assert (np.abs(z) >= _z_crit(z)).mean() > 0.5, np.abs(z).min()
    ratio = mean.mean() / alone[0].mean()
    assert 0.85 < ratio < 0.97, ratio
