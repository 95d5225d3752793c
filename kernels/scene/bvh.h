/* BVH2 traversal over BvhNode/Triangle buffers built by clrestir/bvh.py: closest hit,
 * any hit, a robust secondary-ray origin offset and a two-point visibility test.
 * Triangles are indexed in BVH order. t is parametric along dir (distance if dir is
 * unit). Stack overflows are counted in errors[CLR_ERR_STACK_OVERFLOW], once per ray. */
#ifndef CLR_BVH_H
#define CLR_BVH_H

#include "clr_layout.h"
#include "common/builtins.h"

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

/* Inlining attributes of the traversal; none under Oclgrind (common/builtins.h). */
#ifdef CLR_OCLGRIND
#define CLR_ALWAYS_INLINE
#define CLR_FLATTEN
#else
#define CLR_ALWAYS_INLINE __attribute__((always_inline))
#define CLR_FLATTEN __attribute__((flatten))
#endif

/* Traversal stack depth. The host build caps the tree depth below
 * CLR_BVH_STACK_SIZE (clrestir/bvh.py MAX_SAH_DEPTH); tests override this define to
 * force overflows. On overflow the farther child is dropped: the ray may then miss
 * geometry in that subtree (a hit it returns is still a real hit, maybe not the closest). */
#ifndef CLR_BVH_TRAVERSAL_STACK
#define CLR_BVH_TRAVERSAL_STACK CLR_BVH_STACK_SIZE
#endif

typedef struct {
    float t;      /* parametric distance along dir */
    float b1;     /* barycentric weight of v1 */
    float b2;     /* barycentric weight of v2 */
    int triangle; /* BVH-order index, -1 for no hit */
} Hit;

/* The end of every traversal (all tree widths): count a stack overflow once per ray
 * and write the closest hit; returns whether there is one. */
inline bool bvh_hit_out(Hit* hit, float t, float b1, float b2, int triangle, bool overflow, __global uint* errors)
{
    if (overflow)
        atomic_inc(&errors[CLR_ERR_STACK_OVERFLOW]);
    hit->t = t;
    hit->b1 = b1;
    hit->b2 = b2;
    hit->triangle = triangle;
    return triangle >= 0;
}

/* Per-ray constants of the watertight test (Woop, Benthin, Wald, JCGT 2013): the
 * axis kz where |dir| is largest becomes z, (kx, ky) = (kz+1, kz+2) mod 3; the shear
 * (sx, sy, sz) maps dir to (0, 0, 1). The paper also swaps kx and ky when dir[kz] < 0
 * to keep the winding; that only negates u, v, w, det and t*det exactly (no
 * contraction), which this two-sided test and its results do not see, so it is left out. */
typedef struct {
    int kz;
    float sx, sy, sz;
} BvhRay;

/* v with its components rotated to (v[kx], v[ky], v[kz]). */
inline float3 bvh_permute(float3 v, int kz)
{
    return kz == 0 ? (float3)(v.y, v.z, v.x) : (kz == 1 ? (float3)(v.z, v.x, v.y) : v);
}

inline BvhRay bvh_ray_setup(float3 dir)
{
    BvhRay r;
    float3 a = fabs(dir);
    r.kz = (a.x >= a.y && a.x >= a.z) ? 0 : (a.y >= a.z ? 1 : 2);
    float3 d = bvh_permute(dir, r.kz);
    r.sx = d.x / d.z;
    r.sy = d.y / d.z;
    r.sz = 1.0f / d.z;
    return r;
}

/* Watertight ray-triangle test. Returns 1 and sets *t, *b1, *b2 when the hit lies
 * in (0, tmax). Edges and vertices count as inside for both neighbours, so no ray
 * passes between triangles that share an edge. The three vertices are handled as
 * lanes of one vector: X, Y, Z hold the (permuted) x, y, z of a, b, c. This is the
 * one-triangle reference; traversal uses bvh_triangle4, which does the same
 * arithmetic per lane. */
