/* ReSTIR PT mutation pass (docs/algorithm.md §3, placement after-temporal: between
 * temporal and spatial reuse): for every pixel whose path reservoir has W > 0, k =
 * mutation->steps Metropolis-Hastings steps that leave the PSS target p-hat invariant,
 * W updated by S(1); restir/pt/mutation.h has the moves, their acceptance ratios and
 * the unbiasedness proof. In place on `reservoirs` (each item reads and writes only
 * its own pixel). Adds its proposals and accepts to *stats once per work-group. Random
 * numbers: the stream CLR_PASS_PT_MUTATION per (pixel, frame), never frame-global. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/pt/mutation.h"

inline void pt_mutate_item(PT_SCENE_PARAMS, __global const Surface* surfaces, __global PathReservoir* reservoirs,
                           __global const MutationParams* mutation, __global const PtParams* pt_params,
                           __global uint* errors, __global const FrameParams* params, uint* proposals,
                           uint* accepts)
{
    uint pixel = get_global_id(0);
    if (pixel >= params->width * params->height)
        return;
    Surface g = surfaces[pixel];
    if (g.triangle < 0)
        return;
    PathReservoir r = pt_reservoir_load(reservoirs, pixel, errors);
    if (!pt_has_sample(r))
        return;
    PtVertex x1 = pt_vertex(g, params->cam_origin.xyz, pt_params->rc_roughness);
    x1.b1 = x1.b2 = 0.0f;
    Rng rng = rng_init(params->seed, pixel, params->frame, CLR_PASS_PT_MUTATION);
    pt_mutation_chain(PT_SCENE, &r, x1, params, pt_params, pt_mutation_config(params, pt_params, mutation), &rng, proposals, accepts,
                      errors);
    reservoirs[pixel] = r;
}

CLR_PASS_KERNEL void pt_mutate(PT_SCENE_PARAMS, __global const Surface* surfaces, __global PathReservoir* reservoirs,
                               __global MutationStats* stats, __global const MutationParams* mutation,
                               __global const PtParams* pt_params, __global uint* errors,
                               __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    pt_mutate_item(PT_SCENE, surfaces, reservoirs, mutation, pt_params, errors, params, &proposals, &accepts);
    /* every item reaches the barrier in mutation_stats_group_add (no early return here) */
    __local uint wg_props[CLR_LOCAL_SIZE], wg_accs[CLR_LOCAL_SIZE];
    mutation_stats_group_add(wg_props, wg_accs, proposals, accepts, stats);
}
