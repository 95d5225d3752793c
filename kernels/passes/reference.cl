/* Reference estimator: independent per-pixel sampling, no reuse. Each sample draws
 * one light point (power-proportional) and one BSDF direction and combines them
 * with the balance heuristic (Veach 1997), all in area measure:
 *   L_j = Le + f(y_l) V / (p_l(y_l) + p_b(y_l)) + f(y_b) V / (p_l(y_b) + p_b(y_b)),
 * with f the integrand of restir/target.h. E[L_j] = the pixel's emitted + direct
 * light, the quantity every ReSTIR estimator here targets. Accumulates the sum and
 * the sum of squares of L_j (for standard errors) over `spp` samples per launch;
 * the launch index (params->frame) keeps the streams of launches apart. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "restir/target.h"

CLR_PASS_KERNEL void reference(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                        __global const TriangleShading* shading, __global const Light* lights,
                        __global const AliasEntry* alias, __global const Surface* surfaces,
                        __global float4* sum, __global float4* sum_sq, __global uint* errors,
                        __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    if (pixel >= params->width * params->height)
        return;
    ShadingPoint sp = shading_point(&surfaces[pixel], params->cam_origin.xyz);
    float3 le = surfaces[pixel].emission.xyz;
    float3 acc = (float3)(0.0f), acc2 = (float3)(0.0f);
    Rng rng = rng_init(params->seed, pixel, params->frame, CLR_PASS_REFERENCE);
    for (uint j = 0; j < params->spp; ++j) {
        float3 L = le;
        if (sp.valid && params->light_count > 0) {
            /* light strategy */
            LightPoint lp = light_sample(lights, alias, params->light_count, rng_next3(&rng));
            float3 f = target_rgb(sp, lights, lp);
            float den = lp.pdf + bsdf_pdf_area(sp, lp);
            if (clr_max3(f) > 0.0f && den > 0.0f &&
                bvh8_visible(nodes, blocks, sp.p, sp.ng, sp.offset, lp.position, lp.normal, lp.offset, lp.slope,
                             errors))
                L += f / den;
#if CLR_LIGHT_KINDS & 1
            /* BSDF strategy: only emissive triangles can be hit */
            float pdf_w;
            float3 wi = bsdf_sample(sp.m, sp.ns, sp.wo, rng_next3(&rng), &pdf_w);
            Hit hit;
            if (pdf_w > 0.0f && dot(wi, sp.ng) > 0.0f &&
                bvh8_intersect(nodes, blocks, ray_offset(sp.p, sp.ng, sp.offset), wi, INFINITY, &hit, errors)) {
                int light = shading[hit.triangle].light;
                if (light >= 0) {
                    float2 uv = triangle_unwarp(hit.b1, hit.b2);
                    LightPoint lb = light_at(lights, alias, light, uv.x, uv.y);
                    float3 fb = target_rgb(sp, lights, lb);
                    float denb = lb.pdf + bsdf_pdf_area(sp, lb);
                    if (denb > 0.0f)
                        L += fb / denb; /* the hit itself is the visibility test */
                }
            }
#endif
        }
        if (!clr_finite3(L)) {
            atomic_inc(&errors[CLR_ERR_NAN_RADIANCE]);
            L = (float3)(0.0f);
        }
        acc += L;
        acc2 += L * L;
    }
    sum[pixel] += (float4)(acc, 0.0f);
    sum_sq[pixel] += (float4)(acc2, 0.0f);
}
