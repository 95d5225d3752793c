/* The light sampler that knows where the shading point is (light_sampler = bvh):
 * traversal of the light-bounds BVH built by clrestir.lights.build_light_bvh
 * (Conty Estevez & Kulla 2018; the design of pbrt-v4's BVHLightSampler). Takes the
 * LightBvhNode buffer (`light_tree`), the Light and AliasEntry buffers and a shading
 * point (x, n: n the geometric normal on the side light arrives from); produces a
 * LightPoint whose pdf is pmf(light | x, n) / area (triangles, area measure) or
 * pmf(light | x, n) (punctual, counting measure), and the same pdf for a given light
 * point (light_bvh_pdf), as every MIS weight and source pdf needs.
 *
 * The tree is 4-wide (LightBvhNode: the four children's bounds in float4 lanes, so one
 * vector evaluation bounds them all; depth ceil(log4 L)).
 *
 * pmf. At a node the traversal takes lane k with probability
 *     P(k) = I_k(x, n) / sum_j I_j(x, n)
 * (light_bvh_importance4; phi_k / sum_j phi_j when every importance is 0, so that the
 * pmf sums to 1 over all lights); a light's pmf is the product of P over its path
 * from the root. light_bvh_pmf walks the same path top-down (AliasEntry.bvh_path) and
 * multiplies the same floats in the same order, so the pmf it reports for a sampled
 * light is bit-identical to the sampler's.
 *
 * Zero pmf and MIS. A light gets pmf 0 only when a node on its path has importance
 * 0 while a sibling's is positive, i.e. (with the conservative bounds and margins
 * of the importance) when no point of that subtree emits towards x or all of it is
 * below x's horizon, where the DI integrand is 0. The light strategy then cannot
 * produce such a light point, and its pdf there is honestly 0: the balance /
 * mixture weights n_s p_s / sum_t n_t p_t stay a partition of unity at every y
 * (where p_light(y) = 0 the BSDF strategy's weight is 1), as long as the pdf that
 * enters the weight is the sampler's own, which light_bvh_pdf guarantees.
 *
 * Punctual lights are leaves too: a sphere of radius 0 (rounded up), the cone of all
 * directions for a point light, the outer cone for a spot.
 *
 * Precision. The traversal reuses one uniform, rescaled at each level (as pbrt-v4
 * does): a light's pick probability is its pmf to within about depth x 2^-24
 * absolute (the float grid of u.x). */
#ifndef CLR_LIGHT_BVH_H
#define CLR_LIGHT_BVH_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/lights.h"

/* clrestir.lights.LIGHT_BVH_COS_MARGIN: the cosine tests cull a subtree only when its
 * bound misses by more than this (rounding of the stored float32 bounds and of the
 * arithmetic below is ~1e-6), and each cosine factor is max(cos, 0) + margin. */
#define CLR_LIGHT_BVH_COS_MARGIN 1e-3f
/* Largest importance of one lane: four of them add up without overflow. */
#define CLR_LIGHT_BVH_MAX_IMPORTANCE 0x1p125f

/* float4 forms of the math the lane evaluation needs: common/builtins.h maps sqrt,
 * fmax, fmin, fabs and isnan to scalar clang builtins (see there why), which take no
 * vectors. Each is the IEEE operation per lane (max/min: of two non-NaN values).
 * sqrt, not __builtin_sqrtf: the same llvm.sqrt.f32 on PoCL (builtins.h), and
 * OpenCL's sqrt under Oclgrind, which has no llvm.sqrt intrinsic (.ci/oclgrind.sh).
 */
inline float4 clr_sqrt4(float4 v)
{
    return (float4)(sqrt(v.x), sqrt(v.y), sqrt(v.z), sqrt(v.w));
}
inline float4 clr_max4(float4 a, float4 b)
{
    return b > a ? b : a;
}
inline float4 clr_min4(float4 a, float4 b)
{
    return b < a ? b : a;
}
inline float4 clr_abs4(float4 v)
{
    return as_float4(as_uint4(v) & (uint4)(0x7fffffffu));
}

