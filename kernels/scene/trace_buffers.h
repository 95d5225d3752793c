/* The ray and hit buffers of the trace kernels (passes/trace*_closest.cl,
 * trace*_occluded.cl), as clrestir.accel.device lays them out from numpy arrays:
 * ray i starts at origins[3i .. 3i+2] and runs along dirs[3i .. 3i+2] for t in
 * (0, tmax[i * tmax_stride]) (stride 0: one tmax for every ray); a closest hit is
 * written as t[i] (inf on a miss), b1[i], b2[i] and triangles[i] (BVH order, -1 on a
 * miss), an any-hit test as occluded[i] = 1 if some triangle is hit, else 0. Both tree
 * widths use these, so one host launcher serves both, and one kernel body each
 * (CLR_TRACE_CLOSEST, CLR_TRACE_OCCLUDED below, on the width's P##_intersect /
 * P##_occluded of scene/bvh.h) serves both widths. */
#ifndef CLR_TRACE_BUFFERS_H
#define CLR_TRACE_BUFFERS_H

#include "scene/bvh.h"

inline void trace_store_hit(uint i, bool found, Hit h, __global float* t, __global float* b1, __global float* b2,
                            __global int* triangles)
{
    t[i] = found ? h.t : INFINITY;
    b1[i] = found ? h.b1 : 0.0f;
    b2[i] = found ? h.b2 : 0.0f;
    triangles[i] = found ? h.triangle : -1;
}

/* __kernel NAME(nodes, tris, origins, dirs, tmax, errors, t, b1, b2, triangles,
 * tmax_stride, count): closest hits of `count` rays through the tree of width P. */
#define CLR_TRACE_CLOSEST(NAME, P, NODE, TRI)                                                                          \
    __kernel void NAME(__global const NODE* nodes, __global const TRI* tris, __global const float* origins,            \
                       __global const float* dirs, __global const float* tmax, __global uint* errors,                  \
                       __global float* t, __global float* b1, __global float* b2, __global int* triangles,             \
                       uint tmax_stride, uint count)                                                                   \
    {                                                                                                                  \
        uint i = get_global_id(0);                                                                                     \
        if (i >= count)                                                                                                \
            return;                                                                                                    \
        Hit h;                                                                                                         \
        bool found = P##_intersect(nodes, tris, vload3(i, origins), vload3(i, dirs), tmax[i * tmax_stride], &h,        \
                                   errors);                                                                            \
        trace_store_hit(i, found, h, t, b1, b2, triangles);                                                            \
    }

/* __kernel NAME(nodes, tris, origins, dirs, tmax, errors, occluded, tmax_stride,
 * count): any-hit (shadow) tests of `count` rays through the tree of width P. */
#define CLR_TRACE_OCCLUDED(NAME, P, NODE, TRI)                                                                         \
    __kernel void NAME(__global const NODE* nodes, __global const TRI* tris, __global const float* origins,            \
                       __global const float* dirs, __global const float* tmax, __global uint* errors,                  \
                       __global uchar* occluded, uint tmax_stride, uint count)                                         \
    {                                                                                                                  \
        uint i = get_global_id(0);                                                                                     \
        if (i >= count)                                                                                                \
            return;                                                                                                    \
        occluded[i] = P##_occluded(nodes, tris, vload3(i, origins), vload3(i, dirs), tmax[i * tmax_stride], errors);  \
    }

#endif
