/* Closest hits of a buffer of rays through the BVH8 (kernels/scene/bvh8.h), buffers as
 * in scene/trace_buffers.h (clrestir.accel.device.trace passes numpy arrays without
 * repacking). */
#include "clr_layout.h"
#include "scene/bvh8.h"
#include "scene/trace_buffers.h"

CLR_TRACE_CLOSEST(trace8_closest, bvh8, Bvh8Node, Triangle4)