/* Importance of the four children of `nd` at (x, n), one lane each: an estimate of the
 * irradiance the lights below send to x,
 *     I = phi (max(cos theta_p, 0) + m) (max(cos theta_i, 0) + m) / max(d^2, r^2),
 * with d the distance from x to the child's bounding-sphere centre c, r its radius,
 * theta_b = asin(r / d) the half-angle of the sphere seen from x (pi, no direction
 * bound, when x is inside it), theta_p = max(0, theta_w - theta_o - theta_b) the least
 * angle between the normal cone (axis, theta_o) and a direction from the sphere to x
 * (theta_w: from the axis to x - c; |cos| for two-sided cones), theta_i =
 * max(0, angle(n, c - x) - theta_b) the least angle between n and a direction to the
 * sphere, m the margin. 0 when theta_p > theta_e or theta_i > pi/2 by more than the
 * margin (no light below emits towards x, or all of it is below x's horizon, where the
 * DI integrand is 0), and in unused lanes (phi 0). Each lane is a bound of its own, so
 * any positive values would keep the estimators unbiased: only the zeros must be
 * conservative. The numpy oracle is clrestir.lights.light_bvh_importance. */
inline float4 light_bvh_importance4(__global const LightBvhNode* nd, float3 x, float3 n)
{
    /* no fused multiply-adds: the sampler and light_bvh_pmf inline this at different
     * places and must compute the same bits */
#pragma OPENCL FP_CONTRACT OFF
    float4 dx = x.x - nd->cx, dy = x.y - nd->cy, dz = x.z - nd->cz;
    float4 d2 = dx * dx + dy * dy + dz * dz;
    float4 r = nd->radius;
    float4 r2 = r * r;
    int4 inside = d2 <= r2;
    /* inv2 = 1 / max(d^2, r^2); outside the sphere inv = 1 / d and (dx, dy, dz) * inv
     * is the unit direction from c to x. Inside, inv = 1 / r <= 1 / d keeps every
     * cosine below in [-1, 1] and finite, and cos_b = -1 makes both angle tests pass
     * whatever they are. */
    float4 inv2 = 1.0f / clr_max4(clr_max4(d2, r2), (float4)(CLR_MIN_DIST2));
    float4 inv = clr_sqrt4(inv2);
    float4 sin_b = ((inside) ? (float4)(0.0f) : clr_min4(r * inv, (float4)(1.0f)));
    float4 cos_b = ((inside) ? (float4)(-1.0f) : clr_sqrt4(clr_max4((float4)(0.0f), 1.0f - sin_b * sin_b)));
    float4 cos_w = (nd->ax * dx + nd->ay * dy + nd->az * dz) * inv;
    cos_w = (((nd->flags & CLR_LIGHT_BVH_TWO_SIDED) != (uint4)(0u)) ? clr_abs4(cos_w) : cos_w);
    float4 sin_w = clr_sqrt4(clr_max4((float4)(0.0f), 1.0f - cos_w * cos_w));
    float4 cos_o = nd->cos_o, sin_o = nd->sin_o;
    /* theta_x = max(0, theta_w - theta_o), then theta_p = max(0, theta_x - theta_b) */
    int4 in_cone = cos_w >= cos_o;
    float4 cos_x = ((in_cone) ? (float4)(1.0f) : cos_w * cos_o + sin_w * sin_o);
    float4 sin_x = ((in_cone) ? (float4)(0.0f) : sin_w * cos_o - cos_w * sin_o);
    float4 cos_p = ((cos_x >= cos_b) ? (float4)(1.0f) : cos_x * cos_b + sin_x * sin_b);
    /* receiver: theta_i' = max(0, theta_i - theta_b), theta_i from n to c - x */
    float4 cos_i = -(n.x * dx + n.y * dy + n.z * dz) * inv;
    float4 sin_i = clr_sqrt4(clr_max4((float4)(0.0f), 1.0f - cos_i * cos_i));
    float4 cos_ip = ((cos_i >= cos_b) ? (float4)(1.0f) : cos_i * cos_b + sin_i * sin_b);
    float m = CLR_LIGHT_BVH_COS_MARGIN;
    float4 imp = nd->phi * (clr_max4(cos_p, (float4)(0.0f)) + m) * (clr_max4(cos_ip, (float4)(0.0f)) + m) * inv2;
    int4 culled = (cos_p < nd->cos_e - m) | (cos_ip < -m) | (imp != imp) | (imp <= 0.0f);
    return ((culled) ? (float4)(0.0f) : clr_min4(imp, (float4)(CLR_LIGHT_BVH_MAX_IMPORTANCE)));
}

