/* Probe of the ReSTIR PT mutation target (kernels/restir/pt/mutation.h) for
 * tests/pt/test_pt_mutation.py: the path sampler's restricted walk (pt_walk) at the
 * primary hit surfaces[0] with the numbers (seeds[i], pss[2i], pss[2i+1]) in the
 * sub-space `want` (length | CLR_PT_NEE, 0: no walk). out[i] = (p-hat, path-space
 * pdf, k, 0): the PSS target the chain must sample; nums[i] = (u(1, LIGHT).yz,
 * u(1, BSDF).xy): the numbers of bounce 1 the path was made with. */
#include "pt_probe_walk.h"

__kernel void pt_target_probe(PT_SCENE_PARAMS, __global const Surface* surfaces, __global const uint* seeds,
                              __global const float* pss, __global float4* out, __global float4* nums, uint want,
                              uint count, __global uint* errors, __global const PtParams* pt_params,
                              __global const FrameParams* params)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float u[2] = {pss[2u * i], pss[2u * i + 1u]};
    float3 l = pt_path_u3(seeds[i], u, 1u, PT_DIM_LIGHT), b = pt_path_u3(seeds[i], u, 1u, PT_DIM_BSDF);
    nums[i] = (float4)(l.y, l.z, b.x, b.y);
    out[i] = (float4)(0.0f);
    if (want == 0u)
        return;
    float pdf;
    PathReservoir r = pt_probe_walk(PT_SCENE, surfaces[0], seeds[i], u, want, i, params, pt_params, &pdf, errors);
    if (pt_has_sample(r))
        out[i] = (float4)(r.target, pdf, (float)pt_rc_index(r.flags), 0.0f);
}
