/* ReSTIR PT: the path sample, its random-replay numbers, path vertices and the initial
 * (replayable) path sampler. docs/restir-pt.md is the long form of this comment.
 *
 * A path of pixel q is x_0 (camera) x_1 (the pixel's primary hit, from the G-buffer)
 * x_2 .. x_n; n is Mitsuba's depth (1: x_1 is an emitter seen directly, 2: direct
 * light, 3: one indirect bounce). x_(i+1) is sampled at x_i by bsdf_sample with the
 * three numbers u(i, PT_DIM_BSDF); next-event estimation (NEE) at x_i draws its light
 * point with u(i, PT_DIM_LIGHT). Every number is a hash of (path seed, bounce,
 * dimension) (pt_u3), so the draws of a bounce never depend on what earlier bounces
 * did: a path is replayed from its seed alone, and a mutation can perturb any u(i, d)
 * in primary sample space (PSS) without shifting the others. The two direction numbers
 * of the first bounce, u(1, PT_DIM_BSDF).xy, are kept explicitly in the reservoir
 * (PathReservoir.pss, initially the seed's own values, bit for bit):
 * restir/pt/mutation.h moves them. (The reservoir stays at 96 bytes; the lobe number
 * .z and NEE's light numbers of that bounce come from the seed.)
 *
 * Estimator (a unidirectional path tracer with NEE and BSDF sampling combined by the
 * balance heuristic at every vertex). For each length n >= 2 two techniques produce
 * the paths of that length: NEE at x_(n-1) and a BSDF-sampled hit of an emitter at
 * x_n. With beta_i = prod_(j<i) f_r cos(x_j) / p_bsdf(x_j) (p_bsdf the solid-angle
 * mixture pdf of bsdf_sample),
 *   F_nee(n) = beta_(n-1) f_r cos(x_(n-1) -> y) Le(y) / p_light,w(y) * w_nee,
 *   F_hit(n) = beta_n Le(x_n -> x_(n-1)) * w_hit,
 *   w_nee = p_light,w / (p_light,w + p_bsdf),  w_hit = p_bsdf / (p_bsdf + p_light,w),
 * with both pdfs of the same direction at x_(n-1) in solid angle (punctual lights:
 * Le / p_light,w is I / (d^2 pmf), w_nee = 1: no BSDF sample can hit them). Each F is
 * a PSS integrand: integrated over the uniform numbers it gives that technique's share
 * of the length-n light transport, and the two shares add to the whole (the MIS
 * weights sum to 1 wherever either pdf is > 0). Sum over n of F_nee + F_hit, plus Le
 * at x_1, is the path tracer's unbiased estimate of the pixel's radiance up to depth D.
 *
 * Resampling along one path (Lin et al. 2022, §5): every candidate F_c of the walk is
 * streamed into one reservoir with resampling weight w_c = p-hat(F_c) = luminance(F_c)
 * (its source density is 1 in its own PSS: the candidates live in disjoint (length,
 * technique) sub-spaces), the pick X gets W = sum_c w_c / p-hat(X) and confidence 1.
 * Then E[F(X) W] = sum_c E[F_c]: f(X) W is the path tracer's estimate (less x_1's Le),
 * and W is an unbiased contribution weight in the union of the sub-spaces' PSS.
 * The coin flips come from their own stream (CLR_PASS_PT_RESAMPLE), never the path's.
 *
 * Reconnection vertex (restir/pt/shift.h uses it): x_k is the FIRST vertex with k >= 2,
 * k <= n (not the NEE light point, which is sampled by the light sampler) and
 *   pt_rough(x_(k-1)) and pt_rough(x_k) and |x_k - x_(k-1)| >= rc_min_distance,
 * pt_rough(x) = the material is Lambert, or its perceptual roughness > rc_roughness.
 * It is a function of the path alone, evaluated identically on shifted paths (what
 * makes the hybrid shift invertible). The reservoir keeps x_k (triangle, barycentrics),
 * the radiance after it and the pdfs / geometry term of its own x_(k-1) that the
 * Jacobian needs (layout.py PATH_RESERVOIR). */
#ifndef CLR_PT_PATH_H
#define CLR_PT_PATH_H

#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "scene/lights.h"
#include "scene/shading.h"
#include "scene/surface.h"

