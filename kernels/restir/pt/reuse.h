/* ReSTIR PT: generalised RIS over shifted path samples (Lin et al. 2022, eq. 8 and §7).
 *
 * Pixel c combines its own reservoir (canonical, sample x_0, weight W_0, confidence c_0)
 * with k reused inputs i (samples x_i of neighbour pixels, W_i, c_i). Input i's sample
 * enters c's domain through the hybrid shift y_i = T_(i->c)(x_i) (restir/pt/shift.h),
 * with Jacobian J_i = |du_(y_i) / du_(x_i)| in primary sample space:
 *     w_i = m_i(y_i) * p-hat_c(y_i) * W_i * J_i,       w_0 = m_0(x_0) * p-hat_c(x_0) * W_0,
 * one is picked with probability w / sum(w), and W = sum(w) / p-hat_c(Y). This is an
 * unbiased contribution weight of Y for c whenever the MIS weights form a partition of
 * unity over the inputs that can produce a given y (Lin et al. 2022, Theorem 1).
 *
 * Pairwise MIS with shifts (restir/mis.h; Bitterli's thesis, Lin et al. 2022 §7.1).
 * Input i "produces" y in c's domain with the density of x = T_(c->i)(y)... expressed in
 * c's measure: p-hat_i(T_(c->i) y) |dT_(c->i)/dy| = p-hat_i(x_i) / J_i at y = y_i (T_(c->i)
 * is T_(i->c)'s inverse, so its Jacobian is 1 / J_i). Each reused input forms a
 * two-technique balance heuristic with the canonical one, whose confidence is split k ways:
 *   m_i(y_i) = (1/k) c_i p-hat_i(x_i)/J_i / (c_i p-hat_i(x_i)/J_i + (c_0/k) p-hat_c(y_i)),
 *   m_0(x_0) = (1/k) sum_i (c_0/k) p-hat_c(x_0) / ((c_0/k) p-hat_c(x_0) + c_i p-hat_i(T_(c->i) x_0) J'_i),
 * J'_i the Jacobian of T_(c->i) at x_0. For each i the two terms add to 1/k at every y
 * (they are the two halves of one balance heuristic evaluated at the same path, in one
 * measure), so sum_i m_i + m_0 = 1: unbiased. A failed shift (no counterpart) gives
 * p-hat_i(T_(c->i) x_0) = 0, i.e. the canonical keeps that 1/k share: exactly the
 * support condition. Cost: two shifts (each a replayed prefix and one visibility ray)
 * per neighbour.
 *
 * CLR_MIS_CONSTANT (negative control only): m_i = c_i / sum_j c_j, which ignores that
 * an input cannot produce paths whose shift fails (biased where supports differ).
 *
 * On-read mutation (mutation_placement = on-read / on-read-all, passes/pt/spatial.cl
 * pt_spatial_mutate; DI's counterpart: restir/di/mutation.h, "On-read mutation").
 * Spatial reuse at receiver c borrows input i = (X_i, W_i) from neighbour pixel i.
 * Before shifting it, c runs its own chain of k = mutations steps (pt_mutation_chain,
 * restir/pt/mutation.h) on its private copy, in i's domain: with i's primary hit y_1
 * as the chain's x_1, so every target it evaluates is p-hat_i, in i's PSS; i's buffer is
 * not written. The chain's random numbers are the stream CLR_PASS_PT_MUTATION, sub
 * 1 + slot, keyed by the receiver pixel c and the frame (pt_read_rng): two receivers
 * never share a chain, nor two inputs of one receiver (sub 0 is the after-temporal
 * pass's own stream). This is supplement S(11)'s model: every copy mutated
 * independently; a chain shared by two receivers could not decorrelate them
 * (docs/covariance.md).
 * (a) The mutated copy (Y_i, W'_i) is a UCW pair for i's domain. (X_i, W_i) came out
 * of i's GRIS with target p-hat_i: E[g(X_i) W_i] = int_(D_i) g for every g, D_i = supp
 * p-hat_i in i's PSS. The chain is the mutation pass's, run at pixel i: its kernel K
 * leaves p-hat_i invariant and W' = W p-hat_i(X) / p-hat_i(Y) (S(1)), so by the proof in
 * restir/pt/mutation.h E[h(Y_i) W'_i] = int_(D_i) h for h supported in D_i: the same
 * domain, the same measure (i's PSS). States where the chain does not run (W = 0, or
 * p-hat_i(X) = 0: a set of no mass) keep (X, W) and add nothing to E[h(Y) W'] either
 * way. (Running the chain only on some X, e.g. those whose shift into c succeeds, would
 * be biased: the kernel 1[run] K + 1[idle] delta leaves p-hat_i invariant only if K
 * never leaves the run set.) The chain's record is rebuilt at pixel i (pt_walk /
 * pt_shift from y_1): `target` = p-hat_i(Y_i), the reconnection factors (pdf_prev, geo,
 * pdf_rc) Y's, which is what the shift into c reads.
 * (b) GRIS stays unbiased with the same pairwise weights, evaluated at the mutated
 * sample. Lin et al.'s Theorem 1 uses, per input, only its UCW property for its domain
 * and the shift's Jacobian, with m_i a fixed function of the shifted path y (pixel data,
 * confidences, never another input's sample) and sum_i m_i(y) = 1 on c's support;
 * dependence between inputs (shared neighbours, correlated chains) does not matter by
 * linearity. By (a) the domains are unchanged, so the same partition of unity works,
 * provided every weight is that function evaluated where the sample now is:
 *   reused term, y_i = T_(i->c)(Y_i): m_i(y_i) = (1/k) c_i p-hat_i(Y_i)/J_i(Y_i)
 *       / (c_i p-hat_i(Y_i)/J_i(Y_i) + (c_0/k) p-hat_c(y_i)),  w_i = m_i p-hat_c(y_i) W'_i J_i(Y_i)
 *   with p-hat_i(Y_i) the chain's `target`, J_i(Y_i) and p-hat_c(y_i) from the shift of Y_i
 *   (never X_i's: m_i(y_i) + the canonical's half for input i = 1/k holds at each path,
 *   and X_i's values would pair one path's half with another's);
 *   canonical term: c's own sample X_0 shifted into i, p-hat_i(T_(c->i) X_0) J'_i: it
 *   involves no sample of i, so the chain does not change it.
 * The confidences are the chain's input's (a mutation draws no candidates).
 * The canonical sample. on-read leaves it as temporal reuse gave it: it is not borrowed
 * in this pass (but with temporal reuse it may descend from a path that an earlier
 * frame's spatial reuse copied into several pixels, which on-read-all addresses).
 * on-read-all (MutationParams.read_target & CLR_READ_CANONICAL) gives it a chain too,
 * at c with target p-hat_c (the mutation pass's argument, domain supp p-hat_c
 * unchanged), on sub-stream 1 + CLR_MAX_NEIGHBORS, before anything reads it: then m_0
 * reads p-hat_c(Y_0) from `target` and the shifts into the neighbours start from Y_0.
 * What on-read can decorrelate for paths (notation of restir/di/mutation.h's "which
 * target decorrelates"). The luminance of c's estimate is sum w (W = sum w / p-hat_c(Y)
 * and p-hat_c = luminance F_c), and by S(1) W'_i = W_i p-hat_i(X_i) / p-hat_i(Y_i), so
 *   w_i = [p-hat_i(X_i) W_i] g_i(r_i(Y_i)),  r_i(y) = p-hat_c(T y) J_i(y) / p-hat_i(y),
 *   g_i(r) = (1/k) r / (1 + (c_0 / (k c_i)) r)   (pairwise: m_i depends on y through r_i only).
 * The first factor is the source's own luminance estimate, which no chain in i's domain
 * changes: two receivers borrowing copies of one (X_i, W_i) share it whatever their
 * chains do, and their chains move only g(r(Y)). For near neighbours r is close to 1 for
 * most paths (diffuse: the same BSDF value and nearly the same reconnection geometry),
 * so g(r(Y)) barely varies: the luminance correlation that spatial copies cause stays.
 * (In DI p-hat omits visibility, and p-hat(X) W estimates the unshadowed integral from
 * many candidates, a small-variance factor; the chain randomises f/p-hat, the visibility.)
 * What the chains do decorrelate here is chroma (F / p-hat) and the variation of r
 * between receivers: benchmarks/pt_decor_report.py measures 0.95-1.0x in luminance.
 * No on-read-receiver for paths: the receiver's target lives in c's PSS, another space
 * than X_i's; as a target on i's space it is p-hat_c(T_(i->c) x) J_i(x), one shift per
 * proposal, and by restir/di/mutation.h's covariance argument it could not remove the
 * shared factor W p-hat_c(T X) that correlates two receivers anyway.
 * Negative control CLR_PT_TEST_READ_MIXED_TARGET: the chain accepts with p-hat_i, but
 * W is updated with the receiver's value of the same paths, W' = W p-hat_c(T X) /
 * p-hat_c(T Y) (the product of per-step ratios telescopes to the end points, so it is
 * applied once after the chain): E[f(Y) W'] then integrates against p-hat_c∘T, which K
 * does not leave invariant: biased (tests/pt/test_pt_on_read.py rejects it).
 * Negative control CLR_PT_TEST_READ_SHARED_CHAIN (unbiased, but not what on-read is
 * for): the chain's stream keyed by the neighbour pixel instead of the receiver, so all
 * receivers of one neighbour's path run the same chain and hold bit-identical mutated
 * copies, the after-temporal pass's sharing (the test sees the copies). */
