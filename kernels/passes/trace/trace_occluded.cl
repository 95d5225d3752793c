/* Any-hit (shadow) test of a buffer of rays through the BVH2 (kernels/scene/bvh2.h);
 * rays as in scene/trace_buffers.h. Writes occluded[i] = 1 if some triangle is hit with t
 * in (0, tmax[i * tmax_stride]), else 0. Used through clrestir.accel.device.occluded. */
#include "clr_layout.h"
#include "scene/bvh2.h"
#include "scene/trace_buffers.h"

CLR_TRACE_OCCLUDED(trace_occluded, bvh, BvhNode, Triangle)