/* The lane probabilities of node `nd` at (x, n): I_k / sum_j I_j, or phi_k / sum_j
 * phi_j when every lane's importance is 0 (see the header). */
inline float4 light_bvh_lane_probs(__global const LightBvhNode* nd, float3 x, float3 n)
{
    float4 w = light_bvh_importance4(nd, x, n);
    float s = (w.x + w.y) + (w.z + w.w);
    if (!(s > 0.0f)) {
        w = nd->phi;
        s = (w.x + w.y) + (w.z + w.w);
    }
    return w / s;
}

inline float clr_lane(float4 v, uint k)
{
    return k == 0u ? v.x : k == 1u ? v.y : k == 2u ? v.z : v.w;
}

inline int clr_lane_int(int4 v, uint k)
{
    return k == 0u ? v.x : k == 1u ? v.y : k == 2u ? v.z : v.w;
}

/* The light point of `light` at (u, v) with the BVH sampler's pdf in its measure,
 * given the pmf. */
CLR_ALWAYS_INLINE inline LightPoint light_bvh_point(__global const Light* lights, __global const AliasEntry* alias,
                                                    int light, float u, float v, float pmf)
{
    LightPoint lp = light_at(lights, alias, light, u, v);
    if (lp.light >= 0)
        lp.pdf = lp.delta ? pmf : pmf / lights[light].area; /* pmf times the uniform area density 1/A */
    if (!(lp.pdf > 0.0f))
        return light_point_invalid();
    return lp;
}

/* One level of the traversal: at `*node`, take the lane whose interval [lo, lo + p_k)
 * of the cumulative lane probabilities holds *ux (the last lane with p > 0 takes the
 * rounding remainder; lanes with p = 0 never), multiply its probability into *pmf,
 * rescale *ux to a fresh uniform on it, and move to its child: *light >= 0 once that is
 * a leaf. */
CLR_ALWAYS_INLINE inline void light_bvh_step(__global const LightBvhNode* tree, float3 x, float3 n, int* node,
                                             int* light, float* pmf, float* ux)
{
    float4 p = light_bvh_lane_probs(tree + *node, x, n);
    uint last = p.w > 0.0f ? 3u : p.z > 0.0f ? 2u : p.y > 0.0f ? 1u : 0u;
    uint k = 0u;
    float lo = 0.0f;
    for (; k < last; ++k) {
        float pk = clr_lane(p, k);
        if (*ux < lo + pk)
            break;
        lo += pk;
    }
    float pk = clr_lane(p, k);
    *pmf *= pk;
    *ux = clamp((*ux - lo) / pk, 0.0f, CLR_ONE_MINUS_EPS);
    int c = clr_lane_int(tree[*node].child, k);
    if (c < 0)
        *light = -1 - c;
    else
        *node = c;
}

/* Sample a light point at (x, n): u.x drives the traversal (rescaled at each level
 * to a fresh uniform on the lane taken), (u.y, u.z) are the warp coordinates. */
