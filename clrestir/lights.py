"""Light table and power-proportional alias table over emitters.

``build_lights`` turns emissive triangles and punctual lights into the ``Light`` and
``AliasEntry`` buffers read by ``kernels/scene/lights.h``; ``light_kinds_mask`` gives
the ``CLR_LIGHT_KINDS`` define; ``alias_sample`` is the numpy oracle of the device
pick, for tests.

Light order: emissive triangles in input (BVH) order, then punctual lights in list
order. Emitters with zero area or zero power get no entry (they could never be
picked), so every Light has pmf > 0.
"""

from __future__ import annotations

import numpy as np

from . import layout

_C = layout.CONSTANTS
KIND_BITS = {_C["CLR_LIGHT_TRIANGLE"]: _C["CLR_LIGHT_KIND_TRIANGLES"], _C["CLR_LIGHT_POINT"]: _C["CLR_LIGHT_KIND_POINTS"],
             _C["CLR_LIGHT_SPOT"]: _C["CLR_LIGHT_KIND_SPOTS"]}

# Rec. 709 luminance weights, the same as clr_luminance in kernels/common/math.h.
_LUM = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb) -> np.ndarray:
    """Luminance of (..., 3) linear RGB."""
    return np.asarray(rgb, dtype=np.float64) @ _LUM


def triangle_power(area, radiance_lum, double_sided):
    """Emitted power (luminance-weighted, W) of Lambertian triangles: pi * A * L (x2 if double-sided)."""
    return np.pi * np.asarray(area, np.float64) * radiance_lum * np.where(double_sided, 2.0, 1.0)


def punctual_power(light) -> float:
    """Emitted power (luminance-weighted, W) of a point or spot light.

    Point: 4 pi I. Spot: I times the solid angle of the cone at the mid-point of the
    falloff in cos, 2 pi (1 - (cos_inner + cos_outer) / 2). This approximates the
    exact cone integral of KHR_lights_punctual's squared falloff (which lies between
    the inner and outer cone solid angles); it only steers the alias table, so an
    approximation costs variance, never bias.
    """
    lum = float(luminance(light.intensity))
    if light.kind == "point":
        return 4.0 * np.pi * lum
    if light.kind == "spot":
        ci, co = np.cos(light.inner_cone), np.cos(light.outer_cone)
        return 2.0 * np.pi * (1.0 - 0.5 * (ci + co)) * lum
    raise ValueError(f"unknown punctual light kind {light.kind!r} (expected 'point' or 'spot')")


def build_alias_table(weights) -> np.ndarray:
    """Walker/Vose alias table (``layout.ALIAS_ENTRY``) for non-negative ``weights``.

    See ``alias_table_f64`` for the construction; this stores it in float32.
    """
    thr, alias, pmf = alias_table_f64(weights)
    out = layout.ALIAS_ENTRY.zeros(thr.size)
    out["threshold"] = thr
    out["alias"] = alias
    out["pmf"] = pmf
    return out


