"""The pipeline's plumbing: G-buffer contents, motion vectors, kernel features,
build errors, runtime knobs, and a scene without emitters."""

import warnings

import numpy as np
import pytest

import toy_scenes
from clrestir import passes, program
from clrestir.errors import KernelBuildError
from clrestir.layout import CONSTANTS as C
from clrestir.pipeline import Renderer, camera_vectors
from clrestir.scene import shapes
from clrestir.scene.camera_path import CameraPath
from clrestir.scene.model import Camera, Material, PunctualLight
from clrestir.settings import RenderSettings
from probes import bvh_order


def _wall_scene(z=-2.0, emissive=False):
    """A 4x4 quad facing +z at depth |z| in front of a camera at the origin looking -z."""
    mats = [Material("wall", (0.25, 0.5, 0.75), emission=(1.0, 2.0, 3.0) if emissive else (0, 0, 0))]
    wall = shapes.quad((-3, -3, z), (6, 0, 0), (0, 6, 0))
    return toy_scenes.build([(*wall, 0)], mats, Camera((0, 0, 0), (0, 0, -1), (0, 1, 0), 60.0))


def _project(cam, positions, w, h):
    """Continuous pixel coordinates (x, y) of world points in camera ``cam``
    (pipeline.camera_vectors), as kernels/scene/camera.h camera_project."""
    o, f, rt, up = (cam[k][:3].astype(np.float64) for k in ("origin", "forward", "right", "up"))
    d = positions.astype(np.float64) - o
    z = d @ f
    sx = (d @ rt) / (rt @ rt * z)
    sy = (d @ up) / (up @ up * z)
    return (sx + 1) * 0.5 * w, (1 - sy) * 0.5 * h


def _nearest_previous_pixel(px, py, prev_x, prev_y, valid):
    """For each projection (px, py) into the previous frame, the pixel (x, y) of the 3x3
    around it whose previous sample (prev_x, prev_y: where each previous ray went)
    is nearest; -1 where none is valid."""
    h, w = prev_x.shape
    best = np.full(px.shape, np.inf)
    out = np.full(px.shape + (2,), -1)
    bx, by = np.floor(px).astype(int), np.floor(py).astype(int)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            kx, ky = bx + dx, by + dy
            ok = (kx >= 0) & (ky >= 0) & (kx < w) & (ky < h)
            kxc, kyc = np.clip(kx, 0, w - 1), np.clip(ky, 0, h - 1)
            ok &= valid[kyc, kxc]
            d = (prev_x[kyc, kxc] - px) ** 2 + (prev_y[kyc, kxc] - py) ** 2
            better = ok & (d < best)
            best = np.where(better, d, best)
            out[better] = np.stack([kx, ky], -1)[better]
    return out


@pytest.mark.parametrize("pixel_filter", ["centre", "box"])
def test_gbuffer_matches_analytic_plane(device, pixel_filter):
    w, h = 9, 7
    sc = _wall_scene(emissive=True)
    r = Renderer(sc, RenderSettings(resolution=(w, h), mutations=0, pixel_filter=pixel_filter), device)
    a = r.aovs()
    assert np.allclose(a["geo_normal"], (0, 0, 1), atol=1e-6)
    assert np.allclose(a["albedo"], (0.25, 0.5, 0.75))
    assert np.allclose(a["emission"], (1.0, 2.0, 3.0))
    # view-space depth of a plane perpendicular to the view axis is constant
    assert np.allclose(a["depth"], 2.0, rtol=1e-5)
    assert np.allclose(a["position"][..., 2], -2.0, atol=1e-5)
    # where each ray went, relative to its pixel centre: the centre (centre filter),
    # else a different point of the pixel per pixel and per frame (box)
    cam = camera_vectors(sc.camera_at(0), w, h)
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    x0, y0 = _project(cam, a["position"], w, h)
    off0 = np.stack([x0 - xs, y0 - ys], -1)
    g1 = r.gbuffer(1)
    x1, y1 = _project(cam, g1["position"][..., :3], w, h)
    off1 = np.stack([x1 - xs, y1 - ys], -1)
    if pixel_filter == "centre":
        assert np.allclose(off0, 0.0, atol=1e-4) and np.allclose(off1, 0.0, atol=1e-4)
        # the centre pixel looks straight ahead
        assert np.allclose(a["position"][3, 4, :2], 0.0, atol=1e-5)
    else:
        assert np.all(np.abs(off0) <= 0.5 + 1e-4) and np.all(np.abs(off1) <= 0.5 + 1e-4)
        assert np.abs(off0 - off0[0, 0]).max() > 0.1  # per pixel, not one offset for all
        assert np.abs(off1 - off0).min() > 1e-3  # and per frame
    # with a static camera every motion vector is zero in frame 0 (its own previous frame)
    assert np.allclose(a["motion"], 0.0, atol=1e-4)
    # frame 1: the history pixel is the one whose frame-0 sample is nearest this sample
    want = _nearest_previous_pixel(x1, y1, x0, y0, np.ones((h, w), bool))
    assert np.allclose(np.stack([xs, ys], -1) + g1["motion"], want + 0.5, atol=1e-4)


