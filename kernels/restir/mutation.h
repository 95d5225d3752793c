/* MCMC mutations of reservoir samples (Sawhney et al. 2024; ALGORITHM.md §3).
 * Takes one reservoir (light, u, v, W) at a shading point and applies k
 * Metropolis-Hastings steps that leave the target p-hat invariant; produces the
 * mutated reservoir with its W updated by supplement eq. S(1), plus the number of
 * proposals and acceptances. Used by kernels/passes/mutate.cl and test kernels.
 *
 * Measure. The state is a light point y = (light, u, v). W and p-hat are per unit
 * emitter area on triangles and in the counting measure on punctual lights (the
 * "shared measure" of reservoir.h); light_sample's pdf is in the same measure.
 *
 * Moves, chosen with fixed (state-independent) probabilities, each of which
 * satisfies detailed balance on its own, so their mixture leaves p-hat invariant:
 *   independence (prob independent_prob): y ~ light_sample, T(x -> y) = p_src(y);
 *       a = min(1, p-hat(y) p_src(x) / (p-hat(x) p_src(y)))      (Hastings ratio).
 *   triangle hop (prob hop_prob): same (u, v) on a triangle light j chosen uniformly
 *       among the T triangle lights. T(x -> y) = 1/T in the (index, u, v) measure,
 *       symmetric, so the ratio takes p-hat per unit (u, v): p-hat_uv = p-hat_A * A
 *       (the square-root warp maps the unit square onto the triangle with constant
 *       Jacobian A), a = min(1, p-hat_A(y) A_j / (p-hat_A(x) A_i)).
 *   random walk (otherwise): (u, v) += a Gaussian (sigma = step) or Kelemen-style
 *       exponential step (magnitude from step/64 to step, random sign), wrapped on
 *       the torus [0,1)^2. Wrapping keeps T symmetric (clamping would not: it piles
 *       mass on the border that the reverse move cannot undo). Inside one triangle
 *       the Jacobian A cancels: a = min(1, p-hat_A(y) / p-hat_A(x)).
 * A move that does not apply (walk or hop from a punctual light, hop without a
 * triangle light) is a rejected proposal: staying put keeps any density invariant.
 * Proposals with p-hat(y) = 0, a non-finite ratio or a non-finite new W are rejected.
 *
 * Why the result is unbiased (the proof of ALGORITHM.md §3). Let K(x, y) be the
 * kernel of the k steps; it leaves p-hat invariant, int p-hat(x) K(x, y) dx =
 * p-hat(y). Let W be an unbiased contribution weight for X: E[g(X) W] = int g for
 * every g supported in supp p-hat. On acceptance W' = W p-hat(X) / p-hat(Y) (S(1);
 * on rejection Y = X and the ratio is 1, so one formula covers both). Then
 *   E[f(Y) W'] = E[ W p-hat(X) E[f(Y)/p-hat(Y) | X] ]
 *              = int p-hat(x) int K(x, y) f(y) / p-hat(y) dy dx      (W is a UCW for X)
 *              = int p-hat(y) f(y) / p-hat(y) dy = int f            (invariance)
 * provided supp f ⊆ supp p-hat ⊆ supp X. No burn-in is needed: a single step already
 * gives an unbiased W', and W' is again an unbiased contribution weight, so the
 * spatial reuse that follows stays unbiased. Samples with p-hat(X) = 0 or W = 0 are
 * left alone: they add int_{p-hat = 0} f = 0 either way.
 * The W update is measure-independent: the Jacobians cancel between p-hat(X) and
 * p-hat(Y) as long as W and p-hat share one measure (here area/counting), even for
 * the hop, whose acceptance ratio needs the uv measure.
 *
 * Visibility (cfg.visibility = 1). The chain then targets p-hat_V = p-hat * V, with
 * one shadow ray per proposal that passes the unshadowed test (V is 0 or 1, so
 * testing xi < ratio first and tracing only then gives the same decision). The proof
 * above holds with p-hat_V in place of p-hat because supp f ⊆ supp p-hat_V (f already
 * contains V) ⊆ supp p-hat ⊆ supp X. A sample whose X is occluded is left alone (its
 * f(X) = 0, and it is outside supp p-hat_V, see the last sentence of the proof). For
 * visible X and accepted Y, V(X) = V(Y) = 1, so the W update p-hat_V(X)/p-hat_V(Y)
 * equals p-hat(X)/p-hat(Y) and the stored `target` stays the unshadowed p-hat(Y).
 *
 * weight_sum is left unchanged. It keeps its meaning "sum of resampling weights at the
 * last resampling", and the invariant W = weight_sum / target of reservoir_finalize
 * still holds: W' = W p-hat(X)/p-hat(Y) = (weight_sum / p-hat(X)) p-hat(X)/p-hat(Y)
 * = weight_sum / p-hat(Y). Confidence is unchanged (a mutation draws no candidates).
 *
 * Negative controls (test_flags, for tests only): CLR_TEST_NO_HASTINGS drops
 * p_src(x)/p_src(y) from the independence ratio; CLR_TEST_NO_AREA_JACOBIAN drops
 * A_j/A_i from the hop ratio; CLR_TEST_CLAMP_WALK clamps the walk to the square
 * instead of wrapping it. Each makes the chain's stationary density wrong.
 *
 * Light order (clrestir/lights.py): triangle lights first, then punctual lights, so
 * the triangle lights are exactly the indices [0, T). */
