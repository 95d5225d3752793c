/* Any-hit (shadow) test of a buffer of rays through the BVH8 (kernels/scene/bvh8.h);
 * rays as in scene/trace_buffers.h. Writes occluded[i] = 1 if some triangle is hit with t
 * in (0, tmax[i * tmax_stride]), else 0. Used through clrestir.accel.device.occluded. */
#include "clr_layout.h"
#include "scene/bvh8.h"

__kernel void trace8_occluded(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                              __global const float* origins, __global const float* dirs, __global const float* tmax,
                              __global uint* errors, __global uchar* occluded, uint tmax_stride, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    occluded[i] = bvh8_occluded(nodes, blocks, vload3(i, origins), vload3(i, dirs), tmax[i * tmax_stride], errors);
}
