/* Reference estimator: independent per-pixel sampling, no reuse. Each sample draws
 * one light point (power-proportional) and one BSDF direction and combines them
 * with the balance heuristic (Veach 1997), all in area measure:
 *   L_j = Le + f(y_l) V / (p_l(y_l) + p_b(y_l)) + f(y_b) V / (p_l(y_b) + p_b(y_b)),
 * with f the integrand of restir/di/target.h, at the primary hit of the sample's camera
 * ray. With the centre filter that ray goes through the pixel centre (the G-buffer's
 * hit, `surfaces`); with the box filter each sample traces its own ray through a point
 * (px, py) uniform over the pixel (own stream CLR_PASS_PIXEL, so the light and BSDF
 * draws are the centre filter's), and E[L_j] = \int_pixel (Le + direct)(px, py) dpx dpy,
 * the box-filtered pixel integral of emitted + direct radiance (scene/camera.h): the
 * quantity every ReSTIR estimator here targets with the same filter (without Le when
 * reference->hide_emitters: reflected light only). The host also runs the centre
 * branch on a box-filtered frame's G-buffer (Renderer.reference(at_frame_hits=True)):
 * then E[L_j] is emitted + direct radiance at that frame's own primary hit, what that
 * frame's estimators estimate given its one camera ray. Accumulates the sum and
 * the sum of squares of L_j (for standard errors) over `spp` samples per launch;
 * the launch index (params->frame) keeps the streams of launches apart. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "scene/camera.h"
#include "scene/light_bvh.h"
#include "scene/surface.h"
#include "restir/di/target.h"

/* `surfaces`: the G-buffer (centre filter, or a frame's hits); with the box
 * filter, each work item's own entry is overwritten with each sample's primary hit
 * (shading_point reads a __global Surface). */
CLR_PASS_KERNEL void reference(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                        __global const Triangle* tris, __global const TriangleShading* shading,
                        __global const Material* materials CLR_TEXTURE_ARGS, __global const Light* lights,
                        __global const AliasEntry* alias, __global const LightBvhNode* light_tree,
                        __global Surface* surfaces,
                        __global float4* sum, __global float4* sum_sq, __global const ReferenceParams* reference,
                        __global uint* errors, __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    uint w = params->width, h = params->height;
    if (pixel >= w * h)
        return;
    bool box = params->pixel_filter == CLR_PIXEL_FILTER_BOX;
    float3 org = params->cam_origin.xyz;
    ShadingPoint sp;
    float3 le = (float3)(0.0f);
    if (!box) {
        sp = shading_point(&surfaces[pixel], org);
        le = surfaces[pixel].emission.xyz;
    }
    float3 acc = (float3)(0.0f), acc2 = (float3)(0.0f);
    Rng rng = rng_init(params->seed, pixel, params->frame, CLR_PASS_REFERENCE);
    Rng rng_pixel = rng_init(params->seed, pixel, params->frame, CLR_PASS_PIXEL);
    for (uint j = 0; j < reference->spp; ++j) {
        if (box) {
            /* the primary hit through a uniform point of the pixel, as gbuffer.cl traces it */
            float2 u = rng_next2(&rng_pixel);
            float3 fwd = params->cam_forward.xyz;
            float3 dir = camera_ray(fwd, params->cam_right.xyz, params->cam_up.xyz, (float)(pixel % w) + u.x,
                                    (float)(pixel / w) + u.y, w, h);
            Hit hit;
            Surface s = surface_miss();
            if (bvh8_intersect(nodes, blocks, org, dir, INFINITY, &hit, errors)) {
                s = surface_at(tris, shading, materials CLR_TEXTURE_PASS, hit.triangle, hit.b1, hit.b2, hit.t, org, dir);
                s.depth = hit.t * dot(dir, fwd);
            }
            surfaces[pixel] = s;
            sp = shading_point(&surfaces[pixel], org);
            le = s.emission.xyz;
        }
        float3 L = reference->hide_emitters ? (float3)(0.0f) : le;
        if (sp.valid && params->light_count > 0) {
            /* light strategy (light_sampler: power, or bvh at (sp.p, sp.ng); lp.pdf is its pdf) */
            uint ls = light_sampler_mode(params);
            LightPoint lp = light_sampler_sample(ls, light_tree, lights, alias, params->light_count, sp.p, sp.ng,
                                                 rng_next3(&rng));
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
                    /* p_l(y_b): the light strategy's pdf of the hit at sp (0 if it cannot
                     * produce it; the balance weights still sum to 1 at y_b) */
                    float denb = light_sampler_pdf(ls, light_tree, lights, alias, params->light_count, lb, sp.p, sp.ng) +
                                 bsdf_pdf_area(sp, lb);
                    if (denb > 0.0f)
                        L += fb / denb; /* the hit itself is the visibility test */
                }
            }
#endif
        }
        L = clr_radiance_checked(L, errors);
        acc += L;
        acc2 += L * L;
    }
    sum[pixel] += (float4)(acc, 0.0f);
    sum_sq[pixel] += (float4)(acc2, 0.0f);
}
