/* Resampling MIS weights for generalised RIS, independent of what a sample is (a
 * light point in ReSTIR DI, a path in ReSTIR PT): each weight is written once, as a
 * function of confidences and targets evaluated by the caller. */
#ifndef CLR_MIS_H
#define CLR_MIS_H

/* The MIS weights, written once; every formula is evaluated for one input at its
 * own sample. Notation: c = confidence, p_j(x) = p-hat of input j's pixel at x,
 * input 0 is the canonical one, k = number of reused inputs.
 *
 * constant:  m_i = c_i / sum_j c_j. Unbiased only when every input can produce
 *            every x (equal supports); darkens at shadow and geometric edges.
 * balance:   m_i(x) = c_i p_i(x) / sum_j c_j p_j(x) (generalised balance heuristic).
 *            Unbiased when each p_j describes input j's true support (true here
 *            without visibility reuse; with it, occluded samples are missing from
 *            the inputs and p_j does not know it, unless p_j includes V as in
 *            visibility-aware reuse, restir/di/gris.h). O(k^2) target evaluations.
 * pairwise:  each reused input forms a two-technique balance heuristic with the
 *            canonical, whose confidence is split k ways:
 *              reused:    m_i(x) = (1/k) c_i p_i(x) / (c_i p_i(x) + (c_0/k) p_0(x))
 *              canonical: m_0(x) = (1/k) sum_i (c_0/k) p_0(x) / ((c_0/k) p_0(x) + c_i p_i(x))
 *            For each i the two terms add to 1/k at every x, so the weights add to 1:
 *            unbiased under the same support condition as balance, at O(k) cost.
 * defensive: pairwise scaled by k/(k+1), plus 1/(k+1) for the canonical; still a
 *            partition of unity, and the canonical never gets less than 1/(k+1). */
inline float mis_ratio(float num, float den) { return den > 0.0f ? num / den : 0.0f; }

inline float mis_pairwise_reused(float ci, float pi_xi, float c0, float p0_xi, float k)
{
    return mis_ratio(ci * pi_xi, ci * pi_xi + (c0 / k) * p0_xi) / k;
}

/* One term of the canonical's pairwise sum; m_0 = (1/k) * sum of these. */
inline float mis_pairwise_canonical_term(float c0, float p0_x0, float ci, float pi_x0, float k)
{
    return mis_ratio((c0 / k) * p0_x0, (c0 / k) * p0_x0 + ci * pi_x0);
}

inline float mis_defensive(float m_pairwise, int canonical, float k)
{
    return canonical ? (1.0f + k * m_pairwise) / (k + 1.0f) : k * m_pairwise / (k + 1.0f);
}

#endif