inline bool bvh_triangle(BvhRay r, float4 org, float4 p0, float4 p1, float4 p2, float tmax, float* t, float* b1,
                         float* b2)
{
    /* Contraction would turn a*b - c*d into fma(a, b, -c*d), which is no longer the
     * exact negative of c*d - a*b: the two triangles of a shared edge would then
     * disagree on the edge's sign and a ray could slip between them. */
#pragma OPENCL FP_CONTRACT OFF
    float4 a = p0 - org, b = p1 - org, c = p2 - org;
    float4 X = (float4)(a.x, b.x, c.x, 0.0f);
    float4 Y = (float4)(a.y, b.y, c.y, 0.0f);
    float4 Z = (float4)(a.z, b.z, c.z, 0.0f);
    float4 PX = r.kz == 0 ? Y : (r.kz == 1 ? Z : X);
    float4 PY = r.kz == 0 ? Z : (r.kz == 1 ? X : Y);
    float4 PZ = r.kz == 0 ? X : (r.kz == 1 ? Y : Z);
    float4 SX = PX - r.sx * PZ; /* (ax, bx, cx, 0) */
    float4 SY = PY - r.sy * PZ; /* (ay, by, cy, 0) */
    /* (u, v, w) = (cx*by - cy*bx, ax*cy - ay*cx, bx*ay - by*ax) */
    float4 E = SX.zxyw * SY.yzxw - SY.zxyw * SX.yzxw;
#ifdef cl_khr_fp64
    /* An edge function that rounds to exactly 0 is recomputed in double, where the
     * products are exact, so that the sign decision is consistent. */
    if (E.x == 0.0f || E.y == 0.0f || E.z == 0.0f) {
        double ax = SX.x, bx = SX.y, cx = SX.z, ay = SY.x, by = SY.y, cy = SY.z;
        E = (float4)((float)(cx * by - cy * bx), (float)(ax * cy - ay * cx), (float)(bx * ay - by * ax), 0.0f);
    }
#endif
    int4 neg = E < 0.0f, pos = E > 0.0f;
    if ((neg.x | neg.y | neg.z) & (pos.x | pos.y | pos.z))
        return false;
    float det = E.x + E.y + E.z;
    if (det == 0.0f)
        return false;
    float4 P = E * (r.sz * PZ);
    float tt = P.x + P.y + P.z;
    /* Compare t*det against (0, tmax*det) with det's sign, before dividing. */
    float sgn = det < 0.0f ? -1.0f : 1.0f;
    if (tt * sgn <= 0.0f || tt * sgn >= tmax * fabs(det))
        return false;
    float inv = 1.0f / det;
    *t = tt * inv;
    *b1 = E.y * inv;
    *b2 = E.z * inv;
    return true;
}

/* Bit i set where lane i of m is negative (a set mask lane): one vmovmskps with SSE,
 * else (or with CLR_BVH_PORTABLE_MASKS, tests) a portable reduction. PoCL lowers
 * any() on a vector to one branch per lane. */
inline uint bvh_lane_bits4(int4 m)
{
#if defined(__SSE__) && !defined(CLR_BVH_PORTABLE_MASKS)
    return (uint)__builtin_ia32_movmskps(as_float4(m));
#else
    int4 b = (m >> 31) & (int4)(1, 2, 4, 8);
    int2 c = b.lo | b.hi;
    return (uint)(c.x | c.y);
#endif
}

/* Bit i set where lane i of m is negative (a set mask lane or a leaf's ~index):
 * one vmovmskps with AVX, else (or with CLR_BVH_PORTABLE_MASKS, tests) a portable
 * reduction. */
inline uint bvh_lane_bits8(int8 m)
{
#if defined(__AVX__) && !defined(CLR_BVH_PORTABLE_MASKS)
    return (uint)__builtin_ia32_movmskps256(as_float8(m));
#else
    int8 b = (m >> 31) & (int8)(1, 2, 4, 8, 16, 32, 64, 128);
    int4 a = b.lo | b.hi;
    int2 c = a.lo | a.hi;
    return (uint)(c.x | c.y);
#endif
}

/* The per-lane arithmetic of the watertight test (bvh_triangle's, in the same order),
 * shared by the leaf tests of every tree width (bvh_triangle4 here, bvh8_triangle8
 * in bvh8.h): from the sheared, permuted vertex coordinates of N = 4 or 8 triangles
 * relative to the origin (ax, ay of vertex a, ..., and PZ0..PZ2 their unsheared kz
 * coordinates) to the mask of lanes in `valid` hit in (0, tmax), with t*det, det,
 * and the edge functions V, W (the barycentrics times det). FP_CONTRACT off as in
 * bvh_triangle. One body for both widths (a macro: OpenCL C has no templates), so
 * each lane of either does exactly the same operations. */
#ifdef cl_khr_fp64
/* a * b - c * d per lane in double (the products of floats are exact there), rounded
 * to float: four lanes, the widest double vector that is passed in registers without
 * AVX-512 (double8 arguments and returns of the convert_ builtins changed the ABI,
 * and clang said so on every build). */
