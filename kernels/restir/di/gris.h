/* Generalised RIS (Lin et al. 2022): combine a canonical reservoir (index 0, the
 * receiving pixel's own) with k reused inputs into one reservoir for pixel q.
 *
 * For every input i with sample x_i and contribution weight W_i:
 *     w_i = m_i(x_i) * p-hat_q(x_i) * W_i * |J_i|,   |J_i| = 1 (identity shift: the
 * light point is kept, and W and p-hat are both per unit emitter area),
 * pick one with probability w_i / sum(w), W = sum(w) / p-hat_q(Y).
 * This is unbiased whenever the resampling MIS weights form a partition of unity,
 * sum_i m_i(x) = 1, at every x where p-hat_q(x) > 0 and over the inputs that can
 * produce x. Which modes satisfy that, and when, is documented per mode in
 * restir/mis.h.
 *
 * Visibility-aware reuse (vis = 1: temporal_visibility, spatial_visibility; RTXDI's
 * "ray-traced bias correction"). Every target the combine evaluates becomes
 *     p-hat_V,j(x) = p-hat_j(x) V_j(x)          (V_j: shadow ray from pixel j's surface)
 * for the receiver (j = q: resampling weights and MIS) and for every input's pixel
 * (j = i: MIS weights only). Costs, pairwise/defensive with k inputs: V_q(x_i) for
 * every input (the "re-validation" of a reused sample at the receiver), V_i(x_0) for
 * every input (the canonical's weight), plus V_i(x_i) and V_q(x_0) for samples whose
 * stored target does not already include V (Reservoir.flags & CLR_RES_VISIBLE); balance
 * adds V_j(x_i) for all j != i (k^2). Why this is unbiased for f (which contains V):
 *   - the output W = sum(w) / p-hat_V,q(Y) is a UCW on supp p-hat_V,q = supp f_q, since
 *     one target function, p-hat_V,q, is used in every w_i and in the final division;
 *   - balance: sum_i m_i(x) = sum_i c_i p_V,i(x) / sum_j c_j p_V,j(x) = 1 wherever
 *     p_V,q(x) > 0; an input with p_V,i(x) > 0 must be able to produce x, which holds
 *     because an input's support is supp p-hat_i (no visibility used upstream) or
 *     supp p-hat_V,i (visibility used upstream) and both contain supp p-hat_V,i;
 *     an input that can produce x where p_V,i(x) = 0 gets m_i = 0, which wastes the
 *     sample but loses no mass. Pairwise: each pair's two terms add to 1/k wherever
 *     (c_0/k) p_V,0 + c_i p_V,i > 0, the same argument term by term.
 *   - the output's support is supp p-hat_V,q, smaller than supp p-hat_q: every later
 *     combine that reads it (the next spatial pass, the next frame's temporal pass)
 *     must weight it with p-hat_V (vis = 1 there too), and a mutation of it must
 *     target p-hat V (mutation_visibility), or mass is lost where V = 0 (a chain on
 *     p-hat alone leaks out of the support: E[f(Y) W'] = int f(y) K(y, supp X) dy).
 *     clrestir.knobs.bias_status states which knob combinations are unbiased.
 *   - every evaluation of one function must agree: p-hat_V,i(x_i) is read from the
 *     stored target only when CLR_RES_VISIBLE says it includes V, else traced; using
 *     p-hat_i(x_i) at i's own sample but p-hat_V,i(x_i) when x_i comes from elsewhere
 *     would break the partition of unity.
 * Negative control CLR_TEST_VIS_TARGET_ONLY: V in the receiver's target p-hat_V,q but
 * not in the MIS weights' p-hat_i: inputs whose support is supp p-hat_V,i (after a
 * visibility-aware pass) get weights m_i(x) > 0 where they cannot produce x, and the
 * canonical's weight is reduced there: sum over producing inputs < 1, darkening at
 * shadow boundaries. The biased fast variant, visibility_reuse with vis = 0, has the
 * same defect (restir/mis.h). */
#ifndef CLR_GRIS_H
#define CLR_GRIS_H

