/* MCMC mutations of reservoir samples (Sawhney et al. 2024; docs/algorithm.md §3).
 * Takes one reservoir (light, u, v, W) at a shading point and applies k
 * Metropolis-Hastings steps that leave the target p-hat invariant; produces the
 * mutated reservoir with its W updated by supplement eq. S(1), plus the number of
 * proposals and acceptances. Used by kernels/passes/di/mutate.cl and test kernels.
 *
 * Measure. The state is a light point y = (light, u, v). W and p-hat are per unit
 * emitter area on triangles and in the counting measure on punctual lights (the
 * "shared measure" of reservoir.h); light_sample's pdf is in the same measure.
 *
 * Moves, chosen with fixed (state-independent) probabilities, each of which
 * satisfies detailed balance on its own, so their mixture leaves p-hat invariant:
 *   independence (prob independent_prob): y ~ the light sampler at sp (light_sampler:
 *       the power alias table, or the light BVH's pmf at (sp.p, sp.ng), fixed while the
 *       chain runs at sp, so still independent of x), T(x -> y) = p_src(y);
 *       a = min(1, p-hat(y) p_src(x) / (p-hat(x) p_src(y)))      (Hastings ratio),
 *       p_src(x) evaluated by the same sampler (light_sampler_pdf; negative control
 *       CLR_TEST_BVH_POWER_PDF: light_at's power pdf for x with BVH proposals).
 *   triangle hop (prob hop_prob): same (u, v) on a triangle light j chosen uniformly
 *       among the T triangle lights. T(x -> y) = 1/T in the (index, u, v) measure,
 *       symmetric, so the ratio takes p-hat per unit (u, v): p-hat_uv = p-hat_A * A
 *       (the square-root warp maps the unit square onto the triangle with constant
 *       Jacobian A), a = min(1, p-hat_A(y) A_j / (p-hat_A(x) A_i)).
 *   random walk (otherwise): (u, v) += a Gaussian (sigma = s) or Kelemen-style
 *       exponential step (magnitude from s/64 to s, random sign), wrapped on
 *       the torus [0,1)^2. Wrapping keeps T symmetric (clamping would not: it piles
 *       mass on the border that the reverse move cannot undo). Inside one triangle
 *       the Jacobian A cancels: a = min(1, p-hat_A(y) / p-hat_A(x)).
 *       Scale s (mutation_walk_scale): fixed, s = step; or adaptive, s = s(sp, i) a
 *       function of the shading point and the *triangle* i only, never of (u, v):
 *           s = clamp(adaptive_step * w(sp) / theta_i(sp), CLR_MUTATION_SCALE_MIN, CLR_MUTATION_SCALE_MAX),
 *       theta_i = sqrt(Omega_i), Omega_i = A_i |cos theta_c| / d_c^2 the solid angle of
 *       triangle i seen from sp, taken at its centroid c (capped at 2 pi), and w the
 *       BSDF lobe's angular width in radians (1 for Lambert; GGX: 2 alpha, mixed with 1
 *       by the specular lobe's sampling probability). A uv offset s moves the light
 *       point by about s theta_i radians as seen from sp, so `adaptive_step` is the walk's
 *       angular step in units of the lobe width: the target varies over about one
 *       lobe width, and a walk scaled to it neither stalls (tiny steps on a flat
 *       target) nor is always rejected (huge steps on a peaked one). Why this keeps
 *       the walk symmetric: the walk never changes the triangle, so x and y share i
 *       and s(sp, i), and the offset density is the same wrapped Gaussian (or
 *       exponential) both ways: T(x -> y) = g_s(y - x) = g_s(x - y) = T(y -> x), and
 *       the acceptance ratio stays p-hat_A(y) / p-hat_A(x). A scale taken at the
 *       current point (its own d and cos instead of the centroid's) would differ
 *       between x and y and need the Hastings factor g_{s(y)}(x - y) / g_{s(x)}(y - x);
 *       without it the chain's stationary density is no longer p-hat (negative
 *       control CLR_TEST_ADAPTIVE_AT_STATE, rejected by tests/di/test_mutation_adaptive.py).
 *       CLR_MUTATION_SCALE_MAX = 0.5: the wrapped Gaussian of sigma 0.5 on the unit
 *       torus is uniform within 1.5 % (its first Fourier coefficient is
 *       exp(-2 pi^2 0.25) = 0.007), so larger scales change nothing: the move is then
 *       a fresh uniform (u, v) on the same triangle.
 * A move that does not apply (walk or hop from a punctual light, hop without a
 * triangle light) is a rejected proposal: staying put keeps any density invariant.
 * Proposals with p-hat(y) = 0, a non-finite ratio or a non-finite new W are rejected.
 *
 * Why the result is unbiased (the proof of docs/algorithm.md §3). Let K(x, y) be the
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
 * instead of wrapping it; CLR_TEST_ADAPTIVE_AT_STATE takes the adaptive scale at the
 * current point. Each makes the chain's stationary density wrong.
 *
 * Light order (clrestir/lights.py): triangle lights first, then punctual lights, so
 * the triangle lights are exactly the indices [0, T).
 *
 * On-read mutation (mutation_placement = on-read, kernels/passes/di/spatial.cl). Spatial
 * reuse at receiver q borrows input i = (X_i, W_i) from neighbour pixel i. Before
 * resampling it, q runs its own chain (stream CLR_PASS_READ_MUTATION, keyed by q,
 * the sample, the spatial round and the input's slot, so two receivers never share a
 * chain, nor two rounds) of k steps
 * on its private copy; the neighbour's buffer is not written. This is supplement
 * S(11)'s model: every copy mutated independently. Two choices of target pi:
 *   neighbour (on-read):          pi = p-hat_i, at i's surface, W' = W p-hat_i(X)/p-hat_i(Y);
 *   receiver  (on-read-receiver): pi = p-hat_q * 1[p-hat_i > 0],  W' = W p-hat_q(X)/p-hat_q(Y).
 * (a) (Y, W') is an unbiased contribution-weight pair for the same domain as (X, W).
 * Let D_i = supp X_i = supp p-hat_i (input i came out of GRIS at pixel i with target
 * p-hat_i and light sampling covering every emitter), E[g(X) W] = int_{D_i} g for all g.
 * The proof above gives E[h(Y) W'] = int_{D_i} pi(x) int K(x, y) h(y) / pi(y) dy dx,
 * which is int h for h supported in supp pi provided supp pi ⊆ D_i: invariance,
 * int pi(x) K(x, y) dx = pi(y), integrates over all of supp pi, so the chain's whole
 * stationary mass must lie where X has density. For the neighbour's target that
 * holds trivially; for the receiver's it does not (q can see an emitter below i's
 * horizon), hence the indicator 1[p-hat_i > 0]: a proposal outside D_i is rejected
 * (one p-hat_i evaluation per proposal that passes the test; the negative control
 * CLR_TEST_READ_NO_RESTRICT drops it). States where the chain does not run (W = 0,
 * pi(X) = 0, X occluded with visibility) keep (X, W), so over all of D_i:
 *   E[h(Y) W'] = E[h(X) W 1[chain idle]] + E[h(Y) W' 1[chain runs]] = int_{D_i} h,
 * because "chain idle" is a function of X alone and the second term is the proof
 * above applied to g(x) = 1[runs at x] pi(x) E[h(Y)/pi(Y) | X = x] (supported in supp pi).
 * (b) GRIS stays unbiased with the same MIS weights. GRIS's proof (gris.h) uses only
 * E[m_i(X_i) f(X_i) W_i] = int_{D_i} m_i f per input, with m_i a fixed function of
 * the sample (weights depend on confidences and on p-hat_j of the *pixels*, never on
 * other inputs' samples), and sum_i m_i(x) = 1 on supp p-hat_q over the inputs whose
 * domain contains x. By (a) the domains are unchanged, so the same partition of unity
 * works, and dependence between the inputs (shared neighbours, correlated chains) does
 * not matter by linearity. What the weights need is p-hat_i evaluated at the
 * *mutated* Y (m_i(Y) ∝ c_i p-hat_i(Y) for balance/pairwise): the neighbour's target,
 * whatever the chain targeted. With pi = p-hat_i the chain leaves exactly that in
 * `target`; with the receiver's target the chain tracks p-hat_i(Y) (CLR_CHAIN_TRACK)
 * and `target` is set to it (so W = weight_sum / target no longer holds for the copy:
 * GRIS reads W, never weight_sum, of its inputs). Storing p-hat_q(Y) there instead
 * would break the pairwise/balance partition of unity (the canonical's terms use
 * p-hat_i).
 * Which target decorrelates (supplement S(11) vs S(17), notation of docs/covariance.md):
 * let two receivers j = 1, 2 borrow copies of X (W from a source with target p-hat_s),
 * and let their chains mix fully, independently. Neighbour target: Y_j ~ p-hat_s and
 * F_j = f_j(Y_j) W' = [p-hat_s(X) W] (f_j/p-hat_s)(Y_j), so Cov(F_1, F_2) =
 * Var(p-hat_s(X) W) E[f_1/p-hat_s] E[f_2/p-hat_s]: how well the source sampled its own
 * target, which temporal and spatial reuse make small (S(11)). Receiver target: Y_j ~
 * p-hat_j and F_j = [p-hat_j(X) W] (f_j/p-hat_j)(Y_j), so Cov = c_1 c_2
 * Cov(p-hat_1(X) W, p-hat_2(X) W): the no-mutation term of S(17), which no number of
 * steps removes, because the shared factor W p-hat_j(X) is fixed before the chain
 * starts. Hence on-read targets the neighbour's p-hat (measured in docs/covariance.md).
 * on-read-all (CLR_READ_CANONICAL) also gives the receiver's own (canonical) sample a
 * chain targeting p-hat_q before GRIS reads it: the mutation pass's argument, with
 * domain supp p-hat_q unchanged; its MIS weight reads p-hat_q(Y_0) from `target` and
 * the neighbours' p-hat_i(Y_0) from the mutated point.
 * Several spatial rounds (spatial_rounds > 1, integrators/di.py): round r reads round r-1's
 * output, and its on-read chains mutate the copies they borrow from it. A round's
 * output at pixel i is an unbiased contribution-weight pair for D_i = supp p-hat_i
 * (GRIS over inputs whose canonical covers D_i), with `target` = p-hat_i(Y), so (a)
 * and (b) apply to round r's inputs exactly as to round 1's; the chains of round r
 * draw from their own streams (the round enters the stream id, read_mutation), so a
 * round's chains are independent of the earlier rounds' random numbers that produced
 * their inputs.
 * Negative control CLR_TEST_READ_MIXED_TARGET: the acceptance uses one pixel's p-hat
 * and the W update the other's (W' = W p-hat_2(X)/p-hat_2(Y)); then, as above,
 * E[f(Y) W'] = int p-hat_2(x) int K(x, y) f(y) / p-hat_2(y) dy dx, which is int f only
 * if K leaves p-hat_2 invariant; K leaves pi invariant, so in general it is not. */
