/* ReSTIR PT temporal reuse: combine the pixel's initial path reservoir (canonical) with
 * the previous frame's final reservoir at the reprojected pixel, by GRIS over the hybrid
 * shift with the generalised balance heuristic of the two inputs (restir/pt/reuse.h,
 * k = 1). The history is found and accepted as in DI (passes/di/temporal.cl: the
 * G-buffer's motion vector, normal and depth agreement, the depth as the previous
 * camera saw this point: history_depth); its primary hit is the previous
 * G-buffer's, seen from the previous camera, and its confidence is capped at
 * temporal_cap x the current one. In place on `reservoirs` (each item reads and writes
 * only its own pixel there); reads `prev_reservoirs` at another pixel. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/pt/reuse.h"
#include "restir/neighbors.h"

CLR_PASS_KERNEL void pt_temporal(PT_SCENE_PARAMS, __global const Surface* surfaces,
                                 __global const Surface* prev_surfaces,
                                 __global const PathReservoir* prev_reservoirs, __global PathReservoir* reservoirs,
                                 __global const TemporalParams* temporal, __global const PtParams* pt_params,
                                 __global uint* errors, __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    uint pixels = params->width * params->height;
    if (pixel >= pixels)
        return;
    /* The next pixel's history prefetched a work item ahead (PoCL runs a work-group's
     * items in order on one core), as passes/di/temporal.cl: the previous frame's
     * Surface and PathReservoir left the caches a frame ago. Hints only: no value changes. */
    uint next_prev;
    if (pixel + 1u < pixels && history_pixel(params, pixel + 1u, surfaces[pixel + 1u].motion, &next_prev)) {
        CLR_PREFETCH_LINES(prev_surfaces + next_prev, sizeof(Surface));
        CLR_PREFETCH_LINES(prev_reservoirs + next_prev, sizeof(PathReservoir));
    }
    Surface g = surfaces[pixel];
    uint prev;
    if (g.triangle < 0 || !history_pixel(params, pixel, g.motion, &prev))
        return;
    if (!pt_similar_at(g, history_depth(params, g.position.xyz), prev_surfaces[prev], temporal->normal_threshold,
                       temporal->depth_threshold))
        return;
    PathReservoir cur = pt_reservoir_load(reservoirs, pixel, errors);
    PtVertex x1 = pt_vertex(g, params->cam_origin.xyz, pt_params->rc_roughness);
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_PT_RESAMPLE, 2u);
    reservoirs[pixel] = pt_combine(PT_SCENE, cur, x1, prev_surfaces, prev_reservoirs, &prev, 1,
                                   params->prev_cam_origin.xyz, temporal->cap * cur.confidence, temporal->mis, params,
                                   pt_params, &rng, errors);
}
