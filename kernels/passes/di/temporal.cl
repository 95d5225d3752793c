/* Temporal reuse (docs/algorithm.md §2.3): combine the pixel's initial reservoir
 * (canonical) with the previous frame's final reservoir at the reprojected pixel,
 * by GRIS with the chosen MIS mode. The history is accepted when the previous
 * surface's normal and depth agree, and its confidence is capped at
 * temporal_cap * (current confidence). The temporal input's target is evaluated on
 * the previous frame's surface, seen from the previous frame's camera.
 * In place on `reservoirs`; reads `prev_reservoirs` at another pixel. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/di/gris.h"
#include "restir/neighbors.h"

/* One (pixel, sample) item. vis: gris_combine_mutated's `vis` (CLR_GRIS_VIS: every
 * target includes visibility; nodes/blocks are read only then). */
inline void temporal_item(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                          __global const Light* lights, __global const AliasEntry* alias,
                          __global const Surface* surfaces, __global const Surface* prev_surfaces,
                          __global const Reservoir* prev_reservoirs, __global Reservoir* reservoirs,
                          __global const TemporalParams* temporal, __global uint* errors,
                          __global const FrameParams* params, uint vis)
{
    SampleItem it;
    if (!sample_item(params, &it))
        return;
    uint item = it.item, pixel = it.pixel, sample = it.sample, pixels = it.pixels;
    /* The next pixel's history prefetched a work item ahead (PoCL runs a work-group's
     * items in order on one core): the previous frame's Surface and Reservoir left the
     * caches a frame ago, and the wait on them was a fifth of this pass's samples
     * outside traversal. Hints only: no value changes. */
    uint next_prev;
    if (pixel + 1u < pixels && history_pixel(params, pixel + 1u, surfaces[pixel + 1u].motion, &next_prev)) {
        CLR_PREFETCH_LINES(prev_surfaces + next_prev, sizeof(Surface));
        CLR_PREFETCH_LINES(prev_reservoirs + sample * pixels + next_prev, sizeof(Reservoir));
    }
    ShadingPoint sp = shading_point(&surfaces[pixel], params->cam_origin.xyz);
    uint prev_pixel;
    if (!temporal_history(params, pixel, sp, surfaces[pixel].motion, prev_surfaces, temporal, &prev_pixel))
        return;
    float3 prev_eye = params->prev_cam_origin.xyz;

    Reservoir cur = reservoir_load(reservoirs, item, params->light_count, errors);
    uint prev_item = sample * pixels + prev_pixel;
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_TEMPORAL, sample);
    /* the history's confidence is capped at temporal_cap x the current one */
    uint unused_p = 0u, unused_a = 0u;
    reservoirs[item] = gris_combine_mutated(cur, sp, prev_surfaces, prev_reservoirs, &prev_pixel, &prev_item, 1,
                                            prev_eye, temporal->cap * cur.confidence, temporal->mis, lights, alias,
                                            params->light_count, &rng, read_mutation_off(), nodes, blocks, &unused_p,
                                            &unused_a, errors, vis);
}

CLR_PASS_KERNEL void temporal_reuse(__global const Light* lights, __global const AliasEntry* alias,
                             __global const Surface* surfaces, __global const Surface* prev_surfaces,
                             __global const Reservoir* prev_reservoirs, __global Reservoir* reservoirs,
                             __global const TemporalParams* temporal, __global uint* errors,
                             __global const FrameParams* params)
{
    temporal_item(0, 0, lights, alias, surfaces, prev_surfaces, prev_reservoirs, reservoirs, temporal, errors, params,
                  0u);
}

/* Temporal reuse with visibility re-validation (temporal_visibility): the history's
 * sample x_t is re-validated at this pixel, p-hat_V,q(x_t) = p-hat_q(x_t) V_q(x_t),
 * so an occluded history sample gets weight 0 (as in RTXDI), and the MIS weights use
 * p-hat_V of both pixels: V_prev(x_0) from the previous frame's surface (static
 * geometry: today's BVH is the previous frame's), V_q(x_0) and V_prev(x_t) unless
 * the stored targets include V. Unbiased only if every later combine and mutation
 * is visibility-aware as well (restir/di/gris.h, clrestir.knobs.bias_status).
 * A separate kernel, so that the plain pass above stays the same code. */
CLR_PASS_KERNEL void temporal_reuse_visible(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                                     __global const Light* lights, __global const AliasEntry* alias,
                                     __global const Surface* surfaces, __global const Surface* prev_surfaces,
                                     __global const Reservoir* prev_reservoirs, __global Reservoir* reservoirs,
                                     __global const TemporalParams* temporal, __global uint* errors,
                                     __global const FrameParams* params)
{
    temporal_item(nodes, blocks, lights, alias, surfaces, prev_surfaces, prev_reservoirs, reservoirs, temporal, errors,
                  params, gris_vis_mode(1u, params));
}
