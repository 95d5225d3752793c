/* MCMC mutation pass (docs/algorithm.md §3): for every (pixel, sample) reservoir with
 * W > 0 and p-hat(X) > 0, k = mutation->steps Metropolis-Hastings steps that
 * leave p-hat invariant, with W updated by S(1); see restir/di/mutation.h for the moves,
 * their acceptance ratios and the unbiasedness proof. In place on `reservoirs`
 * (reads only its own item). Adds its proposals and accepts to *stats (64-bit
 * counts in two words, MutationStats) once per work-group.
 * One work item per (pixel, sample): item = sample * pixels + pixel; random numbers
 * are per (pixel, sample, frame), never frame-global. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/di/mutation.h"

/* One (pixel, sample) item; adds its MH proposals and acceptances to *proposals,
 * *accepts. */
inline void mutate_item(__global const Bvh8Node* nodes, __global const Triangle4* blocks, __global const Light* lights,
                        __global const AliasEntry* alias, __global const LightBvhNode* light_tree,
                        __global const Surface* surfaces, __global Reservoir* reservoirs, __global uint* errors,
                        __global const FrameParams* params, __global const MutationParams* mutation,
                        uint* proposals, uint* accepts)
{
    SampleItem it;
    if (!sample_item(params, &it))
        return;
    uint item = it.item, pixel = it.pixel, sample = it.sample;
    ShadingPoint sp = shading_point(&surfaces[pixel], params->cam_origin.xyz);
    if (!sp.valid)
        return;
    Reservoir r = reservoir_load(reservoirs, item, params->light_count, errors);
    if (r.light < 0 || !(r.ucw > 0.0f))
        return;
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_MUTATION, sample);
    MutationConfig cfg = mutation_config(params, mutation);
    cfg.light_tree = light_tree; /* the independence move's source with light_sampler bvh */
    mutation_run(&r, sp, nodes, blocks, lights, alias, cfg, &rng, proposals, accepts, errors);
    if (!mutation->visibility)
        r.flags = 0u; /* the chain may have moved to an occluded point (restir/di/gris.h) */
    reservoirs[item] = r;
}

CLR_PASS_KERNEL void mutate(__global const Bvh8Node* nodes, __global const Triangle4* blocks, __global const Light* lights,
                     __global const AliasEntry* alias, __global const LightBvhNode* light_tree,
                     __global const Surface* surfaces, __global Reservoir* reservoirs, __global MutationStats* stats,
                     __global const MutationParams* mutation, __global uint* errors,
                     __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    mutate_item(nodes, blocks, lights, alias, light_tree, surfaces, reservoirs, errors, params, mutation, &proposals,
                &accepts);
    /* Counts summed per work-group (mutation_stats_group_add). Every item reaches
     * the barrier there (no early return above). */
    __local uint wg_props[CLR_LOCAL_SIZE], wg_accs[CLR_LOCAL_SIZE];
    mutation_stats_group_add(wg_props, wg_accs, proposals, accepts, stats);
}
