/* Any-hit (shadow) test of a buffer of rays through the BVH8
 * (kernels/scene/bvh8.h); same interface as trace_occluded.cl. Writes occluded[i] = 1
 * if some triangle is hit with t in (0, origins[i].w). Used through
 * clrestir.bvh8.occluded8. */
#include "clr_layout.h"
#include "scene/bvh8.h"

__kernel void trace8_occluded(__global const Bvh8Node* nodes, __global const Triangle4* tris,
                              __global const float4* origins, __global const float4* dirs,
                              __global uint* errors, __global uint* occluded, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float4 o = origins[i];
    occluded[i] = bvh8_occluded(nodes, tris, o.xyz, dirs[i].xyz, o.w, errors) ? 1u : 0u;
}
