/* Closest hits of a buffer of rays through the BVH2 (kernels/scene/bvh.h), laid out as
 * in trace8_closest.cl (the same launcher, clrestir.accel.device.trace, runs both):
 * ray i starts at origins[3i .. 3i+2], runs along dirs[3i .. 3i+2], t in (0,
 * tmax[i * tmax_stride]). Writes t[i] (inf on a miss), b1[i], b2[i] and triangles[i]
 * (BVH order, -1 on a miss). Used by tests and benchmarks as the BVH8's cross-check. */
#include "clr_layout.h"
#include "scene/bvh.h"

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
    t[i] = found ? h.t : INFINITY;
    b1[i] = found ? h.b1 : 0.0f;
    b2[i] = found ? h.b2 : 0.0f;
    triangles[i] = found ? h.triangle : -1;
}
