"""Procedural shapes: topology, orientation, convergence to analytic measures, errors."""

import math

import numpy as np
import pytest

from clrestir.errors import SceneError
from clrestir.scene import shapes

WHERE = "scenes/x/scene.toml: shapes[3]"


def directed_edges(indices):
    return np.concatenate([indices[:, [0, 1]], indices[:, [1, 2]], indices[:, [2, 0]]]).astype(np.int64)


def assert_watertight(indices):
    # Closed 2-manifold with consistent winding: every undirected edge is used by
    # exactly two triangles, and each directed edge exactly once (the two triangles
    # traverse it in opposite directions).
    e = directed_edges(indices)
    und = np.sort(e, axis=1)
    _, counts = np.unique(und, axis=0, return_counts=True)
    assert np.all(counts == 2), f"edge use counts {np.unique(counts)}"
    _, dcounts = np.unique(e, axis=0, return_counts=True)
    assert np.all(dcounts == 1), "inconsistent winding: a directed edge is used twice"


def signed_volume(p, i):
    t = p[i].astype(np.float64)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def area(p, i):
    t = p[i].astype(np.float64)
    return float(np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum() / 2)


def face_normals(p, i):
    t = p[i].astype(np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_shapes_dtypes_and_shapes():
    for kind, params in [
        ("quad", {"corner": [0, 0, 0], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0]}),
        ("box", {"min": [0, 0, 0], "max": [1, 2, 3]}),
        ("sphere", {"center": [0, 0, 0], "radius": 1.0, "subdivisions": 1}),
        ("disk", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": 1.0}),
    ]:
        p, i, n = shapes.make(kind, params, WHERE)
        assert p.dtype == np.float32 and p.ndim == 2 and p.shape[1] == 3
        assert i.dtype == np.int32 and i.ndim == 2 and i.shape[1] == 3
        assert i.min() >= 0 and i.max() < len(p)
        assert n is None or (n.dtype == np.float32 and n.shape == p.shape)


def test_quad_faces_along_cross_product():
    u, v = np.array([0.0, 0.0, 2.0]), np.array([3.0, 0.0, 0.0])  # cross = +y * 6
    p, i, n = shapes.make("quad", {"corner": [1, 2, 3], "edge_u": u.tolist(), "edge_v": v.tolist()}, WHERE)
    expected = np.cross(u, v) / np.linalg.norm(np.cross(u, v))
    assert np.allclose(face_normals(p, i), expected)
    assert area(p, i) == pytest.approx(6.0)
    assert n is None


def test_box_watertight_outward_and_volume():
    p, i, _ = shapes.make("box", {"min": [-1, 0, 2], "max": [1, 3, 2.5]}, WHERE)
    assert len(i) == 12
    assert_watertight(i)
    assert signed_volume(p, i) == pytest.approx(2 * 3 * 0.5, rel=1e-6)
    assert area(p, i) == pytest.approx(2 * (2 * 3 + 2 * 0.5 + 3 * 0.5), rel=1e-6)
    # Outward: each face normal points away from the centre.
    centroid = p[i].mean(axis=1) - np.array([0, 1.5, 2.25])
    assert np.all(np.einsum("ij,ij->i", face_normals(p, i), centroid) > 0)


def test_box_rotate_about_centre_then_translate():
    p0, _, _ = shapes.make("box", {"min": [-1, -1, -1], "max": [3, 1, 1]}, WHERE)
    p, i, _ = shapes.make("box", {"min": [-1, -1, -1], "max": [3, 1, 1], "rotate": [0, 90, 0],
                                  "translate": [0, 5, 0]}, WHERE)
    # 90 degrees about y through the centre (1, 0, 0): the 4-long x extent becomes z.
    lo, hi = p.min(axis=0), p.max(axis=0)
    assert np.allclose(lo, [0, 4, -2], atol=1e-6) and np.allclose(hi, [2, 6, 2], atol=1e-6)
    assert signed_volume(p, i) == pytest.approx(signed_volume(p0, i), rel=1e-6)
    assert_watertight(i)


def test_rotation_order_x_then_y():
    r = shapes.rotation_matrix([90, 90, 0])
    # x first sends +y to +z, then y sends +z to +x.
    assert np.allclose(r @ [0, 1, 0], [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("level", [0, 1, 2, 4])
def test_sphere_watertight_outward(level):
    p, i, n = shapes.make("sphere", {"center": [1, 2, 3], "radius": 2.0, "subdivisions": level}, WHERE)
    assert len(i) == 20 * 4**level and len(p) == 10 * 4**level + 2
    assert_watertight(i)
    assert signed_volume(p, i) > 0
    # Smooth normals are unit, radial, and on the same side as the faces they touch
    # (the icosahedron's face-to-vertex normal angle, 37.4 degrees, is the worst case).
    assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-6)
    assert np.allclose(n, (p - [1, 2, 3]) / 2.0, atol=1e-6)
    assert np.all(np.einsum("ij,ij->i", face_normals(p, i), n[i[:, 0]]) > math.cos(math.radians(38)))


def test_sphere_area_and_volume_converge():
    r = 1.5
    errs_a, errs_v = [], []
    for level in range(0, 6):
        p, i, _ = shapes.sphere((0, 0, 0), r, level)
        errs_a.append(abs(area(p, i) - 4 * math.pi * r * r) / (4 * math.pi * r * r))
        errs_v.append(abs(signed_volume(p, i) - 4 / 3 * math.pi * r**3) / (4 / 3 * math.pi * r**3))
    # Second-order convergence: halving the edge length cuts the error about 4x.
    for e in (errs_a, errs_v):
        assert all(b < a / 3 for a, b in zip(e, e[1:])), e
    assert errs_a[-1] < 1e-3 and errs_v[-1] < 1e-3


def test_sphere_silhouette_smooth_at_default_level():
    p, i, n = shapes.make("sphere", {"center": [0, 0, 0], "radius": 1.0}, WHERE)
    assert len(i) == 20 * 4**4
    # The polygonal silhouette deviates from the circle by at most the sagitta of the
    # longest edge: the edge midpoint's distance below the sphere.
    e = np.concatenate([i[:, [0, 1]], i[:, [1, 2]], i[:, [2, 0]]])
    mid = (p[e[:, 0]].astype(np.float64) + p[e[:, 1]]) / 2
    sagitta = 1 - np.linalg.norm(mid, axis=1).min()
    assert sagitta < 1e-3  # e.g. radius 0.9 at 15 m: < 1/20 of a 768x512, 28-degree pixel
    # Adjacent faces differ by a small angle: no visible facet steps in shading.
    fn = face_normals(p, i)
    pairs = _adjacent_pairs(i)
    assert len(pairs) == len(i) * 3 // 2
    worst = np.einsum("ij,ij->i", fn[pairs[:, 0]], fn[pairs[:, 1]]).min()
    assert np.degrees(np.arccos(worst)) < 5.0


def _adjacent_pairs(i):
    e = np.concatenate([i[:, [0, 1]], i[:, [1, 2]], i[:, [2, 0]]])
    tri = np.tile(np.arange(len(i)), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    return tri[order].reshape(-1, 2)  # watertight: each undirected edge appears exactly twice


def test_disk_area_converges_and_faces_normal():
    normal = np.array([1.0, 2.0, -2.0])
    prev = None
    for seg in (8, 16, 32, 64, 128):
        p, i, n = shapes.make("disk", {"center": [1, 1, 1], "normal": normal.tolist(), "radius": 0.5,
                                       "segments": seg}, WHERE)
        assert len(i) == seg and n is None
        err = abs(area(p, i) - math.pi * 0.25)
        if prev is not None:
            assert err < prev / 3
        prev = err
        assert np.allclose(face_normals(p, i), normal / 3.0, atol=1e-5)
        assert np.allclose(np.linalg.norm(p[1:] - [1, 1, 1], axis=1), 0.5, atol=1e-6)
    p, i, _ = shapes.make("disk", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": 1.0}, WHERE)
    assert len(i) == 64  # the documented default
    assert area(p, i) == pytest.approx(32 * math.sin(2 * math.pi / 64))


@pytest.mark.parametrize(
    "kind, params, fragment",
    [
        ("cone", {}, "shapes[3].kind: unknown shape kind"),
        ("quad", {"corner": [0, 0, 0], "edge_u": [1, 0, 0]}, "shapes[3].edge_v: required"),
        ("quad", {"corner": [0, 0, 0], "edge_u": [1, 0, 0], "edge_v": [2, 0, 0]}, "shapes[3].edge_v: edge_u and edge_v are parallel"),
        ("quad", {"corner": [0, 0], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0]}, "shapes[3].corner: must be a list of 3"),
        ("quad", {"corner": [0, 0, "a"], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0]}, "shapes[3].corner: must be a list of 3"),
        ("quad", {"corner": [0, 0, float("nan")], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0]}, "shapes[3].corner: must be finite"),
        ("box", {"min": [0, 0, 0], "max": [1, 0, 1]}, "shapes[3].max: must exceed min"),
        ("box", {"min": [0, 0, 0], "max": [1, 1, 1], "scale": 2}, "shapes[3].scale: unknown key"),
        ("sphere", {"center": [0, 0, 0], "radius": -1}, "shapes[3].radius: must be a finite number > 0"),
        ("sphere", {"center": [0, 0, 0], "radius": True}, "shapes[3].radius: must be a finite number > 0"),
        ("sphere", {"center": [0, 0, 0], "radius": 1, "subdivisions": 2.5}, "shapes[3].subdivisions: must be an integer"),
        ("sphere", {"center": [0, 0, 0], "radius": 1, "subdivisions": 12}, "shapes[3].subdivisions: must be an integer in [0, 7]"),
        ("sphere", {"center": [0, 0, 0], "radius": 1, "radius_": 2}, "shapes[3].radius_: unknown key"),
        ("disk", {"center": [0, 0, 0], "normal": [0, 0, 0], "radius": 1}, "shapes[3].normal: must be a non-zero"),
        ("disk", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": 1, "segments": 2}, "shapes[3].segments: must be an integer in [3,"),
    ],
)
def test_shapes_bad_params_raise_scene_error(kind, params, fragment):
    with pytest.raises(SceneError) as info:
        shapes.make(kind, params, WHERE)
    err = info.value
    assert err.path == "scenes/x/scene.toml"
    assert str(err).startswith("scenes/x/scene.toml: ") and fragment in str(err)
    assert "\n" not in str(err)


def test_where_without_key_path():
    with pytest.raises(SceneError) as info:
        shapes.make("sphere", {"center": [0, 0, 0], "radius": 0}, "gen.toml")
    assert str(info.value) == "gen.toml: radius: must be a finite number > 0, got 0"


def test_merge_deindexes_flat_parts_next_to_smooth():
    b = shapes.box((0, 0, 0), (1, 1, 1))
    s = shapes.sphere((3, 0, 0), 1.0, 1)
    p, i, n, m = shapes.merge([(*b, 0), (*s, 1)])
    assert len(i) == 12 + 80 and np.array_equal(np.bincount(m), [12, 80])
    assert len(p) == 36 + len(s[0]) and n.shape == p.shape
    # Flat part's vertex normals equal their face normals (no smoothing over box edges).
    assert np.allclose(n[i[:12, 0]], face_normals(p, i[:12]), atol=1e-6)
    p2, i2, n2, _ = shapes.merge([(*b, 0), (*b, 0)])
    assert n2 is None and len(p2) == 16 and i2.max() == 15
