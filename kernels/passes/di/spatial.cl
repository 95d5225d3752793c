/* Spatial reuse (docs/algorithm.md §2.4): combine the pixel's reservoir (canonical)
 * with n neighbours from a disk of radius r px. Neighbour offsets follow a Vogel
 * (golden-angle) spiral with a per-pixel random rotation, so offsets are well spread
 * and independent across pixels. Neighbours whose normal or depth differs are
 * skipped (the decision does not depend on their samples, so no bias).
 * Reads `reservoirs` at other pixels, writes `out`: a separate enqueue. With on-read
 * mutation (spatial_reuse_mutate) every borrowed copy is first mutated by this
 * pixel's own chain (restir/di/mutation.h, "On-read mutation"). */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/di/gris.h"
#include "restir/neighbors.h"

/* One (pixel, sample) item. on_read = 0: plain GRIS; 1: on-read mutation of every
 * borrowed copy (restir/di/mutation.h), proposals / accepts counted into *proposals,
 * *accepts. nodes/tris are read only by on-read chains with visibility. */
inline void spatial_item(__global const Bvh8Node* nodes, __global const Triangle4* tris,
                         __global const Light* lights, __global const AliasEntry* alias,
                         __global const LightBvhNode* light_tree, __global const Surface* surfaces,
                         __global const Reservoir* reservoirs, __global Reservoir* out, __global uint* errors,
                         __global const FrameParams* params,
                         __global const SpatialParams* spatial, __global const MutationParams* mutation,
                         int on_read, uint* proposals, uint* accepts, uint vis)
{
    SampleItem it;
    if (!sample_item(params, &it))
        return;
    uint item = it.item, pixel = it.pixel, sample = it.sample, pixels = it.pixels;
    uint w = params->width, h = params->height;
    ShadingPoint sp = shading_point(&surfaces[pixel], params->cam_origin.xyz);
    Reservoir r0 = reservoir_load(reservoirs, item, params->light_count, errors);
    if (!sp.valid || spatial->neighbors == 0) {
        out[item] = r0;
        return;
    }
    /* spatial round r > 0 (integrators/di.py ping-pong): fresh streams after round r-1's */
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_SPATIAL,
                           sample + spatial->round * params->samples_per_pixel);
    NeighborSpiral nb = neighbor_spiral(pixel, w, h, spatial->neighbors, spatial->radius, rng_next(&rng));
    /* The next pixel's neighbours prefetched a work item ahead (PoCL runs a work-group's
     * items in order on one core): its own prefetches below come too late to hide
     * the misses, whose wait on the first neighbour's Surface was a fifth of this
     * pass's samples outside traversal. Hints only: no value changes. */
    if (pixel + 1u < pixels) {
        Rng nrng = rng_init_sub(params->seed, pixel + 1u, params->frame, CLR_PASS_SPATIAL,
                                sample + spatial->round * params->samples_per_pixel);
        NeighborSpiral nn = neighbor_spiral(pixel + 1u, w, h, spatial->neighbors, spatial->radius, rng_next(&nrng));
        CLR_PREFETCH_NEIGHBORS(nn, surfaces, reservoirs + sample * pixels);
    }
    uint nsurf[CLR_MAX_NEIGHBORS], nres[CLR_MAX_NEIGHBORS];
    /* The neighbours' pixels first, each one's Surface and Reservoir prefetched, then
     * the similarity test on them in the same order: the neighbours are up to
     * `radius` rows away, so each read is a cache miss, and issued together the
     * misses overlap instead of following one another (the loads were 40 % of this
     * function's and 17 % of gris_combine_mutated's time; same values, same order). */
    int nc = 0;
    for (uint i = 0; i < nb.k; ++i) {
        uint q;
        if (!neighbor_next(&nb, i, &q))
            continue;
        CLR_PREFETCH_LINES(surfaces + q, sizeof(Surface));
        CLR_PREFETCH_LINES(reservoirs + sample * pixels + q, sizeof(Reservoir));
        nsurf[nc++] = q;
    }
    int n = 0;
    for (int i = 0; i < nc; ++i) {
        uint q = nsurf[i];
        if (!gris_similar(sp, &surfaces[q], spatial->normal_threshold, spatial->depth_threshold))
            continue;
        nsurf[n] = q;
        nres[n] = sample * pixels + q;
        ++n;
    }
    ReadMutation rm = on_read ? read_mutation(params, mutation, pixel, sample, spatial->round) : read_mutation_off();
    rm.cfg.light_tree = light_tree; /* the chains' independence moves with light_sampler bvh */
    out[item] = gris_combine_mutated(r0, sp, surfaces, reservoirs, nsurf, nres, n, params->cam_origin.xyz, INFINITY,
                                     spatial->mis, lights, alias, params->light_count, &rng, rm, nodes, tris,
                                     proposals, accepts, errors, vis);
}

CLR_PASS_KERNEL void spatial_reuse(__global const Light* lights, __global const AliasEntry* alias,
                            __global const Surface* surfaces, __global const Reservoir* reservoirs,
                            __global Reservoir* out, __global const SpatialParams* spatial, __global uint* errors,
                            __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    spatial_item(0, 0, lights, alias, 0, surfaces, reservoirs, out, errors, params, spatial, 0, 0, &proposals, &accepts,
                 0u);
}

/* Spatial reuse with visibility in every target (spatial_visibility; RTXDI's
 * ray-traced bias correction): each neighbour's sample x_i is re-validated at this
 * pixel, p-hat_V,q(x_i) = p-hat_q(x_i) V_q(x_i), and the pairwise/balance MIS weights
 * use p-hat_V,i = p-hat_i V_i at the neighbours' surfaces: pairwise traces 2 rays per
 * neighbour (V_q(x_i), V_i(x_0)) plus one per sample whose stored target lacks V;
 * balance k + k^2. Unbiased for f, whose V it now shares (restir/di/gris.h). */
CLR_PASS_KERNEL void spatial_reuse_visible(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                                    __global const Light* lights, __global const AliasEntry* alias,
                                    __global const Surface* surfaces, __global const Reservoir* reservoirs,
                                    __global Reservoir* out, __global const SpatialParams* spatial,
                                    __global uint* errors, __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    spatial_item(nodes, blocks, lights, alias, 0, surfaces, reservoirs, out, errors, params, spatial, 0, 0, &proposals,
                 &accepts, gris_vis_mode(1u, params));
}

/* Spatial reuse with on-read mutation (mutation_placement on-read / on-read-receiver):
 * a separate kernel, so that the plain pass above stays the same code. Adds the
 * chains' proposals and accepts to *stats once per work-group. */
CLR_PASS_KERNEL void spatial_reuse_mutate(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                                   __global const Light* lights, __global const AliasEntry* alias,
                                   __global const LightBvhNode* light_tree, __global const Surface* surfaces,
                                   __global const Reservoir* reservoirs, __global Reservoir* out,
                                   __global MutationStats* stats,
                                   __global const SpatialParams* spatial, __global const MutationParams* mutation,
                                   __global uint* errors, __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    spatial_item(nodes, blocks, lights, alias, light_tree, surfaces, reservoirs, out, errors, params, spatial, mutation, 1,
                 &proposals,
                 &accepts, gris_vis_mode(spatial->visibility, params));
    /* every item reaches the barrier in here (spatial_item returns, never exits) */
    __local uint wg_props[CLR_LOCAL_SIZE], wg_accs[CLR_LOCAL_SIZE];
    mutation_stats_group_add(wg_props, wg_accs, proposals, accepts, stats);
}
