/* The light sampler that knows where the shading point is (light_sampler = bvh):
 * traversal of the light-bounds BVH built by clrestir.lights.build_light_bvh
 * (Conty Estevez & Kulla 2018; the design of pbrt-v4's BVHLightSampler). Takes the
 * LightBvhNode buffer (`light_tree`), the Light and AliasEntry buffers and a shading
 * point (x, n: n the geometric normal on the side light arrives from); produces a
 * LightPoint whose pdf is pmf(light | x, n) / area (triangles, area measure) or
 * pmf(light | x, n) (punctual, counting measure), and the same pdf for a given light
 * point (light_bvh_pdf), as every MIS weight and source pdf needs.
 *
 * pmf. At an internal node the traversal takes child c with probability
 *     P(c) = I_c(x, n) / (I_left + I_right)
 * (light_bvh_importance; phi_c / (phi_left + phi_right) when both importances are 0,
 * so that the pmf sums to 1 over all lights); a light's pmf is the product of P over
 * its path from the root. light_bvh_pdf walks the same path top-down (the leaf's
 * `trail` bits) and multiplies the same floats in the same order, so the pmf it
 * reports for a sampled light is bit-identical to the sampler's.
 *
 * Zero pmf and MIS. A light gets pmf 0 only when a node on its path has importance
 * 0 while its sibling's is positive, i.e. (with the conservative bounds and margins
 * of the importance) when no point of that subtree emits towards x or all of it is
 * below x's horizon, where the DI integrand is 0. The light strategy then cannot
 * produce such a light point, and its pdf there is honestly 0: the balance /
 * mixture weights n_s p_s / sum_t n_t p_t stay a partition of unity at every y
 * (where p_light(y) = 0 the BSDF strategy's weight is 1), as long as the pdf that
 * enters the weight is the sampler's own, which light_bvh_pdf guarantees.
 *
 * Precision. The traversal reuses one uniform, rescaled at each level (as pbrt-v4
 * does): a light's pick probability is its pmf to within ~2^-24 absolute. */
#ifndef CLR_LIGHT_BVH_H
#define CLR_LIGHT_BVH_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/lights.h"

/* clrestir.lights.LIGHT_BVH_COS_MARGIN: the cosine tests cull a subtree only when its
 * bound misses by more than this (rounding of the stored float32 bounds and of the
 * arithmetic below is ~1e-6), and each cosine factor is max(cos, 0) + margin. */
#define CLR_LIGHT_BVH_COS_MARGIN 1e-3f

/* Importance of a node at (x, n): an estimate of the irradiance its lights send to x,
 *     I = phi (max(cos theta_p, 0) + m) (max(cos theta_i, 0) + m) / max(d^2, r^2),
 * with d the distance from x to the box centre c, r the box's bounding-sphere radius,
 * theta_b the half-angle of that sphere seen from x (pi, i.e. no direction bound,
 * when x is inside it), theta_p = max(0, theta_w - theta_o - theta_b) the least angle
 * between the normal cone and a direction from the box to x (theta_w from the axis to
 * x - c; |cos| for two-sided cones), theta_i = max(0, angle(n, c - x) - theta_b) the
 * least angle between n and a direction to the box, m the margin. 0 when theta_p >
 * theta_e or theta_i > pi/2 by more than the margin: no light below can reach x.
 * The numpy oracle is clrestir.lights.light_bvh_importance. */
inline float light_bvh_importance(__global const LightBvhNode* node, float3 x, float3 n)
{
    float4 b0 = node->bmin, b1 = node->bmax, ax = node->axis;
    float phi = b0.w, cos_o = b1.w, cos_e = ax.w;
    float3 c = 0.5f * (b0.xyz + b1.xyz);
    float3 diag = b1.xyz - b0.xyz;
    float r2 = 0.25f * dot(diag, diag);
    float3 d = x - c;
    float d2 = dot(d, d);
    bool inside = d2 <= r2;
    float3 wi = d * rsqrt(fmax(d2, FLT_MIN)); /* from the box to x */
    float cos_b = inside ? -1.0f : sqrt(fmax(0.0f, 1.0f - r2 / d2));
    float sin_b = sqrt(fmax(0.0f, 1.0f - cos_b * cos_b));
    float cos_w = dot(ax.xyz, wi);
    if (node->flags & CLR_LIGHT_BVH_TWO_SIDED)
        cos_w = fabs(cos_w);
    float sin_w = sqrt(fmax(0.0f, 1.0f - cos_w * cos_w));
    float sin_o = sqrt(fmax(0.0f, 1.0f - cos_o * cos_o));
    /* theta_x = max(0, theta_w - theta_o), then theta_p = max(0, theta_x - theta_b) */
    float cos_x = cos_w >= cos_o ? 1.0f : cos_w * cos_o + sin_w * sin_o;
    float sin_x = cos_w >= cos_o ? 0.0f : sin_w * cos_o - cos_w * sin_o;
    float cos_p = cos_x >= cos_b ? 1.0f : cos_x * cos_b + sin_x * sin_b;
    /* receiver: theta_i' = max(0, theta_i - theta_b), theta_i from n to c - x = -wi */
    float cos_i = -dot(n, wi);
    float sin_i = sqrt(fmax(0.0f, 1.0f - cos_i * cos_i));
    float cos_ip = cos_i >= cos_b ? 1.0f : cos_i * cos_b + sin_i * sin_b;
    float m = CLR_LIGHT_BVH_COS_MARGIN;
    float imp = phi * (fmax(cos_p, 0.0f) + m) * (fmax(cos_ip, 0.0f) + m) / fmax(fmax(d2, r2), CLR_MIN_DIST2);
    bool culled = cos_p < cos_e - m || cos_ip < -m;
    return (culled || !(imp > 0.0f)) ? 0.0f : fmin(imp, FLT_MAX); /* NaN -> 0, +Inf -> FLT_MAX */
}