#ifndef CLR_MUTATION_H
#define CLR_MUTATION_H

#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "scene/lights.h"
#include "restir/reservoir.h"
#include "restir/target.h"

/* Ratio of the Kelemen exponential step's largest to smallest magnitude. */
#define CLR_MUTATION_KELEMEN_RANGE 64.0f

typedef struct {
    uint steps;             /* k: MH steps per sample */
    float step;             /* random-walk scale in the unit (u, v) square */
    float independent_prob; /* probability of an independence move */
    float hop_prob;         /* probability of a triangle hop */
    uint step_kernel;       /* CLR_STEP_GAUSSIAN or CLR_STEP_EXPONENTIAL */
    uint visibility;        /* 1: target includes visibility */
    uint test_flags;        /* CLR_TEST_* negative controls */
    uint light_count;       /* entries in the Light buffer */
} MutationConfig;

inline MutationConfig mutation_config(__global const FrameParams* p)
{
    MutationConfig c;
    c.steps = p->mutations;
    c.step = p->mutation_step;
    c.independent_prob = p->mutation_independent_prob;
    c.hop_prob = p->mutation_hop_prob;
    c.step_kernel = p->mutation_kernel;
    c.visibility = p->mutation_visibility;
    c.test_flags = p->test_flags;
    c.light_count = p->light_count;
    return c;
}

/* Number T of triangle lights: the length of the leading run of triangles in the
 * Light buffer (binary search on the kind; see "Light order" above). */
inline uint mutation_triangle_lights(__global const Light* lights, uint count)
{
#if (CLR_LIGHT_KINDS & (CLR_LIGHT_KIND_POINTS | CLR_LIGHT_KIND_SPOTS))
    uint lo = 0u, hi = count; /* [0, lo) are triangles, [hi, count) punctual */
    while (lo < hi) {
        uint mid = lo + (hi - lo) / 2u;
        if (lights[mid].kind == CLR_LIGHT_TRIANGLE)
            lo = mid + 1u;
        else
            hi = mid;
    }
    return lo;
#elif (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_TRIANGLES)
    return count;
#else
    return 0u;
#endif
}

/* Wrap a coordinate onto [0, 1) (torus). x - floor(x) can round up to 1 for tiny
 * negative x; 1 and 0 are the same point of the torus. */
inline float mutation_wrap(float x)
{
    float w = x - floor(x);
    return (w >= 1.0f || !(w >= 0.0f)) ? 0.0f : w;
}

/* Symmetric random-walk offset in (u, v) from uniforms q in [0,1)^2.
 * Gaussian: Box-Muller, sigma = step per coordinate. Exponential (Kelemen et al.
 * 2002): per coordinate a sign from the first half/second half of q and a magnitude
 * step * exp(-ln(R) t), t uniform: log-uniform between step/R and step. Both are
 * symmetric densities of the offset d (p(d) = p(-d)), so T(x -> y) = T(y -> x). */
inline float2 mutation_walk_offset(uint step_kernel, float step, float2 q)
{
    if (step_kernel == CLR_STEP_EXPONENTIAL) {
        float2 d;
        float t0 = q.x < 0.5f ? 2.0f * q.x : 2.0f * q.x - 1.0f;
        float t1 = q.y < 0.5f ? 2.0f * q.y : 2.0f * q.y - 1.0f;
        float l = log(CLR_MUTATION_KELEMEN_RANGE);
        d.x = step * exp(-l * t0) * (q.x < 0.5f ? -1.0f : 1.0f);
        d.y = step * exp(-l * t1) * (q.y < 0.5f ? -1.0f : 1.0f);
        return d;
    }
    float r = step * sqrt(-2.0f * log(1.0f - q.x)); /* 1 - q.x in (0, 1] */
    float c, s = sincos(CLR_TWO_PI * q.y, &c);
    return (float2)(r * c, r * s);
}

/* Apply cfg.steps MH steps to reservoir *r at shading point sp. Counts proposals and
 * acceptances into *proposals / *accepts (private counters). nodes/tris are read
 * only when cfg.visibility is set. Leaves *r untouched when W = 0 or p-hat(X) = 0. */
