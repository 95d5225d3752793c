/* Any-hit (shadow) test of a buffer of rays through the BVH2 (kernels/scene/bvh2.h);
 * rays as in scene/trace_buffers.h. Writes occluded[i] = 1 if some triangle is hit with t
 * in (0, tmax[i * tmax_stride]), else 0. Used through clrestir.accel.device.occluded. */
#include "clr_layout.h"
#include "scene/bvh2.h"

__kernel void trace_occluded(__global const BvhNode* nodes, __global const Triangle* tris,
                             __global const float* origins, __global const float* dirs, __global const float* tmax,
                             __global uint* errors, __global uchar* occluded, uint tmax_stride, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    occluded[i] = bvh_occluded(nodes, tris, vload3(i, origins), vload3(i, dirs), tmax[i * tmax_stride], errors);
}