def test_gbuffer_misses_are_marked(device):
    sc = _wall_scene()
    sc.camera = Camera((0, 0, 0), (0, 0, 1), (0, 1, 0), 60.0)  # looking away from the wall
    r = Renderer(sc, RenderSettings(resolution=(4, 4), mutations=0), device)
    assert (r.gbuffer()["triangle"] == -1).all()


@pytest.mark.parametrize("pixel_filter", ["centre", "box"])
def test_motion_vectors_follow_the_camera(device, pixel_filter):
    """Dolly sideways: a point's motion vector leads to where it projects in the
    previous frame (centre filter), or to the previous pixel whose jittered sample is
    nearest that projection (box filter: the previous frame's offsets are used)."""
    sc = _wall_scene()
    base = Camera((0, 0, 0), (0, 0, -1), (0, 1, 0), 60.0)
    sc.camera_path = CameraPath("dolly", base, to=(0.5, 0.0, 0.0), frames=5)
    w, h = 16, 12
    r = Renderer(sc, RenderSettings(resolution=(w, h), mutations=0, pixel_filter=pixel_filter), device)
    g = r.gbuffer(frame=3)
    g_prev = r.gbuffer(frame=2)
    prev = camera_vectors(sc.camera_at(2), w, h)
    px, py = _project(prev, g["position"][..., :3], w, h)
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    hit = g["triangle"] >= 0
    assert hit.sum() > w * h // 2
    if pixel_filter == "centre":
        assert np.allclose(g["motion"][..., 0][hit], (px - xs)[hit], atol=1e-3)
        assert np.allclose(g["motion"][..., 1][hit], (py - ys)[hit], atol=1e-3)
    else:
        prev_x, prev_y = _project(prev, g_prev["position"][..., :3], w, h)
        want = _nearest_previous_pixel(px, py, prev_x, prev_y, g_prev["triangle"] >= 0)
        inside = hit & (want[..., 0] >= 0)
        assert inside.sum() > w * h // 2
        got = np.stack([xs, ys], -1) + g["motion"]
        assert np.allclose(got[inside], want[inside] + 0.5, atol=1e-4)
        # the projection alone (no previous offsets) would pick other pixels for some
        assert (np.floor(np.stack([px, py], -1)[inside]) != want[inside]).any()
    cur_x, _ = _project(camera_vectors(sc.camera_at(3), w, h), g["position"][..., :3], w, h)
    assert np.abs(px - cur_x)[hit].min() > 0.1  # the camera did move


def test_features_follow_the_scene(device):
    diffuse = Renderer(_wall_scene(emissive=True), RenderSettings(resolution=(2, 2), mutations=0), device)
    assert diffuse.data.features["CLR_BSDF_KINDS"] == 1 << C["CLR_BSDF_LAMBERT"]
    assert diffuse.data.features["CLR_LIGHT_KINDS"] == 1
    glossy = Renderer(toy_scenes.shadow_edge_scene(glossy=True), RenderSettings(resolution=(2, 2), mutations=0),
                      device)
    # a glossy floor beside a Lambert box and lights: both kinds, each material its own
    assert glossy.data.features["CLR_BSDF_KINDS"] == (1 << C["CLR_BSDF_LAMBERT"]) | (1 << C["CLR_BSDF_METALLIC_ROUGHNESS"])


