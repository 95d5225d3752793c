/* Shading: the pixel estimate L = Le(primary) + (1/R) sum_s f(Y_s) W_s, with f the
 * full integrand including visibility (one shadow ray per sample, unless the
 * reservoir says V = 1 was traced already). Unbiased for the
 * pixel's direct light whenever each W_s is an unbiased contribution weight.
 * Non-finite results are replaced by 0 and counted. */
#include "clr_layout.h"
#include "common/math.h"
#include "scene/bvh8.h"
#include "restir/di/reservoir.h"
#include "restir/di/target.h"

CLR_PASS_KERNEL void shade(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                    __global const Light* lights, __global const AliasEntry* alias, __global const Surface* surfaces,
                    __global const Reservoir* reservoirs, __global float4* image, __global uint* errors,
                    __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    uint pixels = params->width * params->height;
    if (pixel >= pixels)
        return;
    ShadingPoint sp = shading_point(&surfaces[pixel], params->cam_origin.xyz);
    float3 L = surfaces[pixel].emission.xyz;
    if (sp.valid) {
        float3 sum = (float3)(0.0f);
        for (uint s = 0; s < params->samples_per_pixel; ++s) {
            Reservoir r = reservoir_load(reservoirs, s * pixels + pixel, params->light_count, errors);
            if (r.light < 0 || !(r.ucw > 0.0f))
                continue;
            LightPoint lp = light_at(lights, alias, r.light, r.u, r.v);
            float3 f = target_rgb(sp, lights, lp);
            /* CLR_RES_VISIBLE: this pixel's pass that stored Y traced exactly this ray
             * (sp and lp are functions of the surface and (light, u, v)) and found
             * V = 1 (restir/di/gris.h), so tracing it again would give the same V:
             * with visibility-aware reuse (the default) most pixels need no ray here. */
            bool visible = (r.flags & CLR_RES_VISIBLE) != 0u;
            if (clr_max3(f) > 0.0f && (visible || bvh8_visible(nodes, blocks, sp.p, sp.ng, sp.offset, lp.position,
                                                               lp.normal, lp.offset, lp.slope, errors)))
                sum += f * r.ucw;
        }
        L += sum / (float)params->samples_per_pixel;
    }
    L = clr_radiance_checked(L, errors);
    image[pixel] = (float4)(L, 1.0f);
}
