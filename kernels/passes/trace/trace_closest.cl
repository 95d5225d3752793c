/* Closest hits of a buffer of rays through the BVH2 (kernels/scene/bvh2.h), buffers as
 * in scene/trace_buffers.h. Used by tests and benchmarks as the BVH8's cross-check,
 * through clrestir.accel.device.trace. */
#include "clr_layout.h"
#include "scene/bvh2.h"
#include "scene/trace_buffers.h"

CLR_TRACE_CLOSEST(trace_closest, bvh, BvhNode, Triangle)
