/* ReSTIR PT: the hybrid shift T_(q->r) of a path sample from its pixel q into pixel r
 * (Lin et al. 2022, §6.2-6.3), and its Jacobian. docs/restir-pt.md has the long form.
 *
 * Source path x = (x_1 .. x_n) with reconnection index k (restir/pt/path.h: the first
 * vertex with both edge ends rough and far apart; k = 0 if none). The shifted path
 * y = T(x) starts at r's primary hit y_1 and
 *   - random replay: y_2 .. y_(k-1) are traced from y_1 with the SAME primary-sample-
 *     space numbers u(i, d) as x (k = 0: the whole path, with the same length and the
 *     same ending, NEE with the same light numbers or a BSDF hit of an emitter);
 *   - reconnection: y_j = x_j for j >= k (the edge y_(k-1) -> x_k is a new segment,
 *     tested for visibility; everything after x_k, including its cached radiance, is kept).
 *
 * Invertibility. T must be a bijection between the paths of q with index k and those
 * of r with index k, or the GRIS weights below do not add to one. The shifted path is
 * accepted only if r's sampler would have given it the same k: no replayed vertex y_j
 * (2 <= j <= k - 1, or every vertex for k = 0) may be connectible (pt_connectible), and
 * the new edge (y_(k-1), x_k) must be. Then T_(r->q) replays the same numbers from x_1,
 * gets x_2 .. x_(k-1) back and reconnects to the same x_k: T_(r->q) T_(q->r) = id.
 * Any failure (non-invertible, occluded, zero BSDF, y_(k-1) seeing x_k from below
 * its geometric surface, or the continuation at x_k leaving below it, the emitter's
 * back) gives F = 0, J = 0: the sample has no shifted counterpart, which the MIS weights
 * (restir/pt/reuse.h) account for.
 *
 * Jacobian |dy/dx| in primary sample space (the measure in which F and W live). The
 * replayed numbers are the identity: factor 1 (F is re-evaluated with r's pdfs). The
 * reconnection keeps x_k and the suffix fixed in path space; the PSS coordinates that
 * change are those of the bounce at x_(k-1), which picked the direction to x_k, and of
 * the bounce at x_k, which picked omega_out given the incident direction:
 *   du(x_(k-1)) = p_bsdf(x_(k-1) -> x_k) dw = p_bsdf(x_(k-1) -> x_k) G(x_(k-1), x_k) dA(x_k),
 *   G(a, x_k) = |cos(n_g(x_k), a - x_k)| / |a - x_k|^2          (dw = G dA at x_k),
 *   du(x_k) = p_bsdf(x_k: omega_out | omega_in) dw_out           (omega_out fixed),
 * so, with dA(x_k) and dw_out the same for x and y,
 *   J = |du_y / du_x| = [p_y(y_(k-1) -> x_k) G(y_(k-1), x_k)] / [p_x(x_(k-1) -> x_k) G(x_(k-1), x_k)]
 *       * [p_y(x_k: omega_out | y_(k-1)) / p_x(x_k: omega_out | x_(k-1))]
 * where the second factor exists only where x_k continues by BSDF sampling (k < n - 1,
 * or k = n - 1 ending with a BSDF hit); NEE at x_k (k = n - 1) samples its light point
 * independently of omega_in, and x_k = x_n (the emitter hit itself) has no
 * continuation. The source's factors are stored in the reservoir (pdf_prev, geo,
 * pdf_rc): x_(k-1) is not available without a replay. The shifted reservoir stores
 * y's, so that it can be shifted again.
 *
 * Shifted integrand (path.h notation, beta_(k-1) of the replayed prefix):
 *   F(y) = beta_(k-1) [f cos(y_(k-1) -> x_k) / p_y(y_(k-1) -> x_k)] * A,
 *   k <= n - 2:          A = [f cos(x_k) / p_y(x_k)] * radiance after x_k (MIS weights in it: unchanged);
 *   k = n - 1, BSDF hit: A = [f cos(x_k) / p_y(x_k)] Le w_hit(p_y(x_k), p_light,w);
 *   k = n - 1, NEE:      A = f cos(x_k -> light) Le / p_light,w * w_nee(p_light,w, p_y(x_k));
 *   k = n (x_k emits):   A = Le(x_k -> y_(k-1)) w_hit(p_y(y_(k-1) -> x_k), p_A d^2 / |cos|)
 * The MIS weights at x_k (and at y_(k-1) for k = n) depend on the incident direction,
 * so they are recomputed (the cache holds the radiance with them divided out); for k =
 * n the light's solid-angle pdf is re-projected from the stored area pdf. */
