/* The direct-light integrand and the ReSTIR target at a shading point.
 *
 * Integrand (area measure on emitters, counting measure for punctual lights):
 *   f(y) = f_r(wo, wi) |cos(n_s, wi)| * Le(y -> x) * G(x, y) * V(x, y),
 *   G = |cos(n_y, wi)| / d^2 for emissive triangles, 1 / d^2 for punctual lights.
 * Target p-hat(y) = luminance of f without V (so reuse needs no shadow rays).
 * Visibility-aware reuse (temporal_visibility / spatial_visibility, restir/di/gris.h)
 * uses p-hat_V(y) = p-hat(y) V(x, y) instead: target_visible, one shadow ray. */
#ifndef CLR_TARGET_H
#define CLR_TARGET_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/bvh8.h"
#include "scene/lights.h"
#include "scene/shading.h"

/* Unshadowed contribution f(y)/V in RGB of the light point lp at sp. Light from
 * below the geometric surface is 0 (shading normals must not leak light). */
inline float3 target_rgb(ShadingPoint sp, __global const Light* lights, LightPoint lp)
{
    /* Straight-line code with one mask at the end: work-items then run in lock-step
     * (PoCL vectorises across them; GPUs avoid divergence), measured ~1.5x faster
     * than early returns here. */
    float3 d = lp.position - sp.p;
    float d2 = fmax(dot(d, d), CLR_MIN_DIST2);
    float3 wi = d * rsqrt(d2);
    float3 le = light_emission_towards(lights, lp, sp.p);
    float g = (lp.delta ? 1.0f : fabs(dot(lp.normal, wi))) / d2;
    float3 li = shading_local(sp, wi);
    float3 f = bsdf_eval_cos_local(sp.m, sp.lo, li) * le * g;
    bool ok = sp.valid && lp.light >= 0 && dot(wi, sp.ng) > 0.0f && li.z > 0.0f && sp.lo.z > 0.0f;
    return (ok && clr_finite3(f)) ? f : (float3)(0.0f);
}

inline float target_of(ShadingPoint sp, __global const Light* lights, LightPoint lp)
{
    return clr_luminance(target_rgb(sp, lights, lp));
}

/* p-hat_V(y) = p-hat(y) V(x, y) from t = p-hat(y) at sp: one shadow ray, traced only
 * when t > 0 (V is 0 or 1, so an unlit point needs none). */
inline float target_visible(float t, ShadingPoint sp, LightPoint lp, __global const Bvh8Node* nodes,
                            __global const Triangle4* tris, __global uint* errors)
{
    return (t > 0.0f && bvh8_visible(nodes, tris, sp.p, sp.ng, sp.offset, lp.position, lp.normal, lp.offset,
                                     lp.slope, errors))
               ? t
               : 0.0f;
}

/* Solid-angle -> area conversion of a BSDF pdf towards light point lp:
 * p_A = p_omega * |cos theta_y| / d^2 (0 for punctual lights: a BSDF never hits them). */
inline float bsdf_pdf_area(ShadingPoint sp, LightPoint lp)
{
    if (lp.delta)
        return 0.0f;
    float3 d = lp.position - sp.p;
    float d2 = fmax(dot(d, d), CLR_MIN_DIST2);
    float3 wi = d * rsqrt(d2);
    return shading_bsdf_pdf(sp, wi) * fabs(dot(lp.normal, wi)) / d2;
}

#endif