#ifndef CLR_PT_REUSE_H
#define CLR_PT_REUSE_H

#include "restir/mis.h"
#include "restir/neighbors.h"
#include "restir/pt/mutation.h"
#include "restir/pt/shift.h"

/* Reuse allowed between primary hits whose normals and depths agree (G-buffer only, so
 * the choice of inputs does not depend on their samples); a's depth as b's camera sees
 * it is `depth` (a.depth in one frame, history_depth across frames, as DI's
 * gris_similar_at). */
inline bool pt_similar_at(Surface a, float depth, Surface b, float normal_threshold, float depth_threshold)
{
    if (a.triangle < 0 || b.triangle < 0)
        return false;
    if (dot(a.shading_normal.xyz, b.shading_normal.xyz) < normal_threshold)
        return false;
    return fabs(depth - b.depth) <= depth_threshold * depth;
}

inline bool pt_similar(Surface a, Surface b, float normal_threshold, float depth_threshold)
{
    return pt_similar_at(a, a.depth, b, normal_threshold, depth_threshold);
}

/* On-read mutation state of one receiver (module comment, "On-read mutation"). */
typedef struct {
    uint on;        /* 0: plain GRIS, no chain */
    uint canonical; /* 1: the receiver's own sample gets a chain too (on-read-all) */
    uint seed, pixel, frame;
    PtMutationConfig cfg;
} PtReadMutation;

