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
 * therefore the path's own PSS coordinates there; and the path-space data themselves
 * (x_k, and for k = 2 the direction x_1 -> x_2, x_1 being this pixel's). The moves
 * below use only those, so each is a function of the path alone (a kernel that looked
 * at how a reservoir came to hold its path, e.g. "mutate only unshifted samples", would
 * not leave p-hat invariant for W: the UCW property says nothing about such a
 * selection). Hybrid coordinates of a path with index k >= 2: (u_1 .. u_(k-2); x_k in
 * area measure; the suffix as stored); with k = 0: all of u. The change from PSS to
 * hybrid coordinates has the Jacobian of the reconnection (shift.h: p(y_(k-1) -> x_k)
 * G(y_(k-1), x_k) [p(x_k: omega_out | omega_in)]); k is a function of the path (the
 * first connectible vertex), so the sub-space (n, ending, k) is too.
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
 *     k = 2: no random-replay number precedes x_k = x_2 (and PathReservoir.pss of a
 *       shifted k = 2 sample is its source pixel's, not the numbers that would make
 *       x_2 here), so the step moves x_2 itself: the direction move below.
 *   direction move (the small step's slot for k = 2, issue 17's "move on the
 *       reconnection vertex"): for paths whose vertex after x_2 is the last one, i.e.
 *       n = 2 ending with a BSDF hit of an emitter at x_2, or n = 3 (NEE light point
 *       x_3, or a BSDF hit of an emitter at x_3). Coordinates of such a state at this
 *       pixel: z = (omega_1, e) with omega_1 = the unit direction x_1 -> x_2 in solid
 *       angle (x_1 fixed, and x_2 is the first hit along omega_1: a bijection), and e
 *       the fixed end: nothing for n = 2, the light numbers u(2, LIGHT) for NEE (the
 *       light sampler's point does not depend on x_2: light_sample reads u alone, so
 *       holding x_3 fixed in area measure is holding u(2, LIGHT) fixed), x_3 in area
 *       measure for a BSDF hit. The map from the PSS numbers of the bounces at x_1 and
 *       x_2 to z has the Jacobian (p_bsdf the mixture pdf of bsdf_sample: the density
 *       of the direction its three numbers produce, whichever lobe the third picks)
 *           du_1 = p_bsdf(x_1 -> x_2) d omega_1,
 *           du_2 = p_bsdf(x_2: -> x_3 | x_1) G(x_2, x_3) dA(x_3)   (BSDF hit at x_3 only),
 *       so the target's density in z is p-hat_z = p-hat D with
 *           D = p_bsdf(x_1 -> x_2) [p_bsdf(x_2 -> x_3 | x_1) G(x_2, x_3)],
 *       G(x_2, x_3) = |cos(n_g(x_3), x_2 - x_3)| / |x_2 - x_3|^2 (the bracket only
 *       for a BSDF hit at x_3; p-hat D is the path-space contribution in (solid angle,
 *       area) measure). The proposal: omega_1' = normalize(omega_1 + d_t t + d_b b),
 *       (t, b) a tangent frame of omega_1 and (d_t, d_b) the step's 2-D offset
 *       (mutation_walk_offset, scale step * CLR_PT_MUTATION_DIR_SCALE) rotated by a
 *       uniform angle: an isotropic offset in the tangent plane, so the density of
 *       omega_1' depends only on the angle between omega_1 and omega_1' (the gnomonic
 *       map is rotation-equivariant) and T(omega -> omega') = T(omega' -> omega);
 *       e is kept. x_2' is the first hit along omega_1'; Y is the path x_1 x_2' with
 *       the same end, re-evaluated at x_2' (BSDF of the new incoming and the fixed
 *       outgoing direction, G, visibility of x_3 from x_2', x_3's emission towards x_2',
 *       the MIS weights as pt_walk computes them). Symmetric in z:
 *           a = min(1, p-hat(Y) D(Y) / (p-hat(X) D(X))).
 *       Y must keep k = 2 (x_1 -> x_2' connectible: the same test as the sampler and
 *       the shift), the same length and ending. Why this route and not a step on
 *       u_1 followed by a reconnection x_2' -> x_3 (the k >= 3 branch one index up):
 *       the u_1 of a shifted k = 2 sample is not known at this pixel (inverting
 *       bsdf_sample is not unique across lobes), while omega_1 is a function of the
 *       path alone for every sample, shifted or not. The end is recovered from the
 *       reservoir without a new field (it stays at 96 bytes): for a BSDF hit x_3 is
 *       the first hit from x_2 along rc_wi (which is how it was found, and the move
 *       re-checks it from x_2' with the same trace, so Y recovers the same triangle);
 *       for NEE the light point is light_sample(u(2, LIGHT)) of `seed`, which every
 *       operation keeps (the sampler made it so; the shift, the small steps and this
 *       move keep seed and light point together; the independence move draws both
 *       afresh). The same ratio serves x_k for k >= 3 only with x_(k-1) replayed and
 *       x_(k+1) last: not done; paths with k = 2 whose x_3 is not last (n >= 4), and
 *       ends not recovered (the trace from x_2 misses x_3's emitter), keep the null
 *       move.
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
 * integrand; x_k and its cached radiance unchanged) for k >= 3, and for the direction
 * move by pt_mutation_x2_eval, which writes the fields as pt_walk does for that
 * candidate (the new x_2, rc_wi towards the kept end, the radiance after x_2 with its
 * MIS weight divided out, the light pdf, pdf_prev, geo, pdf_rc).
 *
 * Negative controls (PtParams.test_flags; tests/pt/test_pt_mutation.py rejects each):
 * CLR_PT_TEST_MUT_NO_HASTINGS drops P(c_X)/P(c_Y) from the independence ratio;
 * CLR_PT_TEST_MUT_NO_JACOBIAN takes the small step's ratio in path space without the
 * PSS Jacobian: k = 0: f-hat(Y)/f-hat(X) = p-hat(Y) p(Y) / (p-hat(X) p(X)), k >= 3:
 * J dropped. CLR_PT_TEST_MUT_NO_X2_JACOBIAN takes the direction move's ratio without
 * D: p-hat(Y) / p-hat(X). Each makes the chain's stationary density differ from p-hat.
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

/* Tangent-plane offset of the direction move per unit of `step` (header): a PSS step s
 * of a cosine-sampled direction moves it by about s / sqrt(p_bsdf) ~ 2 s radians near
 * the normal (du = p_bsdf dw, p_bsdf = cos / pi), so a given step moves x_2 about as
 * far as it moves the replayed x_2 of a k = 0 path. */
#define CLR_PT_MUTATION_DIR_SCALE 2.0f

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

/* Does the direction move apply to a path with `flags` (header): k = 2 and the vertex
 * after x_2, if any, is the last one. */
inline bool pt_mutation_x2_movable(uint flags)
{
    uint n = pt_length(flags);
    return pt_rc_index(flags) == 2u && (n == 3u || (n == 2u && !(flags & (uint)CLR_PT_NEE)));
}

/* The first hit from x along the unit direction w (false: none), as pt_bounce finds it. */
inline bool pt_mutation_trace(PT_SCENE_PARAMS, PtVertex x, float3 w, float rc_roughness, PtVertex* hitv,
                              __global uint* errors)
{
    Hit hit;
    if (!bvh8_intersect(nodes, blocks, ray_offset(x.sp.p, x.sp.ng, x.sp.offset), w, INFINITY, &hit, errors))
        return false;
    Surface s = surface_at(tris, shading, materials CLR_TEXTURE_PASS, hit.triangle, hit.b1, hit.b2, hit.t, x.sp.p, w);
    *hitv = pt_vertex(s, x.sp.p, rc_roughness);
    hitv->b1 = hit.b1;
    hitv->b2 = hit.b2;
    return hitv->triangle >= 0;
}

/* A path of the direction move, evaluated: its record, D = |du/dz| (header) and ok. */
typedef struct {
    PathReservoir rec;
    float3 w1; /* omega_1 = normalize(x_2 - x_1), as pt_mutation_x2_state finds it */
    float dens;
    int ok;
} PtX2Eval;

/* Evaluate the path x_1 x2 [x_3] of X's length and ending at this pixel (header):
 * x2 is seen from x1; the end is src's light numbers (NEE) or the emitter point
 * (end_tri, end_b1, end_b2) (BSDF hit at x_3). F as pt_walk computes it for that
 * candidate, the record as pt_walk writes it, D = p_1 [p_2 G(x_2, x_3)]. ok = 0: the
 * path does not exist or contributes nothing (a rejected proposal). */
inline PtX2Eval pt_mutation_x2_eval(PT_SCENE_PARAMS, PathReservoir src, PtVertex x1, PtVertex x2, int end_tri,
                                    float end_b1, float end_b2, __global const FrameParams* params,
                                    __global const PtParams* pt_params, __global uint* errors)
{
    PtX2Eval o;
    o.rec = src;
    o.dens = 0.0f;
    o.ok = 0;
    o.w1 = (float3)(0.0f);
    uint n = pt_length(src.flags);
    bool nee = (src.flags & (uint)CLR_PT_NEE) != 0u;
    bool no_mis = (pt_params->test_flags & CLR_PT_TEST_NO_NEE_MIS) != 0u; /* as pt_walk: one F for both */
    float3 w1 = -x2.sp.wo; /* normalize(x2 - x1): x2 was seen from x1 */
    if (!(dot(w1, x1.sp.ng) > 0.0f)) /* the BSDF strategy's support (pt_bounce) */
        return o;
    float3 f1 = shading_bsdf_cos(x1.sp, w1);
    float p1 = shading_bsdf_pdf(x1.sp, w1);
    if (!(p1 > 0.0f) || !(clr_max3(f1) > 0.0f))
        return o;
    float3 F, wo = (float3)(0.0f), after;
    float light_pdf, p2 = 0.0f, dens = p1;
    if (n == 2u) {
        /* x_2 is the emitter hit: F = f cos / p_1 Le w_hit(p_1, p_light,w); light_pdf the area pdf (k = n) */
        if (!(clr_max3(x2.le) > 0.0f))
            return o;
        float lpdf = pt_hit_light_pdf(shading, lights, alias, x2, x1.sp.p, &light_pdf);
        float w = no_mis ? 1.0f : pt_balance(p1, params->light_count > 0u ? lpdf : 0.0f);
        F = f1 / p1 * x2.le * w;
        after = x2.le;
    } else if (nee) {
        /* NEE at x_2 with the path's light numbers: the same light point (header) */
        float3 lop, f2;
        int delta;
        if (!pt_nee(PT_SCENE, x2, src.seed, src.pss, 2u, params->light_count, &lop, &f2, &wo, &light_pdf, &delta,
                    errors))
            return o;
        float w = (delta || no_mis) ? 1.0f : pt_balance(light_pdf, shading_bsdf_pdf(x2.sp, wo));
        F = f1 / p1 * f2 * lop * w;
        after = lop;
    } else {
        /* BSDF hit of the emitter point x_3: visible from x_2 (the trace finds its
         * triangle first), Le towards x_2 (0 from a one-sided back), w_hit(p_2, p_light,w) */
        float rc_rough = pt_params->rc_roughness;
        PtVertex x3 = pt_vertex_on(tris, shading, materials CLR_TEXTURE_PASS, end_tri, end_b1, end_b2, x2.sp.p, rc_rough);
        wo = -x3.sp.wo; /* normalize(x3 - x2): x3 is seen from x2 */
        if (!(dot(wo, x2.sp.ng) > 0.0f) || !(clr_max3(x3.le) > 0.0f))
            return o;
        float3 f2 = shading_bsdf_cos(x2.sp, wo);
        p2 = shading_bsdf_pdf(x2.sp, wo);
        if (!(p2 > 0.0f) || !(clr_max3(f2) > 0.0f))
            return o;
        PtVertex seen;
        if (!pt_mutation_trace(PT_SCENE, x2, wo, rc_rough, &seen, errors) || seen.triangle != end_tri)
            return o;
        float apdf;
        light_pdf = pt_hit_light_pdf(shading, lights, alias, x3, x2.sp.p, &apdf);
        float w = no_mis ? 1.0f : pt_balance(p2, params->light_count > 0u ? light_pdf : 0.0f);
        F = f1 / p1 * (f2 / p2) * x3.le * w;
        after = x3.le;
        dens = p1 * p2 * pt_geometry(x2.sp.p, x3); /* du_1 du_2 = p_1 dw_1 p_2 G dA(x_3) */
    }
    if (!(clr_max3(F) > 0.0f) || !clr_finite3(F) || !(dens > 0.0f) || !clr_finite(dens))
        return o;
    o.rec.rc_triangle = x2.triangle;
    o.rec.rc_b1 = x2.b1;
    o.rec.rc_b2 = x2.b2;
    pt_store3(o.rec.rc_wi, wo);
    pt_store3(o.rec.rc_radiance, after);
    o.rec.light_pdf = light_pdf;
    o.rec.pdf_prev = p1;
    o.rec.geo = pt_geometry(x1.sp.p, x2);
    o.rec.pdf_rc = p2;
    pt_store3(o.rec.integrand, F);
    o.rec.target = clr_luminance(F);
    o.dens = dens;
    o.w1 = w1;
    o.ok = 1;
    return o;
}

/* X's side of the direction move (header), once per chain: the direction omega_1 to
 * its x_2, the fixed end (x_3's triangle and barycentrics for a BSDF hit) and D(X),
 * from the record alone. false: not recovered (the move stays a null move for X). */
inline bool pt_mutation_x2_state(PT_SCENE_PARAMS, PathReservoir r, PtVertex x1, float rc_roughness, float3* w1,
                                 int* end_tri, float* end_b1, float* end_b2, float* dens, __global uint* errors)
{
    if (r.rc_triangle < 0)
        return false;
    *end_tri = -1;
    *end_b1 = *end_b2 = 0.0f;
    if (pt_length(r.flags) != 3u || (r.flags & (uint)CLR_PT_NEE)) {
        /* no end to recover: x_2's position alone (pt_point_on: pt_vertex_on's sp.p) */
        *w1 = normalize(pt_point_on(tris, r.rc_triangle, r.rc_b1, r.rc_b2) - x1.sp.p);
        *dens = shading_bsdf_pdf(x1.sp, *w1);
    } else {
        PtVertex x2 = pt_vertex_on(tris, shading, materials CLR_TEXTURE_PASS, r.rc_triangle, r.rc_b1, r.rc_b2,
                                   x1.sp.p, rc_roughness);
        *w1 = -x2.sp.wo; /* normalize(x2 - x1): x2 is seen from x1 */
        *dens = shading_bsdf_pdf(x1.sp, *w1);
        float3 wo = pt_load3(r.rc_wi);
        PtVertex x3;
        if (!pt_mutation_trace(PT_SCENE, x2, wo, rc_roughness, &x3, errors) || !(clr_max3(x3.le) > 0.0f))
            return false;
        *end_tri = x3.triangle;
        *end_b1 = x3.b1;
        *end_b2 = x3.b2;
        *dens *= shading_bsdf_pdf(x2.sp, wo) * pt_geometry(x2.sp.p, x3);
    }
    return *dens > 0.0f && clr_finite(*dens) && clr_finite3(*w1);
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
    /* the direction move's state of X (pt_mutation_x2_state), recovered at its first use */
    int x2_known = 0, end_tri = -1;
    float3 w1x = (float3)(0.0f);
    float end_b1 = 0.0f, end_b2 = 0.0f, dx = 0.0f;
    uint props = 0u, accs = 0u;
    for (uint s = 0u; s < cfg.steps; ++s) {
        float2 c = rng_next2(rng); /* c.x: move choice, c.y: acceptance */
        ++props;
        PathReservoir y;
        float ty, ratio, py = 0.0f;
        int x2_moved = 0;     /* this proposal is a direction move ... */
        float3 w1y = w1x;     /* ... to the direction w1y ... */
        float dy = dx;        /* ... with D(Y) */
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
            if (k == 2u) {
                /* the direction move (header); paths it does not cover: a null move */
                if (!pt_mutation_x2_movable(r->flags))
                    continue;
                float rc_rough = pt_params->rc_roughness;
                if (x2_known == 0)
                    x2_known = pt_mutation_x2_state(PT_SCENE, *r, x1, rc_rough, &w1x, &end_tri, &end_b1, &end_b2, &dx,
                                                    errors)
                                   ? 1
                                   : -1;
                if (x2_known < 0)
                    continue;
                /* isotropic offset in the tangent plane of omega_1: T symmetric on the sphere */
                float2 d = mutation_walk_offset(cfg.step_kernel, cfg.step * CLR_PT_MUTATION_DIR_SCALE, q);
                float cr, sr = clr_sincos_turn(rng_next(rng), &cr);
                float3 t, b;
                clr_basis(w1x, &t, &b);
                float3 wy = normalize(w1x + (d.x * cr - d.y * sr) * t + (d.x * sr + d.y * cr) * b);
                PtVertex x2y;
                if (!clr_finite3(wy) || !(dot(wy, x1.sp.ng) > 0.0f) ||
                    !pt_mutation_trace(PT_SCENE, x1, wy, rc_rough, &x2y, errors) ||
                    !pt_connectible(x1, x2y, pt_params->rc_min_distance))
                    continue; /* left the scene, or Y would have another k: rejected */
                PtX2Eval ev = pt_mutation_x2_eval(PT_SCENE, *r, x1, x2y, end_tri, end_b1, end_b2, params, pt_params,
                                                  errors);
                if (!ev.ok)
                    continue;
                y = ev.rec;
                ty = y.target;
                /* symmetric in z = (omega_1, end): a = p-hat(Y) D(Y) / (p-hat(X) D(X)) */
                ratio = (cfg.test_flags & CLR_PT_TEST_MUT_NO_X2_JACOBIAN) ? ty / tx : (ty * ev.dens) / (tx * dx);
                x2_moved = 1;
                w1y = ev.w1; /* omega_1 of Y, as pt_mutation_x2_state would find it */
                dy = ev.dens;
            } else {
                float2 d = mutation_walk_offset(cfg.step_kernel, cfg.step, q); /* symmetric, on the torus */
                PathReservoir src = *r;
                src.pss[0] = mutation_wrap(r->pss[0] + d.x);
                src.pss[1] = mutation_wrap(r->pss[1] + d.y);
                if (k == 0u && pt_length(r->flags) == 2u && (r->flags & (uint)CLR_PT_NEE)) {
                    /* NEE at x_1 reads u(1, PT_DIM_LIGHT) only, never the moved numbers
                     * u(1, PT_DIM_BSDF).xy: Y is X's path, and its replay would trace X's own
                     * shadow ray again (the same x_1, light point and code that made `target`
                     * when X entered this pixel, so p-hat(Y) = p-hat(X)). Y = X with the moved
                     * pss, ratio 1: accepted with W unchanged, as the replay gives it, without
                     * its ray. (The record is X's: for a shifted-in X its rc_radiance and
                     * light_pdf are the source's, fields that no k = 0 path reads.) */
                    y = src;
                    py = px;
                    ty = y.target; /* = tx, finite and > 0 (checked above) */
                    ratio = 1.0f;  /* ty / tx, and (ty py) / (tx px) of the no-Jacobian control, exactly */
                } else if (k == 0u) {
                    /* random replay of the whole path in X's sub-space; J = 1 in PSS */
                    y = pt_walk(PT_SCENE, x1, src.seed, src.pss, params, pt_params, r->flags & (15u | (uint)CLR_PT_NEE),
                                &dummy, &py, errors);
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
                    PtShift sh = pt_shift(PT_SCENE, &src, &x1, params, pt_params, errors);
                    if (!sh.ok)
                        continue;
                    y = sh.rec;
                    ty = y.target;
                    ratio = no_jac ? ty / tx : ty * sh.jacobian / tx;
                }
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
        /* the direction move keeps its end and knows D(Y); after any other move X's state
         * is recovered again at the next direction move */
        x2_known = x2_moved ? 1 : 0;
        w1x = w1y;
        dx = dy;
        ++accs;
    }
    *proposals += props;
    *accepts += accs;
}

#endif