#ifndef CLR_MUTATION_H
#define CLR_MUTATION_H

#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "scene/lights.h"
#include "scene/light_bvh.h"
#include "restir/di/reservoir.h"
#include "restir/di/target.h"

/* Ratio of the Kelemen exponential step's largest to smallest magnitude. */
#define CLR_MUTATION_KELEMEN_RANGE 64.0f
/* Limits of the adaptive walk scale in (u, v) (see "random walk" in the header). */
#define CLR_MUTATION_SCALE_MIN 1e-4f
#define CLR_MUTATION_SCALE_MAX 0.5f

typedef struct {
    uint steps;             /* k: MH steps per sample */
    float step;             /* fixed random-walk scale in the unit (u, v) square */
    float adaptive_step;    /* adaptive walk: angular step in units of the BSDF lobe's width */
    float independent_prob; /* probability of an independence move */
    float hop_prob;         /* probability of a triangle hop */
    uint step_kernel;       /* CLR_STEP_GAUSSIAN or CLR_STEP_EXPONENTIAL */
    uint step_mode;         /* CLR_STEP_MODE_FIXED or CLR_STEP_MODE_ADAPTIVE */
    uint visibility;        /* 1: target includes visibility */
    uint test_flags;        /* CLR_TEST_* negative controls */
    uint light_count;       /* entries in the Light buffer */
    uint light_sampler;     /* FrameParams.light_sampler: the independence move's source */
    /* the light BVH (light_sampler bvh): set by the kernel that owns the buffer
     * (passes/di/mutate.cl, spatial.cl); 0 where no chain samples from it */
    __global const LightBvhNode* light_tree;
} MutationConfig;