inline PtReadMutation pt_read_mutation_off(void)
{
    PtReadMutation m;
    m.on = m.canonical = 0u;
    m.seed = m.pixel = m.frame = 0u;
    m.cfg.steps = 0u;
    m.cfg.test_flags = 0u;
    return m;
}

inline PtReadMutation pt_read_mutation(__global const FrameParams* params, __global const PtParams* pt_params,
                                       __global const MutationParams* mut, uint pixel)
{
    PtReadMutation m;
    m.on = mut->steps > 0u;
    m.canonical = (mut->read_target & CLR_READ_CANONICAL) != 0u;
    m.seed = params->seed;
    m.pixel = pixel;
    m.frame = params->frame;
    m.cfg = pt_mutation_config(params, pt_params, mut);
    return m;
}

/* The chain stream of receiver rm.pixel for input `slot` (0 .. CLR_MAX_NEIGHBORS - 1;
 * CLR_MAX_NEIGHBORS: its canonical sample). Sub 0 of CLR_PASS_PT_MUTATION is the
 * mutation pass's (passes/pt/mutate.cl), so these are 1 + slot. */
inline Rng pt_read_rng(PtReadMutation rm, uint slot)
{
    return rng_init_sub(rm.seed, rm.pixel, rm.frame, CLR_PASS_PT_MUTATION, 1u + slot);
}