/* The scene buffers every PT function reads, as parameters and as arguments. */
#define PT_SCENE_PARAMS                                                                                                \
    __global const Bvh8Node *nodes, __global const Triangle4 *blocks, __global const Triangle *tris,                   \
        __global const TriangleShading *shading, __global const Material *materials CLR_TEXTURE_ARGS,                  \
        __global const Light *lights, __global const AliasEntry *alias
#define PT_SCENE nodes, blocks, tris, shading, materials CLR_TEXTURE_PASS, lights, alias

/* PSS dimensions of one bounce: three numbers each. */
#define PT_DIM_BSDF 0u
#define PT_DIM_LIGHT 1u

/* The path's numbers u(bounce, dim) in [0,1)^3: one counter-based hash each. */
inline float3 pt_u3(uint seed, uint bounce, uint dim)
{
    Rng r = rng_init(seed, bounce, dim, CLR_PASS_PT_PATH);
    return rng_next3(&r);
}

/* The path's numbers u(bounce, dim): u(1, PT_DIM_BSDF).xy from its explicit copy
 * pss[2], every other number from the seed. */
inline float3 pt_path_u3(uint seed, const float* pss, uint bounce, uint dim)
{
    float3 u = pt_u3(seed, bounce, dim);
    if (bounce == 1u && dim == PT_DIM_BSDF) {
        u.x = pss[0];
        u.y = pss[1];
    }
    return u;
}

/* pss of a fresh path with key `seed`: its own hashed numbers. */
inline void pt_pss_of_seed(uint seed, float* pss)
{
    float3 u = pt_u3(seed, 1u, PT_DIM_BSDF);
    pss[0] = u.x;
    pss[1] = u.y;
}

/* The replay key of pixel `pixel`'s path `sample` in a frame. */
inline uint pt_path_seed(uint user_seed, uint pixel, uint frame, uint sample)
{
    return clr_pcg4d((uint4)(pixel, frame, CLR_PASS_PT_PATH | ((sample + 1u) << 4), user_seed)).x;
}

/* ---------------------------------------------------------------- flags */
inline uint pt_length(uint flags) { return flags & 15u; }
inline uint pt_rc_index(uint flags) { return (flags >> 4) & 15u; }
inline uint pt_flags(uint n, uint k, int nee, int delta)
{
    return (n & 15u) | ((k & 15u) << 4) | (nee ? (uint)CLR_PT_NEE : 0u) | (delta ? (uint)CLR_PT_DELTA_LIGHT : 0u);
}

inline float3 pt_load3(const float* a) { return (float3)(a[0], a[1], a[2]); }
inline void pt_store3(float* a, float3 v)
{
    a[0] = v.x;
    a[1] = v.y;
    a[2] = v.z;
}

inline PathReservoir pt_reservoir_empty(void)
{
    PathReservoir r;
    r.seed = 0u;
    r.flags = 0u;
    r.rc_triangle = -1;
    r.rc_b1 = r.rc_b2 = 0.0f;
    pt_store3(r.rc_wi, (float3)(0.0f));
    pt_store3(r.rc_radiance, (float3)(0.0f));
    r.light_pdf = r.pdf_prev = r.geo = r.pdf_rc = 0.0f;
    pt_store3(r.integrand, (float3)(0.0f));
    r.target = r.weight_sum = r.confidence = r.ucw = 0.0f;
    r.pss[0] = r.pss[1] = 0.0f;
    return r;
}

/* A reservoir holds a sample when its length is >= 2 and W > 0. */
inline bool pt_has_sample(PathReservoir r) { return pt_length(r.flags) >= 2u && r.ucw > 0.0f; }

/* W = weight_sum / p-hat(X) (GRIS), 0 when either is 0 or the result is not finite. */
inline void pt_finalize(PathReservoir* r)
{
    float w = (r->target > 0.0f && r->weight_sum > 0.0f) ? r->weight_sum / r->target : 0.0f;
    if (!clr_finite(w) || pt_length(r->flags) < 2u)
        w = 0.0f;
    r->ucw = w;
    if (w == 0.0f) {
        r->flags = 0u;
        r->target = 0.0f;
        pt_store3(r->integrand, (float3)(0.0f));
    }
}

/* A reservoir as loaded from a buffer: non-finite or negative weights are dropped
 * (replaced by an empty reservoir) and counted, as restir/di/reservoir.h does for DI. */
