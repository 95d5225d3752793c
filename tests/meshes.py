"""Meshes and rays for the BVH tests (tests/accel/): closed icospheres and boxes with
rays from inside them, triangle soups, random directions and rays aimed at edges."""

from __future__ import annotations

import numpy as np


def icosphere(level: int, radius=1.0, center=(0.0, 0.0, 0.0)):
    """Closed icosphere: (vertices float64 (V,3), faces int (F,3)), shared vertices."""
    t = (1.0 + 5**0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(level):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = len(v) + inv.reshape(3, -1)  # midpoints of edges 01, 12, 20
        v = np.concatenate([v, mid])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        f = np.concatenate([np.stack(x, 1) for x in
                            ([a, m[0], m[2]], [b, m[1], m[0]], [c, m[2], m[1]], [m[0], m[1], m[2]])])
    return v * radius + np.asarray(center, float), f


def box(n: int, lo=(-1.0, -1.0, -1.0), hi=(1.0, 1.0, 1.0)):
    """Closed box, each face an n x n grid of quads split in two; shared vertices."""
    index = {}
    verts, faces = [], []

    def vid(p):
        if p not in index:
            index[p] = len(verts)
            verts.append(p)
        return index[p]

    for axis in range(3):
        for side in (0, n):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            for i in range(n):
                for j in range(n):
                    q = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = [0, 0, 0]
                        p[axis], p[u_ax], p[v_ax] = side, i + di, j + dj
                        q.append(vid(tuple(p)))
                    faces += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + np.array(verts, float) / n * (hi - lo), np.array(faces)


def closed_mesh_interior(rng, mesh: str, n: int):
    """The closed mesh "icosphere" (level 3) or "box" (6 x 6 quads a face) and n ray
    origins strictly inside it: (vertices, faces, origins (n, 3))."""
    if mesh == "icosphere":
        v, f = icosphere(3, 2.0, (0.3, -0.2, 5.0))
        o = (0.3, -0.2, 5.0) + random_dirs(rng, n) * rng.uniform(0, 1.8, (n, 1))
    else:
        v, f = box(6, (-1.0, -2.0, 3.0), (2.0, 1.0, 4.0))
        o = rng.uniform((-0.99, -1.99, 3.01), (1.99, 0.99, 3.99), (n, 3))
    return v, f, o


def soup(rng, n, size=0.08):
    c = rng.random((n, 3))
    return [c + size * rng.standard_normal((n, 3)) for _ in range(3)]


def tri_arrays(v, f):
    v = v.astype(np.float32)  # what the device sees; shared vertices stay identical
    return v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]


def random_dirs(rng, n):
    d = rng.standard_normal((n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def edge_targets(rng, v, f):
    """Points on a mesh's vertices and edges (every vertex, a random point and the
    midpoint of every edge; float32 as the device sees them), the mesh's centre and
    the unit directions from it: (targets (T, 3), center (3,), out (T, 3))."""
    vf = v.astype(np.float32)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    s = rng.random((len(e), 1)).astype(np.float32)
    targets = np.concatenate([vf, vf[e[:, 0]] * (1 - s) + vf[e[:, 1]] * s, 0.5 * (vf[e[:, 0]] + vf[e[:, 1]])])
    center = vf.mean(axis=0)
    out = targets - center
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return targets, center, out
