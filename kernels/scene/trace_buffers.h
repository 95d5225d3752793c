/* The ray and hit buffers of the trace kernels (passes/trace*_closest.cl,
 * trace*_occluded.cl), as clrestir.accel.device lays them out from numpy arrays:
 * ray i starts at origins[3i .. 3i+2] and runs along dirs[3i .. 3i+2] for t in
 * (0, tmax[i * tmax_stride]) (stride 0: one tmax for every ray); a closest hit is
 * written as t[i] (inf on a miss), b1[i], b2[i] and triangles[i] (BVH order, -1 on a
 * miss). Both tree widths use these, so one host launcher serves both. */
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

#endif
