/* Closest hits of a buffer of rays through the BVH8 (kernels/scene/bvh8.h), laid out
 * as the host holds them (clrestir.accel.device.trace passes numpy arrays without repacking):
 * ray i starts at origins[3i .. 3i+2], runs along dirs[3i .. 3i+2], t in (0,
 * tmax[i * tmax_stride]) (stride 0: one tmax for all). Writes t[i] (inf on a miss),
 * b1[i], b2[i] and triangles[i] (BVH order, -1 on a miss). */
#include "clr_layout.h"
#include "scene/bvh8.h"

__kernel void trace8_closest(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                             __global const float* origins, __global const float* dirs, __global const float* tmax,
                             __global uint* errors, __global float* t, __global float* b1, __global float* b2,
                             __global int* triangles, uint tmax_stride, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    Hit h;
    bool found = bvh8_intersect(nodes, blocks, vload3(i, origins), vload3(i, dirs), tmax[i * tmax_stride], &h, errors);
    t[i] = found ? h.t : INFINITY;
    b1[i] = found ? h.b1 : 0.0f;
    b2[i] = found ? h.b2 : 0.0f;
    triangles[i] = found ? h.triangle : -1;
}
