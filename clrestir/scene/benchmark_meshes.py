"""Procedural triangle meshes for the BVH and traversal benchmarks and tests, defined
once so that a test's "50 k sphere" is the benchmark's sphere at another size.

    displaced_sphere(n) : a closed UV sphere with a bumpy radius (concavities, so
                          bounce rays re-hit the surface), ~n triangles
    random_soup(n)      : n triangles, centres uniform in the unit cube, vertices
                          jittered by ~n^(-1/3) (overlapping, no structure)

Both return (v0, v1, v2) float32 (n, 3) arrays and are deterministic.
"""

from __future__ import annotations

import numpy as np


def displaced_sphere(n_tris: int):
    """Closed UV sphere with a bumpy radius (concavities, so bounce rays re-hit):
    (v0, v1, v2) float32 arrays of ~n_tris triangles."""
    k = max(4, int(round(np.sqrt(n_tris / 4.0))))
    th = np.linspace(0.0, np.pi, k + 1)
    ph = np.linspace(0.0, 2.0 * np.pi, 2 * k + 1)
    T, P = np.meshgrid(th, ph, indexing="ij")
    r = 1.0 + 0.12 * np.sin(5 * T) * np.cos(7 * P) + 0.04 * np.sin(23 * T + 3 * P) + 0.015 * np.cos(61 * P - 40 * T)
    xyz = np.stack([r * np.sin(T) * np.cos(P), r * np.sin(T) * np.sin(P), r * np.cos(T)], -1)
    xyz[:, -1] = xyz[:, 0]  # close the seam exactly
    v = xyz.reshape(-1, 3).astype(np.float32)
    i, j = np.meshgrid(np.arange(k), np.arange(2 * k), indexing="ij")
    a = (i * (2 * k + 1) + j).ravel()
    b, c, d = a + 2 * k + 1, a + 2 * k + 2, a + 1
    f = np.concatenate([np.stack([a, b, c], 1)[i.ravel() < k - 1], np.stack([a, c, d], 1)[i.ravel() > 0]])
    return v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]


def random_soup(n_tris: int, seed: int = 1):
    """(v0, v1, v2) of n_tris triangles: centres uniform in the unit cube, vertices
    jittered by ~n^(-1/3)."""
    rng = np.random.default_rng(seed)
    c = rng.random((n_tris, 3))
    size = n_tris ** (-1.0 / 3.0)
    return tuple((c + size * rng.standard_normal((n_tris, 3))).astype(np.float32) for _ in range(3))
