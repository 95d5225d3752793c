/* Reservoir operations: streaming RIS, finalisation, guarded loads.
 * Measure: the sample is a point y on an emitter; `target` is p-hat(y) per unit
 * emitter area (counting measure for punctual lights) and `ucw` W is in the inverse
 * of that measure, so f(y) * W estimates the pixel's direct-light integral
 * (docs/algorithm.md §1, §2.1). */
#ifndef CLR_RESERVOIR_H
#define CLR_RESERVOIR_H

#include "clr_layout.h"
#include "common/math.h"

/* Passes that run once per reservoir sample: work item = sample * pixels + pixel
 * (the R samples of a pixel are R planes of the reservoir buffers). */
typedef struct {
    uint item, pixel, sample, pixels;
} SampleItem;

inline bool sample_item(__global const FrameParams* p, SampleItem* it)
{
    it->pixels = p->width * p->height;
    it->item = get_global_id(0);
    if (it->item >= it->pixels * p->samples_per_pixel)
        return false;
    it->pixel = it->item % it->pixels;
    it->sample = it->item / it->pixels;
    return true;
}

inline Reservoir reservoir_empty(void)
{
    Reservoir r;
    r.light = -1;
    r.u = 0.0f;
    r.v = 0.0f;
    r.target = 0.0f;
    r.weight_sum = 0.0f;
    r.ucw = 0.0f;
    r.confidence = 0.0f;
    r.flags = 0u;
    return r;
}

/* Stream one candidate with resampling weight w (>= 0): it replaces the current
 * pick with probability w / weight_sum (weighted reservoir sampling). `rnd` is a
 * fresh uniform. Returns 1 if the candidate was picked. */
inline int reservoir_stream(Reservoir* r, float w, int light, float u, float v, float target, float rnd)
{
    if (!(w > 0.0f) || !clr_finite(w))
        return 0;
    r->weight_sum += w;
    if (rnd * r->weight_sum < w) {
        r->light = light;
        r->u = u;
        r->v = v;
        r->target = target;
        return 1;
    }
    return 0;
}

/* W = weight_sum / p-hat(Y) (GRIS, Lin et al. 2022 eq. 8); W = 0 when the target
 * or the weight sum is 0, or the result is not finite (docs/algorithm.md §5). */
inline void reservoir_finalize(Reservoir* r)
{
    float w = (r->target > 0.0f && r->weight_sum > 0.0f) ? r->weight_sum / r->target : 0.0f;
    if (!clr_finite(w) || r->light < 0)
        w = 0.0f;
    r->ucw = w;
    if (w == 0.0f) {
        r->light = -1;
        r->target = 0.0f;
    }
}

/* 0: valid; CLR_ERR_NAN_DROP: a non-finite field; CLR_ERR_NEGATIVE_DROP: a negative
 * weight; CLR_ERR_BAD_LIGHT: a light index outside the light table (an empty
 * reservoir has light = -1). */
inline int reservoir_check(Reservoir r, uint light_count)
{
    if (r.light < -1 || (r.light >= 0 && (uint)r.light >= light_count))
        return CLR_ERR_BAD_LIGHT;
    if (!(clr_finite(r.ucw) && clr_finite(r.weight_sum) && clr_finite(r.target) && clr_finite(r.confidence)))
        return CLR_ERR_NAN_DROP;
    if (r.ucw < 0.0f || r.weight_sum < 0.0f || r.target < 0.0f || r.confidence < 0.0f)
        return CLR_ERR_NEGATIVE_DROP;
    return 0;
}

/* Load with the guards of docs/algorithm.md §5: a reservoir whose weights are non-finite
 * or negative is dropped (replaced by an empty one) and counted. */
inline Reservoir reservoir_load(__global const Reservoir* buf, uint i, uint light_count, __global uint* errors)
{
    Reservoir r = buf[i];
    int bad = reservoir_check(r, light_count);
    if (bad) {
        atomic_inc(&errors[bad]);
        return reservoir_empty();
    }
    return r;
}

/* The same guard without counting, for a second read of a reservoir already loaded
 * (and counted) once by the same work item. */
inline Reservoir reservoir_load_again(__global const Reservoir* buf, uint i, uint light_count)
{
    Reservoir r = buf[i];
    return reservoir_check(r, light_count) ? reservoir_empty() : r;
}

#endif