/* Mutate receiver c's private copy *ri of input `slot`, the path of pixel q, whose
 * primary hit is yi (the chain runs in i's domain: module comment (a)); x1c is c's
 * primary hit (q and x1c are read by the negative controls only). On return ri->target = p-hat_i(Y), ri->ucw = W'.
 * Called only with rm.on (pt_combine_mutated decides). */
inline void pt_mutate_on_read(PT_SCENE_PARAMS, PathReservoir* ri, PtVertex yi, PtVertex x1c, uint slot, uint q,
                              PtReadMutation rm, __global const FrameParams* params,
                              __global const PtParams* pt_params, uint* proposals, uint* accepts,
                              __global uint* errors)
{
    if (!pt_has_sample(*ri))
        return; /* the chain runs only on a sample with W > 0 (module comment (a)) */
    Rng rng = pt_read_rng(rm, slot);
    if (rm.cfg.test_flags & CLR_PT_TEST_READ_SHARED_CHAIN) { /* negative control only: keyed by the neighbour q */
        rm.pixel = q;
        rng = pt_read_rng(rm, 0u);
    }
    PathReservoir x = *ri;
    pt_mutation_chain(PT_SCENE, ri, yi, params, pt_params, rm.cfg, &rng, proposals, accepts, errors);
    if ((rm.cfg.test_flags & CLR_PT_TEST_READ_MIXED_TARGET) && ri->ucw != x.ucw) {
        /* negative control only: W' = W p-hat_c(T X) / p-hat_c(T Y) (module comment) */
        PtShift a = pt_shift(PT_SCENE, &x, &x1c, params, pt_params, errors);
        PtShift b = pt_shift(PT_SCENE, ri, &x1c, params, pt_params, errors);
        float w = (a.ok && b.ok) ? x.ucw * (a.rec.target / b.rec.target) : 0.0f;
        if (w > 0.0f && clr_finite(w))
            ri->ucw = w;
    }
}

/* Combine pixel c's canonical reservoir r0 (primary hit x1c) with the reservoirs of the
 * k pixels nq[0..k-1] (module comment), whose primary hits are `surfaces` seen from
 * `eye` (this frame's camera for spatial reuse, the previous one for temporal reuse),
 * their confidences capped at `cap`, with MIS `mis` (CLR_MIS_PAIRWISE, or CLR_MIS_CONSTANT as a
 * negative control: the stage struct's). Returns c's new reservoir.
 * With k = 1 (temporal reuse) the pairwise weights are the generalised balance
 * heuristic of the two inputs: m_1 = c_1 p_1 / (c_1 p_1 + c_0 p_0) and m_0 = c_0 p_0 /
 * (c_0 p_0 + c_1 p_1), each with its shift's Jacobian as above. rm: on-read mutation of
 * the inputs (and, on-read-all, of r0) before they are read; pt_read_mutation_off() for
 * none. Proposals and accepts of its chains are added to *proposals, *accepts.
 * Always inlined (as restir/di/gris.h's gris_combine_mutated): out of line it keeps rm,
 * k and mis as run-time values, so plain temporal and spatial reuse would carry the
 * on-read chains and copy their structs through the stack. */