inline PathReservoir pt_reservoir_load(__global const PathReservoir* buf, uint i, __global uint* errors)
{
    PathReservoir r = buf[i];
    float3 f = pt_load3(r.integrand);
    if (!(clr_finite(r.ucw) && clr_finite(r.weight_sum) && clr_finite(r.target) && clr_finite(r.confidence) &&
          clr_finite3(f))) {
        atomic_inc(&errors[CLR_ERR_NAN_DROP]);
        return pt_reservoir_empty();
    }
    if (r.ucw < 0.0f || r.weight_sum < 0.0f || r.target < 0.0f || r.confidence < 0.0f) {
        atomic_inc(&errors[CLR_ERR_NEGATIVE_DROP]);
        return pt_reservoir_empty();
    }
    return r;
}

/* Weighted reservoir sampling of candidate `cand` with weight w >= 0: replaces the pick
 * with probability w / weight_sum. `rnd` is a fresh uniform of the coin stream. */
inline int pt_stream(PathReservoir* r, float w, PathReservoir cand, float rnd)
{
    if (!(w > 0.0f) || !clr_finite(w))
        return 0;
    r->weight_sum += w;
    if (rnd * r->weight_sum < w) {
        float ws = r->weight_sum, c = r->confidence;
        *r = cand;
        r->weight_sum = ws;
        r->confidence = c;
        return 1;
    }
    return 0;
}

/* ---------------------------------------------------------------- vertices */
typedef struct {
    ShadingPoint sp; /* position, normals, frame, BSDF, wo towards the previous vertex */
    float3 le;       /* radiance emitted towards the previous vertex (0 from the back of a one-sided emitter) */
    int triangle;    /* BVH-order triangle, -1 for none */
    float b1, b2;    /* barycentrics of the hit */
    int rough;       /* pt_rough: may be either end of a reconnection edge */
} PtVertex;

/* Reconnectible end of an edge: a Lambert material, or perceptual roughness above the
 * threshold (GGX alpha = roughness^2; 0.2 as the reference implementation uses). A
 * property of the material alone, so a source and a shifted path judge x_k alike. */
inline int pt_rough(Surface g, float rc_roughness)
{
    return (uint)g.shading_normal.w == CLR_BSDF_LAMBERT || g.emission.w > rc_roughness;
}

/* The vertex at G-buffer or hit entry g with its shading point sp (shading_point_*). */
inline PtVertex pt_vertex_of(Surface g, ShadingPoint sp, float rc_roughness)
{
    PtVertex v;
    v.sp = sp;
    v.le = g.emission.xyz;
    v.triangle = g.triangle;
    v.rough = g.triangle >= 0 && pt_rough(g, rc_roughness);
    v.b1 = v.b2 = 0.0f;
    return v;
}

/* The vertex at g seen from `eye`. */
inline PtVertex pt_vertex(Surface g, float3 eye, float rc_roughness)
{
    return pt_vertex_of(g, shading_point_seen_from(g, eye), rc_roughness);
}

/* The position of the point on triangle `tri` at barycentrics (b1, b2): the same
 * value as pt_vertex_on's sp.p (surface_at's bvh_hit_point takes it from
 * bvh_hit_position), without the normal, offset and shading. */
inline float3 pt_point_on(__global const Triangle* tris, int tri, float b1, float b2)
{
    Triangle T = tris[tri];
    return bvh_hit_position(T.v0.xyz, T.v1.xyz, T.v2.xyz, b1, b2);
}

/* The vertex on triangle `tri` at barycentrics (b1, b2), seen from `eye`. */
inline PtVertex pt_vertex_on(__global const Triangle* tris, __global const TriangleShading* shading,
                             __global const Material* materials CLR_TEXTURE_ARGS, int tri, float b1, float b2,
                             float3 eye, float rc_roughness)
{
    /* wo once: surface_at needs only the sign of dot(n_g, -wo), which faces n_g to eye,
     * and shading_point_seen_from would normalise eye - p again (the same p:
     * pt_point_on). The Surface's hit distance (position.w) is not part of a PtVertex:
     * not computed. */
    float3 p = pt_point_on(tris, tri, b1, b2);
    float3 wo = normalize(eye - p);
    Surface s = surface_at(tris, shading, materials CLR_TEXTURE_PASS, tri, b1, b2, 0.0f, eye, -wo);
    PtVertex v = pt_vertex_of(s, shading_point_towards(s, wo), rc_roughness);
    v.b1 = b1;
    v.b2 = b2;
    return v;
}

