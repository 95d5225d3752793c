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
# The tree is 4-wide, its nodes structure-of-arrays (layout.LIGHT_BVH_NODE): one float4
# evaluation bounds all four children, and the depth is ceil(log4 L) (<= 15: a light's
# path fits AliasEntry.bvh_path). Each range of lights is halved twice at the median
# of its box centres along its longest axis (a kd-tree order). A simplification of
# pbrt's SAOH build (a cost of area and orientation per split); it costs quality, never
# correctness. Measured against a Morton order cut in quarters (independent
# estimator, 16 spp, 128^2, relMSE): lamp-hall 2.24 -> 0.76, city-lights 0.263 ->
# 0.209, cornell-many-lights equal; orientation as extra split axes did not help.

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


def _median_halve(order, centre, a, b):
    """Halve the ranges [a, b) of ``order`` (in place): each range's lights sorted
    along the longest axis of their centres' box, vectorised over the ranges; returns
    the cuts a + ceil((b - a) / 2)."""
    n = b - a
    mid = a + (n + 1) // 2
    big = np.flatnonzero(n >= 2)
    if big.size == 0:
        return mid
    lens = n[big]
    seg = np.repeat(np.arange(big.size), lens)
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    pos = a[big][seg] + (np.arange(seg.size) - starts[seg])
    c = centre[order[pos]]
    ext = np.maximum.reduceat(c, starts, axis=0) - np.minimum.reduceat(c, starts, axis=0)
    key = c[np.arange(seg.size), np.argmax(ext, axis=1)[seg]]
    order[pos] = order[pos[np.lexsort((key, seg))]]
    return mid


