/* ReSTIR PT: MCMC mutations of path samples (Sawhney et al. 2024, for path reuse;
 * docs/algorithm.md §3, docs/restir-pt.md "Mutations"). Takes one path reservoir (X, W)
 * at pixel q and applies k Metropolis-Hastings steps that leave the target p-hat
 * invariant; W is updated by supplement eq. S(1), as for DI (restir/di/mutation.h,
 * whose proof this one follows). Used by kernels/passes/pt/mutate.cl.
 *
 * Measure and target. A path sample lives in the union over sub-spaces c = (length n,
 * ending: NEE or a BSDF hit of an emitter) of primary sample space (PSS), the counting
 * measure on c times Lebesgue measure on the path's numbers u in [0,1)^D
 * (restir/pt/path.h). W is an unbiased contribution weight (UCW) in that measure and
 * p-hat = luminance(F) with F the PSS integrand: F(u) = f(x(u)) w_MIS(x(u)) / p(x(u)),
 * where f is the path-space contribution, p the sampler's pdf of the path in path
 * space (product of the solid-angle BSDF pdfs, and the light's for NEE) and 1/p =
 * |dx/du| the Jacobian of the sample-to-path map. So the target in PSS is exactly the
 * stored `target`: the path-space target f-hat = luminance(f w_MIS) times |dx/du|.
 *
 * Coordinates of the state. A reservoir does not hold every number of its path: after
 * a hybrid shift (restir/pt/shift.h) its vertices from the reconnection vertex x_k on
 * are path-space data (x_k, the direction leaving it, the radiance cached after it),
 * and the numbers that would generate them at this pixel are not known. What IS known
 * for every sample, shifted or not: the random-replay numbers of its prefix (bounces 1
 * .. k-2, the whole path for k = 0), which the shift keeps, replays and which are
 * therefore the path's own PSS coordinates there. The moves below use only those, so
 * each is a function of the path alone (a kernel that looked at how a reservoir came
 * to hold its path, e.g. "mutate only unshifted samples", would not leave p-hat
 * invariant for W: the UCW property says nothing about such a selection). Hybrid
 * coordinates of a path with index k >= 2: (u_1 .. u_(k-2); x_k in area measure; the
 * suffix as stored); with k = 0: all of u. The change from PSS to hybrid coordinates
 * has the Jacobian of the reconnection (shift.h: p(y_(k-1) -> x_k) G(y_(k-1), x_k)
 * [p(x_k: omega_out | omega_in)]); k is a function of the path (the first connectible
 * vertex), so the sub-space (n, ending, k) is too.
 *
 * Moves, chosen with fixed (state-independent) probabilities, each satisfying detailed
 * balance on its own, so their mixture leaves p-hat invariant:
 *   small step (prob 1 - independent_prob): u_1' = u_1 + d on the two stored direction
 *       numbers of bounce 1 (PathReservoir.pss), d a Gaussian (sigma = step) or
 *       Kelemen-style exponential offset (restir/di/mutation.h mutation_walk_offset: the
 *       same symmetric densities), wrapped on the torus [0,1) (clamping would not be
 *       symmetric); a subset of the coordinates, the others fixed, is still a
 *       symmetric proposal. Then:
 *     k = 0: random replay of the whole path from x_1 with (seed, u_1') (pt_walk,
 *       restricted to X's sub-space c). T is symmetric in u, so in PSS
 *           a = min(1, p-hat(Y) / p-hat(X)).
 *       Y must have k = 0 too (a replayed vertex that is connectible gives the sampler
 *       another k: another sub-space, rejected).
 *     k >= 3: random replay of the prefix from x_1 with u_1', then reconnection to the
 *       same x_k with the same suffix: the hybrid shift of X into its own pixel with
 *       new prefix numbers (pt_shift, which also checks that Y keeps index k). T is
 *       symmetric in hybrid coordinates, whose density is p-hat_hyb = p-hat |du/dhyb|,
 *       and the ratio |du/dhyb|(Y) / |du/dhyb|(X) is the shift's Jacobian J = |du_Y/du_X|:
 *           a = min(1, p-hat(Y) J / p-hat(X)).
 *     k = 2: no random-replay number precedes x_k = x_2, so nothing moves: a rejected
 *       (null) proposal. (A move of x_k itself is issue 17's next item.)
 *   independence (prob independent_prob): a fresh path of the path sampler in a
 *       sub-space chosen by a fixed distribution P(c): length n uniform in
 *       [max(2, min_depth), max_depth], ending NEE with probability
 *       CLR_PT_MUTATION_NEE_PROB (0 without lights), numbers u' uniform (a fresh seed,
 *       its own pss). Its density in PSS is T(x -> y) = P(c_y), whatever x, so
 *           a = min(1, p-hat(Y) P(c_X) / (p-hat(X) P(c_Y)))        (Hastings ratio);
 *       it needs no coordinate of X, so it applies to shifted samples too. (The RIS pick
 *       of pt_sample_path would be a better proposal, but its density p-hat_c(u) /
 *       sum_c' p-hat_c'(u) needs every candidate of X's walk, unknown after a shift.)
 * A proposal that fails (the replay leaves the scene, a BSDF sample fails, a delta or
 * near-specular vertex breaks the reconnection conditions, another k, occlusion, p-hat
 * = 0) is rejected; so is one with a non-finite ratio or new W. Never NaN: X is kept.
 *
 * Why the result is unbiased (docs/algorithm.md §3, as restir/di/mutation.h). Let
 * K(x, y) be the kernel of the k steps; it leaves p-hat invariant, int p-hat(x)
 * K(x, y) dx = p-hat(y) (in PSS; the small step's detailed balance in hybrid
 * coordinates is the same statement in another measure: both sides carry |du/dhyb|).
 * Let W be a UCW for X: E[g(X) W] = int g for every g supported in supp p-hat. On
 * acceptance W' = W p-hat(X) / p-hat(Y) (S(1); on rejection Y = X and the ratio is 1):
 *   E[f(Y) W'] = E[ W p-hat(X) E[f(Y)/p-hat(Y) | X] ]
 *              = int p-hat(x) int K(x, y) f(y) / p-hat(y) dy dx      (W is a UCW for X)
 *              = int p-hat(y) f(y) / p-hat(y) dy = int f            (invariance)
 * for supp f ⊆ supp p-hat (F = 0 outside it: f is the pixel's PSS integrand). The W
 * update uses PSS targets only: the hybrid Jacobian enters the acceptance, never W'
 * (both p-hat(X) and p-hat(Y) are PSS densities, the measure W refers to). W' is again
 * a UCW in the pixel's domain, so spatial reuse and the next frame's temporal reuse,
 * which read `target` = p-hat(Y) and the rebuilt record, stay unbiased. Samples with W
 * = 0 are left alone. weight_sum is unchanged, so W = weight_sum / target still holds
 * (as in DI); confidence is unchanged (a mutation draws no candidates).
 *
 * The accepted path's record is rebuilt by the code that built it the first time: by
 * pt_walk (the sampler: flags, reconnection vertex, its pdfs, cached radiance) for k = 0
 * and for independence moves, by pt_shift (the receiver's pdf_prev, geo, pdf_rc and
 * integrand; x_k and its cached radiance unchanged) for k >= 3.
 *
 * Negative controls (PtParams.test_flags; tests/pt/test_pt_mutation.py rejects each):
 * CLR_PT_TEST_MUT_NO_HASTINGS drops P(c_X)/P(c_Y) from the independence ratio;
 * CLR_PT_TEST_MUT_NO_JACOBIAN takes the small step's ratio in path space without the
 * PSS Jacobian: k = 0: f-hat(Y)/f-hat(X) = p-hat(Y) p(Y) / (p-hat(X) p(X)), k >= 3:
 * J dropped. Either makes the chain's stationary density differ from p-hat.
 * CLR_PT_TEST_MUT_STALE_RECORD moves the path but keeps X's cached integrand in the
 * record (a record not rebuilt): the pixel then shows F(X) W p-hat(X)/p-hat(Y). */