/* Does the edge a -> b make b the reconnection vertex (file comment)? */
inline int pt_connectible(PtVertex a, PtVertex b, float min_distance)
{
    float3 d = b.sp.p - a.sp.p;
    return a.rough && b.rough && dot(d, d) >= min_distance * min_distance;
}

/* Geometry term at x_k of the edge from x: |cos(n_g(x_k), x - x_k)| / |x - x_k|^2,
 * as |n_g . d| / |d|^3 with one division (rsqrt(d2) / d2 was a square root and two
 * divisions in series, most of a shift's own time in perf). */
inline float pt_geometry(float3 x, PtVertex xk)
{
    float3 d = x - xk.sp.p;
    float d2 = fmax(dot(d, d), CLR_MIN_DIST2);
    return fabs(dot(xk.sp.ng, d)) / (d2 * sqrt(d2));
}

/* One BSDF bounce from v with the path's numbers of bounce i: the next vertex (false:
 * the sample failed or the ray left the scene), the direction, its pdf and f cos. */
inline bool pt_bounce(PT_SCENE_PARAMS, PtVertex v, uint seed, const float* pss, uint i, float rc_roughness,
                      PtVertex* next, float3* wi, float* pdf, float3* fcos, __global uint* errors)
{
    *wi = bsdf_sample(v.sp.m, v.sp.ns, v.sp.wo, pt_path_u3(seed, pss, i, PT_DIM_BSDF), pdf);
    /* directions below the geometric surface are failed samples: the BSDF strategy's
     * support is the geometric upper hemisphere, as NEE's (shift.h relies on it) */
    if (!(*pdf > 0.0f) || !(dot(*wi, v.sp.ng) > 0.0f))
        return false;
    *fcos = shading_bsdf_cos(v.sp, *wi);
    Hit hit;
    if (!bvh8_intersect(nodes, blocks, ray_offset(v.sp.p, v.sp.ng, v.sp.offset), *wi, INFINITY, &hit, errors))
        return false;
    Surface s = surface_at(tris, shading, materials CLR_TEXTURE_PASS, hit.triangle, hit.b1, hit.b2, hit.t, v.sp.p, *wi);
    *next = pt_vertex(s, v.sp.p, rc_roughness);
    next->b1 = hit.b1;
    next->b2 = hit.b2;
    return true;
}

/* NEE at v with the path's numbers of bounce i: Le / p_light (solid angle; I / (d^2
 * pmf) for a punctual light), f cos at v, the direction, the light's solid-angle pdf
 * (pmf when punctual) and whether it is punctual. false when the light point
 * contributes nothing or is occluded. */
inline bool pt_nee(PT_SCENE_PARAMS, PtVertex v, uint seed, const float* pss, uint i, uint light_count,
                   float3* le_over_pdf, float3* fcos, float3* wi, float* light_pdf, int* delta, __global uint* errors)
{
    LightPoint lp = light_sample(lights, alias, light_count, pt_path_u3(seed, pss, i, PT_DIM_LIGHT));
    if (lp.light < 0 || !(lp.pdf > 0.0f))
        return false;
    float3 d = lp.position - v.sp.p;
    float d2 = fmax(dot(d, d), CLR_MIN_DIST2);
    *wi = d * rsqrt(d2);
    if (!(dot(*wi, v.sp.ng) > 0.0f))
        return false;
    float3 le = light_emission_towards(lights, lp, v.sp.p);
    *delta = lp.delta;
    *light_pdf = light_pdf_solid_angle(lights, lp, v.sp.p);
    if (!(*light_pdf > 0.0f) || !(clr_max3(le) > 0.0f))
        return false;
    *le_over_pdf = lp.delta ? le / (d2 * lp.pdf) : le / *light_pdf;
    *fcos = shading_bsdf_cos(v.sp, *wi);
    if (!(clr_max3(*fcos) > 0.0f))
        return false;
    return bvh8_visible(nodes, blocks, v.sp.p, v.sp.ng, v.sp.offset, lp.position, lp.normal, lp.offset, lp.slope,
                        errors);
}

/* Balance heuristic of two techniques with pdfs a (this one) and b, same measure. */
inline float pt_balance(float a, float b) { return (a + b) > 0.0f ? a / (a + b) : 0.0f; }

/* Solid-angle pdf at x of light sampling the emitter point on triangle `tri` (the
 * light of a BSDF hit); 0 when the triangle is not a light. area_pdf gets pmf / area. */