LAMBERT_ONLY = 1 << C["CLR_BSDF_LAMBERT"]
GLTF_ONLY = 1 << C["CLR_BSDF_METALLIC_ROUGHNESS"]
BOTH = LAMBERT_ONLY | GLTF_ONLY
# The supported feature permutations. Every one shares its light kinds with another
# that differs in the BSDF kinds or textures, so each is compared with a partner below.
PERMUTATIONS = [
    {"CLR_BSDF_KINDS": LAMBERT_ONLY, "CLR_LIGHT_KINDS": 1},
    {"CLR_BSDF_KINDS": GLTF_ONLY, "CLR_LIGHT_KINDS": 1},
    {"CLR_BSDF_KINDS": BOTH, "CLR_LIGHT_KINDS": 1},
    {"CLR_BSDF_KINDS": GLTF_ONLY, "CLR_LIGHT_KINDS": 2},
    {"CLR_BSDF_KINDS": BOTH, "CLR_LIGHT_KINDS": 2},
    {"CLR_BSDF_KINDS": LAMBERT_ONLY, "CLR_LIGHT_KINDS": 6},
    {"CLR_BSDF_KINDS": BOTH, "CLR_LIGHT_KINDS": 6},
    {"CLR_BSDF_KINDS": BOTH, "CLR_LIGHT_KINDS": 7},
    {"CLR_BSDF_KINDS": BOTH, "CLR_LIGHT_KINDS": 7, "CLR_TEXTURES": 1},
]


@pytest.mark.parametrize("features", PERMUTATIONS)
def test_every_supported_permutation_builds(device, features):
    """The supported feature permutations (kept in this table) all compile, and every
    pass kernel takes the arguments clrestir/passes.py declares for it."""
    prog = program.build(device, [p.file for p in passes.DI_PASSES], features)
    for p in passes.DI_PASSES:
        names = p.signature(prog.kernel(p.kernel))
        assert names[-2:] == passes.COMMON


# Materials of the permutation scenes: two walls side by side. A material with the same
# name is the same definition in every scene that uses it.
WALL_A = Material("A lambert", (0.6, 0.5, 0.4))
WALL_A_GLTF = Material("A gltf", (0.6, 0.5, 0.4), bsdf="metallic-roughness")  # metallic 0, roughness 1: not Lambert
WALL_B = Material("B glossy", (0.3, 0.5, 0.7), metallic=1.0, roughness=0.4)
WALL_B_LAMBERT = Material("B lambert", (0.3, 0.5, 0.7))
WALL_B_TEXTURED = Material("B textured", (0.3, 0.5, 0.7), metallic=1.0, roughness=0.4, base_color_texture=0)