#ifndef CLR_PT_MUTATION_H
#define CLR_PT_MUTATION_H

#include "restir/di/mutation.h"
#include "restir/pt/shift.h"

/* Probability that the independence move's path ends with NEE (when the scene has
 * lights): light sampling is the better technique for most emitters; any value in
 * (0, 1) is unbiased with the Hastings ratio (and P != 1/2 makes the negative control
 * CLR_PT_TEST_MUT_NO_HASTINGS visible). */
#define CLR_PT_MUTATION_NEE_PROB 0.75f

typedef struct {
    uint steps;             /* k: MH steps per sample */
    float step;             /* small-step scale in PSS (sigma, or the exponential's largest step) */
    float independent_prob; /* probability of an independence move */
    uint step_kernel;       /* CLR_STEP_GAUSSIAN or CLR_STEP_EXPONENTIAL */
    uint test_flags;        /* CLR_PT_TEST_* negative controls */
    uint n_lo, n_hi;        /* path lengths the sampler produces */
    uint light_count;
} PtMutationConfig;

inline PtMutationConfig pt_mutation_config(__global const FrameParams* params, __global const PtParams* p,
                                           __global const MutationParams* mut)
{
    PtMutationConfig c;
    c.steps = mut->steps;
    c.step = mut->step;
    c.independent_prob = mut->independent_prob;
    c.step_kernel = mut->step_kernel;
    c.test_flags = p->test_flags;
    c.n_lo = max(2u, p->min_depth);
    c.n_hi = min(p->max_depth, (uint)CLR_PT_MAX_DEPTH);
    c.light_count = params->light_count;
    return c;
}