inline MutationConfig mutation_config(__global const FrameParams* p, __global const MutationParams* mut)
{
    MutationConfig c;
    c.steps = mut->steps;
    c.step = mut->step;
    c.adaptive_step = mut->adaptive_step;
    c.independent_prob = mut->independent_prob;
    c.hop_prob = mut->hop_prob;
    c.step_kernel = mut->step_kernel;
    c.step_mode = mut->step_mode;
    c.visibility = mut->visibility;
    c.test_flags = p->test_flags;
    c.light_count = p->light_count;
    c.light_sampler = light_sampler_mode(p);
    c.light_tree = 0;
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
    float c, s = clr_sincos_turn(q.y, &c);
    return (float2)(r * c, r * s);
}

/* Angular width (radians) of the BSDF lobe at sp, for the adaptive walk scale: 1 for
 * Lambert (the cosine lobe's half-width is pi/3), 2 alpha for the GGX lobe (the
 * reflected lobe is about twice the half-vector lobe), mixed with 1 by the specular
 * lobe's sampling probability. A heuristic: any value gives a correct chain (the
 * scale depends on sp only, see the header). */
inline float mutation_lobe_width(ShadingPoint sp)
{
#if CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS)
    if (!bsdf_is_lambert(sp.m)) {
        float ps = bsdf_spec_prob(sp.m, sp.lo.z);
        return mix(1.0f, fmin(1.0f, 2.0f * sp.m.alpha), ps);
    }
#endif
    return 1.0f;
}

