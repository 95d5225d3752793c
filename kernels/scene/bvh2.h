/* BVH2 traversal over BvhNode / Triangle buffers built by clrestir.accel.build_bvh:
 * bvh_intersect, bvh_occluded and bvh_visible (the query interface: scene/bvh.h).
 * Used by clrestir.accel.device.trace, the benchmarks and as the tests' reference for
 * the BVH8 (scene/bvh8.h) that the renderer's passes traverse. */
#ifndef CLR_BVH2_H
#define CLR_BVH2_H

#include "clr_layout.h"
#include "scene/bvh.h"
#include "scene/triangle.h"

/* Slab test of both children of a node at once (lanes 0-3 left, 4-7 right; w unused)
 * against [lo, hi], with the far distance scaled by 1 + 2*gamma(3) (Ize 2013,
 * pbrt-v4) so rounding never culls a box that a triangle inside it hits. The near
 * plane of each axis is picked by the sign of dir (neg: lanes where it is negative,
 * -0 included), so near <= far per axis and no min/max of the two is needed.
 * inv_dir = 1/dir may hold +-inf; 0*inf = NaN then arises only for an origin on a
 * slab plane of an axis the ray runs parallel to. That slab contains the whole ray
 * (an axis-aligned ray along a box face, as in a Cornell box), so the lane must not
 * cull: the ordered comparisons below (x > acc ? x : acc) skip a NaN lane, i.e. treat
 * it as (-inf, +inf). Sets *tl, *tr to the entry distances. */
inline int2 bvh_box2(float8 org, float8 inv_dir, int8 neg, float8 lo, float8 hi, float tmax, float* tl, float* tr)
{
    /* bitwise blends: PoCL lowers select() on float8 to slower code */
    int8 l = as_int8(lo), h = as_int8(hi);
    float8 tn = (as_float8((l & ~neg) | (h & neg)) - org) * inv_dir;
    float8 tf = (as_float8((h & ~neg) | (l & neg)) - org) * inv_dir;
    float nl = 0.0f, nr = 0.0f, fl = tmax, fr = tmax;
    nl = tn.s0 > nl ? tn.s0 : nl;
    nr = tn.s4 > nr ? tn.s4 : nr;
    fl = tf.s0 < fl ? tf.s0 : fl;
    fr = tf.s4 < fr ? tf.s4 : fr;
    nl = tn.s1 > nl ? tn.s1 : nl;
    nr = tn.s5 > nr ? tn.s5 : nr;
    fl = tf.s1 < fl ? tf.s1 : fl;
    fr = tf.s5 < fr ? tf.s5 : fr;
    nl = tn.s2 > nl ? tn.s2 : nl;
    nr = tn.s6 > nr ? tn.s6 : nr;
    fl = tf.s2 < fl ? tf.s2 : fl;
    fr = tf.s6 < fr ? tf.s6 : fr;
    *tl = nl;
    *tr = nr;
    return (int2)(nl <= fl * 1.00000036f, nr <= fr * 1.00000036f);
}

/* Shared traversal: closest-child first, leaves intersected when their parent is
 * visited, inner children on an explicit stack with their entry distance (popped
 * entries beyond the current closest hit are skipped). any_hit: stop at the first hit. */
inline bool bvh_traverse(__global const BvhNode* restrict nodes, __global const Triangle* restrict tris, float3 org,
                         float3 dir, float tmax, bool any_hit, Hit* hit, __global uint* errors)
{
    BvhRay r = bvh_ray_setup(dir);
    float4 o4 = (float4)(org, 0.0f);
    float4 inv4 = (float4)(1.0f / dir, 0.0f);
    int4 neg4 = (int4)(signbit(dir.x) ? -1 : 0, signbit(dir.y) ? -1 : 0, signbit(dir.z) ? -1 : 0, 0);
    float8 o8 = (float8)(o4, o4), inv8 = (float8)(inv4, inv4);
    int8 neg8 = (int8)(neg4, neg4);
    CLR_BVH_TRAVERSAL_STATE(CLR_BVH_TRAVERSAL_STACK, tmax);
    for (;;) {
        __global const BvhNode* nd = nodes + node;
        float tl, tr;
        int2 h = bvh_box2(o8, inv8, neg8, (float8)(nd->lmin, nd->rmin), (float8)(nd->lmax, nd->rmax), best, &tl, &tr);
        int4 ch = vload4(0, &nd->left); /* left, right, left_count, right_count */
        bool hl = h.x && (ch.x >= 0 || ch.z > 0);
        bool hr = h.y && (ch.y >= 0 || ch.w > 0);
        int c0 = ch.x, c1 = ch.y;
        uint k0 = ch.z, k1 = ch.w;
        float t0 = tl, t1 = tr;
        bool h0 = hl, h1 = hr;
        if (hl && hr && tr < tl) { /* visit the nearer child first */
            c0 = ch.y; c1 = ch.x; k0 = ch.w; k1 = ch.z;
            t0 = tr; t1 = tl;
        }
        int next = -1;
        for (int side = 0; side < 2; ++side) {
            bool hs = side == 0 ? h0 : h1;
            int c = side == 0 ? c0 : c1;
            uint k = side == 0 ? k0 : k1;
            float tc = side == 0 ? t0 : t1;
            if (!hs || tc > best)
                continue;
            if (c < 0) {
                int first = ~c;
                for (uint i = 0; i < k; i += 4) {
                    float4 tt, det, vv, ww;
                    int cnt = min((int)(k - i), 4);
                    int4 m = bvh_triangle4(r, o4, tris + first + i, cnt, best, &tt, &det, &vv, &ww);
                    if (!any(m))
                        continue;
                    /* accept lanes in order against the current closest hit */
#define CLR_ACCEPT(L)                                                                                                  \
    if (m.L && tt.L * (det.L < 0.0f ? -1.0f : 1.0f) < best * fabs(det.L)) {                                            \
        float inv = 1.0f / det.L;                                                                                      \
        best = tt.L * inv; fb1 = vv.L * inv; fb2 = ww.L * inv;                                                         \
        found = first + (int)i + CLR_LANE_##L;                                                                         \
        if (any_hit)                                                                                                   \
            goto done;                                                                                                 \
    }
#define CLR_LANE_x 0
#define CLR_LANE_y 1
#define CLR_LANE_z 2
#define CLR_LANE_w 3
                    CLR_ACCEPT(x)
                    CLR_ACCEPT(y)
                    CLR_ACCEPT(z)
                    CLR_ACCEPT(w)
#undef CLR_ACCEPT
                }
            } else if (next < 0) {
                next = c;
            } else if (sp < CLR_BVH_TRAVERSAL_STACK) {
                stack[sp] = c; stack_t[sp] = tc; ++sp;
            } else {
                overflow = true; /* the farther child is dropped (see above) */
            }
        }
        if (next >= 0) {
            node = next;
            continue;
        }
        node = bvh_pop(stack, stack_t, &sp, best);
        if (node < 0)
            break;
    }
done:
    return bvh_hit_out(hit, best, fb1, fb2, found, overflow, errors);
}

/* bvh_intersect, bvh_occluded, bvh_visible: the interface in scene/bvh.h */
CLR_BVH_QUERIES(bvh, BvhNode, Triangle)

#endif
