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
 * an input cannot produce paths whose shift fails (biased where supports differ). */
#ifndef CLR_PT_REUSE_H
#define CLR_PT_REUSE_H

#include "restir/mis.h"
#include "restir/pt/shift.h"

/* Reuse allowed between primary hits whose normals and depths agree (G-buffer only, so
 * the choice of inputs does not depend on their samples). */
inline bool pt_similar(Surface a, Surface b, float normal_threshold, float depth_threshold)
{
    if (a.triangle < 0 || b.triangle < 0)
        return false;
    if (dot(a.shading_normal.xyz, b.shading_normal.xyz) < normal_threshold)
        return false;
    return fabs(a.depth - b.depth) <= depth_threshold * a.depth;
}

/* Combine pixel c's canonical reservoir r0 (primary hit x1c) with the reservoirs of the
 * k pixels nq[0..k-1] (module comment), whose primary hits are `surfaces` seen from
 * `eye` (this frame's camera for spatial reuse, the previous one for temporal reuse),
 * their confidences capped at `cap`, with MIS `mis` (CLR_MIS_PAIRWISE, or CLR_MIS_CONSTANT as a
 * negative control: the stage struct's). Returns c's new reservoir.
 * With k = 1 (temporal reuse) the pairwise weights are the generalised balance
 * heuristic of the two inputs: m_1 = c_1 p_1 / (c_1 p_1 + c_0 p_0) and m_0 = c_0 p_0 /
 * (c_0 p_0 + c_1 p_1), each with its shift's Jacobian as above. */
inline PathReservoir pt_combine(PT_SCENE_PARAMS, PathReservoir r0, PtVertex x1c, __global const Surface* surfaces,
                                __global const PathReservoir* res, const uint* nq, int k, float3 eye, float cap,
                                uint mis, __global const FrameParams* params, __global const PtParams* pt_params,
                                Rng* rng, __global uint* errors)
{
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
                PtShift s = pt_shift(PT_SCENE, r0, yi, params, pt_params, errors);
                pi_x0 = s.ok ? clr_luminance(s.F) * s.jacobian : 0.0f;
            }
            m0_acc += mis_pairwise_canonical_term(c0, p0_x0, ci, pi_x0, kf);
        }
        if (!pt_has_sample(ri))
            continue;
        PtShift t = pt_shift(PT_SCENE, ri, x1c, params, pt_params, errors);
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

#endif
