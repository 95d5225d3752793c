/* ReSTIR PT spatial reuse: combine the pixel's path reservoir (canonical) with n
 * neighbours from a disk of radius r px by GRIS over hybrid shifts with pairwise MIS
 * (restir/pt/reuse.h). Neighbour offsets: a Vogel spiral with a per-pixel random
 * rotation, as in DI (passes/di/spatial.cl); neighbours whose normal or depth differs
 * are skipped (a G-buffer decision, independent of their samples). Reads `reservoirs`
 * at other pixels, writes `out`: a separate enqueue. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "restir/pt/reuse.h"

CLR_PASS_KERNEL void pt_spatial(PT_SCENE_PARAMS, __global const Surface* surfaces,
                                __global const PathReservoir* reservoirs, __global PathReservoir* out,
                                __global uint* errors, __global const PtParams* pt_params)
{
    __global const PtParams* params = pt_params;
    uint pixel = get_global_id(0);
    uint w = params->width, h = params->height;
    if (pixel >= w * h)
        return;
    Surface g = surfaces[pixel];
    PathReservoir r0 = pt_reservoir_load(reservoirs, pixel, errors);
    if (g.triangle < 0 || params->spatial_neighbors == 0u) {
        out[pixel] = r0;
        return;
    }
    PtVertex x1 = pt_vertex(g, params->cam_origin.xyz, params->rc_roughness);
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_PT_RESAMPLE, 1u);
    float cs, sn = sincos(CLR_TWO_PI * rng_next(&rng), &cs);
    const float cg = -0.73736887f, sg = 0.67549029f; /* cos, sin of the golden angle */
    uint k = min(params->spatial_neighbors, (uint)CLR_MAX_NEIGHBORS);
    uint nq[CLR_MAX_NEIGHBORS];
    int n = 0;
    int x = (int)(pixel % w), y = (int)(pixel / w);
    for (uint i = 0; i < k; ++i) {
        float rad = params->spatial_radius * sqrt(((float)i + 0.5f) / (float)k);
        int nx = x + (int)rint(rad * cs), ny = y + (int)rint(rad * sn);
        float c2 = cs * cg - sn * sg;
        sn = sn * cg + cs * sg;
        cs = c2;
        if (nx < 0 || ny < 0 || nx >= (int)w || ny >= (int)h || (nx == x && ny == y))
            continue;
        uint q = (uint)ny * w + (uint)nx;
        if (!pt_similar(g, surfaces[q], params->normal_threshold, params->depth_threshold))
            continue;
        nq[n++] = q;
    }
    out[pixel] = pt_combine(PT_SCENE, r0, x1, surfaces, reservoirs, nq, n, params->cam_origin.xyz,
                            params->confidence_cap, params, &rng, errors);
}