#include "clr_layout.h"
#include "common/rng.h"
#include "restir/di/mutation.h"
#include "restir/mis.h"
#include "restir/neighbors.h"
#include "restir/di/reservoir.h"
#include "restir/di/target.h"

/* The `vis` argument of gris_combine_mutated: CLR_GRIS_VIS, visibility-aware reuse
 * (see the header); CLR_GRIS_VIS_TARGET_ONLY with it, the negative control. */
#define CLR_GRIS_VIS 1u
#define CLR_GRIS_VIS_TARGET_ONLY 2u

inline uint gris_vis_mode(uint on, __global const FrameParams* p)
{
    return on ? (CLR_GRIS_VIS | ((p->test_flags & CLR_TEST_VIS_TARGET_ONLY) ? CLR_GRIS_VIS_TARGET_ONLY : 0u)) : 0u;
}

/* CLR_MAX_NEIGHBORS (clr_layout.h) is clrestir.knobs.MAX_NEIGHBORS, the spatial_neighbors
 * knob's limit: the neighbour arrays below are that long. */

/* A reused input: its reservoir (guarded load, counted only when `count`), with the
 * confidence cap applied. */
inline Reservoir gris_input(__global const Reservoir* res, uint idx, float cap, int count, uint light_count,
                            __global uint* errors)
{
    Reservoir r = count ? reservoir_load(res, idx, light_count, errors) : reservoir_load_again(res, idx, light_count);
    r.confidence = fmin(r.confidence, cap);
    return r;
}

inline LightPoint gris_light_point(__global const Light* lights, __global const AliasEntry* alias, Reservoir r)
{
    return r.light >= 0 ? light_at(lights, alias, r.light, r.u, r.v) : light_point_invalid();
}

/* Combine the canonical reservoir r0 at shading point sp0 with k reused inputs
 * i = 1..k: input i's reservoir is nres[nres_idx[i-1]] (confidence capped at `cap`)
 * and its surface nsurf[nsurf_idx[i-1]] seen from `neye` (the camera of the frame
 * that rendered it). Streams the inputs one at a time, so the private state is O(1)
 * besides the index lists; surfaces of other inputs are re-read from memory when
 * the balance heuristic needs them. Returns pixel q's reservoir; confidence = sum of
 * the (capped) input confidences. */
/* gris_combine_mutated: the same, with on-read mutation (rm.on): each reused input's
 * copy is mutated by the receiver's own chain before its weight is computed
 * (mutation_on_read; unbiasedness argument in restir/di/mutation.h, "On-read
 * mutation": the MIS weights below are unchanged and read p-hat_i(Y) from `target`).
 * nodes/tris are read only for a mutation target with visibility and with vis = 1
 * (visibility-aware reuse, see the header). */