def alias_table_f64(weights):
    """Alias table in float64: ``(threshold, alias, pmf)`` for non-negative ``weights``.

    Column i keeps i with probability ``threshold[i]`` and takes ``alias[i]``
    otherwise; ``pmf[i] = weights[i] / sum`` (counting measure). Built in float64 and
    vectorised: every round pairs all current small columns (scaled weight < 1) with
    large ones at once, by matching the cumulative deficits of the small columns
    against the cumulative excess of the large ones (each small column takes its
    deficit from the large one where its deficit interval starts); large columns
    overdrawn that way are the small columns of the next round. A few rounds suffice
    in practice; a bounded sequential pass finishes any remainder.
    """
    w = np.asarray(weights, dtype=np.float64).ravel()
    n = w.size
    if n == 0:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0)
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("alias table weights must be finite and >= 0")
    total = w.sum()
    if not total > 0:
        raise ValueError("alias table weights sum to 0")
    pmf = w / total
    prob = pmf * n  # scaled: mean 1
    thr = np.ones(n)
    alias = np.arange(n, dtype=np.int64)
    done = np.zeros(n, dtype=bool)

    for _ in range(64):
        open_ = ~done
        small = np.flatnonzero(open_ & (prob < 1.0))
        large = np.flatnonzero(open_ & (prob >= 1.0))
        if small.size == 0 or large.size == 0:
            break
        deficit = 1.0 - prob[small]
        excess = prob[large] - 1.0
        d_end = np.cumsum(deficit)
        d_start = d_end - deficit
        e_end = np.cumsum(excess)
        k = np.searchsorted(e_end, d_start, side="right")
        # A small column whose deficit runs past the end of large k's excess still
        # takes it all from k (as in sequential Vose): k then drops below 1 (never
        # below the straddler's own scaled weight >= 0) and is a small column of the
        # next round. Only rounding can put a start beyond the last excess.
        ok = k < large.size
        s, kk = small[ok], k[ok]
        if s.size == 0:
            break
        thr[s] = prob[s]
        alias[s] = large[kk]
        done[s] = True
        np.subtract.at(prob, large[kk], deficit[ok])

    # Remainder (straddlers), sequential Vose; rarely more than a handful.
    small = [int(i) for i in np.flatnonzero(~done & (prob < 1.0))]
    large = [int(i) for i in np.flatnonzero(~done & (prob >= 1.0))]
    while small and large:
        s, g = small.pop(), large[-1]
        thr[s], alias[s], done[s] = prob[s], g, True
        prob[g] -= 1.0 - prob[s]
        if prob[g] < 1.0:
            small.append(large.pop())
    # Leftovers are 1 up to rounding: keep themselves.
    rest = ~done
    thr[rest] = 1.0
    alias[rest] = np.flatnonzero(rest)

    return thr, alias, pmf


def alias_implied_pmf(threshold, alias) -> np.ndarray:
    """Exact pick probabilities (float64) of an alias table given as its columns."""
    thr = np.asarray(threshold, np.float64)
    p = thr.copy()
    np.add.at(p, np.asarray(alias, np.int64), 1.0 - thr)
    return p / thr.size


def alias_sample(alias: np.ndarray, u) -> np.ndarray:
    """Numpy oracle of ``light_sample``'s pick: column from u[..., 0], coin u[..., 1].

    Returns the picked indices (int64), computed in float32 like the device.
    """
    u = np.asarray(u, dtype=np.float32)
    n = alias.size
    col = np.minimum((u[..., 0] * np.float32(n)).astype(np.int64), n - 1)
    keep = u[..., 1] < alias["threshold"][col]
    return np.where(keep, col, alias["alias"][col].astype(np.int64))


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    norm = np.linalg.norm(v)
    if not norm > 0:
        raise ValueError("spot light direction must be non-zero")
    return v / norm


