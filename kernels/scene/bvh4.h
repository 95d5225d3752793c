/* BVH4 traversal (prototype) over Bvh4Node/Triangle buffers built by clrestir/bvh4.py:
 * closest hit and any hit with the semantics of bvh_intersect / bvh_occluded
 * (kernels/scene/bvh.h), whose watertight leaf test (bvh_triangle4) it reuses, so a
 * ray hits the same triangles at the same t. Only the visiting order differs: of two
 * triangles hit at exactly the same t, either may be reported. Stack overflows are
 * counted in errors[CLR_ERR_STACK_OVERFLOW], once per ray. */
#ifndef CLR_BVH4_H
#define CLR_BVH4_H

#include "clr_layout.h"
#include "scene/bvh.h"

/* Bvh4Node: clrestir/layout.py BVH4_NODE (bounds[0..5] = min x, y, z, max x, y, z lanes). */

/* A node pushes up to 3 children per level: the host tree keeps 3 * (depth - 1) below
 * this for the meshes used so far; tests override it to force overflows. On overflow
 * a child is dropped (a hit returned is still a real hit, maybe not the closest). */
#ifndef CLR_BVH4_TRAVERSAL_STACK
#define CLR_BVH4_TRAVERSAL_STACK CLR_BVH_STACK_SIZE
#endif

/* Prefetch of a child node's two cache lines when it is pushed or picked next (see
 * bvh8.h; PoCL's prefetch() is a no-op): 1.01-1.07x at 99 k triangles. */
#if defined(__has_builtin)
#if __has_builtin(__builtin_prefetch)
#define CLR4_PREFETCH_NODE(P)                                                                                          \
    {                                                                                                                  \
        __global const char* p_ = (__global const char*)(P);                                                           \
        __builtin_prefetch(p_);                                                                                        \
        __builtin_prefetch(p_ + 64);                                                                                   \
    }
#endif
#endif
#ifndef CLR4_PREFETCH_NODE
#define CLR4_PREFETCH_NODE(P)
#endif

/* Sort four int keys ascending (network (0,1)(2,3)(0,2)(1,3)(1,2), branch-free). */
inline int4 bvh4_sort4(int4 k)
{
    int4 b = k.yxwz;
    k = select(min(k, b), max(k, b), (int4)(0, -1, 0, -1));
    b = k.zwxy;
    k = select(min(k, b), max(k, b), (int4)(0, 0, -1, -1));
    b = k.xzyw;
    k = select(min(k, b), max(k, b), (int4)(0, 0, -1, 0));
    return k;
}

/* v[i] for i in 0..3 without a trip through private memory */
inline int bvh4_lane(int4 v, int i)
{
    return i == 0 ? v.x : (i == 1 ? v.y : (i == 2 ? v.z : v.w));
}