def _permutation_scene(features, wall_a=None):
    """A scene whose kernel features are exactly ``features``: wall A (x < 0) and wall
    B (x > 0) facing the camera, Lambert or metallic-roughness as the BSDF kinds
    allow, lit by the light kinds' emitters (a triangle light, a point light, a spot)."""
    kinds, lk = features["CLR_BSDF_KINDS"], features["CLR_LIGHT_KINDS"]
    a = wall_a or (WALL_A if kinds & LAMBERT_ONLY else WALL_A_GLTF)
    b = (WALL_B_TEXTURED if features.get("CLR_TEXTURES") else WALL_B) if kinds & GLTF_ONLY else WALL_B_LAMBERT
    # the emitter's base is black; its kind must be one the permutation compiles
    panel = (Material("panel", (0, 0, 0), emission=(8.0, 7.0, 6.0)) if kinds & LAMBERT_ONLY else
             Material("panel gltf", (0, 0, 0), emission=(8.0, 7.0, 6.0), bsdf="metallic-roughness"))
    mats = [a, b, panel]
    parts = [(*shapes.quad((-2, -1, 0), (2, 0, 0), (0, 2, 0)), 0), (*shapes.quad((0, -1, 0), (2, 0, 0), (0, 2, 0)), 1)]
    if lk & 1:  # a panel above the camera's view, facing down and towards the walls
        parts.append((*shapes.quad((-0.6, 1.6, 0.4), (1.2, 0, 0), (0, -0.3, 0.8)), 2))
    sc = toy_scenes.build(parts, mats, Camera((0, 0, 3.2), (0, 0, 0), (0, 1, 0), 50.0))
    sc.uvs = np.tile(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32), (len(sc.positions) // 4, 1))
    sc.textures = [np.random.default_rng(5).random((4, 4, 3)).astype(np.float32)]
    if lk & 2:
        sc.lights.append(PunctualLight("point", (-1.2, 0.6, 1.5), (3.0, 2.0, 1.0)))
    if lk & 4:
        sc.lights.append(PunctualLight("spot", (1.0, -0.5, 2.0), (4.0, 4.0, 5.0), direction=(0.0, 0.2, -1.0),
                                       inner_cone=0.3, outer_cone=0.7))
    return sc


def _permutation_images(device, features, wall_a=None):
    """(material name per pixel, reference image, image of 2 frames without reuse) of
    the permutation scene, rendered by the build of exactly ``features``."""
    settings = RenderSettings(resolution=(24, 12), spatial_neighbors=0, temporal=False, mutations=1, seed=3)
    r = Renderer(_permutation_scene(features, wall_a), settings, device)
    assert r.data.features == features  # the scene selects this permutation
    g = r.gbuffer()
    names = np.array([m.name for m in r.scene.materials] + ["miss"])
    order = r.scene.material_ids[bvh_order(r.scene)]
    tri = g["triangle"]
    mat = np.where(tri >= 0, order[np.maximum(tri, 0)], len(names) - 1)
    ref, _ = r.reference(8, seed=11)
    return names[mat], ref, r.render(2).image


def _shared_mismatch(p, q):
    """Pixels that show the same material in both renders but differ in either image."""
    (na, ra, ia), (nb, rb, ib) = p, q
    same = (na == nb) & (na != "miss")
    differ = np.any(ra != rb, axis=-1) | np.any(ia != ib, axis=-1)
    return int(same.sum()), int((same & differ).sum())


def test_permutations_render_shared_materials_identically(device):
    """Kernel specialisation may remove code, never change a material: every
    permutation renders the materials it shares with another permutation (same light
    kinds, other BSDF kinds or textures) to the same bits, in the reference estimator
    and in frames of initial candidates + mutation + shading (per-pixel passes: no
    reuse, so a pixel sees only its own material). Negative control: the old
    behaviour, wall A evaluated by the metallic-roughness model at metallic 0,
    roughness 1, differs on every pixel of the wall."""
    renders = {i: _permutation_images(device, f) for i, f in enumerate(PERMUTATIONS)}
    compared = set()
    for i, f in enumerate(PERMUTATIONS):
        for j in range(i + 1, len(PERMUTATIONS)):
            if PERMUTATIONS[j]["CLR_LIGHT_KINDS"] != f["CLR_LIGHT_KINDS"]:
                continue
            shared, bad = _shared_mismatch(renders[i], renders[j])
            assert bad == 0, (f, PERMUTATIONS[j], f"{bad} of {shared} shared pixels differ")
            if shared > 50:
                compared |= {i, j}
    assert compared == set(range(len(PERMUTATIONS)))  # every permutation had a partner
    lambert = renders[0]  # Lambert walls, triangle light
    old = _permutation_images(device, PERMUTATIONS[2], wall_a=WALL_A_GLTF.__class__(**{**WALL_A_GLTF.__dict__,
                                                                                        "name": WALL_A.name}))
    on_a = lambert[0] == WALL_A.name
    assert on_a.sum() > 50 and np.all(old[0][on_a] == WALL_A.name)
    ratio = old[1][on_a].sum() / lambert[1][on_a].sum()
    assert ratio < 0.97, ratio  # the dielectric layer darkens the wall (~0.93)
    assert _shared_mismatch(lambert, old)[1] == on_a.sum()


def test_build_error_names_file_and_line(device, tmp_path):
    src = tmp_path / "broken.cl"
    src.write_text('#include "common/math.h"\n__kernel void k(__global float* x)\n{\n    x[0] = undefined_name;\n}\n')
    with pytest.raises(KernelBuildError) as err:
        program.build(device, [src], {})
    assert f"{src}:4" in str(err.value)
    assert "undefined_name" in err.value.log


@pytest.mark.parametrize("option", program._FORBIDDEN)
def test_fast_math_options_are_refused(option):
    with pytest.raises(ValueError, match="forbidden build option"):
        program.options_for({"CLR_X": f"1 {option}"})
    assert "-DCLR_X=1" in program.options_for({"CLR_X": "1"})  # control: a plain define passes


def test_knob_changes_do_not_rebuild(device):
    r = Renderer(_wall_scene(emissive=True), RenderSettings(resolution=(4, 4), mutations=0), device)
    prog = r.program
    r.set_settings(r.settings.replace(spatial_neighbors=2, mis="balance", initial_light_candidates=3))
    r.render_frame()
    assert r.program is prog


def test_scene_without_emitters_is_black_with_warning(device):
    sc = _wall_scene(emissive=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = Renderer(sc, RenderSettings(resolution=(5, 3), mutations=0), device)
    assert any("no emitters" in str(w.message) for w in caught)
    img = r.render(2).image
    assert img.shape == (3, 5, 3) and (img == 0).all()


def test_emitter_seen_directly_has_its_radiance(device):
    r = Renderer(_wall_scene(emissive=True), RenderSettings(resolution=(3, 3), mutations=0, frames=1), device)
    img = r.render().image
    # a single planar emitter cannot light itself: only the emission is seen
    assert np.allclose(img, (1.0, 2.0, 3.0), rtol=1e-6)


def test_out_of_range_light_index_is_dropped_and_counted(device):
    """A reservoir naming a light outside the table is dropped on load (BAD_LIGHT)."""
    import pyopencl as cl

    from clrestir import layout

    sc = toy_scenes.shadow_edge_scene()
    # centre filter: with a static camera and no jitter every pixel reprojects onto itself
    r = Renderer(sc, RenderSettings(resolution=(8, 8), mutations=0, pixel_filter="centre"), device)
    r.render_frame()
    bad = r.reservoirs()
    bad["light"][0, :4, :] = 10_000  # light indices past the table
    bad["light"][0, 4:, :] = -7  # negative ones other than "empty" (-1)
    cl.enqueue_copy(device.queue, r.final[(r.frame - 1) % 2], np.ascontiguousarray(bad.reshape(-1)))
    res = r.render_frame()
    # static camera: temporal reuse loads each valid pixel's own history exactly once
    valid = int((r.gbuffer(0)["triangle"] >= 0).sum())
    assert valid > 20
    assert res.errors["BAD_LIGHT"] == valid
    assert np.isfinite(res.image).all()
    r.render(2)
    assert r.error_totals["BAD_LIGHT"] == valid  # later frames are clean
    assert layout.CONSTANTS["CLR_ERR_BAD_LIGHT"] == layout.ERRORS.index("BAD_LIGHT")


def test_ray_counters_count_every_query_and_change_nothing(device):
    """Renderer(count_rays=True) (scene/bvh.h CLR_COUNT_RAYS) counts the frame's
    traversal queries exactly, and its images are the timed build's bit for bit.

    Derivation, for a Lambert wall filling the view (centre filter: every pixel's
    primary ray hits it) under an emitter behind the camera, with no reuse and no
    mutations: the G-buffer traces one closest-hit ray per pixel; each of the N_B BSDF
    candidates of a pixel traces one ray against the emitter tree (a cosine-sampled
    direction about the wall's flat normal always has pdf > 0 and lies above it); the
    shade pass traces at most one shadow ray per pixel. So CLOSEST = pixels + EMITTER,
    EMITTER = N_B x pixels, 0 < OCCLUDED <= pixels. A missed call site, a second count
    per query or a counter in the wrong slot breaks one of the equalities."""
    mats = [Material("wall", (0.5, 0.5, 0.5)), Material("lamp", (0, 0, 0), emission=(4.0, 4.0, 4.0))]
    wall = shapes.quad((-3, -3, -2.0), (6, 0, 0), (0, 6, 0))
    lamp = shapes.quad((-1, -1, 1.0), (0, 2, 0), (2, 0, 0))  # faces -z, towards the wall
    sc = toy_scenes.build([(*wall, 0), (*lamp, 1)], mats, Camera((0, 0, 0), (0, 0, -1), (0, 1, 0), 60.0))
    w, h, nb = 12, 10, 2
    s = RenderSettings(resolution=(w, h), temporal=False, spatial_neighbors=0, mutations=0,
                       initial_bsdf_candidates=nb, pixel_filter="centre")
    plain = Renderer(sc, s, device).render(2)
    counted = Renderer(sc, s, device, count_rays=True).render(2)
    assert plain.rays is None
    assert np.array_equal(plain.image, counted.image)
    rays = counted.rays
    assert rays["EMITTER"] == nb * w * h
    assert rays["CLOSEST"] == w * h + rays["EMITTER"]
    assert 0 < rays["OCCLUDED"] <= w * h
