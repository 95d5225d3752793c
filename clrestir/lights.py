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


# --------------------------------------------------------------------------------------
# Light-bounds BVH (light_sampler = bvh; kernels/scene/light_bvh.h)
#
# The design of Conty Estevez & Kulla 2018 ("Importance sampling of many lights with
# adaptive tree splitting") as in pbrt-v4's BVHLightSampler: every node bounds its
# lights by a box, a total "power" phi, a cone of normals (axis, theta_o) and the
# spread theta_e of emission beyond it; the importance of a node at a shading point
# (x, n) is an estimate of the light it sends there that is 0 only where every light
# below it sends none (see ``light_bvh_importance``). Traversal picks a child with
# probability proportional to its importance, so the pmf of a light is the product of
# the choices on its path. Built here in float64 numpy, stored in float32.
#
# The tree: lights sorted along a Morton curve of their box centres (orientation as
# the last key bits), split at the middle of each range, so the depth is
# ceil(log2 L) (<= 32: the leaf's path fits LightBvhNode.trail). A simplification of
# pbrt's SAOH build (cost of area and orientation per split), which groups by
# orientation earlier; it costs quality, never correctness.

#: Conservative margin of the cosine tests of ``light_bvh_importance`` (device and
#: oracle): a subtree is culled only when the bound misses by more than this in
#: cosine, far above the float32 rounding of the stored bounds (~1e-7) and of the
#: device's own arithmetic, so rounding never culls a light that emits towards x.
LIGHT_BVH_COS_MARGIN = 1e-3


