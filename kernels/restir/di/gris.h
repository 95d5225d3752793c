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
 * restir/mis.h. */
#ifndef CLR_GRIS_H
#define CLR_GRIS_H

#include "clr_layout.h"
#include "common/rng.h"
#include "restir/di/mutation.h"
#include "restir/mis.h"
#include "restir/di/reservoir.h"
#include "restir/di/target.h"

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
 * nodes/tris are read only for a mutation target with visibility. */
inline Reservoir gris_combine_mutated(Reservoir r0, ShadingPoint sp0, __global const Surface* nsurf,
                                      __global const Reservoir* nres, const uint* nsurf_idx, const uint* nres_idx,
                                      int k, float3 neye, float cap, uint mode, __global const Light* lights,
                                      __global const AliasEntry* alias, uint light_count, Rng* rng,
                                      ReadMutation rm, __global const Bvh8Node* nodes,
                                      __global const Triangle4* tris, uint* proposals, uint* accepts,
                                      __global uint* errors)
{
    /* on-read-all: the canonical copy gets the receiver's chain before anything reads it */
    mutation_on_read_canonical(&r0, sp0, rm, nodes, tris, lights, alias, proposals, accepts, errors);
    float kf = (float)k;
    float c0 = r0.confidence;
    float csum = c0; /* accumulated below; constant MIS divides by it at the end */
    LightPoint lp0 = gris_light_point(lights, alias, r0);
    float p0_x0 = r0.light >= 0 ? r0.target : 0.0f; /* p-hat_q(x_0) */

    Reservoir out = reservoir_empty();
    float m0_acc = 0.0f; /* pairwise: sum of canonical terms; balance: sum_j c_j p_j(x_0) */
    for (int i = 0; i < k; ++i) {
        Reservoir ri = gris_input(nres, nres_idx[i], cap, 1, light_count, errors);
        csum += ri.confidence;
        ShadingPoint spi = shading_point(&nsurf[nsurf_idx[i]], neye);
        /* the canonical's weight needs p_i(x_0) whatever input i holds */
        float pi_x0 = r0.light >= 0 ? target_of(spi, lights, lp0) : 0.0f;
        if (mode == CLR_MIS_BALANCE)
            m0_acc += ri.confidence * pi_x0;
        else if (mode != CLR_MIS_CONSTANT)
            m0_acc += mis_pairwise_canonical_term(c0, p0_x0, ri.confidence, pi_x0, kf);
        if (ri.light < 0 || !(ri.ucw > 0.0f))
            continue;
        if (rm.on) /* receiver's own chain on its copy: (X_i, W_i) -> (Y_i, W_i') */
            mutation_on_read(&ri, sp0, spi, (uint)i, rm, nodes, tris, lights, alias, proposals, accepts, errors);
        LightPoint lpi = light_at(lights, alias, ri.light, ri.u, ri.v);
        float p0_xi = target_of(sp0, lights, lpi); /* p-hat_q(x_i): identity shift, |J| = 1 */
        if (!(p0_xi > 0.0f))
            continue;
        float pi_xi = ri.target; /* p-hat_i(x_i), stored when input i's W was computed */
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
                den += cj * target_of(spj, lights, lpi);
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
    return out;
}

inline Reservoir gris_combine(Reservoir r0, ShadingPoint sp0, __global const Surface* nsurf,
                              __global const Reservoir* nres, const uint* nsurf_idx, const uint* nres_idx, int k,
                              float3 neye, float cap, uint mode, __global const Light* lights,
                              __global const AliasEntry* alias, uint light_count, Rng* rng, __global uint* errors)
{
    uint unused_p = 0u, unused_a = 0u;
    return gris_combine_mutated(r0, sp0, nsurf, nres, nsurf_idx, nres_idx, k, neye, cap, mode, lights, alias,
                                light_count, rng, read_mutation_off(), 0, 0, &unused_p, &unused_a, errors);
}

/* Reuse is allowed between surfaces whose normals and depths agree. Reads only the
 * candidate's normal, depth and hit flag: the full shading point of an accepted
 * input is built once, inside gris_combine. */
inline bool gris_similar(ShadingPoint a, __global const Surface* b, float normal_threshold, float depth_threshold)
{
    if (!a.valid || b->triangle < 0)
        return false;
    if (dot(a.ns, b->shading_normal.xyz) < normal_threshold)
        return false;
    return fabs(a.depth - b->depth) <= depth_threshold * a.depth;
}

#endif