inline void mutation_run(Reservoir* r, ShadingPoint sp, __global const Bvh8Node* nodes, __global const Triangle4* tris,
                         __global const Light* lights, __global const AliasEntry* alias, MutationConfig cfg,
                         Rng* rng, uint* proposals, uint* accepts, __global uint* errors)
{
    if (!sp.valid || r->light < 0 || !(r->ucw > 0.0f) || cfg.steps == 0u)
        return;
    if ((uint)r->light >= cfg.light_count) {
        atomic_inc(&errors[CLR_ERR_BAD_LIGHT]);
        return;
    }
    LightPoint x = light_at(lights, alias, r->light, r->u, r->v);
    /* p-hat(X) at this pixel (area/counting measure, unshadowed): the reservoir stores
     * it, and W = weight_sum / target is defined with exactly that value. */
    float tx = r->target;
    if (!(tx > 0.0f) || !clr_finite(tx))
        return;
    if (cfg.visibility &&
        !bvh8_visible(nodes, tris, sp.p, sp.ng, sp.offset, x.position, x.normal, x.offset, x.slope, errors))
        return; /* X outside supp p-hat_V: leave it (see the header) */
    uint ntri = mutation_triangle_lights(lights, cfg.light_count);
    float w = r->ucw;
    uint props = 0u, accs = 0u;

    for (uint s = 0u; s < cfg.steps; ++s) {
        float2 c = rng_next2(rng); /* c.x: move choice, c.y: acceptance */
        float3 q = rng_next3(rng); /* proposal */
        ++props;
        LightPoint y;
        float ty, ratio;
        if (c.x < cfg.independent_prob) {
            y = light_sample(lights, alias, cfg.light_count, q);
            if (!(y.pdf > 0.0f))
                continue;
            ty = target_of(sp, lights, y);
            /* a = p-hat(y) T(y->x) / (p-hat(x) T(x->y)) with T(x->y) = p_src(y):
             * p-hat/p_src is a density ratio in the shared measure (area/counting). */
            ratio = (cfg.test_flags & CLR_TEST_NO_HASTINGS) ? ty / tx : (ty * x.pdf) / (tx * y.pdf);
        } else if (c.x < cfg.independent_prob + cfg.hop_prob) {
            if (x.delta || ntri == 0u)
                continue;
            uint j = min((uint)(q.x * (float)ntri), ntri - 1u);
            y = light_at(lights, alias, (int)j, x.u, x.v);
            if (!(y.pdf > 0.0f))
                continue;
            ty = target_of(sp, lights, y);
            /* symmetric in the (index, u, v) measure: a = p-hat_uv(y) / p-hat_uv(x),
             * p-hat_uv = p-hat_A * A (Jacobian of the square-root warp). */
            float aj = lights[j].area, ai = lights[x.light].area;
            ratio = (cfg.test_flags & CLR_TEST_NO_AREA_JACOBIAN) ? ty / tx : (ty * aj) / (tx * ai);
        } else {
            if (x.delta)
                continue;
            float2 d = mutation_walk_offset(cfg.step_kernel, cfg.step, q.xy);
            float2 uv = (float2)(mutation_wrap(x.u + d.x), mutation_wrap(x.v + d.y));
            if (cfg.test_flags & CLR_TEST_CLAMP_WALK) /* negative control: clamping is not symmetric */
                uv = clamp((float2)(x.u + d.x, x.v + d.y), 0.0f, 0.99999994f);
            y = light_at(lights, alias, x.light, uv.x, uv.y);
            if (!(y.pdf > 0.0f))
                continue;
            ty = target_of(sp, lights, y);
            /* symmetric in (u, v) on one triangle: the Jacobian A cancels */
            ratio = ty / tx;
        }
        if (!(ty > 0.0f) || !clr_finite(ty) || isnan(ratio))
            continue; /* p-hat(y) = 0 or non-finite: reject (ratio = +Inf accepts) */
        if (!(c.y < ratio)) /* accept with probability min(1, ratio); c.y in [0, 1) */
            continue;
        if (cfg.visibility &&
            !bvh8_visible(nodes, tris, sp.p, sp.ng, sp.offset, y.position, y.normal, y.offset, y.slope, errors))
            continue; /* p-hat_V(y) = 0 */
        /* S(1): W' = W p-hat(X) / p-hat(Y), both per unit area (counting for punctual) */
        float w_new = w * (tx / ty);
        if (!(w_new > 0.0f) || !clr_finite(w_new))
            continue;
        x = y;
        tx = ty;
        w = w_new;
        ++accs;
    }
    r->light = x.light;
    r->u = x.u;
    r->v = x.v;
    r->target = tx;
    r->ucw = w;
    *proposals += props;
    *accepts += accs;
}

#endif