def build_lights(tri_v0, tri_v1, tri_v2, tri_material, materials, punctual=()):
    """Light, alias and per-triangle light-index tables.

    Parameters
    ----------
    tri_v0, tri_v1, tri_v2 : (T, 3) array
        Triangle vertices, world space (BVH order: ``Light.triangle`` indexes them).
    tri_material : (T,) int array
        Material index per triangle.
    materials : list of clrestir.scene.model.Material
        Uses ``.emission`` (radiance W/(m^2 sr)) and ``.double_sided``.
    punctual : list of clrestir.scene.model.PunctualLight

    Returns
    -------
    lights : ndarray of layout.LIGHT
    alias : ndarray of layout.ALIAS_ENTRY, power-proportional (pmf per light, counting measure)
    tri_light : (T,) int32, light index of each triangle or -1

    With no emitter of positive power all three light arrays are empty (tri_light all
    -1); the caller decides whether to warn.
    """
    v0 = np.asarray(tri_v0, np.float64).reshape(-1, 3)
    v1 = np.asarray(tri_v1, np.float64).reshape(-1, 3)
    v2 = np.asarray(tri_v2, np.float64).reshape(-1, 3)
    mat = np.asarray(tri_material, np.int64).ravel()
    t = v0.shape[0]
    if not (v1.shape[0] == t and v2.shape[0] == t and mat.size == t):
        raise ValueError("tri_v0, tri_v1, tri_v2 and tri_material must have the same length")
    if t and (mat.min() < 0 or mat.max() >= len(materials)):
        raise ValueError("tri_material index outside the material list")

    emission = np.array([m.emission for m in materials], np.float64).reshape(-1, 3)
    two_sided = np.array([bool(m.double_sided) for m in materials], bool)
    area = 0.5 * np.linalg.norm(np.cross(v1 - v0, v2 - v0), axis=1)
    if t:
        lum = luminance(np.maximum(emission[mat], 0.0))
        power = triangle_power(area, lum, two_sided[mat])
    else:
        power = np.zeros(0)
    emissive = np.flatnonzero(np.isfinite(power) & (power > 0) & (area > 0))

    punctual = list(punctual or ())
    p_power = np.array([punctual_power(p) for p in punctual], np.float64)
    p_keep = [i for i in range(len(punctual)) if np.isfinite(p_power[i]) and p_power[i] > 0]

    nl = emissive.size + len(p_keep)
    lights = layout.LIGHT.zeros(nl)
    tri_light = np.full(t, -1, np.int32)
    if nl == 0:
        return lights, layout.ALIAS_ENTRY.zeros(0), tri_light

    ne = emissive.size
    lt = lights[:ne]
    # The w lanes carry the unit geometric normal, so the kernels never recompute
    # cross + normalise per light point (float64 here, rounded once to float32).
    ev = [np.asarray(v, np.float64)[emissive] for v in (v0, v1, v2)]
    nrm = np.cross(ev[1] - ev[0], ev[2] - ev[0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    lt["p0"] = layout.pack_float4(v0[emissive], nrm[:, 0])
    lt["p1"] = layout.pack_float4(v1[emissive], nrm[:, 1])
    lt["p2"] = layout.pack_float4(v2[emissive], nrm[:, 2])
    lt["emission"] = layout.pack_float4(emission[mat[emissive]])
    lt["kind"] = _C["CLR_LIGHT_TRIANGLE"]
    lt["triangle"] = emissive
    lt["flags"] = np.where(two_sided[mat[emissive]], _C["CLR_LIGHT_DOUBLE_SIDED"], 0)
    lt["area"] = area[emissive]
    tri_light[emissive] = np.arange(ne, dtype=np.int32)

    for j, i in enumerate(p_keep):
        p = punctual[i]
        rec = lights[ne + j]
        rec["p0"] = layout.pack_float4(p.position)
        rec["emission"] = layout.pack_float4(p.intensity)
        rec["triangle"] = -1
        rec["area"] = 0.0
        if p.kind == "point":
            rec["kind"] = _C["CLR_LIGHT_POINT"]
        else:
            if not (0.0 <= p.inner_cone <= p.outer_cone <= np.pi):
                raise ValueError(f"spot light {p.name or i}: need 0 <= inner_cone <= outer_cone <= pi")
            rec["kind"] = _C["CLR_LIGHT_SPOT"]
            rec["p1"] = layout.pack_float4(_unit(p.direction), np.cos(p.outer_cone))
            rec["p2"] = layout.pack_float4((0.0, 0.0, 0.0), np.cos(p.inner_cone))

    weights = np.concatenate([power[emissive], p_power[p_keep]])
    return lights, build_alias_table(weights), tri_light


def light_kinds_mask(lights: np.ndarray) -> int:
    """``CLR_LIGHT_KINDS`` for a Light table: 1 triangles, 2 points, 4 spots (0 if empty)."""
    mask = 0
    for kind in np.unique(lights["kind"]) if lights.size else ():
        mask |= KIND_BITS[int(kind)]
    return mask