#ifndef CLR_PT_SHIFT_H
#define CLR_PT_SHIFT_H

#include "restir/pt/path.h"

/* The result of a shift: the reservoir record of the shifted path in the receiving
 * pixel (same seed, flags and reconnection vertex; the receiver's pdf_prev, geo, pdf_rc
 * and integrand), and the Jacobian J = |du_y / du_x|. ok = 0: no shifted path (F = 0, J = 0). */
typedef struct {
    PathReservoir rec;
    float3 F;
    float jacobian;
    int ok;
} PtShift;

inline PtShift pt_shift_fail(PathReservoir src)
{
    PtShift s;
    s.rec = src;
    s.F = (float3)(0.0f);
    s.jacobian = 0.0f;
    s.ok = 0;
    return s;
}

/* The reconnection Jacobian's edge factor: [p_y G_y] / [p_x G_x] (0 if not finite or
 * the source's factors are 0). Without CLR_PT_TEST_NO_JACOBIAN only. */
inline float pt_edge_jacobian(float pdf_x, float geo_x, float pdf_y, float geo_y)
{
    float j = (pdf_y * geo_y) / (pdf_x * geo_x);
    return (clr_finite(j) && j > 0.0f) ? j : 0.0f;
}

/* Shift reservoir sample *srcp (a path of some pixel) to the pixel whose primary hit is
 * *y1p (module comment). By pointer: by value, every call made the caller copy both
 * structs (96 and 192 bytes) onto the stack first. */