inline float4 bvh_edge_fp64x4(float4 a, float4 b, float4 c, float4 d)
{
    return convert_float4(convert_double4(a) * convert_double4(b) - convert_double4(c) * convert_double4(d));
}
#define CLR_BVH_EDGE_FP64_4(A, B, C, D) bvh_edge_fp64x4(A, B, C, D)
#define CLR_BVH_EDGE_FP64_8(A, B, C, D)                                                                                \
    ((float8)(bvh_edge_fp64x4((A).lo, (B).lo, (C).lo, (D).lo), bvh_edge_fp64x4((A).hi, (B).hi, (C).hi, (D).hi)))
/* As in bvh_triangle: a lane with an edge function of exactly 0 is recomputed in
 * double (that lane only, so the others keep their float values). */
#define CLR_BVH_EDGES_FP64(N)                                                                                          \
    int##N zero = (U == 0.0f) | (V == 0.0f) | (W == 0.0f);                                                             \
    if (bvh_lane_bits##N(zero & valid)) {                                                                              \
        U = select(U, CLR_BVH_EDGE_FP64_##N(cx, by, cy, bx), zero);                                                    \
        V = select(V, CLR_BVH_EDGE_FP64_##N(ax, cy, ay, cx), zero);                                                    \
        W = select(W, CLR_BVH_EDGE_FP64_##N(bx, ay, by, ax), zero);                                                    \
    }
#else
#define CLR_BVH_EDGES_FP64(N)
#endif
#define CLR_BVH_EDGES(N)                                                                                               \
    CLR_ALWAYS_INLINE inline int##N bvh_edges##N(                                                                     \
        BvhRay r, float##N ax, float##N bx, float##N cx, float##N ay, float##N by, float##N cy, float##N PZ0,          \
        float##N PZ1, float##N PZ2, int##N valid, float tmax, float##N* tt_out, float##N* det_out, float##N* v_out,    \
        float##N* w_out)                                                                                               \
    {                                                                                                                  \
        _Pragma("OPENCL FP_CONTRACT OFF")                                                                              \
        float##N U = cx * by - cy * bx;                                                                                \
        float##N V = ax * cy - ay * cx;                                                                                \
        float##N W = bx * ay - by * ax;                                                                                \
        CLR_BVH_EDGES_FP64(N)                                                                                          \
        valid &= ~(((U < 0.0f) | (V < 0.0f) | (W < 0.0f)) & ((U > 0.0f) | (V > 0.0f) | (W > 0.0f)));                 \
        float##N det = U + V + W;                                                                                      \
        valid &= det != 0.0f;                                                                                          \
        float##N tt = U * (r.sz * PZ0) + V * (r.sz * PZ1) + W * (r.sz * PZ2);                                         \
        /* t*det with det's sign taken off (bvh_triangle's tt * sgn: a sign flip  */ \
        /* is exact; lanes with det = -0 or NaN are already invalid)             */ \
        float##N ts = as_float##N(as_int##N(tt) ^ (as_int##N(det) & (int##N)(INT_MIN)));                              \
        valid &= (ts > 0.0f) & (ts < tmax * fabs(det));                                                                \
        *tt_out = tt;                                                                                                  \
        *det_out = det;                                                                                                \
        *v_out = V;                                                                                                    \
        *w_out = W;                                                                                                    \
        return valid;                                                                                                  \
    }
CLR_BVH_EDGES(4)
CLR_BVH_EDGES(8)
#undef CLR_BVH_EDGES
#undef CLR_BVH_EDGES_FP64
#undef CLR_BVH_EDGE_FP64_4
#undef CLR_BVH_EDGE_FP64_8

/* The watertight test of bvh_triangle on up to four triangles of a leaf at once,
 * one per vector lane: tris[first .. first+cnt), cnt in 1..4 (lanes >= cnt repeat
 * the first triangle and are masked). Every lane does exactly bvh_triangle's
 * arithmetic, in the same order. Lanes are tested against tmax; the caller accepts
 * them in lane order against its current closest hit (CLR_ACCEPT in bvh_traverse),
 * which reproduces the triangle-by-triangle loop bit for bit. FP_CONTRACT stays off
 * for the reason given in bvh_triangle. Returns the mask of lanes that hit. */
inline int4 bvh_triangle4(BvhRay r, float4 org, __global const Triangle* restrict tri, int cnt, float tmax,
                          float4* tt_out, float4* det_out, float4* v_out, float4* w_out)
{
#pragma OPENCL FP_CONTRACT OFF
    __global const Triangle* t0 = tri;
    __global const Triangle* t1 = tri + (cnt > 1 ? 1 : 0);
    __global const Triangle* t2 = tri + (cnt > 2 ? 2 : 0);
    __global const Triangle* t3 = tri + (cnt > 3 ? 3 : 0);
#define CLR_TRANSPOSE(V, X, Y, Z)                                                                                     \
    float4 X, Y, Z;                                                                                                    \
    {                                                                                                                  \
        float4 q0 = t0->V - org, q1 = t1->V - org, q2 = t2->V - org, q3 = t3->V - org;                                 \
        X = (float4)(q0.x, q1.x, q2.x, q3.x);                                                                          \
        Y = (float4)(q0.y, q1.y, q2.y, q3.y);                                                                          \
        Z = (float4)(q0.z, q1.z, q2.z, q3.z);                                                                          \
    }
    CLR_TRANSPOSE(v0, X0, Y0, Z0)
    CLR_TRANSPOSE(v1, X1, Y1, Z1)
    CLR_TRANSPOSE(v2, X2, Y2, Z2)
#undef CLR_TRANSPOSE
    int kz = r.kz;
    float4 PZ0 = kz == 0 ? X0 : (kz == 1 ? Y0 : Z0);
    float4 PZ1 = kz == 0 ? X1 : (kz == 1 ? Y1 : Z1);
    float4 PZ2 = kz == 0 ? X2 : (kz == 1 ? Y2 : Z2);
    float4 ax = (kz == 0 ? Y0 : (kz == 1 ? Z0 : X0)) - r.sx * PZ0;
    float4 bx = (kz == 0 ? Y1 : (kz == 1 ? Z1 : X1)) - r.sx * PZ1;
    float4 cx = (kz == 0 ? Y2 : (kz == 1 ? Z2 : X2)) - r.sx * PZ2;
    float4 ay = (kz == 0 ? Z0 : (kz == 1 ? X0 : Y0)) - r.sy * PZ0;
    float4 by = (kz == 0 ? Z1 : (kz == 1 ? X1 : Y1)) - r.sy * PZ1;
    float4 cy = (kz == 0 ? Z2 : (kz == 1 ? X2 : Y2)) - r.sy * PZ2;
    int4 valid = (int4)(0, 1, 2, 3) < (int4)(cnt);
    return bvh_edges4(r, ax, bx, cx, ay, by, cy, PZ0, PZ1, PZ2, valid, tmax, tt_out, det_out, v_out, w_out);
}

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

/* Pop the next subtree that can still hold a closer hit than best (entries whose
 * entry distance is beyond it are skipped): its node index, or -1 when the stack
 * is empty. Shared by the traversals of every tree width. */
inline int bvh_pop(const int* stack, const float* stack_t, int* sp, float best)
{
    while (*sp > 0) {
        --*sp;
        if (stack_t[*sp] <= best)
            return stack[*sp];
    }
    return -1;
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
    int stack[CLR_BVH_TRAVERSAL_STACK];
    float stack_t[CLR_BVH_TRAVERSAL_STACK];
    int sp = 0;
    bool overflow = false;
    float best = tmax;
    int found = -1;
    float fb1 = 0.0f, fb2 = 0.0f;
    int node = 0;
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

/* Ray origins on surfaces, from conservative floating-point error bounds (pbrt-v4,
 * Pharr, Jakob & Humphreys, "Physically Based Rendering" 4th ed., sec. 6.8): a point
 * computed on a triangle carries an error bound, and a ray leaving it starts off the
 * triangle's plane by at least (1) that bound projected on the normal, dot(|n|, err),
 * and (2) the error of the watertight test (bvh_edges) itself, so that it can report
 * neither the triangle it leaves nor the one it aims at. Both scale with the geometry
 * (coordinates' magnitude, triangle size, segment length), never with a fixed floor,
 * so a scene behaves the same at any translation and any scale.
 *
 * gamma(n) = n u / (1 - n u), u = 2^-24: the relative error of n float operations. */
#define CLR_GAMMA(n) ((float)(n) * 0x1p-24f / (1.0f - (float)(n) * 0x1p-24f))

/* (2) The traversal margin of a triangle of longest edge D and area A, seen from an
 * origin at distance at most R from its vertices (R = D for the triangle a ray leaves,
 * R = D + the segment's length for the one it aims at): bvh_edges works on
 * a_i = fl(v_i - o), which moves each vertex by <= u R per coordinate (the plane by
 * <= sqrt(3) u R); its sheared coordinates err by <= gamma(3) 2R, so each edge
 * function E_i by <= 8 gamma(3) R D, and t det = sum_i E_i z_i by <= 24 gamma(3) R D^2 |s_z|
 * (z_i spread by <= D |s_z| about the crossing, where the computed barycentrics sum
 * to 1). At the crossing point inside the triangle |t det| is 2 A h |s_z| for an origin
 * at distance h from the plane (det = 2 A |cos| |s_z|, unit d), so t has its true sign
 * once h > 12 gamma(3) R D^2 / A + sqrt(3) (gamma(3) + u) R. Doubled for the rounding
 * of det and of these bounds. Returned per unit of R: the slope k, margin = k R. A
 * sliver (D^2 / A huge) is capped at 2^-10 (its true margin would be larger: such a
 * triangle can still be re-hit; a zero-area one is never hit by the test at all). */
inline float bvh_margin_slope(float d2, float two_area)
{
    float k = 2.0f * (24.0f * CLR_GAMMA(3) * d2 / two_area + 1.7320508f * (CLR_GAMMA(3) + 0x1p-24f));
    return (two_area > 0.0f && k < 0x1p-10f) ? k : 0x1p-10f; /* also NaN / inf -> cap */
}

/* Squared longest edge of a triangle with edge vectors e1 = v1 - v0, e2 = v2 - v0. */
inline float bvh_longest_edge2(float3 e1, float3 e2)
{
    float3 e3 = e2 - e1;
    return fmax(fmax(dot(e1, e1), dot(e2, e2)), dot(e3, e3));
}

/* The point at barycentrics (b1, b2) of v1, v2 on triangle (v0, v1, v2), its unit
 * normal normalize(cross(v1 - v0, v2 - v0)) in *n (not flipped), and in *offset the
 * distance off the plane a ray leaving the point must start at (ray_offset).
 * From the barycentrics, not origin + t dir: that errs by ulps of |origin| and of t
 * along the ray, this only by the interpolation's rounding:
 * (1) |p - p*| <= gamma(7) (|b0 v0| + |b1 v1| + |b2 v2|) per coordinate, p* the exact
 * affine combination with the weights (b0, b1, b2) normalised to sum 1: gamma(3) for
 * the products and sums, gamma(2) for b0 = 1 - b1 - b2 (the weights sum to 1 within
 * 2u, which scales p), the rest for the rounding of the bound (pbrt-v4's gamma(7)
 * for its triangle hit points). Plus (2) the margin of the triangle itself, R = D. */
inline float3 bvh_hit_point(float3 v0, float3 v1, float3 v2, float b1, float b2, float3* n, float* offset)
{
    float b0 = 1.0f - b1 - b2;
    float3 p = b0 * v0 + b1 * v1 + b2 * v2;
    float3 err = CLR_GAMMA(7) * (fabs(b0 * v0) + fabs(b1 * v1) + fabs(b2 * v2));
    float3 e1 = v1 - v0, e2 = v2 - v0;
    float3 c = cross(e1, e2);
    float3 nn = normalize(c);
    float d2 = bvh_longest_edge2(e1, e2);
    *n = nn;
    *offset = dot(fabs(nn), err) + bvh_margin_slope(d2, length(c)) * sqrt(d2);
    return p;
}

/* A ray origin for a ray leaving surface point p off its plane: p + offset n with n
 * the unit normal on the side the ray leaves towards and offset from bvh_hit_point
 * (or light_at), then each moved coordinate rounded one more float away from the
 * surface (pbrt-v4 OffsetRayOrigin): the sum rounds to nearest, which may be back
 * towards the plane. Every coordinate with n != 0 moves by at least one float, so
 * the origin leaves the plane even where offset is 0.
 * CLR_TEST_RAY_OFFSET (tests only, a negative control): a fixed distance instead,
 * with no rounding away, as renderers with one global epsilon do. */
inline float clr_round_away(float x, float n)
{
    /* nextafter(x, n > 0 ? inf : -inf) by the bits (pip PoCL 3.0 calls nextafter out of
     * line; common/builtins.h): finite floats of one sign are ordered as their bit
     * patterns, so the neighbour is the pattern +-1, and +-0 steps to +-2^-149. */
    if (n == 0.0f || isinf(x) || isnan(x))
        return x;
    if (x == 0.0f)
        return n > 0.0f ? as_float(1) : as_float((int)0x80000001u);
    return as_float(as_int(x) + (((x > 0.0f) == (n > 0.0f)) ? 1 : -1));
}

inline float3 ray_offset(float3 p, float3 n, float offset)
{
#ifdef CLR_TEST_RAY_OFFSET
    return p + (float)(CLR_TEST_RAY_OFFSET) * n;
#else
    float3 o = p + offset * n;
    return (float3)(clr_round_away(o.x, n.x), clr_round_away(o.y, n.y), clr_round_away(o.z, n.z));
#endif
}

/* The offset segment between surface points p (normal np, offset op from
 * bvh_hit_point) and q (normal nq, offset oq and margin slope kq from light_at; nq = 0
 * for a punctual light, which is not moved) used by the visibility tests:
 * *origin + t * *dir, t in (0, 1). q is the end the segment aims at: its margin grows
 * with the segment's length (bvh_margin_slope, R = D + |q - p|). */
inline void bvh_visible_segment(float3 p, float3 np, float op, float3 q, float3 nq, float oq, float kq, float3* origin,
                                float3* dir)
{
    /* p moves off its surface towards q; then q moves off its surface towards the
     * moved p. Deciding q's side against po, not p, matters when p and q lie in one
     * plane (one triangle, a tessellated floor): there dot(nq, p - q) is rounding
     * noise whose sign is tied to dot(np, q - p), and the two independent choices
     * always put the ends on opposite sides, so the offset segment crossed the very
     * surface it lies in and reported it as the occluder. po is off the plane by more
     * than p's error, so dot(nq, po - q) has po's side. */
    float3 po = ray_offset(p, dot(np, q - p) < 0.0f ? -np : np, op);
    float3 d = fabs(q - po);
    float len = fmax(fmax(d.x, d.y), d.z); /* the R of bvh_margin_slope within sqrt(3) (in its doubling) */
    float3 qo = (nq.x == 0.0f && nq.y == 0.0f && nq.z == 0.0f)
                    ? q
                    : ray_offset(q, dot(nq, po - q) < 0.0f ? -nq : nq, oq + kq * len);
    *origin = po;
    *dir = qo - po; /* dir spans the offset segment, so t in (0, 1) is exactly the open segment */
}

/* The queries of a tree of width P (bvh: BVH2, bvh8: BVH8), on P##_traverse(nodes,
 * tris, origin, dir, tmax, any_hit, hit, errors) over NODE / TRI buffers; one body for
 * every width (a macro: OpenCL C has no templates):
 *   P##_intersect(nodes, tris, origin, dir, tmax, hit, errors): closest hit with t in (0, tmax);
 *   P##_occluded(nodes, tris, origin, dir, tmax, errors): any hit with t in (0, tmax);
 *   P##_visible(nodes, tris, p, np, op, q, nq, oq, kq, errors): 1 if the segment
 *     between surface points p (normal np, offset op) and q (normal nq, 0 for a
 *     punctual light; offset oq, margin slope kq) is unoccluded, both ends offset to
 *     their own side (bvh_visible_segment). */
#define CLR_BVH_QUERIES(P, NODE, TRI)                                                                                  \
    inline bool P##_intersect(__global const NODE* nodes, __global const TRI* tris, float3 origin, float3 dir,         \
                              float tmax, Hit* hit, __global uint* errors)                                             \
    {                                                                                                                  \
        return P##_traverse(nodes, tris, origin, dir, tmax, false, hit, errors);                                       \
    }                                                                                                                  \
    inline bool P##_occluded(__global const NODE* nodes, __global const TRI* tris, float3 origin, float3 dir,          \
                             float tmax, __global uint* errors)                                                        \
    {                                                                                                                  \
        Hit h;                                                                                                         \
        return P##_traverse(nodes, tris, origin, dir, tmax, true, &h, errors);                                         \
    }                                                                                                                  \
    inline bool P##_visible(__global const NODE* nodes, __global const TRI* tris, float3 p, float3 np, float op,       \
                            float3 q, float3 nq, float oq, float kq, __global uint* errors)                            \
    {                                                                                                                  \
        float3 o, d;                                                                                                   \
        bvh_visible_segment(p, np, op, q, nq, oq, kq, &o, &d);                                                         \
        return !P##_occluded(nodes, tris, o, d, 1.0f, errors);                                                         \
    }

CLR_BVH_QUERIES(bvh, BvhNode, Triangle)

#endif
