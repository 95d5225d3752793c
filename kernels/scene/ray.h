/* Rays leaving surfaces: hit points with their floating-point error bounds
 * (bvh_hit_point), the traversal margin of a triangle (bvh_margin_slope), ray origins
 * moved off a surface (ray_offset) and the offset segment between two surface points
 * that every visibility query traces (bvh_visible_segment). Geometry only: no buffers
 * and no traversal (bvh.h's queries take these origins). */
#ifndef CLR_RAY_H
#define CLR_RAY_H

#include "clr_layout.h"
#include "common/builtins.h"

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

/* The point at barycentrics (b1, b2) of v1, v2 on triangle (v0, v1, v2): bvh_hit_point's
 * point alone, for callers that need neither its normal nor its offset. */
inline float3 bvh_hit_position(float3 v0, float3 v1, float3 v2, float b1, float b2)
{
    float b0 = 1.0f - b1 - b2;
    return b0 * v0 + b1 * v1 + b2 * v2;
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
    float3 p = bvh_hit_position(v0, v1, v2, b1, b2);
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

#endif