/* Scale of the random walk from state x (a triangle light point) at sp: cfg.step, or
 * the adaptive s(sp, triangle) of the header, which reads the triangle's centroid,
 * normal and area and never x's (u, v). CLR_TEST_ADAPTIVE_AT_STATE (negative control)
 * uses x's own point and normal instead: state-dependent, without the Hastings
 * factor it would need. */
inline float mutation_walk_scale(MutationConfig cfg, ShadingPoint sp, __global const Light* lights, LightPoint x)
{
    if (cfg.step_mode != CLR_STEP_MODE_ADAPTIVE)
        return cfg.step;
    Light L = lights[x.light];
    float3 c = (L.p0.xyz + L.p1.xyz + L.p2.xyz) * (1.0f / 3.0f);
    float3 n = (float3)(L.p0.w, L.p1.w, L.p2.w); /* unit normal (layout.py, Light) */
    if (cfg.test_flags & CLR_TEST_ADAPTIVE_AT_STATE) {
        c = x.position;
        n = x.normal;
    }
    float3 d = c - sp.p;
    float d2 = fmax(dot(d, d), CLR_MIN_DIST2);
    /* Omega = A |cos theta_c| / d^2, |cos theta_c| = |n . d| / |d| */
    float omega = fmin(L.area * fabs(dot(n, d)) * rsqrt(d2) / d2, CLR_TWO_PI);
    float s = cfg.adaptive_step * mutation_lobe_width(sp) / sqrt(omega); /* +Inf or NaN for omega = 0 */
    return (s < CLR_MUTATION_SCALE_MAX) ? fmax(s, CLR_MUTATION_SCALE_MIN) : CLR_MUTATION_SCALE_MAX;
}

/* Second-target bits of mutation_chain (on-read mutation, see the header): */
#define CLR_CHAIN_RESTRICT 1u /* reject proposals with p-hat_2(y) = 0: target p-hat * 1[p-hat_2 > 0] */
#define CLR_CHAIN_TRACK 2u    /* track p-hat_2 of the current state in *t2 (in: p-hat_2(X)) */

/* Apply cfg.steps MH steps to reservoir *r at shading point sp. Counts proposals and
 * acceptances into *proposals / *accepts (private counters). nodes/tris are read
 * only when cfg.visibility is set. Leaves *r untouched when W = 0 or p-hat(X) = 0.
 * sp2/mode2/t2: a second shading point for on-read mutation (mode2 = 0: unused, and
 * the chain is exactly mutation_run's). With CLR_CHAIN_RESTRICT the target is
 * p-hat_sp(y) * 1[p-hat_sp2(y) > 0]; with CLR_CHAIN_TRACK, *t2 follows p-hat_sp2 of
 * the state (the caller passes p-hat_sp2(X) in). p-hat_sp2 is evaluated only for
 * proposals that pass the acceptance test (an indicator, like visibility: testing
 * xi < ratio first and the indicator next is the same decision). */
