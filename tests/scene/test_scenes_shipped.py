"""The shipped scenes: each loads through load_scene with the counts, bounds, materials
and camera motion its construction implies. Expected numbers are derived here from how
each scene is built (12 triangles per box, 20*4^level per icosphere, ...)."""

import math
import tomllib

import numpy as np
import pytest

from clrestir.errors import SceneError
from clrestir.scene import generators, load_scene
from clrestir.scene.catalog import scene_stats, scenes_root, shipped_scenes

NAMES = {"cornell-box", "cornell-box-glossy", "cornell-many-lights", "city-lights", "door-ajar", "glossy-sweep",
         "large", "veach-mis", "lamp-hall", "city-block"}
BIG = ("large", "city-block")  # ~1 M triangles each: loaded by their own tests
SHAPE_TRIANGLES = {"quad": lambda s: 2, "box": lambda s: 12, "disk": lambda s: s.get("segments", 64),
                   "sphere": lambda s: 20 * 4 ** s.get("subdivisions", 4)}
CORNELL_TRIANGLES = 2 * 4 + 8 + 2 + 2 * 10  # floor/back/left/right, ceiling around the light, light, 2 blocks


def by_name():
    return {s.name: s for s in shipped_scenes()}


@pytest.fixture(scope="module")
def loaded():
    """Every shipped scene except the ~1 M-triangle ones, loaded once (they have their own tests)."""
    return {n: (tomllib.loads(s.path.read_text()), load_scene(s.path)) for n, s in by_name().items() if n not in BIG}