inline float pt_hit_light_pdf(__global const TriangleShading* shading, __global const Light* lights,
                              __global const AliasEntry* alias, PtVertex hitv, float3 x, float* area_pdf)
{
    *area_pdf = 0.0f;
    int light = shading[hitv.triangle].light;
    if (light < 0)
        return 0.0f;
    float2 uv = triangle_unwarp(hitv.b1, hitv.b2);
    LightPoint lp = light_at(lights, alias, light, uv.x, uv.y);
    *area_pdf = lp.pdf;
    return light_pdf_solid_angle(lights, lp, x);
}

/* The reconnection record of a candidate of length n (nee: NEE at x_(n-1)) whose walk
 * found x_k (k = 0: none). Written into the candidate's reservoir fields. */
typedef struct {
    uint k;
    int triangle;
    float b1, b2;
    float pdf_prev, geo; /* at x_(k-1) towards x_k, and x_k's geometry term */
    float3 wi;           /* x_k's sampled direction (k < n) */
    float pdf_rc;        /* its pdf */
    float3 suffix;       /* prod of f cos / p_bsdf at the vertices after x_k walked so far */
} PtRc;

/* Write candidate c of the walk: its flags, the reconnection record rc with x_k's
 * sampled direction wi, the radiance `after` x_k, the light pdf (PathReservoir's
 * light_pdf), its integrand F and target p-hat = luminance(F). */
inline void pt_candidate(PathReservoir* c, uint flags, PtRc rc, float3 wi, float3 after, float light_pdf, float3 F)
{
    c->flags = flags;
    c->rc_triangle = rc.triangle;
    c->rc_b1 = rc.b1;
    c->rc_b2 = rc.b2;
    pt_store3(c->rc_wi, wi);
    pt_store3(c->rc_radiance, after);
    c->light_pdf = light_pdf;
    c->pdf_prev = rc.pdf_prev;
    c->geo = rc.geo;
    c->pdf_rc = rc.pdf_rc;
    pt_store3(c->integrand, F);
    c->target = clr_luminance(F);
}

/* Does a candidate of length n (nee: ending with NEE) belong to the sub-space `want`
 * (0: every candidate; else pt_length | CLR_PT_NEE of the one wanted)? */
inline bool pt_wanted(uint want, uint n, int nee)
{
    return want == 0u || (pt_length(want) == n && ((want & (uint)CLR_PT_NEE) != 0u) == (nee != 0));
}

/* The walk of pixel q's path from its primary hit x1 with the numbers (seed, pss):
 * every candidate of length in [min_depth, max_depth] that is in `want` (pt_wanted)
 * streamed into a reservoir (file comment), finalised (W, confidence 1). With one
 * wanted sub-space the walk stops after it and the reservoir holds that one candidate
 * (if it exists), and *path_pdf gets its sampling pdf in path space: the product of
 * the BSDF pdfs (solid angle) of its bounces, times the light's solid-angle pdf for
 * NEE (only the negative control CLR_PT_TEST_MUT_NO_JACOBIAN of mutation.h reads it). */
