/* ReSTIR PT initial path sampling: one path per pixel from the pixel's primary hit
 * (the G-buffer), every NEE and emitter-hit candidate along it streamed into one path
 * reservoir (restir/pt/path.h pt_sample_path: W = sum w / p-hat(X), confidence 1).
 * f(X) W alone is the path tracer's estimate of the pixel's radiance of lengths
 * [min_depth, max_depth], without the emission seen at x_1 (shade.cl adds it). */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/pt/path.h"

CLR_PASS_KERNEL void pt_initial(PT_SCENE_PARAMS, __global const Surface* surfaces, __global PathReservoir* reservoirs,
                                __global const PtParams* pt_params, __global uint* errors,
                                __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    if (pixel >= params->width * params->height)
        return;
    Surface g = surfaces[pixel];
    PtVertex x1 = pt_vertex(g, params->cam_origin.xyz, pt_params->rc_roughness);
    x1.b1 = x1.b2 = 0.0f;
    uint seed = pt_path_seed(params->seed, pixel, params->frame, 0u);
    Rng coin = rng_init(params->seed, pixel, params->frame, CLR_PASS_PT_RESAMPLE);
    reservoirs[pixel] = pt_sample_path(PT_SCENE, x1, seed, params, pt_params, &coin, errors);
}