/* Probability of taking the left child of internal node `node` at (x, n). */
inline float light_bvh_left_prob(__global const LightBvhNode* tree, int node, float3 x, float3 n)
{
    __global const LightBvhNode* l = tree + tree[node].left;
    __global const LightBvhNode* r = tree + tree[node].right;
    float il = light_bvh_importance(l, x, n), ir = light_bvh_importance(r, x, n);
    /* halved before the sum so that two importances near FLT_MAX do not overflow */
    float hl = 0.5f * il, hs = hl + 0.5f * ir;
    if (hs > 0.0f)
        return fmin(hl / hs, 1.0f);
    return l->bmin.w / (l->bmin.w + r->bmin.w); /* both 0: by phi, see the header */
}

inline int light_bvh_root(uint count)
{
    return count > 1u ? (int)count : 0;
}

/* The light point of `light` at (u, v) with the BVH sampler's pdf at (x, n) in its
 * measure, given the pmf. */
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

/* Sample a light point at (x, n): u.x drives the traversal (rescaled at each level
 * to a fresh uniform on the branch taken), (u.y, u.z) are the warp coordinates. */
CLR_ALWAYS_INLINE inline LightPoint light_bvh_sample(__global const LightBvhNode* tree,
                                                     __global const Light* lights,
                                                     __global const AliasEntry* alias, uint count, float3 x,
                                                     float3 n, float3 u)
{
    if (count == 0u)
        return light_point_invalid();
    int node = light_bvh_root(count);
    float pmf = 1.0f, ux = u.x;
    for (uint depth = 0u; tree[node].left >= 0 && depth < 32u; ++depth) {
        float pl = light_bvh_left_prob(tree, node, x, n);
        if (ux < pl) {
            ux = ux / pl;
            pmf *= pl;
            node = tree[node].left;
        } else {
            float pr = 1.0f - pl; /* > 0 here, since ux >= pl and ux < 1 */
            ux = (ux - pl) / pr;
            pmf *= pr;
            node = tree[node].right;
        }
        ux = clamp(ux, 0.0f, CLR_ONE_MINUS_EPS);
    }
    if (tree[node].left >= 0 || (uint)node >= count)
        return light_point_invalid(); /* a malformed tree: never with build_light_bvh's */
    return light_bvh_point(lights, alias, node, u.y, u.z, pmf);
}

/* pmf(light | x, n): the product of the same child probabilities, in the same order,
 * along the leaf's trail (bit d: level d takes the right child). */
inline float light_bvh_pmf(__global const LightBvhNode* tree, uint count, int light, float3 x, float3 n)
{
    if (light < 0 || (uint)light >= count)
        return 0.0f;
    uint trail = tree[light].trail, depth = tree[light].flags & CLR_LIGHT_BVH_DEPTH_MASK;
    int node = light_bvh_root(count);
    float pmf = 1.0f;
    for (uint d = 0u; d < depth && tree[node].left >= 0; ++d) {
        float pl = light_bvh_left_prob(tree, node, x, n);
        if ((trail >> d) & 1u) {
            pmf *= 1.0f - pl;
            node = tree[node].right;
        } else {
            pmf *= pl;
            node = tree[node].left;
        }
    }
    return node == light ? pmf : 0.0f;
}

/* The pdf light_bvh_sample would report for light point lp at (x, n). */
inline float light_bvh_pdf(__global const LightBvhNode* tree, __global const Light* lights, uint count, LightPoint lp,
                           float3 x, float3 n)
{
    if (lp.light < 0 || !(lp.pdf > 0.0f))
        return 0.0f;
    float pmf = light_bvh_pmf(tree, count, lp.light, x, n);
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
                               uint count, LightPoint lp, float3 x, float3 n)
{
    if (sampler == CLR_LIGHT_SAMPLER_BVH)
        return light_bvh_pdf(tree, lights, count, lp, x, n);
    return lp.pdf;
}

#endif
