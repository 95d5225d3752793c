/* Path reference: a unidirectional path tracer with next-event estimation, no reuse.
 * The ground truth that path reuse (ReSTIR PT) is measured against.
 *
 * What it estimates. Per pixel, the sum over path lengths k = 1 .. D (D =
 * path->max_depth, Mitsuba's max_depth convention: k counts the segments of the
 * path x0 -> x1 -> ... -> xk from the eye x0, so k = 1 is an emitter seen directly,
 * k = 2 direct light, k = 3 one indirect bounce, ...) of the path integral
 *   I_k = \int_{M^k} Le(xk -> x_{k-1}) G(x_{k-1}, xk) V prod_{i=1}^{k-1} f_r(x_{i+1} -> xi -> x_{i-1}) G(xi, x_{i-1}) V
 *         d A(x1) ... d A(xk),
 * in the product area measure over the scene's surfaces (Veach 1997, eq. 8.7), with
 * x1 restricted to the pixel's footprint and weighted by the pixel filter: the box
 * filter draws each sample's camera ray through a uniform point of the pixel, so that
 * E[L_j] = \int_pixel sum_k I_k(px, py) dpx dpy, the box-filtered pixel integral
 * (scene/camera.h); the centre filter traces every sample through the pixel centre.
 * Punctual lights enter in the counting measure at xk (G = 1/d^2 there, no BSDF
 * strategy can find them). path->indirect_only drops k = 1 and k = 2 (the paper's
 * Fig. 1: indirect light only); path->hide_emitters drops k = 1 alone (Mitsuba's
 * hide_emitters). There is no environment: a ray that leaves the scene ends the path.
 *
 * How. Each vertex xn (n = 1 .. D-1) combines two strategies for the path of k = n + 1
 * segments that ends on an emitter: a light sample y (scene/lights.h, power-
 * proportional emitter, uniform point; area density p_l(y)) and the BSDF sample that
 * also continues the path (solid-angle density p_b(w), p_b,A(y) = p_b(w) |cos_y| / d^2
 * in area measure). MIS by the balance heuristic (Veach 1997, eq. 9.12), both weights
 * from the same two area densities of the same y, so that they sum to 1 on every
 * path either strategy can produce:
 *   w_l(y) = p_l(y) / (p_l(y) + p_b,A(y)),   w_b(y) = p_b,A(y) / (p_l(y) + p_b,A(y)).
 * With the throughput beta_n = prod_{i<n} f_r cos / p_b (the BSDF samples that led to
 * xn), the contributions are
 *   light: beta_n f(y) V / p_l(y) * w_l(y)   = beta_n f(y) V / (p_l(y) + p_b,A(y)),
 *   BSDF:  beta_n f(y) / p_b,A(y) * w_b(y)   = beta_n f(y) / (p_l(y) + p_b,A(y))   (y: the emitter hit),
 * with f(y) = f_r cos Le G the direct-light integrand of restir/di/target.h at xn:
 * exactly the DI reference (passes/reference.cl) at every vertex, so D = 2 is that
 * estimator in expectation. A punctual light has p_b,A = 0: weight 1. Emission at x1
 * (k = 1) has one strategy only: weight 1. The BSDF strategy cannot find an emissive
 * triangle that is not in the light table (none exist: clrestir/lights.py lists every
 * emissive triangle of positive area).
 *
 * Russian roulette (path->rr_depth > 0; off in reference runs): at vertex xn with
 * n >= rr_depth, before its NEE, the path survives with probability
 * q = min(max_c beta_n, 0.95) and beta_n /= q: E[1{u < q} / q] = 1, unbiased.
 *
 * Random numbers: sample j of launch params->frame draws from its own stream
 * rng_init_sub(seed, pixel, frame, CLR_PASS_PATH_REFERENCE, j), two draws per vertex
 * in a fixed order whatever the branch (the light sample's three uniforms, then the
 * BSDF's three and the roulette's one), so that a path is replayable from
 * (seed, pixel, frame, j) and its bounce n's numbers are dimensions 2n-1 and 2n. The
 * box filter's point in the pixel comes from CLR_PASS_PIXEL sub-stream 0, drawn in
 * sample order as passes/reference.cl draws it: both references see the same camera
 * rays for the same seed and launch.
 *
 * Accumulates the sum and the sum of squares of L_j over path->spp samples per
 * launch (for standard errors). Non-finite L_j are counted in CLR_ERR_NAN_RADIANCE and
 * replaced by 0. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "scene/camera.h"
#include "scene/surface.h"
#include "restir/di/target.h"

/* The surface at the closest hit of the ray (org, dir), or surface_miss(). */
inline Surface path_trace(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                          __global const Triangle* tris, __global const TriangleShading* shading,
                          __global const Material* materials CLR_TEXTURE_ARGS, float3 org, float3 dir, Hit* hit,
                          __global uint* errors)
{
    if (bvh8_intersect(nodes, blocks, org, dir, INFINITY, hit, errors))
        return surface_at(tris, shading, materials CLR_TEXTURE_PASS, hit->triangle, hit->b1, hit->b2, hit->t, org,
                          dir);
    return surface_miss();
}