def build_light_bvh(lights: np.ndarray):
    """The 4-wide light-bounds BVH over a Light table: ``(nodes, paths)``, nodes of
    ``layout.LIGHT_BVH_NODE`` (root 0, breadth-first) and every light's path from the
    root (``AliasEntry.bvh_path``: 2 bits per level from bit 0 under a leading 1). An
    empty table gives one node without children."""
    L = lights.size
    if L == 0:
        nodes = layout.LIGHT_BVH_NODE.zeros(1)
        nodes["child"] = -1
        return nodes, np.zeros(0, np.uint32)
    bmin, bmax, phi, axis, theta_o, theta_e, two = light_leaf_bounds(lights)
    total = phi.sum()
    if not (np.isfinite(total) and total > 0):
        raise ValueError("light powers must be finite with a positive sum")
    centre = 0.5 * (bmin + bmax)
    order = np.arange(L)

    # Topology, breadth-first: ranges [a, b) of `order`, each split into 4 quarters by
    # two median halvings (empty quarters are unused lanes); a range of one light is a
    # leaf lane.
    child = []  # per node: (4,) int64 codes, >= 0 node, < 0: -1 - light, EMPTY unused
    EMPTY = np.iinfo(np.int64).min
    level_nodes = []
    path = np.zeros(L, np.int64)
    depth = np.zeros(L, np.int64)
    a, b, npath, nid = np.array([0]), np.array([L]), np.array([0]), 0
    d = 0
    while a.size:
        ids = np.arange(nid, nid + a.size)
        nid += a.size
        level_nodes.append(ids)
        size = b - a
        c2 = _median_halve(order, centre, a, b)
        cuts = [a, _median_halve(order, centre, a, c2), c2, _median_halve(order, centre, c2, b), b]
        codes = np.full((a.size, 4), EMPTY, np.int64)
        na, nb, np_ = [], [], []
        off = nid  # the next level's nodes are numbered lane-major, as concatenated below
        for k in range(4):
            lo, hi = cuts[k], cuts[k + 1]
            n_k = hi - lo
            lane_path = npath | (k << (2 * d))
            leaf = n_k == 1
            li = order[lo[leaf]]
            codes[leaf, k] = -1 - li
            path[li] = lane_path[leaf]
            depth[li] = d + 1
            inner = n_k >= 2
            cnt = int(np.count_nonzero(inner))
            codes[inner, k] = off + np.arange(cnt)
            off += cnt
            na.append(lo[inner])
            nb.append(hi[inner])
            np_.append(lane_path[inner])
        child.append(codes)
        nxt_a, nxt_b, nxt_p = np.concatenate(na), np.concatenate(nb), np.concatenate(np_)
        a, b, npath = nxt_a, nxt_b, nxt_p
        d += 1
    if d > 15:
        raise ValueError(f"{L} lights: light BVH deeper than 15 levels")
    codes = np.concatenate(child)  # (N, 4)
    N = codes.shape[0]

    # Bounds bottom-up: item i < L is light i, item L + j is node j.
    items = L + N
    B0, B1 = np.zeros((items, 3)), np.zeros((items, 3))
    PHI, AX, TO, TE = np.zeros(items), np.zeros((items, 3)), np.zeros(items), np.zeros(items)
    TWO = np.zeros(items, bool)
    B0[:L], B1[:L], PHI[:L], AX[:L], TO[:L], TE[:L], TWO[:L] = bmin, bmax, phi / total, axis, theta_o, theta_e, two
    item = np.where(codes == EMPTY, -1, np.where(codes < 0, -1 - codes, L + codes))
    for ids in reversed(level_nodes):
        it = item[ids]
        dst = L + ids
        first = it[:, 0]  # lane 0 is never empty (quarters of >= 2 lights: the first has one)
        B0[dst], B1[dst], PHI[dst], AX[dst], TO[dst] = B0[first], B1[first], PHI[first], AX[first], TO[first]
        TE[dst], TWO[dst] = TE[first], TWO[first]
        for k in range(1, 4):
            m = it[:, k] >= 0
            s, t = dst[m], it[m, k]
            B0[s], B1[s] = np.minimum(B0[s], B0[t]), np.maximum(B1[s], B1[t])
            PHI[s] += PHI[t]
            AX[s], TO[s] = _cone_union(AX[s], TO[s], AX[t], TO[t])
            TE[s] = np.maximum(TE[s], TE[t])
            TWO[s] |= TWO[t]

    nodes = layout.LIGHT_BVH_NODE.zeros(N)
    used = item >= 0
    src = np.where(used, item, 0)
    centre = 0.5 * (B0[src] + B1[src])  # (N, 4, 3)
    r = 0.5 * np.linalg.norm(B1[src] - B0[src], axis=2)
    # float32 storage: the radius rounded up past the rounding of the centre, so the
    # stored sphere still contains every light below
    c32 = centre.astype(np.float32)
    slack = np.linalg.norm(c32.astype(np.float64) - centre, axis=2)
    r32 = np.nextafter((r + slack).astype(np.float32), np.float32(np.inf))
    nodes["cx"], nodes["cy"], nodes["cz"] = c32[..., 0], c32[..., 1], c32[..., 2]
    nodes["radius"] = np.where(used, r32, 0)
    nodes["phi"] = np.where(used, PHI[src], 0)
    ax = AX[src]
    nodes["ax"], nodes["ay"], nodes["az"] = ax[..., 0], ax[..., 1], ax[..., 2]
    nodes["cos_o"] = np.where(used, np.cos(TO[src]), 1)
    nodes["sin_o"] = np.where(used, np.sin(TO[src]), 0)
    nodes["cos_e"] = np.where(used, np.cos(TE[src]), 1)
    nodes["child"] = np.where(codes == EMPTY, -1, codes)  # unused lanes have phi 0: never taken
    nodes["flags"] = np.where(used & TWO[src], _C["CLR_LIGHT_BVH_TWO_SIDED"], 0)
    paths = (path | (1 << (2 * depth))).astype(np.uint32)
    return nodes, paths


