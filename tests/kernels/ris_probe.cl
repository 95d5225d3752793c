/* Test kernels for restir/di/reservoir.h: the streaming pick for a fixed candidate set,
 * and f(Y) W on a 1-D toy domain. The host checks distributions and means. */
#include "clr_layout.h"
#include "common/rng.h"
#include "restir/di/reservoir.h"

/* Stream k candidates with fixed weights w[j]; write the picked index per item.
 * wrong != 0: a deliberately wrong rule (uniform reservoir sampling, ignoring w). */
__kernel void ris_pick(__global const float* w, uint k, uint seed, uint wrong, __global int* picked)
{
    uint i = get_global_id(0);
    Rng rng = rng_init(seed, i, 0, CLR_PASS_TEST);
    Reservoir r = reservoir_empty();
    for (uint j = 0; j < k; ++j) {
        if (wrong) {
            if (rng_next(&rng) * (float)(j + 1) < 1.0f)
                r.light = (int)j;
        } else {
            reservoir_stream(&r, w[j], (int)j, 0.0f, 0.0f, w[j], rng_next(&rng));
        }
    }
    picked[i] = r.light;
}

/* 1-D toy on [0, 1]: M uniform candidates (source pdf 1), target p-hat, integrand f.
 * Output f(Y) W with W = sum(w) / p-hat(Y), w = p-hat(x) / (M p_src(x)).
 * variant 0: correct; 1: W without the 1/M; 2: target with a smaller support than f. */
inline float toy_f(float x) { return x * (1.0f - x) + 0.05f; }
inline float toy_target(float x, uint variant) { return (variant == 2 && x < 0.2f) ? 0.0f : x * x + 0.1f; }

__kernel void ris_toy(uint m, uint seed, uint variant, __global float* out)
{
    uint i = get_global_id(0);
    Rng rng = rng_init(seed, i, 0, CLR_PASS_TEST);
    Reservoir r = reservoir_empty();
    float mw = (variant == 1) ? 1.0f : (float)m;
    for (uint j = 0; j < m; ++j) {
        float x = rng_next(&rng);
        float t = toy_target(x, variant);
        reservoir_stream(&r, t / mw, 0, x, 0.0f, t, rng_next(&rng));
    }
    reservoir_finalize(&r);
    out[i] = r.light >= 0 ? toy_f(r.u) * r.ucw : 0.0f;
}