def tri_geometry(scene, mask=None):
    t = scene.positions[scene.indices if mask is None else scene.indices[mask]].astype(np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    area = np.linalg.norm(n, axis=1) / 2
    return t.mean(axis=1), n / np.linalg.norm(n, axis=1, keepdims=True), area


def emissive_mask(scene):
    em = np.array([m.is_emissive for m in scene.materials])
    return em[scene.material_ids]


def test_catalog_lists_every_scene_with_description():
    found = by_name()
    assert set(found) == NAMES
    for s in found.values():
        assert s.path.is_file() and s.path.parent.parent == scenes_root()
        assert s.description and "\n" not in s.description
        assert s.description == tomllib.loads(s.path.read_text())["description"]


def test_shipped_files_are_small():
    for f in scenes_root().rglob("*"):
        if f.is_file() and "__pycache__" not in f.parts:
            assert f.stat().st_size < 1 << 20, f


def test_every_scene_declares_render_camera_and_path(loaded):
    for name, (doc, scene) in loaded.items():
        assert scene.resolution == tuple(doc["render"]["resolution"]), name
        assert scene.frames == doc["render"]["frames"], name
        assert scene.description == doc["description"]
        assert scene.camera.origin == tuple(doc["camera"]["origin"]), name
        assert doc["camera"]["path"]["kind"] in ("static", "orbit", "dolly"), name
        lo, hi = scene.bounds()
        # The camera looks at something inside the scene.
        assert np.all(np.asarray(scene.camera.target) >= lo - 1e-6) and np.all(np.asarray(scene.camera.target) <= hi + 1e-6), name
        assert scene.emissive_triangle_count > 0
        st = scene_stats(scene)
        assert st["triangles"] == scene.indices.shape[0] and st["emissive_triangles"] == emissive_mask(scene).sum()
        assert st["bounds_min"] == pytest.approx(lo.tolist()) and st["punctual_lights"] == len(scene.lights)


def _angle_about(axis, a, b):
    a, b = a - axis * (a @ axis), b - axis * (b @ axis)
    return math.degrees(math.atan2(np.cross(a, b) @ axis, a @ b))


def test_camera_paths_move_as_declared(loaded):
    for name, (doc, scene) in loaded.items():
        p = doc["camera"]["path"]
        c0 = np.asarray(scene.camera_at(0).origin)
        assert np.allclose(c0, doc["camera"]["origin"]), name
        frames = scene.frames
        if p["kind"] == "static":
            assert scene.camera_at(frames - 1) == scene.camera_at(0), name
        elif p["kind"] == "orbit":
            axis = np.asarray(p.get("axis", [0, 1, 0]), float)
            axis /= np.linalg.norm(axis)
            centre = np.asarray(p["center"], float)
            for k in (1, frames - 1):
                ck = np.asarray(scene.camera_at(k).origin)
                assert np.linalg.norm(ck - centre) == pytest.approx(np.linalg.norm(c0 - centre)), name
                assert _angle_about(axis, c0 - centre, ck - centre) == pytest.approx(p["degrees_per_frame"] * k), name
        elif p["kind"] == "dolly":
            to = np.asarray(p["to"])
            assert np.allclose(scene.camera_at(p["frames"]).origin, to), name
            mid = np.asarray(scene.camera_at(p["frames"] / 2).origin)
            assert np.allclose(mid, (c0 + to) / 2), name


def test_cornell_box_from_published_measurements(loaded):
    doc, s = loaded["cornell-box"]
    assert s.triangle_count == CORNELL_TRIANGLES and s.emissive_triangle_count == 2
    lo, hi = s.bounds()
    assert np.allclose(lo, [0, 0, 0]) and np.allclose(hi, [0.556, 0.5488, 0.5592], atol=1e-6)
    # Camera: focal length 0.035 on a 0.025 sensor.
    assert s.camera.fov == pytest.approx(math.degrees(2 * math.atan(0.0125 / 0.035)), abs=1e-4)
    em = emissive_mask(s)
    c, n, a = tri_geometry(s, em)
    assert a.sum() == pytest.approx(0.130 * 0.105, rel=1e-5)
    assert np.allclose(n, [0, -1, 0], atol=1e-6)  # the light faces down into the box
    assert np.allclose(c[:, 1], 0.5488, atol=1e-6)
    # Walls face inward: every non-block, non-light triangle faces the box centre.
    c, n, a = tri_geometry(s)
    names = [s.materials[i].name for i in s.material_ids]
    room = np.array([nm in ("red", "green") for nm in names]) | (np.isclose(c[:, 1], 0) | np.isclose(c[:, 1], 0.5488)
                                                               | (c[:, 2] > 0.559))
    inward = np.einsum("ij,ij->i", n, np.array([0.278, 0.2744, 0.2796]) - c)
    assert np.all(inward[room] > 0)
    # White area from the published polygons (mm): floor, back wall, ceiling minus the
    # light, and each block's top plus four sides.
    def quad_area(q):
        q = np.asarray(q, float) / 1000
        return 0.5 * np.linalg.norm(np.cross(q[2] - q[0], q[3] - q[1]))

    def block_area(top, h):
        top = np.asarray(top, float) / 1000
        return quad_area(top * 1000) + sum(np.linalg.norm(top[k] - top[(k + 1) % 4]) * h / 1000 for k in range(4))

    expected = (quad_area([(552.8, 0, 0), (0, 0, 0), (0, 0, 559.2), (549.6, 0, 559.2)])
                + quad_area([(549.6, 0, 559.2), (0, 0, 559.2), (0, 548.8, 559.2), (556, 548.8, 559.2)])
                + 0.556 * 0.5592 - 0.130 * 0.105
                + block_area([(130, 165, 65), (82, 165, 225), (240, 165, 272), (290, 165, 114)], 165)
                + block_area([(423, 330, 247), (265, 330, 296), (314, 330, 456), (472, 330, 406)], 330))
    white_area = a[[nm == "white" for nm in names]].sum()
    assert white_area == pytest.approx(expected, rel=1e-5)
    red = next(m for m in s.materials if m.name == "red")
    green = next(m for m in s.materials if m.name == "green")
    assert red.base_color[0] > 5 * red.base_color[1] and green.base_color[1] > 3 * green.base_color[0]


def test_cornell_colours_match_published_spectra():
    colour = pytest.importorskip("colour", reason="colour-science re-derives the Cornell RGB values")
    assert colour is not None
    import importlib.util

    spec = importlib.util.spec_from_file_location("derive_rgb", scenes_root() / "cornell-box" / "derive_rgb.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    derived = mod.derive()
    for key, rgb in generators.CORNELL_RGB.items():
        assert rgb == pytest.approx(derived[key], abs=1e-4), key


def test_cornell_glossy_tall_block_is_rough_metal(loaded):
    doc, s = loaded["cornell-box-glossy"]
    assert s.triangle_count == CORNELL_TRIANGLES
    metal = [i for i, m in enumerate(s.materials) if m.metallic == 1.0]
    assert len(metal) == 1 and s.materials[metal[0]].roughness == pytest.approx(0.2)
    c, _, _ = tri_geometry(s, s.material_ids == metal[0])
    assert len(c) == 10 and c[:, 1].max() == pytest.approx(0.330, abs=1e-6)  # the 330 mm block


def test_many_lights_grid_and_total_power(loaded):
    doc, s = loaded["cornell-many-lights"]
    n = doc["generator"]["params"]["n"]
    decades = doc["generator"]["params"]["decades"]
    assert s.emissive_triangle_count == 2 * n * n
    assert s.triangle_count == 2 * 5 + 2 * 10 + 2 * n * n  # whole ceiling (no hole)
    em = emissive_mask(s)
    c, nrm, a = tri_geometry(s, em)
    assert np.allclose(nrm, [0, -1, 0], atol=1e-6) and np.all(c[:, 1] < 0.5488)
    lum = np.array([generators.luminance(s.materials[i].emission) for i in s.material_ids[em]])
    power = math.pi * float((lum * a).sum())
    assert power == pytest.approx(math.pi * 0.130 * 0.105 * generators.luminance(generators.CORNELL_RGB["light"]), rel=1e-6)
    assert lum.max() / lum.min() <= 10**decades * (1 + 1e-9) and lum.max() / lum.min() > 10 ** (decades / 2)
    rgb = np.array([s.materials[i].emission for i in s.material_ids[em]])
    hue = np.arctan2(math.sqrt(3) * (rgb[:, 1] - rgb[:, 2]), 2 * rgb[:, 0] - rgb[:, 1] - rgb[:, 2])
    assert np.histogram(hue, bins=6, range=(-math.pi, math.pi))[0].min() > 0  # hues all round the wheel
    # Distinct cells: the x/z centres form an n x n grid.
    assert len(np.unique(np.round(c[:, 0] / (0.556 / n) - 0.5))) == n


def test_many_lights_up_to_64_and_seeded():
    s = generators.many_lights(n=64)
    assert s.emissive_triangle_count == 2 * 64 * 64
    a, b = generators.many_lights(n=8, seed=5), generators.many_lights(n=8, seed=5)
    assert [m.emission for m in a.materials] == [m.emission for m in b.materials]
    assert [m.emission for m in a.materials] != [m.emission for m in generators.many_lights(n=8, seed=6).materials]


def test_city_lights_counts(loaded):
    doc, s = loaded["city-lights"]
    blocks = doc["generator"]["params"]["blocks"]
    # The generator's own stats may not survive the settings merge; regenerate for them.
    g = generators.city_lights(**doc["generator"]["params"])
    st = g.stats
    assert st["buildings"] == blocks * blocks
    assert s.triangle_count == 2 + 12 * st["buildings"] + 2 * st["windows"]
    assert s.emissive_triangle_count == 2 * st["lit_windows"] >= 10_000
    assert np.array_equal(s.positions, g.positions) and np.array_equal(s.indices, g.indices)
    # Windows face horizontally outward from the building they sit on.
    c, n, a = tri_geometry(s, emissive_mask(s))
    assert np.allclose(n[:, 1], 0, atol=1e-6)
    pitch = 20.0
    centre = np.round((c[:, [0, 2]] + (blocks - 1) / 2 * pitch) / pitch) * pitch - (blocks - 1) / 2 * pitch
    out = c[:, [0, 2]] - centre
    assert np.all(np.einsum("ij,ij->i", out, n[:, [0, 2]]) > 5.9)  # 6 m half-width + 2 cm
    assert a.sum() == pytest.approx(st["lit_windows"] * 1.4 * 1.6, rel=1e-5)


def test_city_seed_changes_scene():
    a, b = generators.city_lights(seed=1, blocks=2), generators.city_lights(seed=2, blocks=2)
    assert not np.array_equal(a.material_ids, b.material_ids) or a.triangle_count != b.triangle_count


def test_glossy_sweep_counts_from_its_shapes(loaded):
    doc, s = loaded["glossy-sweep"]
    assert s.triangle_count == sum(SHAPE_TRIANGLES[t["kind"]](t) for t in doc["shapes"])
    mats = {m["name"]: m for m in doc["materials"]}
    em = {m["name"] for m in doc["materials"] if max(m.get("emission", [0])) > 0}
    assert s.emissive_triangle_count == sum(SHAPE_TRIANGLES[t["kind"]](t) for t in doc["shapes"] if t["material"] in em)
    spheres = [mats[t["material"]] for t in doc["shapes"] if t["kind"] == "sphere" and t["material"] not in em]
    for metallic in (0.0, 1.0):
        r = sorted(m["roughness"] for m in spheres if m["metallic"] == metallic)
        assert r[0] == 0.02 and r[-1] == 1.0 and len(r) >= 6
    light_areas = sorted(
        (t["radius"] ** 2 * 4 * math.pi if t["kind"] == "sphere" else
         float(np.linalg.norm(np.cross(t["edge_u"], t["edge_v"]))), t["kind"])
        for t in doc["shapes"] if t["material"] in em)
    assert [k for _, k in light_areas] == ["sphere"] * 3 + ["quad"]  # three small, one large
    assert light_areas[-1][0] > 100 * light_areas[-2][0]


def test_veach_mis_numbers(loaded):
    doc, s = loaded["veach-mis"]
    spheres = [t for t in doc["shapes"] if t["kind"] == "sphere"]
    assert s.triangle_count == 6 * 2 + len(spheres) * 20 * 4**4
    assert s.emissive_triangle_count == 5 * 20 * 4**4
    mats = {m["name"]: m for m in doc["materials"]}
    # The four lights have equal power (radiance * r^2); 0.03333 is 1/30 rounded, hence 2e-3.
    pw = [mats[t["material"]]["emission"][0] * t["radius"] ** 2 for t in spheres if t["center"][1] == 0]
    assert len(pw) == 4 and max(pw) / min(pw) < 1 + 2e-3
    # Plates: GGX alpha = roughness^2 = 0.005 ... 0.1 from top (highest) to bottom.
    plates = sorted((t for t in doc["shapes"] if t["material"].startswith("plate")), key=lambda t: -t["corner"][1])
    assert [round(mats[t["material"]]["roughness"] ** 2, 6) for t in plates] == [0.005, 0.02, 0.05, 0.1]
    cam = np.asarray(s.camera.origin)
    for t in plates:
        n = np.cross(t["edge_u"], t["edge_v"])
        centre = np.asarray(t["corner"]) + (np.asarray(t["edge_u"]) + t["edge_v"]) / 2
        assert n[1] > 0 and n @ (cam - centre) > 0  # faces up and towards the camera
        assert mats[t["material"]]["base_color"] == [0.07, 0.09, 0.13] and mats[t["material"]]["metallic"] == 0
    assert s.camera.fov == 28.0 and s.resolution == (768, 512)


def test_door_ajar_numbers(loaded):
    """The door is 0.9 m wide and open 12 degrees about its hinge; the partition covers its
    plane except the 0.9 x 2.1 m opening; the one emitter faces the ceiling from the lit
    room, where the camera cannot see it (every eye-to-lamp segment crosses the partition
    outside the opening). How much of the light is indirect: test_path_reference.py."""
    doc, s = loaded["door-ajar"]
    shapes_ = doc["shapes"]
    door = next(t for t in shapes_ if t["material"] == "door")
    u = np.asarray(door["edge_u"])
    assert np.linalg.norm(u) == pytest.approx(0.9, abs=1e-6) and u[1] == 0
    assert math.degrees(math.atan2(u[0], u[2])) == pytest.approx(12.0, abs=1e-4)
    assert door["corner"] == [4.0, 0.0, 2.0] and door["edge_v"] == [0.0, 2.1, 0.0]
    partition = [t for t in shapes_ if t["kind"] == "quad" and t["material"] == "wall"
                 and all(np.asarray(t["corner"])[0] + np.asarray([t["edge_u"][0], t["edge_v"][0]]) == 4.0)]
    area = sum(float(np.linalg.norm(np.cross(t["edge_u"], t["edge_v"]))) for t in partition)
    assert len(partition) == 3 and area == pytest.approx(2.5 * 5.0 - 0.9 * 2.1, rel=1e-9)
    em = emissive_mask(s)
    assert s.emissive_triangle_count == 2 and len(s.lights) == 0
    c, n, a = tri_geometry(s, em)
    assert np.allclose(n, [0, 1, 0], atol=1e-6) and np.all(c[:, 0] > 4.0) and np.all(c[:, 1] < 2.5)
    eye = np.asarray(s.camera.origin)
    assert eye[0] < 4.0 and s.camera.target[0] <= 4.0
    lamp = s.positions[s.indices[em]].reshape(-1, 3)
    g = np.linspace(0, 1, 9)
    pts = [lamp.min(0) + (lamp.max(0) - lamp.min(0)) * (x, 0, z) for x in g for z in g]
    for q in pts:
        t = (4.0 - eye[0]) / (q[0] - eye[0])
        y, z = eye[1] + t * (q[1] - eye[1]), eye[2] + t * (q[2] - eye[2])
        assert not (0.0 <= y <= 2.1 and 2.0 <= z <= 2.9), q  # not through the opening
    assert s.render_settings["max_depth"] == 8


def test_large_scene_about_a_million_triangles():
    s = load_scene(by_name()["large"].path)  # load time: benchmarks/bench_host_timings.py
    g = generators.large(seed=3, triangles=1_000_000, level=3, emissive_fraction=0.05)
    assert abs(s.triangle_count - 1_000_000) < 20 * 4**3  # within one sphere of the target
    assert s.triangle_count == 2 + g.stats["spheres"] * g.stats["triangles_per_sphere"]
    assert s.emissive_triangle_count == g.stats["emissive_spheres"] * 20 * 4**3 > 0
    assert s.positions.dtype == np.float32 and s.indices.dtype == np.int32 and s.normals.shape == s.positions.shape


def test_generator_bad_param_is_one_line_scene_error(tmp_path):
    f = tmp_path / "scene.toml"
    f.write_text('[generator]\nname = "many_lights"\nparams = { n = 65 }\n')
    with pytest.raises(SceneError) as info:
        load_scene(f)
    msg = str(info.value)
    assert msg.startswith(f"{f}: generator.params.n: ") and "\n" not in msg


# --------------------------------------------------------------------------- many-light scenes
def _lamp_counts(bays, nave_rows, bulbs_per_string):
    """The lamp hall's counts from its construction (clrestir.scene.many_light_scenes):
    pillars every 3 m on two rows, partitions between bays on two sides, pendants every
    1.5 m in ``nave_rows`` rows, 3 strings of bulbs per bay side, 4 sconces per pillar."""
    length = 12 * bays
    pillars = 2 * len(np.arange(1.5, length, 3.0))
    pendants = nave_rows * len(np.arange(0.75, length, 1.5))
    bulbs = bays * 2 * 3 * bulbs_per_string
    return {"pillars": pillars, "partitions": 2 * (bays - 1), "pendants": pendants, "bulbs": bulbs,
            "sconces": 4 * pillars}


def test_lamp_hall_counts_and_lamps(loaded):
    doc, s = loaded["lamp-hall"]
    p = doc["generator"]["params"]
    c = _lamp_counts(p["bays"], p["nave_rows"], p["bulbs_per_string"])
    # room 6 quads; pillars and partitions boxes (12); shades open boxes (10); octahedra (8); sconce quads (2)
    assert s.triangle_count == (12 + 12 * (c["pillars"] + c["partitions"]) + 10 * c["pendants"]
                                + 8 * (c["pendants"] + c["bulbs"]) + 2 * c["sconces"])
    em = emissive_mask(s)
    assert s.emissive_triangle_count == 8 * (c["pendants"] + c["bulbs"]) + 2 * c["sconces"] >= 10_000
    g = generators.GENERATORS["lamp_hall"](**p)
    assert np.array_equal(s.positions, g.positions) and np.array_equal(s.material_ids, g.material_ids)
    assert {k: g.stats[k] for k in c} == c
    # Every lamp is inside the hall (x in [-12, 12], y in [0, 9], z in [0, 12 bays]).
    centre, nrm, area = tri_geometry(s, em)
    assert np.all(np.abs(centre[:, 0]) < 12) and np.all((centre[:, 1] > 0) & (centre[:, 1] < 9))
    assert np.all((centre[:, 2] > 0) & (centre[:, 2] < 12 * p["bays"]))
    # Power varies over about `decades` decades (log-uniform palette of 48).
    lum = np.array([generators.luminance(s.materials[i].emission) for i in s.material_ids[em]])
    assert 10 ** (p["decades"] / 2) < lum.max() / lum.min() <= 10 ** p["decades"] * (1 + 1e-9)
    # Orientation: the sconces (the only 2-triangle lamps: area 0.02 m^2 each) face up.
    sconce = np.isclose(area, 0.01, rtol=1e-4)
    assert sconce.sum() == 2 * c["sconces"] and np.allclose(nrm[sconce], [0, 1, 0], atol=1e-6)


def test_lamp_hall_shades_cover_the_pendants_upper_half(loaded):
    doc, s = loaded["lamp-hall"]
    em = emissive_mask(s)
    centre, nrm, _ = tri_geometry(s, em)
    pend = np.isclose(centre[:, 1], 5.5, atol=0.05)  # pendant bulbs hang at 5.5 m, bay bulbs at 2.8..4 m
    assert pend.sum() == 8 * _lamp_counts(**{k: doc["generator"]["params"][k] for k in
                                             ("bays", "nave_rows", "bulbs_per_string")})["pendants"]
    up = pend & (nrm[:, 1] > 0)
    assert up.sum() == pend.sum() // 2  # an octahedron: 4 of 8 faces look up
    shade = s.material_ids == next(i for i, m in enumerate(s.materials) if m.name == "shade")
    sc, sn, _ = tri_geometry(s, shade)
    tops = sc[np.isclose(sn[:, 1], 1, atol=1e-6)]
    # Every up-facing bulb face has a shade top 15..30 cm above it within the shade's 40 cm half-width.
    for p in centre[up]:
        d = tops - p
        assert np.any((np.abs(d[:, 0]) < 0.4) & (np.abs(d[:, 2]) < 0.4) & (d[:, 1] > 0.15) & (d[:, 1] < 0.3)), p


def test_lamp_hall_bays_are_walled_off(loaded):
    doc, s = loaded["lamp-hall"]
    bays = doc["generator"]["params"]["bays"]
    plaster = next(i for i, m in enumerate(s.materials) if m.name == "plaster")
    c, n, a = tri_geometry(s, s.material_ids == plaster)
    # Partition faces facing +-z between bays (not the end walls at z = 0 and 12 bays).
    inner = (np.abs(n[:, 2]) > 0.99) & (c[:, 2] > 1) & (c[:, 2] < 12 * bays - 1) & (a > 1)
    for k in range(1, bays):
        at = inner & (np.abs(c[:, 2] - 12 * k) < 0.2)
        assert np.any(at & (c[:, 0] < -7.5)) and np.any(at & (c[:, 0] > 7.5)), k


def test_lamp_hall_seeded_and_bad_param():
    a, b = generators.GENERATORS["lamp_hall"](seed=3, bays=2), generators.GENERATORS["lamp_hall"](seed=3, bays=2)
    assert np.array_equal(a.material_ids, b.material_ids)
    assert not np.array_equal(a.material_ids, generators.GENERATORS["lamp_hall"](seed=4, bays=2).material_ids)
    with pytest.raises(generators.GeneratorParamError) as info:
        generators.GENERATORS["lamp_hall"](bays=0)
    assert info.value.key == "bays"


@pytest.fixture(scope="module")
def city_block():
    s = by_name()["city-block"]
    return tomllib.loads(s.path.read_text()), load_scene(s.path)  # load and BVH times: benchmarks/sweep_report.py


def test_city_block_a_million_triangles_and_100k_emitters(city_block):
    doc, s = city_block
    p = doc["generator"]["params"]
    g = generators.GENERATORS["city_block"](**p)
    st = g.stats
    assert st["buildings"] == p["blocks"] ** 2
    assert s.triangle_count == 2 + 12 * st["buildings"] + 14 * st["windows"]  # box; per window quad + sill
    assert s.emissive_triangle_count == 2 * st["lit_windows"]
    assert 0.9e6 < s.triangle_count < 1.2e6 and 0.9e5 < s.emissive_triangle_count < 1.2e5
    assert np.array_equal(s.positions, g.positions) and np.array_equal(s.material_ids, g.material_ids)
    assert s.positions.dtype == np.float32 and s.indices.dtype == np.int32
    # Windows face horizontally away from the centre of the building they belong to.
    c, n, a = tri_geometry(s, emissive_mask(s))
    assert np.allclose(n[:, 1], 0, atol=1e-6) and a.sum() == pytest.approx(st["lit_windows"] * 1.4 * 1.6, rel=1e-4)
    pitch, blocks = 24.0, p["blocks"]
    home = (np.round(c[:, [0, 2]] / pitch + (blocks - 1) / 2) - (blocks - 1) / 2) * pitch
    assert np.all(np.einsum("ij,ij->i", c[:, [0, 2]] - home, n[:, [0, 2]]) > 7.9)  # 8 m half-width + 2 cm
    # Instanced: every building's height is one of the templates' (floors x 3.2 m).
    concrete = s.material_ids == next(i for i, m in enumerate(s.materials) if m.name == "concrete")
    y = s.positions[s.indices[concrete]][..., 1].astype(np.float64)
    flat = (y.max(axis=1) == y.min(axis=1)) & (y.max(axis=1) > 0)  # roofs (floors are at y = 0)
    assert flat.sum() == 2 * st["buildings"]
    tops = set(np.round(y[flat, 0], 2))
    assert tops <= set(np.round(np.array(st["template_floors"]) * 3.2, 2)) and len(tops) <= p["templates"]


def test_city_block_renders(device, city_block):
    """Smoke test at 32x18: the 1 M-triangle, 100 k-emitter scene builds (BVH, light
    table), renders finite non-negative pixels with a clean error buffer, and sees
    light (about 4 s; tests/test_scenes_render.py's check of the mean is `slow` for it)."""
    from clrestir.pipeline import Renderer
    from clrestir.settings import RenderSettings

    _, s = city_block
    r = Renderer(s, RenderSettings(resolution=(32, 18), frames=2, mutations=1), device)
    img = r.render().image
    assert np.isfinite(img).all() and (img >= 0).all() and img.mean() > 0
    assert not any(r.error_totals.values()), r.error_totals