def light_bvh_importance(nodes: np.ndarray, x, n, use_normal: bool = True) -> np.ndarray:
    """Importance (float64, (N, 4)) of every lane of every node at shading point x
    with geometric normal n (unit, the side light arrives from): the numpy oracle of
    the device's light_bvh_importance4 (kernels/scene/light_bvh.h), same formulas and
    margins. ``use_normal = False`` drops the receiver's factor (a negative control for
    tests). See the device function for the definition."""
    x = np.asarray(x, np.float64)
    nn = np.asarray(n, np.float64)
    f = {k: nodes[k].astype(np.float64) for k in ("cx", "cy", "cz", "radius", "phi", "ax", "ay", "az", "cos_o",
                                                   "sin_o", "cos_e")}
    two = (nodes["flags"] & _C["CLR_LIGHT_BVH_TWO_SIDED"]) != 0
    eps = LIGHT_BVH_COS_MARGIN
    dx, dy, dz = x[0] - f["cx"], x[1] - f["cy"], x[2] - f["cz"]
    d2 = dx * dx + dy * dy + dz * dz
    r = f["radius"]
    r2 = r * r
    inside = d2 <= r2
    inv2 = 1.0 / np.maximum(np.maximum(d2, r2), 1e-12)
    inv = np.sqrt(inv2)  # 1 / d outside the sphere; inside, unused (cos_b = -1)
    sin_b = np.minimum(r * inv, 1.0)
    cos_b = np.where(inside, -1.0, np.sqrt(np.maximum(0.0, 1.0 - sin_b * sin_b)))
    sin_b = np.where(inside, 0.0, sin_b)
    cos_w = (f["ax"] * dx + f["ay"] * dy + f["az"] * dz) * inv
    cos_w = np.where(two, np.abs(cos_w), cos_w)
    sin_w = np.sqrt(np.maximum(0.0, 1.0 - cos_w**2))
    cos_o, sin_o = f["cos_o"], f["sin_o"]
    in_cone = cos_w >= cos_o
    cos_x = np.where(in_cone, 1.0, cos_w * cos_o + sin_w * sin_o)
    sin_x = np.where(in_cone, 0.0, sin_w * cos_o - cos_w * sin_o)
    cos_p = np.where(cos_x >= cos_b, 1.0, cos_x * cos_b + sin_x * sin_b)
    cos_i = -(nn[0] * dx + nn[1] * dy + nn[2] * dz) * inv
    sin_i = np.sqrt(np.maximum(0.0, 1.0 - cos_i**2))
    cos_ip = np.where(cos_i >= cos_b, 1.0, cos_i * cos_b + sin_i * sin_b)
    if not use_normal:
        cos_ip = np.ones_like(cos_ip)
    imp = f["phi"] * (np.maximum(cos_p, 0.0) + eps) * (np.maximum(cos_ip, 0.0) + eps) * inv2
    culled = (cos_p < f["cos_e"] - eps) | (cos_ip < -eps) | ~(imp > 0)
    return np.where(culled, 0.0, imp)


def light_bvh_pmf(nodes: np.ndarray, count: int, x, n, use_normal: bool = True) -> np.ndarray:
    """pmf (float64) of every light at (x, n) under the BVH sampler: the product along
    its path of the lane probabilities I_k / sum_j I_j, or phi_k / sum_j phi_j at a node
    whose lanes all have importance 0 (no light below reaches x: its samples are wasted
    either way, and this keeps the pmf a distribution over all lights, summing to 1)."""
    if count == 0:
        return np.zeros(0)
    imp = light_bvh_importance(nodes, x, n, use_normal)
    phi = nodes["phi"].astype(np.float64)
    s = imp.sum(axis=1, keepdims=True)
    prob = np.where(s > 0, imp / np.where(s > 0, s, 1.0), phi / phi.sum(axis=1, keepdims=True))
    node_p = np.zeros(nodes.size)
    node_p[0] = 1.0
    out = np.zeros(count)
    child = nodes["child"]
    for i in range(nodes.size):  # breadth-first: parents before children
        for k in range(4):
            c = child[i, k]
            if nodes["phi"][i, k] == 0:
                continue
            if c >= 0:
                node_p[c] = node_p[i] * prob[i, k]
            else:
                out[-1 - c] = node_p[i] * prob[i, k]
    return out
