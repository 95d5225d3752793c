/* ReSTIR PT spatial reuse: combine the pixel's path reservoir (canonical) with n
 * neighbours from a disk of radius r px by GRIS over hybrid shifts with pairwise MIS
 * (restir/pt/reuse.h). Neighbour offsets: a Vogel spiral with a per-pixel random
 * rotation, as in DI (passes/di/spatial.cl); neighbours whose normal or depth differs
 * are skipped (a G-buffer decision, independent of their samples). Reads `reservoirs`
 * at other pixels, writes `out`: a separate enqueue. With on-read mutation
 * (pt_spatial_mutate) every borrowed path is first mutated by this pixel's own chain,
 * in the neighbour's domain (restir/pt/reuse.h, "On-read mutation"). */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/pt/reuse.h"
#include "restir/neighbors.h"

/* One pixel. mutation = 0: plain GRIS; else on-read mutation of every borrowed path
 * with mutation->steps steps, proposals / accepts counted into *proposals, *accepts. */
inline void pt_spatial_item(PT_SCENE_PARAMS, __global const Surface* surfaces,
                            __global const PathReservoir* reservoirs, __global PathReservoir* out,
                            __global const SpatialParams* spatial, __global const MutationParams* mutation,
                            __global const PtParams* pt_params, __global uint* errors,
                            __global const FrameParams* params, uint* proposals, uint* accepts)
{
    uint pixel = get_global_id(0);
    uint w = params->width, h = params->height;
    if (pixel >= w * h)
        return;
    Surface g = surfaces[pixel];
    PathReservoir r0 = pt_reservoir_load(reservoirs, pixel, errors);
    if (g.triangle < 0 || spatial->neighbors == 0u) {
        out[pixel] = r0;
        return;
    }
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_PT_RESAMPLE, 1u);
    NeighborSpiral nb = neighbor_spiral(pixel, w, h, spatial->neighbors, spatial->radius,
                                        rng_next(&rng));
    /* The next pixel's neighbours prefetched a work item ahead (PoCL runs a work-group's
     * items in order on one core), as passes/di/spatial.cl: this item's own prefetches
     * below come too late to hide its misses. Its spiral's rotation is the next item's
     * first draw of the same stream. Hints only: no value changes. */
    if (pixel + 1u < w * h) {
        Rng nrng = rng_init_sub(params->seed, pixel + 1u, params->frame, CLR_PASS_PT_RESAMPLE, 1u);
        NeighborSpiral nn = neighbor_spiral(pixel + 1u, w, h, spatial->neighbors, spatial->radius, rng_next(&nrng));
        CLR_PREFETCH_NEIGHBORS(nn, surfaces, reservoirs);
    }
    /* The neighbours' pixels first, each one's Surface and PathReservoir lines
     * prefetched, then the similarity test on them in the same order: the neighbours
     * are up to `radius` rows away, so each read is a cache miss, and issued together
     * the misses overlap instead of following one another (as passes/di/spatial.cl;
     * same values, same order). */
    uint nq[CLR_MAX_NEIGHBORS];
    int nc = 0;
    for (uint i = 0; i < nb.k; ++i) {
        uint q;
        if (!neighbor_next(&nb, i, &q))
            continue;
        CLR_PREFETCH_LINES(surfaces + q, sizeof(Surface));
        CLR_PREFETCH_LINES(reservoirs + q, sizeof(PathReservoir));
        nq[nc++] = q;
    }
    /* work that needs no neighbour while their lines arrive */
    PtVertex x1 = pt_vertex(g, params->cam_origin.xyz, pt_params->rc_roughness);
    PtReadMutation rm = mutation ? pt_read_mutation(params, pt_params, mutation, pixel) : pt_read_mutation_off();
    int n = 0;
    for (int i = 0; i < nc; ++i) {
        uint q = nq[i];
        if (!pt_similar(g, surfaces[q], spatial->normal_threshold, spatial->depth_threshold))
            continue;
        nq[n++] = q;
    }
    /* the neighbours' confidences uncapped: the next frame's temporal cap bounds the sum */
    out[pixel] = pt_combine_mutated(PT_SCENE, r0, x1, surfaces, reservoirs, nq, n, params->cam_origin.xyz, INFINITY,
                                    spatial->mis, params, pt_params, &rng, rm, proposals, accepts, errors);
}

CLR_PASS_KERNEL void pt_spatial(PT_SCENE_PARAMS, __global const Surface* surfaces,
                                __global const PathReservoir* reservoirs, __global PathReservoir* out,
                                __global const SpatialParams* spatial, __global const PtParams* pt_params,
                                __global uint* errors, __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    pt_spatial_item(PT_SCENE, surfaces, reservoirs, out, spatial, 0, pt_params, errors, params, &proposals, &accepts);
}

/* Spatial reuse with on-read mutation (mutation_placement on-read / on-read-all): a
 * separate kernel, so that the plain pass above stays the same code. Adds the chains'
 * proposals and accepts to *stats once per work-group. */
CLR_PASS_KERNEL void pt_spatial_mutate(PT_SCENE_PARAMS, __global const Surface* surfaces,
                                       __global const PathReservoir* reservoirs, __global PathReservoir* out,
                                       __global MutationStats* stats, __global const SpatialParams* spatial,
                                       __global const MutationParams* mutation, __global const PtParams* pt_params,
                                       __global uint* errors, __global const FrameParams* params)
{
    uint proposals = 0u, accepts = 0u;
    pt_spatial_item(PT_SCENE, surfaces, reservoirs, out, spatial, mutation, pt_params, errors, params, &proposals,
                    &accepts);
    /* every item reaches the barrier in mutation_stats_group_add (pt_spatial_item returns, never exits) */
    __local uint wg_props[CLR_LOCAL_SIZE], wg_accs[CLR_LOCAL_SIZE];
    mutation_stats_group_add(wg_props, wg_accs, proposals, accepts, stats);
}