inline PathReservoir pt_walk(PT_SCENE_PARAMS, PtVertex x1, uint seed, const float* pss,
                             __global const FrameParams* params,
                             __global const PtParams* pt_params, uint want, Rng* coin, float* path_pdf,
                             __global uint* errors)
{
    PathReservoir r = pt_reservoir_empty();
    r.confidence = 1.0f;
    uint max_depth = min(pt_params->max_depth, (uint)CLR_PT_MAX_DEPTH), min_depth = pt_params->min_depth;
    float rc_rough = pt_params->rc_roughness, rc_dist = pt_params->rc_min_distance;
    PathReservoir cand = pt_reservoir_empty();
    cand.seed = seed;
    cand.pss[0] = pss[0];
    cand.pss[1] = pss[1];
    cand.confidence = 1.0f;
    float ppdf = 1.0f; /* product of the BSDF pdfs of the bounces so far */
    *path_pdf = 0.0f;
    if (want != 0u)
        max_depth = min(max_depth, pt_length(want));
    PtRc rc;
    rc.k = 0u;
    rc.triangle = -1;
    rc.b1 = rc.b2 = rc.pdf_prev = rc.geo = rc.pdf_rc = 0.0f;
    rc.wi = (float3)(0.0f);
    rc.suffix = (float3)(1.0f);
    PtVertex v = x1;
    float3 beta = (float3)(1.0f);
    if (!x1.sp.valid)
        return r;
    for (uint i = 1u; i + 1u <= max_depth; ++i) {
        uint n = i + 1u; /* both candidates of this iteration have length n */
        /* NEE at x_i: a candidate of length n ending at a light point */
        if (n >= min_depth && params->light_count > 0u && pt_wanted(want, n, 1)) {
            float3 lop, fcos, wl;
            float lpdf;
            int delta;
            if (pt_nee(PT_SCENE, v, seed, pss, i, params->light_count, &lop, &fcos, &wl, &lpdf, &delta, errors)) {
                float w = delta ? 1.0f : pt_balance(lpdf, shading_bsdf_pdf(v.sp, wl));
                if (pt_params->test_flags & CLR_PT_TEST_NO_NEE_MIS)
                    w = 1.0f;
                float3 F = beta * fcos * lop * w;
                /* radiance after x_k with x_k's MIS weight divided out where x_k is x_i */
                float3 after = rc.k == i ? lop : rc.suffix * fcos * lop * w;
                pt_candidate(&cand, pt_flags(n, rc.k, 1, delta), rc, rc.k == i ? wl : rc.wi, after, lpdf, F);
                if (pt_stream(&r, cand.target, cand, rng_next(coin)) && want != 0u)
                    *path_pdf = ppdf * lpdf;
            }
        }
        /* a walk restricted to NEE at length n is done: the bounce below could only
         * give the emitter hit of length n (not wanted) and longer paths (beyond
         * max_depth = n), so its ray would be traced for nothing */
        if (want != 0u && (want & (uint)CLR_PT_NEE) && n == pt_length(want))
            break;
        /* BSDF sample at x_i */
        PtVertex nv;
        float3 wi, fcos;
        float pdf;
        if (!pt_bounce(PT_SCENE, v, seed, pss, i, rc_rough, &nv, &wi, &pdf, &fcos, errors))
            break;
        ppdf *= pdf;
        float3 scatter = fcos / pdf;
        if (rc.k == i) { /* x_i is the reconnection vertex: its sampled direction */
            rc.wi = wi;
            rc.pdf_rc = pdf;
        } else if (rc.k != 0u) {
            rc.suffix *= scatter;
        }
        beta *= scatter;
        if (rc.k == 0u && pt_connectible(v, nv, rc_dist)) {
            rc.k = n;
            rc.triangle = nv.triangle;
            rc.b1 = nv.b1;
            rc.b2 = nv.b2;
            rc.pdf_prev = pdf;
            rc.geo = pt_geometry(v.sp.p, nv);
        }
        /* the emitter hit at x_n: a candidate of length n */
        if (n >= min_depth && clr_max3(nv.le) > 0.0f && pt_wanted(want, n, 0)) {
            float apdf;
            float lpdf = pt_hit_light_pdf(shading, lights, alias, nv, v.sp.p, &apdf);
            float w = pt_balance(pdf, params->light_count > 0u ? lpdf : 0.0f);
            if (pt_params->test_flags & CLR_PT_TEST_NO_NEE_MIS)
                w = 1.0f;
            float3 F = beta * nv.le * w;
            /* after x_k: Le itself (k = n or k = n - 1, MIS weight divided out), else the suffix */
            float3 after = (rc.k + 1u >= n) ? nv.le : rc.suffix * nv.le * w;
            /* light pdf: k = n: the area pdf, re-projected at each new x_(k-1) */
            pt_candidate(&cand, pt_flags(n, rc.k, 0, 0), rc, rc.wi, after, rc.k == n ? apdf : lpdf, F);
            if (pt_stream(&r, cand.target, cand, rng_next(coin)) && want != 0u)
                *path_pdf = ppdf;
        }
        v = nv;
    }
    pt_finalize(&r);
    r.confidence = 1.0f;
    return r;
}

/* Sample pixel q's path from its primary hit x1 with the replay key `seed` (pt_walk
 * over every candidate). Le at x_1 itself is not a candidate: the shade pass adds it. */
inline PathReservoir pt_sample_path(PT_SCENE_PARAMS, PtVertex x1, uint seed, __global const FrameParams* params,
                                    __global const PtParams* pt_params, Rng* coin, __global uint* errors)
{
    float pss[2], unused;
    pt_pss_of_seed(seed, pss);
    return pt_walk(PT_SCENE, x1, seed, pss, params, pt_params, 0u, coin, &unused, errors);
}

#endif
