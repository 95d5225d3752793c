/* ReSTIR PT shading: L = Le(x_1) (when paths of length 1 are counted) + F(X) W, with
 * F(X) the path contribution cached in the reservoir for this pixel (every pass that
 * moves a sample into a pixel evaluates it there), so no ray is traced here. Unbiased
 * for the pixel's radiance over path lengths [min_depth, max_depth] whenever W is an
 * unbiased contribution weight. Non-finite values are replaced by 0 and counted. */
#include "clr_layout.h"
#include "common/math.h"
#include "restir/pt/path.h"

CLR_PASS_KERNEL void pt_shade(__global const Surface* surfaces, __global const PathReservoir* reservoirs,
                              __global float4* image, __global const PtParams* pt_params, __global uint* errors,
                              __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    if (pixel >= params->width * params->height)
        return;
    float3 L = pt_params->min_depth <= 1u ? surfaces[pixel].emission.xyz : (float3)(0.0f);
    PathReservoir r = pt_reservoir_load(reservoirs, pixel, errors);
    if (pt_has_sample(r))
        L += pt_load3(r.integrand) * r.ucw;
    L = clr_radiance_checked(L, errors);
    image[pixel] = (float4)(L, 1.0f);
}