CLR_ALWAYS_INLINE inline Reservoir gris_combine_mutated(Reservoir r0, ShadingPoint sp0, __global const Surface* nsurf,
                                      __global const Reservoir* nres, const uint* nsurf_idx, const uint* nres_idx,
                                      int k, float3 neye, float cap, uint mode, __global const Light* lights,
                                      __global const AliasEntry* alias, uint light_count, Rng* rng,
                                      ReadMutation rm, __global const Bvh8Node* nodes,
                                      __global const Triangle4* tris, uint* proposals, uint* accepts,
                                      __global uint* errors, uint vis)
{
    /* on-read-all: the canonical copy gets the receiver's chain before anything reads it */
    mutation_on_read_canonical(&r0, sp0, rm, nodes, tris, lights, alias, proposals, accepts, errors);
    if (rm.on && rm.canonical && !rm.cfg.visibility)
        r0.flags = 0u; /* the chain may have moved x_0 to an occluded point */
    /* visw: V in the MIS weights' targets too (only the negative control separates
     * it from V in the receiver's target) */
    int visw = (vis & CLR_GRIS_VIS) && !(vis & CLR_GRIS_VIS_TARGET_ONLY);
    float kf = (float)k;
    float c0 = r0.confidence;
    float csum = c0; /* accumulated below; constant MIS divides by it at the end */
    LightPoint lp0 = gris_light_point(lights, alias, r0);
    float p0_x0 = r0.light >= 0 ? r0.target : 0.0f; /* p-hat_q(x_0), or p-hat_V,q(x_0) with vis */
    if ((vis & CLR_GRIS_VIS) && !(r0.flags & CLR_RES_VISIBLE))
        p0_x0 = target_visible(p0_x0, sp0, lp0, nodes, tris, errors);

    Reservoir out = reservoir_empty();
    float m0_acc = 0.0f; /* pairwise: sum of canonical terms; balance: sum_j c_j p_j(x_0) */
    for (int i = 0; i < k; ++i) {
        Reservoir ri = gris_input(nres, nres_idx[i], cap, 1, light_count, errors);
        csum += ri.confidence;
        ShadingPoint spi = shading_point(&nsurf[nsurf_idx[i]], neye);
        /* the canonical's weight needs p_i(x_0) whatever input i holds */
        float pi_x0 = r0.light >= 0 ? target_of(spi, lights, lp0) : 0.0f;
        if (visw && p0_x0 > 0.0f) /* p-hat_V,i(x_0); unused when the canonical is not streamed */
            pi_x0 = target_visible(pi_x0, spi, lp0, nodes, tris, errors);
        if (mode == CLR_MIS_BALANCE)
            m0_acc += ri.confidence * pi_x0;
        else if (mode != CLR_MIS_CONSTANT)
            m0_acc += mis_pairwise_canonical_term(c0, p0_x0, ri.confidence, pi_x0, kf);
        if (ri.light < 0 || !(ri.ucw > 0.0f))
            continue;
        if (rm.on) { /* receiver's own chain on its copy: (X_i, W_i) -> (Y_i, W_i') */
            mutation_on_read(&ri, sp0, spi, (uint)i, rm, nodes, tris, lights, alias, proposals, accepts, errors);
            ri.flags = 0u; /* `target` is p-hat_i(Y), its visibility from i not traced */
        }
        LightPoint lpi = light_at(lights, alias, ri.light, ri.u, ri.v);
        float p0_xi = target_of(sp0, lights, lpi); /* p-hat_q(x_i): identity shift, |J| = 1 */
        if (vis & CLR_GRIS_VIS) /* re-validation: an occluded reused sample gets p-hat_V,q(x_i) = 0 */
            p0_xi = target_visible(p0_xi, sp0, lpi, nodes, tris, errors);
        if (!(p0_xi > 0.0f))
            continue;
        float pi_xi = ri.target; /* p-hat_i(x_i), stored when input i's W was computed */
        if (visw && !(ri.flags & CLR_RES_VISIBLE)) /* p-hat_V,i(x_i), unless stored with V */
            pi_xi = target_visible(pi_xi, spi, lpi, nodes, tris, errors);
        float m;
        if (mode == CLR_MIS_CONSTANT) {
            /* m_i = c_i / sum_j c_j: the common 1/sum is applied to weight_sum at the
             * end (a common factor does not change which input is picked) */
            m = ri.confidence;
        } else if (mode == CLR_MIS_BALANCE) {
            float den = c0 * p0_xi + ri.confidence * pi_xi;
            for (int j = 0; j < k; ++j) {
                if (j == i)
                    continue;
                float cj = gris_input(nres, nres_idx[j], cap, 0, light_count, errors).confidence;
                ShadingPoint spj = shading_point(&nsurf[nsurf_idx[j]], neye);
                float pj_xi = target_of(spj, lights, lpi);
                if (visw) /* p-hat_V,j(x_i): k^2 rays in all */
                    pj_xi = target_visible(pj_xi, spj, lpi, nodes, tris, errors);
                den += cj * pj_xi;
            }
            m = mis_ratio(ri.confidence * pi_xi, den);
        } else {
            m = mis_pairwise_reused(ri.confidence, pi_xi, c0, p0_xi, kf);
            if (mode == CLR_MIS_DEFENSIVE_PAIRWISE)
                m = mis_defensive(m, 0, kf);
        }
        /* w_i = m_i(x_i) p-hat_q(x_i) W_i (GRIS; W and p-hat per unit emitter area) */
        reservoir_stream(&out, m * p0_xi * ri.ucw, ri.light, ri.u, ri.v, p0_xi, rng_next(rng));
    }
    if (r0.light >= 0 && r0.ucw > 0.0f && p0_x0 > 0.0f) {
        float m0;
        if (k == 0)
            m0 = 1.0f;
        else if (mode == CLR_MIS_CONSTANT)
            m0 = c0; /* / csum, applied below */
        else if (mode == CLR_MIS_BALANCE)
            m0 = mis_ratio(c0 * p0_x0, c0 * p0_x0 + m0_acc);
        else {
            m0 = m0_acc / kf;
            if (mode == CLR_MIS_DEFENSIVE_PAIRWISE)
                m0 = mis_defensive(m0, 1, kf);
        }
        reservoir_stream(&out, m0 * p0_x0 * r0.ucw, r0.light, r0.u, r0.v, p0_x0, rng_next(rng));
    }
    if (mode == CLR_MIS_CONSTANT && k > 0)
        out.weight_sum = csum > 0.0f ? out.weight_sum / csum : 0.0f;
    reservoir_finalize(&out);
    out.confidence = csum;
    /* with vis every streamed candidate had V_q = 1, so `target` = p-hat_V,q(Y) */
    out.flags = ((vis & CLR_GRIS_VIS) && out.light >= 0) ? CLR_RES_VISIBLE : 0u;
    return out;
}

