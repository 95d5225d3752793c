/* Ray-triangle intersection: the watertight test (Woop, Benthin, Wald, JCGT 2013) on
 * one triangle (bvh_triangle, the reference) and per vector lane on four or eight at
 * once (bvh_triangle4 here for BVH2 leaves, bvh8_triangle8 in bvh8.h), all doing the
 * same arithmetic in the same order, so every tree width reports the same hits at the
 * same t. Triangles are indexed in BVH order; t is parametric along dir (distance if
 * dir is unit). The lane-mask helpers (bvh_lane_bits4/8) live here beside the tests
 * that produce the masks. */
#ifndef CLR_TRIANGLE_H
#define CLR_TRIANGLE_H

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
 * them in lane order against its current closest hit (CLR_ACCEPT in bvh2.h's bvh_traverse),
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

#endif