CLR_ALWAYS_INLINE inline PathReservoir pt_combine_mutated(PT_SCENE_PARAMS, PathReservoir r0, PtVertex x1c,
                                        __global const Surface* surfaces, __global const PathReservoir* res,
                                        const uint* nq, int k, float3 eye, float cap, uint mis,
                                        __global const FrameParams* params, __global const PtParams* pt_params,
                                        Rng* rng, PtReadMutation rm, uint* proposals, uint* accepts,
                                        __global uint* errors)
{
    if (rm.on && rm.canonical && pt_has_sample(r0)) {
        /* on-read-all: c's own chain on its canonical sample, target p-hat_c, before anything reads it */
        Rng crng = pt_read_rng(rm, (uint)CLR_MAX_NEIGHBORS);
        pt_mutation_chain(PT_SCENE, &r0, x1c, params, pt_params, rm.cfg, &crng, proposals, accepts, errors);
    }
    float kf = (float)k;
    bool const_mis = mis == CLR_MIS_CONSTANT;
    float c0 = r0.confidence, csum = c0; /* the canonical's own confidence is never capped */
    bool has0 = pt_has_sample(r0);
    float p0_x0 = has0 ? r0.target : 0.0f; /* p-hat_c(x_0), cached when x_0 entered c */
    PathReservoir out = pt_reservoir_empty();
    float m0_acc = 0.0f;
    for (int i = 0; i < k; ++i) {
        PathReservoir ri = pt_reservoir_load(res, nq[i], errors);
        ri.confidence = fmin(ri.confidence, cap);
        float ci = ri.confidence;
        csum += ci;
        PtVertex yi = pt_vertex(surfaces[nq[i]], eye, pt_params->rc_roughness);
        if (!const_mis) {
            /* the canonical's term needs p-hat_i(T_(c->i) x_0) J'_i, whatever input i holds */
            float pi_x0 = 0.0f;
            if (has0) {
                PtShift s = pt_shift(PT_SCENE, &r0, &yi, params, pt_params, errors);
                pi_x0 = s.ok ? clr_luminance(s.F) * s.jacobian : 0.0f;
            }
            m0_acc += mis_pairwise_canonical_term(c0, p0_x0, ci, pi_x0, kf);
        }
        if (!pt_has_sample(ri))
            continue;
        /* on-read: c's own chain on its copy of input i, in i's domain; everything below
         * (the shift, m_i, w_i) then reads the mutated sample Y_i (module comment (b)).
         * rm.on is a constant in the plain passes: the test removes the call and its
         * by-value copies of two PtVertex there (about a tenth of the plain spatial
         * kernel's own instructions under callgrind) */
        if (rm.on)
            pt_mutate_on_read(PT_SCENE, &ri, yi, x1c, (uint)i, nq[i], rm, params, pt_params, proposals, accepts,
                              errors);
        PtShift t = pt_shift(PT_SCENE, &ri, &x1c, params, pt_params, errors);
        if (!t.ok)
            continue;
        float pc_y = t.rec.target; /* p-hat_c(y_i) */
        /* pairwise MIS in c's path space: input i's target, carried to y_i = T(x_i), is
         * p-hat_i(x_i) / |J| (J = |dy/dx|, the change of variables of T), compared with
         * the canonical's p-hat_c(y_i): m_i = (1/k) c_i (p-hat_i / J) / (c_i (p-hat_i / J) + (c_0 / k) p-hat_c) */
        float m = const_mis ? ci : mis_pairwise_reused(ci, ri.target / t.jacobian, c0, pc_y, kf);
        /* w_i = m_i p-hat_c(y_i) W_i J_i */
        float w = m * pc_y * ri.ucw * t.jacobian;
        if (clr_finite(w))
            pt_stream(&out, w, t.rec, rng_next(rng));
    }
    if (has0 && p0_x0 > 0.0f) {
        float m0 = (k == 0) ? 1.0f : (const_mis ? c0 : m0_acc / kf);
        pt_stream(&out, m0 * p0_x0 * r0.ucw, r0, rng_next(rng));
    }
    if (const_mis && k > 0)
        out.weight_sum = csum > 0.0f ? out.weight_sum / csum : 0.0f; /* the common 1 / sum_j c_j */
    pt_finalize(&out);
    out.confidence = csum;
    return out;
}


/* pt_combine_mutated without on-read mutation (temporal reuse, plain spatial reuse). */
inline PathReservoir pt_combine(PT_SCENE_PARAMS, PathReservoir r0, PtVertex x1c, __global const Surface* surfaces,
                                __global const PathReservoir* res, const uint* nq, int k, float3 eye, float cap,
                                uint mis, __global const FrameParams* params, __global const PtParams* pt_params,
                                Rng* rng, __global uint* errors)
{
    uint props = 0u, accs = 0u;
    return pt_combine_mutated(PT_SCENE, r0, x1c, surfaces, res, nq, k, eye, cap, mis, params, pt_params, rng,
                              pt_read_mutation_off(), &props, &accs, errors);
}

#endif