inline void mutation_chain(Reservoir* r, ShadingPoint sp, ShadingPoint sp2, uint mode2, float* t2,
                           __global const Bvh8Node* nodes, __global const Triangle4* tris,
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
    /* CLR_RES_VISIBLE: V(X) = 1 was already traced from sp (restir/di/gris.h) */
    if (cfg.visibility && !(r->flags & CLR_RES_VISIBLE) &&
        !bvh8_visible(nodes, tris, sp.p, sp.ng, sp.offset, x.position, x.normal, x.offset, x.slope, errors))
        return; /* X outside supp p-hat_V: leave it (see the header) */
    uint ntri = mutation_triangle_lights(lights, cfg.light_count);
    float w = r->ucw;
    float t2x = *t2; /* p-hat_sp2 of the current state (mode2 != 0 only) */
    uint props = 0u, accs = 0u;

    for (uint s = 0u; s < cfg.steps; ++s) {
        float2 c = rng_next2(rng); /* c.x: move choice, c.y: acceptance */
        float3 q = rng_next3(rng); /* proposal */
        ++props;
        LightPoint y;
        float ty, ratio;
        if (c.x < cfg.independent_prob) {
            y = light_sampler_sample(cfg.light_sampler, cfg.light_tree, lights, alias, cfg.light_count, sp.p, sp.ng,
                                     q);
            if (!(y.pdf > 0.0f))
                continue;
            ty = target_of(sp, lights, y);
            /* p_src(x): the same sampler's pdf of the current state at sp (x may come
             * from a walk or a hop, whose light_at pdf is the power one) */
            float px = light_sampler_pdf(cfg.light_sampler, cfg.light_tree, lights, alias, cfg.light_count, x, sp.p,
                                         sp.ng);
            /* a = p-hat(y) T(y->x) / (p-hat(x) T(x->y)) with T(x->y) = p_src(y):
             * p-hat/p_src is a density ratio in the shared measure (area/counting). */
            ratio = (cfg.test_flags & CLR_TEST_NO_HASTINGS) ? ty / tx : (ty * px) / (tx * y.pdf);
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
            float2 d = mutation_walk_offset(cfg.step_kernel, mutation_walk_scale(cfg, sp, lights, x), q.xy);
            float2 uv = (float2)(mutation_wrap(x.u + d.x), mutation_wrap(x.v + d.y));
            if (cfg.test_flags & CLR_TEST_CLAMP_WALK) /* negative control: clamping is not symmetric */
                uv = clamp((float2)(x.u + d.x, x.v + d.y), 0.0f, 0.99999994f);
            y = light_at(lights, alias, x.light, uv.x, uv.y);
            if (!(y.pdf > 0.0f))
                continue;
            ty = target_of(sp, lights, y);
            /* symmetric in (u, v) on one triangle (the scale is the triangle's, the
             * same from y: see the header): the Jacobian A cancels */
            ratio = ty / tx;
        }
        if (!(ty > 0.0f) || !clr_finite(ty) || isnan(ratio))
            continue; /* p-hat(y) = 0 or non-finite: reject (ratio = +Inf accepts) */
        if (!(c.y < ratio)) /* accept with probability min(1, ratio); c.y in [0, 1) */
            continue;
        float t2y = 0.0f;
        if (mode2) {
            t2y = target_of(sp2, lights, y);
            if ((mode2 & CLR_CHAIN_RESTRICT) && !(t2y > 0.0f))
                continue; /* outside supp p-hat_2: the restricted target is 0 */
        }
        if (cfg.visibility &&
            !bvh8_visible(nodes, tris, sp.p, sp.ng, sp.offset, y.position, y.normal, y.offset, y.slope, errors))
            continue; /* p-hat_V(y) = 0 */
        /* S(1): W' = W p-hat(X) / p-hat(Y), both per unit area (counting for punctual),
         * with the p-hat the acceptance used (the indicators are 1 at X and Y).
         * Negative control CLR_TEST_READ_MIXED_TARGET: the other pixel's p-hat_2. */
        float w_new = (mode2 && (cfg.test_flags & CLR_TEST_READ_MIXED_TARGET)) ? w * (t2x / t2y) : w * (tx / ty);
        if (!(w_new > 0.0f) || !clr_finite(w_new))
            continue;
        x = y;
        tx = ty;
        t2x = t2y;
        w = w_new;
        ++accs;
    }
    r->light = x.light;
    r->u = x.u;
    r->v = x.v;
    r->target = tx;
    r->ucw = w;
    *t2 = t2x;
    *proposals += props;
    *accepts += accs;
}