inline PtShift pt_shift(PT_SCENE_PARAMS, const PathReservoir* srcp, const PtVertex* y1p,
                        __global const FrameParams* params, __global const PtParams* pt_params, __global uint* errors)
{
    const PathReservoir src = *srcp;
    const PtVertex y1 = *y1p;
    PtShift out = pt_shift_fail(src);
    uint n = pt_length(src.flags), k = pt_rc_index(src.flags);
    int nee = (src.flags & CLR_PT_NEE) != 0u, delta = (src.flags & CLR_PT_DELTA_LIGHT) != 0u;
    float rc_rough = pt_params->rc_roughness, rc_dist = pt_params->rc_min_distance;
    if (n < 2u || !y1.sp.valid || !(src.ucw > 0.0f))
        return out;
    uint seed = src.seed;
    /* random replay: bounces at y_1 .. y_(last-1) produce y_2 .. y_last */
    uint last = k > 0u ? k - 1u : (nee ? n - 1u : n);
    PtVertex v = y1;
    float3 prev = y1.sp.p; /* the vertex before v, and the pdf of the bounce that left it */
    float3 beta = (float3)(1.0f);
    float3 wi, fcos;
    float pdf = 0.0f;
    for (uint i = 1u; i < last; ++i) {
        PtVertex nv;
        if (!pt_bounce(PT_SCENE, v, seed, src.pss, i, rc_rough, &nv, &wi, &pdf, &fcos, errors))
            return out;
        if (pt_connectible(v, nv, rc_dist))
            return out; /* r's sampler would reconnect at y_(i+1): not invertible */
        beta *= fcos / pdf;
        prev = v.sp.p;
        v = nv;
    }
    if (k == 0u) {
        /* pure random replay, J = 1: the ending at the same PSS numbers */
        float3 F;
        if (nee) {
            float3 lop, fl, wl;
            float lpdf;
            int d;
            if (!pt_nee(PT_SCENE, v, seed, src.pss, n - 1u, params->light_count, &lop, &fl, &wl, &lpdf, &d, errors))
                return out;
            float w = d ? 1.0f : pt_balance(lpdf, shading_bsdf_pdf(v.sp, wl));
            F = beta * fl * lop * w;
        } else {
            /* v is y_n, the BSDF hit from y_(n-1) = prev with pdf `pdf` (the last bounce above) */
            if (!(clr_max3(v.le) > 0.0f))
                return out;
            float apdf;
            float lpdf = pt_hit_light_pdf(shading, lights, alias, v, prev, &apdf);
            F = beta * v.le * pt_balance(pdf, params->light_count > 0u ? lpdf : 0.0f);
        }
        if (!(clr_max3(F) > 0.0f) || !clr_finite3(F))
            return out;
        out.F = F;
        out.jacobian = 1.0f;
        out.ok = 1;
        pt_store3(out.rec.integrand, F);
        out.rec.target = clr_luminance(F);
        return out;
    }
    /* reconnection from y_(k-1) = v to x_k */
    if (src.rc_triangle < 0)
        return out;
    PtVertex xk = pt_vertex_on(tris, shading, materials CLR_TEXTURE_PASS, src.rc_triangle, src.rc_b1, src.rc_b2,
                               v.sp.p, rc_rough);
    int rough_ok = (pt_params->test_flags & CLR_PT_TEST_RC_NO_ROUGH) ? 1 : v.rough;
    float3 e = xk.sp.p - v.sp.p;
    if (!(rough_ok && xk.rough && dot(e, e) >= rc_dist * rc_dist))
        return out;
    float3 dir = -xk.sp.wo; /* normalize(e): xk's wo is normalize(-e), from v.sp.p */
    if (!(dot(dir, v.sp.ng) > 0.0f))
        return out;
    float3 f1 = shading_bsdf_cos(v.sp, dir);
    float p1 = shading_bsdf_pdf(v.sp, dir);
    if (!(p1 > 0.0f) || !(clr_max3(f1) > 0.0f))
        return out;
    if (!bvh8_visible(nodes, blocks, v.sp.p, v.sp.ng, v.sp.offset, xk.sp.p, xk.sp.ng, xk.sp.offset, 0.0f, errors))
        return out;
    float geo_y = pt_geometry(v.sp.p, xk);
    float J = (pt_params->test_flags & CLR_PT_TEST_NO_JACOBIAN) ? 1.0f
                                                            : pt_edge_jacobian(src.pdf_prev, src.geo, p1, geo_y);
    float3 after = pt_load3(src.rc_radiance);
    float3 A;
    float p2 = 0.0f;
    if (k == n) {
        /* x_k is the emitter hit itself: Le towards y_(k-1) (0 from a one-sided back) */
        float d2 = fmax(dot(e, e), CLR_MIN_DIST2);
        float lpdf = src.light_pdf * d2 / fmax(fabs(dot(xk.sp.ng, dir)), CLR_MIN_COS);
        if (shading[xk.triangle].light < 0 || params->light_count == 0u)
            lpdf = 0.0f;
        A = xk.le * pt_balance(p1, lpdf);
    } else {
        float3 wo = pt_load3(src.rc_wi);
        if (!(dot(wo, xk.sp.ng) > 0.0f))
            return out; /* the continuation would leave x_k below its surface as seen from y */
        float3 f2 = shading_bsdf_cos(xk.sp, wo);
        if (!(clr_max3(f2) > 0.0f))
            return out;
        p2 = shading_bsdf_pdf(xk.sp, wo);
        if (nee && k == n - 1u) {
            float w = delta ? 1.0f : pt_balance(src.light_pdf, p2);
            A = f2 * after * w;
        } else {
            if (!(p2 > 0.0f))
                return out;
            float w = (k == n - 1u) ? pt_balance(p2, src.light_pdf) : 1.0f;
            A = f2 / p2 * after * w;
            if (!(pt_params->test_flags & CLR_PT_TEST_NO_JACOBIAN))
                J *= (src.pdf_rc > 0.0f) ? p2 / src.pdf_rc : 0.0f; /* continuation pdf ratio at x_k */
        }
    }
    float3 F = beta * f1 / p1 * A;
    if (!(J > 0.0f) || !clr_finite(J) || !(clr_max3(F) > 0.0f) || !clr_finite3(F))
        return out;
    out.F = F;
    out.jacobian = J;
    out.ok = 1;
    out.rec.pdf_prev = p1;
    out.rec.geo = geo_y;
    out.rec.pdf_rc = p2;
    pt_store3(out.rec.integrand, F);
    out.rec.target = clr_luminance(F);
    return out;
}

#endif