inline bool bvh4_traverse(__global const Bvh4Node* restrict nodes, __global const Triangle* restrict tris,
                          float3 org, float3 dir, float tmax, bool any_hit, Hit* hit, __global uint* errors)
{
    BvhRay r = bvh_ray_setup(dir);
    float4 o4 = (float4)(org, 0.0f);
    float3 inv = 1.0f / dir;
    float4 ox = (float4)(org.x), oy = (float4)(org.y), oz = (float4)(org.z);
    float4 ix = (float4)(inv.x), iy = (float4)(inv.y), iz = (float4)(inv.z);
    /* near / far plane of each axis by the sign of dir (-0 counts as negative, as in
     * bvh_box2): float4 offsets into the node (bounds[0] .. bounds[5] = 0 .. 5) */
    int nx = signbit(dir.x) ? 3 : 0, ny = signbit(dir.y) ? 4 : 1, nz = signbit(dir.z) ? 5 : 2;
    int fx = nx ^ 3, fy = ((ny - 1) ^ 3) + 1, fz = ((nz - 2) ^ 3) + 2;
    int stack[CLR_BVH4_TRAVERSAL_STACK];
    float stack_t[CLR_BVH4_TRAVERSAL_STACK];
    int sp = 0;
    bool overflow = false;
    float best = tmax;
    int found = -1;
    float fb1 = 0.0f, fb2 = 0.0f;
    int node = 0;
    for (;;) {
        __global const float4* b = (__global const float4*)(nodes + node);
        /* slab test of the four children, same arithmetic and NaN rule as bvh_box2:
         * ordered comparisons skip a NaN lane (origin on the slab plane of a
         * parallel axis), and far is scaled by 1 + 2*gamma(3) */
        float4 tnx = (b[nx] - ox) * ix, tfx = (b[fx] - ox) * ix;
        float4 tny = (b[ny] - oy) * iy, tfy = (b[fy] - oy) * iy;
        float4 tnz = (b[nz] - oz) * iz, tfz = (b[fz] - oz) * iz;
        float4 tn = (float4)(0.0f), tf = (float4)(best);
        tn = tnx > tn ? tnx : tn;
        tf = tfx < tf ? tfx : tf;
        tn = tny > tn ? tny : tn;
        tf = tfy < tf ? tfy : tf;
        tn = tnz > tn ? tnz : tn;
        tf = tfz < tf ? tfz : tf;
        int4 ch = as_int4(b[6]);
        int4 cnt = as_int4(b[7]);
        int4 h = (tn <= tf * 1.00000036f) & ((ch >= 0) | (cnt > 0));
        int next = -1;
        /* a lane count, not any(): PoCL lowers any() to a chain of branches */
        int2 h2 = h.lo + h.hi;
        int nh = -(h2.x + h2.y);
        if (nh > 0) {
            /* keys: entry distance (>= 0, so its bits order as ints) with the lane in
             * the two low bits (t rounded down by <= 3 ulps: culling stays
             * conservative); missed lanes sort last */
            int4 key = select((int4)(INT_MAX), (as_int4(tn) & (int4)(~3)) | (int4)(0, 1, 2, 3), h);
            if (nh > 1)
                key = bvh4_sort4(key);
            else
                key.x = min(min(key.x, key.y), min(key.z, key.w));
            int pend[4];
            float pend_t[4];
            int np = 0;
            for (int j = 0; j < nh; ++j) {
                int kj = key.x;
                key = key.yzwx; /* the next key in .x */
                int lane = kj & 3;
                float tc = as_float(kj & ~3);
                if (tc > best)
                    break; /* sorted: the rest are farther */
                int c = bvh4_lane(ch, lane);
                if (c >= 0) {
                    CLR4_PREFETCH_NODE(nodes + c)
                    pend[np] = c;
                    pend_t[np] = tc;
                    ++np;
                    continue;
                }
                int first = ~c;
                uint k = (uint)bvh4_lane(cnt, lane);
                for (uint i = 0; i < k; i += 4) {
                    float4 tt, det, vv, ww;
                    int cntl = min((int)(k - i), 4);
                    int4 m = bvh_triangle4(r, o4, tris + first + i, cntl, best, &tt, &det, &vv, &ww);
                    if (!any(m))
                        continue;
#define CLR4_ACCEPT(L, I)                                                                                              \
    if (m.L && tt.L * (det.L < 0.0f ? -1.0f : 1.0f) < best * fabs(det.L)) {                                            \
        float invd = 1.0f / det.L;                                                                                     \
        best = tt.L * invd; fb1 = vv.L * invd; fb2 = ww.L * invd;                                                       \
        found = first + (int)i + I;                                                                                     \
        if (any_hit)                                                                                                    \
            goto done;                                                                                                  \
    }
                    CLR4_ACCEPT(x, 0)
                    CLR4_ACCEPT(y, 1)
                    CLR4_ACCEPT(z, 2)
                    CLR4_ACCEPT(w, 3)
#undef CLR4_ACCEPT
                }
            }
            if (np > 0) {
                next = pend[0];
                /* the others far to near, so the nearest of them is popped first */
                for (int j = np - 1; j >= 1; --j) {
                    if (pend_t[j] > best)
                        continue;
                    if (sp < CLR_BVH4_TRAVERSAL_STACK) {
                        stack[sp] = pend[j];
                        stack_t[sp] = pend_t[j];
                        ++sp;
                    } else {
                        overflow = true;
                    }
                }
                if (pend_t[0] > best)
                    next = -1;
            }
        }
        if (next >= 0) {
            node = next;
            continue;
        }
        node = -1;
        while (sp > 0) {
            --sp;
            if (stack_t[sp] <= best) {
                node = stack[sp];
                break;
            }
        }
        if (node < 0)
            break;
    }
done:
    return bvh_hit_out(hit, best, fb1, fb2, found, overflow, errors);
}

/* Closest hit with t in (0, tmax). */
inline bool bvh4_intersect(__global const Bvh4Node* nodes, __global const Triangle* tris, float3 origin, float3 dir,
                           float tmax, Hit* hit, __global uint* errors)
{
    return bvh4_traverse(nodes, tris, origin, dir, tmax, false, hit, errors);
}

/* Any hit with t in (0, tmax). */
inline bool bvh4_occluded(__global const Bvh4Node* nodes, __global const Triangle* tris, float3 origin, float3 dir,
                          float tmax, __global uint* errors)
{
    Hit h;
    return bvh4_traverse(nodes, tris, origin, dir, tmax, true, &h, errors);
}

/* 1 if the segment between surface points p and q is unoccluded (see bvh_visible). */
inline bool bvh4_visible(__global const Bvh4Node* nodes, __global const Triangle* tris, float3 p, float3 np,
                         float3 q, float3 nq, __global uint* errors)
{
    float3 o, d;
    bvh_visible_segment(p, np, q, nq, &o, &d);
    return !bvh4_occluded(nodes, tris, o, d, 1.0f, errors);
}

#endif