inline Reservoir gris_combine(Reservoir r0, ShadingPoint sp0, __global const Surface* nsurf,
                              __global const Reservoir* nres, const uint* nsurf_idx, const uint* nres_idx, int k,
                              float3 neye, float cap, uint mode, __global const Light* lights,
                              __global const AliasEntry* alias, uint light_count, Rng* rng, __global uint* errors)
{
    uint unused_p = 0u, unused_a = 0u;
    return gris_combine_mutated(r0, sp0, nsurf, nres, nsurf_idx, nres_idx, k, neye, cap, mode, lights, alias,
                                light_count, rng, read_mutation_off(), 0, 0, &unused_p, &unused_a, errors, 0u);
}

/* Reuse is allowed between surfaces whose normals and depths agree: a's depth as b's
 * camera sees it is `depth` (a.depth in the same frame, history_depth across frames).
 * Reads only the candidate's normal, depth and hit flag: the full shading point of an
 * accepted input is built once, inside gris_combine. */
inline bool gris_similar_at(ShadingPoint a, float depth, __global const Surface* b, float normal_threshold,
                            float depth_threshold)
{
    if (!a.valid || b->triangle < 0)
        return false;
    if (dot(a.ns, b->shading_normal.xyz) < normal_threshold)
        return false;
    return fabs(depth - b->depth) <= depth_threshold * depth;
}

/* gris_similar_at for two surfaces of one frame (spatial reuse). */
inline bool gris_similar(ShadingPoint a, __global const Surface* b, float normal_threshold, float depth_threshold)
{
    return gris_similar_at(a, a.depth, b, normal_threshold, depth_threshold);
}

/* Temporal reuse's history test for `pixel` with primary hit sp (its Surface's motion):
 * the reprojected pixel *prev of the previous frame, accepted when its surface is
 * similar, sp's depth taken from the previous camera (history_depth). G-buffer data
 * only, so the initial pass may read it too (the disocclusion boost,
 * passes/di/initial.cl) without making its candidate count depend on samples. */
inline bool temporal_history(__global const FrameParams* params, uint pixel, ShadingPoint sp, float2 motion,
                             __global const Surface* prev_surfaces, __global const TemporalParams* temporal,
                             uint* prev)
{
    if (!sp.valid || !history_pixel(params, pixel, motion, prev))
        return false;
    return gris_similar_at(sp, history_depth(params, sp.p), &prev_surfaces[*prev], temporal->normal_threshold,
                           temporal->depth_threshold);
}

#endif
