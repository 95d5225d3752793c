/* Spatial neighbours of a pixel, shared by every integrator's spatial reuse
 * (passes/di/spatial.cl, passes/pt/spatial.cl): k offsets on a Vogel spiral of radius
 * r, offset i at radius r sqrt((i + 0.5) / k) and angle rot + i * golden angle, with
 * rot uniform per pixel. The angle is stepped by a fixed rotation (one sincos per
 * pixel instead of one per neighbour). Which neighbours a pixel draws changes no
 * estimator's expectation (GRIS is unbiased for any choice independent of the
 * reused samples); the spiral spreads them evenly over the disk.
 *
 * And the temporal neighbour, shared by every integrator's temporal reuse
 * (passes/di/temporal.cl, passes/pt/temporal.cl): history_pixel. */
#ifndef CLR_RESTIR_NEIGHBORS_H
#define CLR_RESTIR_NEIGHBORS_H

#include "common/builtins.h"
#include "common/math.h"

typedef struct {
    float cs, sn; /* cos, sin of the next offset's angle */
    float radius; /* r, px */
    uint k;       /* neighbours drawn */
    int x, y;     /* the pixel */
    uint w, h;    /* image size */
} NeighborSpiral;

/* The spiral of `pixel` without its rotation (cs = 1, sn = 0). */
inline NeighborSpiral neighbor_spiral_at(uint pixel, uint w, uint h, uint k, float radius)
{
    NeighborSpiral s;
    s.cs = 1.0f;
    s.sn = 0.0f;
    s.radius = radius;
    s.k = min(k, (uint)CLR_MAX_NEIGHBORS);
    s.x = (int)(pixel % w);
    s.y = (int)(pixel / w);
    s.w = w;
    s.h = h;
    return s;
}

/* u: the pixel's uniform for the spiral's rotation. */
inline NeighborSpiral neighbor_spiral(uint pixel, uint w, uint h, uint k, float radius, float u)
{
    NeighborSpiral s = neighbor_spiral_at(pixel, w, h, k, radius);
    s.sn = clr_sincos_turn(u, &s.cs);
    return s;
}

/* Offset i (call with i = 0, 1, .. k-1 in order: it advances the angle). 1 and the
 * neighbour's pixel in *q if it lies inside the image and is not the pixel itself. */
inline int neighbor_next(NeighborSpiral* s, uint i, uint* q)
{
    const float cg = -0.73736887f, sg = 0.67549029f; /* cos, sin of the golden angle 2.39996323 */
    float rad = s->radius * sqrt(((float)i + 0.5f) / (float)s->k);
    int nx = s->x + (int)rint(rad * s->cs), ny = s->y + (int)rint(rad * s->sn);
    float c2 = s->cs * cg - s->sn * sg;
    s->sn = s->sn * cg + s->cs * sg;
    s->cs = c2;
    if (nx < 0 || ny < 0 || nx >= (int)s->w || ny >= (int)s->h || (nx == s->x && ny == s->y))
        return 0;
    *q = (uint)ny * s->w + (uint)nx;
    return 1;
}

/* Prefetch hints for every neighbour of spiral S (walked on a copy): its Surface
 * SURFACES[q] and its record RECORDS[q] (a Reservoir or PathReservoir array). The DI
 * and PT spatial passes issue them a work item ahead, for the next pixel's spiral:
 * PoCL runs a work-group's items in order on one core, so an item's own prefetches
 * come too late to hide its misses. Hints only: no value changes. CLR_PREFETCH_LINES
 * is common/builtins.h's. */
#define CLR_PREFETCH_NEIGHBORS(S, SURFACES, RECORDS)                                                                \
    {                                                                                                              \
        NeighborSpiral pn_ = (S);                                                                                  \
        for (uint i_ = 0; i_ < pn_.k; ++i_) {                                                                      \
            uint q_;                                                                                               \
            if (!neighbor_next(&pn_, i_, &q_))                                                                     \
                continue;                                                                                          \
            CLR_PREFETCH_LINES((SURFACES) + q_, sizeof(*(SURFACES)));                                              \
            CLR_PREFETCH_LINES((RECORDS) + q_, sizeof(*(RECORDS)));                                                \
        }                                                                                                          \
    }

/* The depth at which the previous frame's camera saw render-space point p (along its
 * axis, as Surface.depth): what the history's depth must agree with. Comparing the
 * current frame's depth instead rejects every history the camera moved towards or
 * away from by more than depth_threshold of its distance: dollies of 4 and 3 m per
 * frame down a street left 0.3-3.2 % of city-lights' and 4.0-4.2 % of city-block's
 * hit pixels a history (95-96 % with this depth; benchmarks/history_share.py). For a
 * static camera it is the current depth, up to rounding. */
inline float history_depth(__global const FrameParams* params, float3 p)
{
    return dot(p - params->prev_cam_origin.xyz, params->prev_cam_forward.xyz);
}

/* The previous frame's pixel *prev that holds pixel `pixel`'s history: the one whose
 * square contains the pixel centre moved by the G-buffer's motion vector
 * (Surface.motion); false if the motion is not finite or leads off the image. A
 * G-buffer decision, independent of any reservoir's sample. */
inline bool history_pixel(__global const FrameParams* params, uint pixel, float2 motion, uint* prev)
{
    uint w = params->width, h = params->height;
    if (!clr_finite(motion.x) || !clr_finite(motion.y))
        return false;
    float px = (float)(pixel % w) + 0.5f + motion.x, py = (float)(pixel / w) + 0.5f + motion.y;
    int ix = (int)floor(px), iy = (int)floor(py);
    if (ix < 0 || iy < 0 || ix >= (int)w || iy >= (int)h)
        return false;
    *prev = (uint)iy * w + (uint)ix;
    return true;
}

#endif
