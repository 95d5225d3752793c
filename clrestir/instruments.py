"""Instruments on reservoir buffers (``Renderer.reservoirs()`` output, (R, H, W) of
``layout.RESERVOIR``), independent of the Renderer itself.

``duplicate_fraction`` measures sample impoverishment of multi-sample reservoirs
(docs/algorithm.md §3): after reuse, several of a pixel's R samples are often copies of
one light point; mutating each copy independently de-duplicates them.
"""

from __future__ import annotations

import numpy as np


def duplicate_mask(reservoirs: np.ndarray) -> np.ndarray:
    """Boolean (R, H, W): sample s of pixel (y, x) equals another non-empty sample of
    the same pixel (same light index and bit-identical u, v). Empty samples
    (light < 0) are never duplicates."""
    r = np.asarray(reservoirs)
    if r.ndim != 3:
        raise ValueError(f"expected reservoirs of shape (R, H, W), got {r.shape}")
    light, u, v = r["light"], r["u"].view(np.uint32), r["v"].view(np.uint32)
    valid = light >= 0
    dup = np.zeros(r.shape, bool)
    for a in range(r.shape[0]):
        for b in range(r.shape[0]):
            if a != b:
                dup[a] |= valid[a] & valid[b] & (light[a] == light[b]) & (u[a] == u[b]) & (v[a] == v[b])
    return dup


def duplicate_fraction(reservoirs: np.ndarray) -> float:
    """Fraction of a pixel's samples that equal another of its samples, averaged over
    pixels (R >= 2 samples per pixel). Returns a float in [0, 1]; 0.0 for R = 1.

    The per-pixel fraction counts every sample that has a twin: a pixel whose 4
    samples are (a, a, b, c) scores 2/4, (a, a, a, a) scores 1.
    """
    r = np.asarray(reservoirs)
    if r.ndim != 3:
        raise ValueError(f"expected reservoirs of shape (R, H, W), got {r.shape}")
    if r.shape[0] < 2:
        return 0.0
    return float(duplicate_mask(r).mean(axis=0).mean())


def shared_mask(reservoirs: np.ndarray) -> np.ndarray:
    """Boolean mask of reservoirs.shape: the non-empty sample equals (same light,
    bit-identical u, v) a sample held by some other reservoir entry of the buffer
    (another pixel, or another sample of the same pixel)."""
    r = np.asarray(reservoirs).ravel()
    valid = r["light"] >= 0
    order = np.lexsort((r["v"].view(np.uint32), r["u"].view(np.uint32), r["light"]))
    l, u, v = r["light"][order], r["u"].view(np.uint32)[order], r["v"].view(np.uint32)[order]
    same_next = (l[1:] == l[:-1]) & (u[1:] == u[:-1]) & (v[1:] == v[:-1])
    dup_sorted = np.zeros(r.size, bool)
    dup_sorted[1:] |= same_next
    dup_sorted[:-1] |= same_next
    out = np.zeros(r.size, bool)
    out[order] = dup_sorted
    return (out & valid).reshape(np.shape(reservoirs))


def shared_fraction(reservoirs: np.ndarray) -> float:
    """Fraction of non-empty samples in the buffer that are copies of a sample held
    elsewhere in it (sample impoverishment across pixels after reuse); 0.0 if empty.

    In clrestir each of the R samples of a pixel is reused only with the same sample
    index at other pixels (its own "layer"), so copies arise between pixels rather
    than within one pixel: use this measure for the effect of mutations."""
    r = np.asarray(reservoirs)
    valid = r["light"] >= 0
    if not valid.any():
        return 0.0
    return float(shared_mask(r)[valid].mean())


def path_shared_fraction(reservoirs: np.ndarray) -> float:
    """``shared_fraction`` for ReSTIR PT's path reservoirs (``Renderer.reservoirs()`` of
    the pt integrator, (H, W) of ``layout.PATH_RESERVOIR``): the fraction of non-empty
    samples whose path is a copy of a path another pixel holds. A path is identified by
    its random-replay seed and its reconnection vertex (triangle and bit-identical
    barycentrics): each pixel's initial path gets its own seed every frame
    (kernels/restir/pt/path.h pt_path_seed), and a shift keeps the seed and the vertex
    (kernels/restir/pt/shift.h), so equal keys mean one sampled path reused in several
    pixels. Non-empty: path length >= 2 and W > 0 (pt_has_sample). 0.0 if empty."""
    r = np.asarray(reservoirs).ravel()
    valid = ((r["flags"] & 15) >= 2) & (r["ucw"] > 0)
    if not valid.any():
        return 0.0
    r = r[valid]
    keys = np.stack([r["seed"].astype(np.uint64), r["rc_triangle"].astype(np.int64).view(np.uint64),
                     r["rc_b1"].view(np.uint32).astype(np.uint64), r["rc_b2"].view(np.uint32).astype(np.uint64)], 1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return float(np.mean(counts[inverse.ravel()] > 1))