inline void mutation_run(Reservoir* r, ShadingPoint sp, __global const Bvh8Node* nodes, __global const Triangle4* tris,
                         __global const Light* lights, __global const AliasEntry* alias, MutationConfig cfg,
                         Rng* rng, uint* proposals, uint* accepts, __global uint* errors)
{
    float unused = 0.0f;
    mutation_chain(r, sp, sp, 0u, &unused, nodes, tris, lights, alias, cfg, rng, proposals, accepts, errors);
}

/* On-read mutation state of one receiver (see "On-read mutation" in the header). */
typedef struct {
    uint on;     /* 0: plain GRIS, no chain */
    uint target; /* CLR_READ_TARGET_NEIGHBOR or CLR_READ_TARGET_RECEIVER */
    uint canonical; /* 1: the receiver's own (canonical) sample gets a chain too */
    uint seed, pixel, frame, sample;
    MutationConfig cfg;
} ReadMutation;

inline ReadMutation read_mutation_off(void)
{
    ReadMutation m;
    m.on = 0u;
    m.target = 0u;
    m.canonical = 0u;
    m.seed = m.pixel = m.frame = m.sample = 0u;
    m.cfg.steps = 0u;
    m.cfg.light_tree = 0;
    return m;
}

inline ReadMutation read_mutation(__global const FrameParams* p, __global const MutationParams* mut, uint pixel,
                                  uint sample, uint round)
{
    ReadMutation m;
    m.on = mut->steps > 0u;
    m.target = mut->read_target & CLR_READ_TARGET_RECEIVER;
    m.canonical = (mut->read_target & CLR_READ_CANONICAL) != 0u;
    m.seed = p->seed;
    m.pixel = pixel;
    m.frame = p->frame;
    /* each spatial round its own chains: round r's stream ids follow round r-1's
     * (round 0: the sample itself, as with one round) */
    m.sample = sample + round * p->samples_per_pixel;
    m.cfg = mutation_config(p, mut);
    return m;
}

/* Mutate receiver q's private copy *ri of input `slot` (0 .. CLR_MAX_NEIGHBORS-1),
 * whose pixel's shading point is spi; sp0 is q's. On return ri->target is
 * p-hat_i(Y), ri->ucw the updated W (header, "On-read mutation"). */
