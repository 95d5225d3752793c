/* Closest hit of a buffer of rays through the BVH8 (kernels/scene/bvh8.h);
 * same interface as trace_closest.cl: origins[i].xyz, origins[i].w = tmax, dirs[i].xyz;
 * writes hits[i] = (t, b1, b2, 0) and triangles[i] (BVH order, -1 and t = inf on a
 * miss). Used by tests and benchmarks through clrestir.bvh8.trace8. */
#include "clr_layout.h"
#include "scene/bvh8.h"

__kernel void trace8_closest(__global const Bvh8Node* nodes, __global const Triangle4* tris,
                             __global const float4* origins, __global const float4* dirs,
                             __global uint* errors, __global float4* hits, __global int* triangles, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float4 o = origins[i];
    Hit h;
    bool found = bvh8_intersect(nodes, tris, o.xyz, dirs[i].xyz, o.w, &h, errors);
    hits[i] = found ? (float4)(h.t, h.b1, h.b2, 0.0f) : (float4)(INFINITY, 0.0f, 0.0f, 0.0f);
    triangles[i] = found ? h.triangle : -1;
}
