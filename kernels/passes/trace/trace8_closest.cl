/* Closest hits of a buffer of rays through the BVH8 (kernels/scene/bvh8.h), buffers as
 * in scene/trace_buffers.h (clrestir.accel.device.trace passes numpy arrays without
 * repacking). */
#include "clr_layout.h"
#include "scene/bvh8.h"
#include "scene/trace_buffers.h"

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
    trace_store_hit(i, found, h, t, b1, b2, triangles);
}