CLR_PASS_KERNEL void path_reference(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                                    __global const Triangle* tris, __global const TriangleShading* shading,
                                    __global const Material* materials CLR_TEXTURE_ARGS,
                                    __global const Light* lights, __global const AliasEntry* alias,
                                    __global float4* sum, __global float4* sum_sq,
                                    __global const PathParams* path, __global uint* errors,
                                    __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    uint w = params->width, h = params->height;
    if (pixel >= w * h)
        return;
    bool box = params->pixel_filter == CLR_PIXEL_FILTER_BOX;
    uint depth = path->max_depth;
    bool no_mis = params->test_flags & CLR_TEST_PATH_NO_MIS;
    /* CLR_TEST_PATH_EXTRA_NEE (negative control): NEE at xD too, adding paths of D + 1 segments */
    uint last = depth + ((params->test_flags & CLR_TEST_PATH_EXTRA_NEE) ? 1u : 0u);
    /* the first path length counted: 3 with indirect_only, 2 with hide_emitters, else 1 */
    uint k_min = path->indirect_only ? 3u : (path->hide_emitters ? 2u : 1u);
    float3 org = params->cam_origin.xyz;
    float3 fwd = params->cam_forward.xyz;
    float3 acc = (float3)(0.0f), acc2 = (float3)(0.0f);
    Rng rng_pixel = rng_init(params->seed, pixel, params->frame, CLR_PASS_PIXEL);
    for (uint j = 0; j < path->spp; ++j) {
        Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_PATH_REFERENCE, j);
        float2 u = box ? rng_next2(&rng_pixel) : (float2)(0.5f);
        float3 dir = camera_ray(fwd, params->cam_right.xyz, params->cam_up.xyz, (float)(pixel % w) + u.x,
                                (float)(pixel / w) + u.y, w, h);
        Hit hit;
        Surface s = path_trace(nodes, blocks, tris, shading, materials CLR_TEXTURE_PASS, org, dir, &hit, errors);
        float3 L = (float3)(0.0f);
        float3 beta = (float3)(1.0f);
        if (s.triangle >= 0 && depth >= 1u && k_min <= 1u)
            L += s.emission.xyz; /* k = 1: the emitter seen directly (surface_at: 0 from a one-sided back) */
        float3 wo = -dir;
        /* xn = s, reached along -wo; NEE and the BSDF sample at xn make paths of n + 1 segments */
        for (uint n = 1u; n < last && s.triangle >= 0; ++n) {
            float3 ul = rng_next3(&rng);
            float4 ub = rng_next4(&rng);
            if (path->rr_depth > 0u && n >= path->rr_depth) {
                float q = fmin(clr_max3(beta), 0.95f);
                if (!(ub.w < q))
                    break;
                beta /= q;
            }
            ShadingPoint sp = shading_point_towards(s, wo);
            bool counted = n + 1u >= k_min;
            if (counted && params->light_count > 0u) {
                /* light strategy: beta f(y) V / (p_l + p_b,A) */
                LightPoint lp = light_sample(lights, alias, params->light_count, ul);
                float3 f = target_rgb(sp, lights, lp);
                float den = lp.pdf + (no_mis ? 0.0f : bsdf_pdf_area(sp, lp));
                if (clr_max3(f) > 0.0f && den > 0.0f &&
                    bvh8_visible(nodes, blocks, sp.p, sp.ng, sp.offset, lp.position, lp.normal, lp.offset, lp.slope,
                                 errors))
                    L += beta * f / den;
            }
            if (n >= depth)
                break; /* only the negative control gets here (NEE at xD) */
            /* BSDF strategy, which also continues the path */
            float pdf_w;
            float3 wi = bsdf_sample(sp.m, sp.ns, sp.wo, ub.xyz, &pdf_w);
            if (!(pdf_w > 0.0f) || !(dot(wi, sp.ng) > 0.0f))
                break; /* a failed sample, or below the geometric surface: reflection only */
            Surface next = path_trace(nodes, blocks, tris, shading, materials CLR_TEXTURE_PASS,
                                      ray_offset(sp.p, sp.ng, sp.offset), wi, &hit, errors);
            if (next.triangle < 0)
                break; /* left the scene: no environment light */
#if CLR_LIGHT_KINDS & 1
            int light = shading[hit.triangle].light;
            if (counted && light >= 0) {
                /* the emitter hit: beta f(y) / (p_l + p_b,A) (the hit itself is the visibility test) */
                float2 uv = triangle_unwarp(hit.b1, hit.b2);
                LightPoint lb = light_at(lights, alias, light, uv.x, uv.y);
                float3 fb = target_rgb(sp, lights, lb);
                float pb = bsdf_pdf_area(sp, lb);
                float denb = no_mis ? pb : lb.pdf + pb;
                if (denb > 0.0f)
                    L += beta * fb / denb;
            }
#endif
            beta *= shading_bsdf_cos(sp, wi) / pdf_w; /* f_r cos / p_b of the bounce at xn */
            if (!clr_finite3(beta)) {
                L = (float3)(NAN); /* an anomaly: counted below */
                break;
            }
            if (!(clr_max3(beta) > 0.0f))
                break;
            s = next;
            wo = -wi;
        }
        L = clr_radiance_checked(L, errors);
        acc += L;
        acc2 += L * L;
    }
    sum[pixel] += (float4)(acc, 0.0f);
    sum_sq[pixel] += (float4)(acc2, 0.0f);
}
