/* The one walk the ReSTIR PT probes take (pt_mutation_probe.cl, pt_mutation_rc_probe.cl):
 * the path sampler's restricted walk (restir/pt/path.h pt_walk) at the primary hit g
 * with the numbers (seed, u[0], u[1]) in the sub-space `want` (length | CLR_PT_NEE),
 * the walk's resampling coins from a test stream keyed by the probe index i, and the
 * path-space pdf of its path in *pdf. */
#ifndef CLR_TEST_PT_PROBE_WALK_H
#define CLR_TEST_PT_PROBE_WALK_H

#include "clr_layout.h"
#include "common/math.h"
#include "restir/pt/path.h"

inline PathReservoir pt_probe_walk(PT_SCENE_PARAMS, Surface g, uint seed, const float* u, uint want, uint i,
                                   __global const FrameParams* params, __global const PtParams* pt_params,
                                   float* pdf, __global uint* errors)
{
    PtVertex x1 = pt_vertex(g, params->cam_origin.xyz, pt_params->rc_roughness);
    x1.b1 = x1.b2 = 0.0f;
    Rng coin = rng_init(0u, i, 0u, CLR_PASS_TEST);
    return pt_walk(PT_SCENE, x1, seed, u, params, pt_params, want, &coin, pdf, errors);
}

#endif