CLR_ALWAYS_INLINE inline LightPoint light_bvh_sample(__global const LightBvhNode* tree,
                                                     __global const Light* lights,
                                                     __global const AliasEntry* alias, uint count, float3 x,
                                                     float3 n, float3 u)
{
    if (count == 0u)
        return light_point_invalid();
    int node = 0, light = -1;
    float pmf = 1.0f, ux = u.x;
    for (uint depth = 0u; depth < 16u && light < 0; ++depth)
        light_bvh_step(tree, x, n, &node, &light, &pmf, &ux);
    if (light < 0 || (uint)light >= count)
        return light_point_invalid(); /* a malformed tree: never with build_light_bvh's */
    return light_bvh_point(lights, alias, light, u.y, u.z, pmf);
}

/* pmf(light | x, n): the product of the same lane probabilities, in the same order,
 * along the light's path (AliasEntry.bvh_path: 2 bits per level under a leading 1). */
inline float light_bvh_pmf(__global const LightBvhNode* tree, __global const AliasEntry* alias, uint count,
                           int light, float3 x, float3 n)
{
    if (light < 0 || (uint)light >= count)
        return 0.0f;
    uint path = alias[light].bvh_path;
    int node = 0;
    float pmf = 1.0f;
    for (uint depth = 0u; depth < 16u && path > 1u; ++depth, path >>= 2) {
        uint k = path & 3u;
        pmf *= clr_lane(light_bvh_lane_probs(tree + node, x, n), k);
        int c = clr_lane_int(tree[node].child, k);
        if (c < 0)
            return (path == (4u | k) && -1 - c == light) ? pmf : 0.0f;
        node = c;
    }
    return 0.0f; /* the path did not end at the light: a malformed table */
}

/* The pdf light_bvh_sample would report for light point lp at (x, n). */
inline float light_bvh_pdf(__global const LightBvhNode* tree, __global const Light* lights,
                           __global const AliasEntry* alias, uint count, LightPoint lp, float3 x, float3 n)
{
    if (lp.light < 0 || !(lp.pdf > 0.0f))
        return 0.0f;
    float pmf = light_bvh_pmf(tree, alias, count, lp.light, x, n);
    return lp.delta ? pmf : pmf / lights[lp.light].area;
}

/* The sampler code of a frame: FrameParams.light_sampler, or the negative control
 * CLR_LIGHT_SAMPLER_BVH_POWER_PDF (test flag CLR_TEST_BVH_POWER_PDF: samples from the
 * BVH, but light_sampler_pdf reports light_at's power pdf, the bug of a weight that
 * forgets which sampler produced the candidates). */
inline uint light_sampler_mode(__global const FrameParams* p)
{
    uint s = p->light_sampler;
    return (s == CLR_LIGHT_SAMPLER_BVH && (p->test_flags & CLR_TEST_BVH_POWER_PDF)) ? CLR_LIGHT_SAMPLER_BVH_POWER_PDF
                                                                                    : s;
}

/* The light sampler chosen by FrameParams.light_sampler. With
 * CLR_LIGHT_SAMPLER_POWER these are exactly light_sample and lp.pdf (frames
 * bit-identical to the alias table's); with CLR_LIGHT_SAMPLER_BVH the light-bounds
 * BVH at the shading point (x, n). */
CLR_ALWAYS_INLINE inline LightPoint light_sampler_sample(uint sampler, __global const LightBvhNode* tree,
                                                         __global const Light* lights,
                                                         __global const AliasEntry* alias, uint count, float3 x,
                                                         float3 n, float3 u)
{
    if (sampler != CLR_LIGHT_SAMPLER_POWER)
        return light_bvh_sample(tree, lights, alias, count, x, n, u);
    return light_sample(lights, alias, count, u);
}

/* The pdf of light point lp (from light_at or light_sampler_sample) under the
 * sampler at (x, n), in lp's measure (area: triangles; counting: punctual). */
inline float light_sampler_pdf(uint sampler, __global const LightBvhNode* tree, __global const Light* lights,
                               __global const AliasEntry* alias, uint count, LightPoint lp, float3 x, float3 n)
{
    if (sampler == CLR_LIGHT_SAMPLER_BVH)
        return light_bvh_pdf(tree, lights, alias, count, lp, x, n);
    return lp.pdf;
}

#endif