/* P(c) of the independence move's sub-space choice (header) for a path with `flags`. */
inline float pt_mutation_subspace_prob(PtMutationConfig cfg, uint flags)
{
    uint n = pt_length(flags);
    if (n < cfg.n_lo || n > cfg.n_hi)
        return 0.0f;
    float pn = cfg.light_count > 0u ? CLR_PT_MUTATION_NEE_PROB : 0.0f;
    return ((flags & (uint)CLR_PT_NEE) ? pn : 1.0f - pn) / (float)(cfg.n_hi - cfg.n_lo + 1u);
}

/* A fresh 32-bit key from the chain's stream (the independence move's path seed). */
inline uint pt_mutation_key(Rng* r)
{
    r->key.w += 1u;
    return clr_pcg4d(r->key).x;
}

/* Apply cfg.steps MH steps to the path reservoir *r of the pixel whose primary hit is
 * x1 (header). Counts proposals and acceptances into *proposals / *accepts. */
inline void pt_mutation_chain(PT_SCENE_PARAMS, PathReservoir* r, PtVertex x1, __global const FrameParams* params,
                              __global const PtParams* pt_params, PtMutationConfig cfg, Rng* rng, uint* proposals, uint* accepts,
                              __global uint* errors)
{
    if (!x1.sp.valid || !pt_has_sample(*r) || cfg.steps == 0u || cfg.n_hi < cfg.n_lo)
        return;
    float tx = r->target; /* p-hat(X) in PSS, the value W = weight_sum / target refers to */
    if (!(tx > 0.0f) || !clr_finite(tx))
        return;
    bool no_jac = (cfg.test_flags & CLR_PT_TEST_MUT_NO_JACOBIAN) != 0u;
    float px = 0.0f; /* negative control only: the path-space pdf of a k = 0 state */
    Rng dummy = rng_init(0u, 0u, 0u, CLR_PASS_PT_MUTATION); /* the restricted walk's one candidate needs no coin */
    if (no_jac && pt_rc_index(r->flags) == 0u)
        pt_walk(PT_SCENE, x1, r->seed, r->pss, params, pt_params, r->flags & (15u | (uint)CLR_PT_NEE), &dummy, &px, errors);
    float w = r->ucw;
    uint props = 0u, accs = 0u;
    for (uint s = 0u; s < cfg.steps; ++s) {
        float2 c = rng_next2(rng); /* c.x: move choice, c.y: acceptance */
        ++props;
        PathReservoir y;
        float ty, ratio, py = 0.0f;
        if (c.x < cfg.independent_prob) {
            float2 q = rng_next2(rng);
            uint n = cfg.n_lo + min((uint)(q.x * (float)(cfg.n_hi - cfg.n_lo + 1u)), cfg.n_hi - cfg.n_lo);
            bool nee = cfg.light_count > 0u && q.y < CLR_PT_MUTATION_NEE_PROB;
            uint want = n | (nee ? (uint)CLR_PT_NEE : 0u);
            uint seed = pt_mutation_key(rng);
            float pss[2];
            pt_pss_of_seed(seed, pss);
            y = pt_walk(PT_SCENE, x1, seed, pss, params, pt_params, want, &dummy, &py, errors);
            if (!pt_has_sample(y))
                continue;
            ty = y.target;
            /* a = p-hat(y) T(y -> x) / (p-hat(x) T(x -> y)), T(x -> y) = P(c_y) in PSS */
            ratio = (cfg.test_flags & CLR_PT_TEST_MUT_NO_HASTINGS)
                        ? ty / tx
                        : (ty * pt_mutation_subspace_prob(cfg, r->flags)) / (tx * pt_mutation_subspace_prob(cfg, y.flags));
        } else {
            float2 q = rng_next2(rng);
            uint k = pt_rc_index(r->flags);
            if (k == 2u)
                continue; /* no random-replay number before x_k: a null move (header) */
            float2 d = mutation_walk_offset(cfg.step_kernel, cfg.step, q); /* symmetric, on the torus */
            PathReservoir src = *r;
            src.pss[0] = mutation_wrap(r->pss[0] + d.x);
            src.pss[1] = mutation_wrap(r->pss[1] + d.y);
            if (k == 0u) {
                /* random replay of the whole path in X's sub-space; J = 1 in PSS */
                y = pt_walk(PT_SCENE, x1, src.seed, src.pss, params, pt_params, r->flags & (15u | (uint)CLR_PT_NEE), &dummy, &py,
                            errors);
                if (!pt_has_sample(y) || pt_rc_index(y.flags) != 0u)
                    continue; /* failed, or another k: outside the sub-space */
                ty = y.target;
                /* symmetric in u: a = p-hat(y) / p-hat(x). Control: f-hat = p-hat p (no |dx/du|) */
                ratio = no_jac ? (ty * py) / (tx * px) : ty / tx;
            } else {
                /* replayed prefix, reconnection to the same x_k: a = p-hat(y) J / p-hat(x), both
                 * p-hat PSS densities at this pixel; the step on u_1 is symmetric and the
                 * numbers of the reconnection edge follow from (u_1', x_k), so the move is the
                 * deterministic map u_X -> u_Y whose |du_Y/du_X| is the shift's Jacobian J
                 * (restir/pt/shift.h: the edge's geometry ratio times the pdf ratio). */
                PtShift sh = pt_shift(PT_SCENE, src, x1, params, pt_params, errors);
                if (!sh.ok)
                    continue;
                y = sh.rec;
                ty = y.target;
                ratio = no_jac ? ty / tx : ty * sh.jacobian / tx;
            }
        }
        if (!(ty > 0.0f) || !clr_finite(ty) || isnan(ratio))
            continue; /* p-hat(y) = 0 or non-finite: reject (ratio = +Inf accepts) */
        if (!(c.y < ratio)) /* accept with probability min(1, ratio); c.y in [0, 1) */
            continue;
        /* S(1): W' = W p-hat(X) / p-hat(Y), both PSS densities at this pixel */
        float w_new = w * (tx / ty);
        if (!(w_new > 0.0f) || !clr_finite(w_new))
            continue;
        if (cfg.test_flags & CLR_PT_TEST_MUT_STALE_RECORD)
            for (int j = 0; j < 3; ++j)
                y.integrand[j] = r->integrand[j];
        y.weight_sum = r->weight_sum;
        y.confidence = r->confidence;
        y.ucw = w_new;
        *r = y;
        tx = ty;
        px = py;
        w = w_new;
        ++accs;
    }
    *proposals += props;
    *accepts += accs;
}

#endif