def _cone_union(wa, ta, wb, tb):
    """Smallest-ish cone (axis, half-angle) containing cones (wa, ta) and (wb, tb),
    vectorised over rows (pbrt-v4's DirectionCone Union, then widened so that both
    inputs are contained whatever the rounding)."""
    wa, wb = np.asarray(wa, np.float64), np.asarray(wb, np.float64)
    ta, tb = np.asarray(ta, np.float64), np.asarray(tb, np.float64)
    td = np.arccos(np.clip(np.sum(wa * wb, axis=1), -1.0, 1.0))
    w, t = wa.copy(), ta.copy()
    b_in = np.minimum(td + ta, np.pi) <= tb
    w[b_in], t[b_in] = wb[b_in], tb[b_in]
    a_in = np.minimum(td + tb, np.pi) <= ta
    mix = ~(a_in | b_in)
    if np.any(mix):
        t_new = 0.5 * (ta[mix] + td[mix] + tb[mix])
        k = np.cross(wa[mix], wb[mix])
        kn = np.linalg.norm(k, axis=1)
        deg = kn < 1e-12  # opposite axes: any perpendicular axis of rotation
        if np.any(deg):
            a = wa[mix][deg]
            alt = np.where(np.abs(a[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
            k[deg] = np.cross(a, alt)
            kn[deg] = np.linalg.norm(k[deg], axis=1)
        k /= kn[:, None]
        rot = t_new - ta[mix]
        wn = wa[mix] * np.cos(rot)[:, None] + np.cross(k, wa[mix]) * np.sin(rot)[:, None]
        wn /= np.linalg.norm(wn, axis=1, keepdims=True)
        # widen to contain both inputs exactly as computed (rounding of the rotation)
        ca = np.arccos(np.clip(np.sum(wn * wa[mix], axis=1), -1, 1)) + ta[mix]
        cb = np.arccos(np.clip(np.sum(wn * wb[mix], axis=1), -1, 1)) + tb[mix]
        w[mix], t[mix] = wn, np.maximum(t_new, np.maximum(ca, cb))
    full = (ta >= np.pi) | (tb >= np.pi) | (t >= np.pi)
    t[full] = np.pi
    return w, np.minimum(t, np.pi)


def light_leaf_bounds(lights: np.ndarray):
    """Per-light bounds (float64): bmin, bmax (L, 3), phi (L,), axis (L, 3), theta_o,
    theta_e (L,), two_sided (L,) bool.

    phi is the light's luminance intensity scale in W/sr: L A for an emissive triangle
    (its intensity along the normal; both sides the same when double-sided), I for a
    point or spot light, so that phi cos / d^2 is an irradiance in the same unit for
    every kind. Cones: a one-sided triangle emits into the hemisphere of its normal
    (theta_o = 0, theta_e = pi/2), a double-sided one into both (the mirrored cone,
    flag two_sided); a point light everywhere (theta_o = pi); a spot inside its outer
    cone (theta_o = outer, theta_e = 0).
    """
    n = lights.size
    kind = lights["kind"]
    p = [np.asarray(lights[f][:, :3], np.float64) for f in ("p0", "p1", "p2")]
    tri = kind == _C["CLR_LIGHT_TRIANGLE"]
    spot = kind == _C["CLR_LIGHT_SPOT"]
    bmin = np.where(tri[:, None], np.minimum(np.minimum(p[0], p[1]), p[2]), p[0])
    bmax = np.where(tri[:, None], np.maximum(np.maximum(p[0], p[1]), p[2]), p[0])
    lum = luminance(np.maximum(np.asarray(lights["emission"][:, :3], np.float64), 0.0))
    phi = np.where(tri, lum * np.asarray(lights["area"], np.float64), lum)
    axis = np.zeros((n, 3))
    axis[:, 2] = 1.0
    normal = np.stack([lights["p0"][:, 3], lights["p1"][:, 3], lights["p2"][:, 3]], axis=1).astype(np.float64)
    axis[tri] = normal[tri]
    axis[spot] = p[1][spot]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    theta_o = np.full(n, np.pi)
    theta_o[tri] = 0.0
    theta_o[spot] = np.arccos(np.clip(np.asarray(lights["p1"][spot, 3], np.float64), -1, 1))
    theta_e = np.where(spot, 0.0, 0.5 * np.pi)
    two_sided = tri & ((lights["flags"] & _C["CLR_LIGHT_DOUBLE_SIDED"]) != 0)
    return bmin, bmax, phi, axis, theta_o, theta_e, two_sided


def _morton_keys(centre, axis):
    """64-bit sort keys: a 10-bit-per-axis Morton code of the centre in the lights'
    bounding box, then 3 bits of the axis' octant (orientation breaks ties last)."""
    lo, hi = centre.min(axis=0), centre.max(axis=0)
    q = np.clip(((centre - lo) / np.where(hi > lo, hi - lo, 1.0) * 1023.0).astype(np.int64), 0, 1023)
    code = np.zeros(centre.shape[0], np.int64)
    for bit in range(9, -1, -1):
        for a in range(3):
            code = (code << 1) | ((q[:, a] >> bit) & 1)
    octant = ((axis[:, 0] > 0).astype(np.int64) << 2) | ((axis[:, 1] > 0).astype(np.int64) << 1) | (axis[:, 2] > 0)
    return (code << 3) | octant


def build_light_bvh(lights: np.ndarray) -> np.ndarray:
    """The light-bounds BVH (``layout.LIGHT_BVH_NODE``) over a Light table: 2L - 1
    nodes, leaf i = light i, internal nodes from L on in breadth-first order (root L;
    a single light is its own root). An empty table gives one zero node (never read:
    light_count = 0 samples nothing)."""
    n = lights.size
    nodes = layout.LIGHT_BVH_NODE.zeros(max(2 * n - 1, 1))
    nodes["left"] = nodes["right"] = -1
    if n == 0:
        return nodes
    bmin, bmax, phi, axis, theta_o, theta_e, two = light_leaf_bounds(lights)
    total = phi.sum()
    if not (np.isfinite(total) and total > 0):
        raise ValueError("light powers must be finite with a positive sum")
    m = 2 * n - 1
    B0, B1 = np.zeros((m, 3)), np.zeros((m, 3))
    PHI, AX, TO, TE = np.zeros(m), np.zeros((m, 3)), np.zeros(m), np.zeros(m)
    TWO = np.zeros(m, bool)
    B0[:n], B1[:n], PHI[:n], AX[:n], TO[:n], TE[:n], TWO[:n] = bmin, bmax, phi / total, axis, theta_o, theta_e, two
    left, right = np.full(m, -1, np.int64), np.full(m, -1, np.int64)
    trail, depth = np.zeros(m, np.int64), np.zeros(m, np.int64)

    order = np.argsort(_morton_keys(0.5 * (bmin + bmax), axis), kind="stable")
    # breadth-first: ranges [a, b) of `order` of the current level's internal nodes
    levels = []
    if n > 1:
        a, b, ids = np.array([0]), np.array([n]), np.array([n])
        next_id, d = n + 1, 0
        while a.size:
            levels.append(ids)
            mid = a + (b - a + 1) // 2
            kids = []
            for lo, hi, side in ((a, mid, 0), (mid, b, 1)):
                leaf = hi - lo == 1
                cid = np.empty(lo.size, np.int64)
                cid[leaf] = order[lo[leaf]]
                cnt = int(np.count_nonzero(~leaf))
                cid[~leaf] = np.arange(next_id, next_id + cnt)
                next_id += cnt
                (left if side == 0 else right)[ids] = cid
                trail[cid] = trail[ids] | (side << d)
                depth[cid] = d + 1
                kids.append((lo[~leaf], hi[~leaf], cid[~leaf]))
            a = np.concatenate([kids[0][0], kids[1][0]])
            b = np.concatenate([kids[0][1], kids[1][1]])
            ids = np.concatenate([kids[0][2], kids[1][2]])
            d += 1
        assert next_id == m and d <= 32
    for ids in reversed(levels):  # children before parents
        l, r = left[ids], right[ids]
        B0[ids], B1[ids] = np.minimum(B0[l], B0[r]), np.maximum(B1[l], B1[r])
        PHI[ids] = PHI[l] + PHI[r]
        AX[ids], TO[ids] = _cone_union(AX[l], TO[l], AX[r], TO[r])
        TE[ids] = np.maximum(TE[l], TE[r])
        TWO[ids] = TWO[l] | TWO[r]
    nodes["bmin"] = layout.pack_float4(B0, PHI)
    nodes["bmax"] = layout.pack_float4(B1, np.cos(TO))
    nodes["axis"] = layout.pack_float4(AX, np.cos(TE))
    nodes["left"], nodes["right"] = left, right
    nodes["trail"] = trail
    nodes["flags"] = depth | np.where(TWO, _C["CLR_LIGHT_BVH_TWO_SIDED"], 0)
    return nodes


def light_bvh_root(count: int) -> int:
    """Root node index of a light BVH over ``count`` lights (the device's rule)."""
    return count if count > 1 else 0


def light_bvh_importance(nodes: np.ndarray, x, n, use_normal: bool = True) -> np.ndarray:
    """Importance (float64) of every node at shading point x with geometric normal n
    (unit, the side light arrives from): the numpy oracle of the device's
    light_bvh_importance (kernels/scene/light_bvh.h), with the same margins.

        I = phi * cos(theta_p)' * cos(theta_i)' / max(d^2, r^2),
    d the distance from x to the box centre, r the box's bounding-sphere radius,
    theta_b the half-angle of that sphere seen from x (pi when x is inside it),
    theta_p = max(0, theta_w - theta_o - theta_b) the least angle between the cone and a
    direction from the box to x (theta_w: from the axis, mirrored when two-sided),
    theta_i = max(0, angle(n, centre - x) - theta_b) the least angle between n and a
    direction to the box. Zero when theta_p exceeds theta_e or theta_i exceeds pi/2 by
    more than the margin (no light below emits towards x, or all are below x's
    horizon, where the DI integrand is 0); otherwise each cosine factor is
    max(cos, 0) + margin, so a light that might reach x keeps a positive pmf.
    ``use_normal = False`` drops the theta_i factor (a negative control for tests).
    """
    x = np.asarray(x, np.float64)
    nn = np.asarray(n, np.float64)
    b0 = nodes["bmin"][:, :3].astype(np.float64)
    b1 = nodes["bmax"][:, :3].astype(np.float64)
    phi = nodes["bmin"][:, 3].astype(np.float64)
    cos_o = nodes["bmax"][:, 3].astype(np.float64)
    axis = nodes["axis"][:, :3].astype(np.float64)
    cos_e = nodes["axis"][:, 3].astype(np.float64)
    two = (nodes["flags"] & _C["CLR_LIGHT_BVH_TWO_SIDED"]) != 0
    eps = LIGHT_BVH_COS_MARGIN
    pc = 0.5 * (b0 + b1)
    r2 = 0.25 * np.sum((b1 - b0) ** 2, axis=1)
    d = x - pc
    d2 = np.sum(d * d, axis=1)
    inside = d2 <= r2
    wi = d / np.sqrt(np.maximum(d2, 1e-300))[:, None]
    cos_b = np.where(inside, -1.0, np.sqrt(np.maximum(0.0, 1.0 - r2 / np.maximum(d2, 1e-300))))
    sin_b = np.sqrt(np.maximum(0.0, 1.0 - cos_b**2))
    cos_w = np.sum(axis * wi, axis=1)
    cos_w = np.where(two, np.abs(cos_w), cos_w)
    sin_w = np.sqrt(np.maximum(0.0, 1.0 - cos_w**2))
    sin_o = np.sqrt(np.maximum(0.0, 1.0 - cos_o**2))
    cos_x = np.where(cos_w >= cos_o, 1.0, cos_w * cos_o + sin_w * sin_o)
    sin_x = np.where(cos_w >= cos_o, 0.0, sin_w * cos_o - cos_w * sin_o)
    cos_p = np.where(cos_x >= cos_b, 1.0, cos_x * cos_b + sin_x * sin_b)
    cos_i = -np.sum(nn * wi, axis=1)
    sin_i = np.sqrt(np.maximum(0.0, 1.0 - cos_i**2))
    cos_ip = np.where(cos_i >= cos_b, 1.0, cos_i * cos_b + sin_i * sin_b)
    if not use_normal:
        cos_ip = np.ones_like(cos_ip)
    imp = phi * (np.maximum(cos_p, 0.0) + eps) * (np.maximum(cos_ip, 0.0) + eps) / np.maximum(
        np.maximum(d2, r2), 1e-12)
    return np.where((cos_p < cos_e - eps) | (cos_ip < -eps), 0.0, imp)


def light_bvh_pmf(nodes: np.ndarray, count: int, x, n, use_normal: bool = True) -> np.ndarray:
    """pmf (float64) of every light at (x, n) under the BVH sampler: the product of
    the child probabilities along its path, I_child / (I_left + I_right), or
    phi_child / (phi_left + phi_right) at a node whose children both have importance 0
    (no light below reaches x: its samples are wasted either way, and this keeps the
    pmf a distribution over all lights, summing to 1)."""
    if count == 0:
        return np.zeros(0)
    imp = light_bvh_importance(nodes, x, n, use_normal)
    phi = nodes["bmin"][:, 3].astype(np.float64)
    prob = np.zeros(nodes.size)
    root = light_bvh_root(count)
    prob[root] = 1.0
    front = np.array([root])
    while front.size:
        front = front[nodes["left"][front] >= 0]
        l, r = nodes["left"][front], nodes["right"][front]
        s = imp[l] + imp[r]
        p0 = np.where(s > 0, imp[l] / np.where(s > 0, s, 1.0), phi[l] / (phi[l] + phi[r]))
        prob[l] = prob[front] * p0
        prob[r] = prob[front] * (1.0 - p0)
        front = np.concatenate([l, r])
    return prob[:count]