inline void mutation_on_read(Reservoir* ri, ShadingPoint sp0, ShadingPoint spi, uint slot, ReadMutation rm,
                             __global const Bvh8Node* nodes, __global const Triangle4* tris,
                             __global const Light* lights, __global const AliasEntry* alias, uint* proposals,
                             uint* accepts, __global uint* errors)
{
    if (!rm.on || ri->light < 0 || !(ri->ucw > 0.0f))
        return;
    /* one stream per (receiver, sample, slot): slot < 32 (CLR_MAX_NEIGHBORS <= 16) */
    Rng rng = rng_init_sub(rm.seed, rm.pixel, rm.frame, CLR_PASS_READ_MUTATION, rm.sample * 32u + slot);
    int mixed = (rm.cfg.test_flags & CLR_TEST_READ_MIXED_TARGET) != 0u;
    if (rm.target == CLR_READ_TARGET_RECEIVER) {
        /* pi = p-hat_q * 1[p-hat_i > 0]: start from pi(X) = p-hat_q(X), track p-hat_i */
        float p0 = target_of(sp0, lights, light_at(lights, alias, ri->light, ri->u, ri->v));
        if (!(p0 > 0.0f) || !clr_finite(p0))
            return; /* w_i = m_i p-hat_q(X) W = 0 at q either way */
        Reservoir c = *ri;
        c.target = p0;
        c.flags = 0u; /* ri's visibility flag is pixel i's, and this chain runs at q */
        float t2 = ri->target; /* p-hat_i(X), stored by pixel i */
        /* negative control CLR_TEST_READ_NO_RESTRICT: pi = p-hat_q, whose support may leave D_i */
        uint mode2 = (rm.cfg.test_flags & CLR_TEST_READ_NO_RESTRICT) ? CLR_CHAIN_TRACK : CLR_CHAIN_RESTRICT | CLR_CHAIN_TRACK;
        mutation_chain(&c, sp0, spi, mode2, &t2, nodes, tris, lights, alias, rm.cfg, &rng, proposals, accepts, errors);
        c.target = t2; /* the MIS weights need p-hat_i(Y) */
        *ri = c;
    } else {
        /* pi = p-hat_i at the neighbour's surface: `target` already holds p-hat_i(X) */
        float t2 = 0.0f;
        uint mode2 = 0u;
        if (mixed) { /* negative control only: W updated with p-hat_q */
            t2 = target_of(sp0, lights, light_at(lights, alias, ri->light, ri->u, ri->v));
            if (!(t2 > 0.0f))
                return;
            mode2 = CLR_CHAIN_TRACK;
        }
        mutation_chain(ri, spi, sp0, mode2, &t2, nodes, tris, lights, alias, rm.cfg, &rng, proposals, accepts,
                       errors);
    }
}

/* The receiver's own chain on its canonical sample *r0 (placement on-read-all): an
 * ordinary mutation targeting p-hat_q (the canonical's target and domain are q's, so
 * this is the mutation pass's argument), on its own stream (slot 31). */
inline void mutation_on_read_canonical(Reservoir* r0, ShadingPoint sp0, ReadMutation rm,
                                       __global const Bvh8Node* nodes, __global const Triangle4* tris,
                                       __global const Light* lights, __global const AliasEntry* alias,
                                       uint* proposals, uint* accepts, __global uint* errors)
{
    if (!rm.on || !rm.canonical || r0->light < 0 || !(r0->ucw > 0.0f))
        return;
    Rng rng = rng_init_sub(rm.seed, rm.pixel, rm.frame, CLR_PASS_READ_MUTATION, rm.sample * 32u + 31u);
    mutation_run(r0, sp0, nodes, tris, lights, alias, rm.cfg, &rng, proposals, accepts, errors);
}

/* *lo, *hi += v as one 64-bit number under concurrent adds: the adder whose add
 * wraps the low word (old + v < old) is the one that carries, exactly once. Read only
 * after the kernel has finished. */
inline void clr_atomic_add64(volatile __global uint* lo, volatile __global uint* hi, uint v)
{
    uint old = atomic_add(lo, v);
    if (old + v < old)
        atomic_inc(hi);
}

/* Add a work-group's proposals and accepts to *stats, one atomic pair per group: an
 * atomic per item on the same two words cost ~20 % of the mutation pass on a 2-core
 * CPU (cache-line ping-pong). Every item of the group must call it (a barrier);
 * wg_props / wg_accs are __local arrays of CLR_LOCAL_SIZE declared by the kernel. A
 * group's sum is at most CLR_LOCAL_SIZE * mutations * inputs per frame (settings cap
 * mutations so that it fits 32 bits). */
inline void mutation_stats_group_add(__local uint* wg_props, __local uint* wg_accs, uint proposals, uint accepts,
                                     __global MutationStats* stats)
{
    uint lid = (uint)get_local_id(0);
    wg_props[lid] = proposals;
    wg_accs[lid] = accepts;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0u) {
        uint p = 0u, a = 0u;
        for (uint i = 0u; i < (uint)CLR_LOCAL_SIZE; ++i) {
            p += wg_props[i];
            a += wg_accs[i];
        }
        if (p)
            clr_atomic_add64(&stats->proposals_lo, &stats->proposals_hi, p);
        if (a)
            clr_atomic_add64(&stats->accepts_lo, &stats->accepts_hi, a);
    }
}

#endif
