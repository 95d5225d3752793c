/* Closest hits of a buffer of rays through the BVH2 (kernels/scene/bvh2.h), buffers as
 * in scene/trace_buffers.h. Used by tests and benchmarks as the BVH8's cross-check,
 * through clrestir.accel.device.trace. */
#include "clr_layout.h"
#include "scene/bvh2.h"
#include "scene/trace_buffers.h"

__kernel void trace_closest(__global const BvhNode* nodes, __global const Triangle* tris,
                            __global const float* origins, __global const float* dirs, __global const float* tmax,
                            __global uint* errors, __global float* t, __global float* b1, __global float* b2,
                            __global int* triangles, uint tmax_stride, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    Hit h;
    bool found = bvh_intersect(nodes, tris, vload3(i, origins), vload3(i, dirs), tmax[i * tmax_stride], &h, errors);
    trace_store_hit(i, found, h, t, b1, b2, triangles);
}
