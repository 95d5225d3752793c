/* Probes of the ReSTIR PT mutation target on paths that reconnect, for
 * tests/pt/test_pt_mutation_rc.py.
 *
 * pt_rc_target_probe: the path sampler's restricted walk (pt_walk) at the primary hit
 * surfaces[0] with the numbers (seeds[i], pss[2i], pss[2i+1]) in the sub-space `want`
 * (length | CLR_PT_NEE). out[i] = (p-hat, k, 0, 0) of the walk's path (0 if none),
 * pos[i] = its reconnection vertex x_k (w = 1; w = 0 when k = 0).
 *
 * pt_rc_position: the point on BVH-order triangle tri[i] at barycentrics
 * (b[2i], b[2i+1]) (w = 1; w = 0 for tri < 0): x_k of a reservoir. */
#include "pt_probe_walk.h"

__kernel void pt_rc_target_probe(PT_SCENE_PARAMS, __global const Surface* surfaces, __global const uint* seeds,
                                 __global const float* pss, __global float4* out, __global float4* pos, uint want,
                                 uint count, __global uint* errors, __global const PtParams* pt_params,
                                 __global const FrameParams* params)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float u[2] = {pss[2u * i], pss[2u * i + 1u]};
    out[i] = (float4)(0.0f);
    pos[i] = (float4)(0.0f);
    float pdf;
    PathReservoir r = pt_probe_walk(PT_SCENE, surfaces[0], seeds[i], u, want, i, params, pt_params, &pdf, errors);
    if (!pt_has_sample(r))
        return;
    out[i] = (float4)(r.target, (float)pt_rc_index(r.flags), 0.0f, 0.0f);
    if (r.rc_triangle >= 0 && pt_rc_index(r.flags) > 0u)
        pos[i] = (float4)(pt_point_on(tris, r.rc_triangle, r.rc_b1, r.rc_b2), 1.0f);
}

__kernel void pt_rc_position(__global const Triangle* tris, __global const int* tri, __global const float* b,
                             __global float4* pos, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    pos[i] = (float4)(0.0f);
    if (tri[i] >= 0)
        pos[i] = (float4)(pt_point_on(tris, tri[i], b[2u * i], b[2u * i + 1u]), 1.0f);
}

/* pt_rc_record: the reservoir of pt_walk's path at surfaces[0] with the numbers
 * (seeds[i], pss[2i], pss[2i+1]) in the sub-space wants[i] (a start state of the
 * chains: W = weight_sum / p-hat = 1 for the walk's one candidate). */
__kernel void pt_rc_record(PT_SCENE_PARAMS, __global const Surface* surfaces, __global const uint* seeds,
                           __global const float* pss, __global const uint* wants, __global PathReservoir* res,
                           uint count, __global uint* errors, __global const PtParams* pt_params,
                           __global const FrameParams* params)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float u[2] = {pss[2u * i], pss[2u * i + 1u]};
    float pdf;
    res[i] = pt_probe_walk(PT_SCENE, surfaces[0], seeds[i], u, wants[i], i, params, pt_params, &pdf, errors);
}
