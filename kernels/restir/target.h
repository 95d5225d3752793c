/* The direct-light integrand and the ReSTIR target at a shading point.
 *
 * Integrand (area measure on emitters, counting measure for punctual lights):
 *   f(y) = f_r(wo, wi) |cos(n_s, wi)| * Le(y -> x) * G(x, y) * V(x, y),
 *   G = |cos(n_y, wi)| / d^2 for emissive triangles, 1 / d^2 for punctual lights.
 * Target p-hat(y) = luminance of f without V (so reuse needs no shadow rays). */
#ifndef CLR_TARGET_H
#define CLR_TARGET_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/bsdf.h"
#include "scene/lights.h"

typedef struct {
    float3 p;  /* world position */
    float3 ng; /* geometric normal, facing the viewer */
    float offset; /* distance off the surface that rays leaving p start at (surface_at, ray_offset) */
    float3 ns; /* shading normal, same hemisphere as ng */
    float3 wo; /* unit direction to the viewer */
    float3 t, b; /* tangent frame of ns (clr_basis), computed once per shading point */
    float3 lo;   /* wo in that frame: every BSDF evaluation at this point reuses it */
    BsdfParams m;
    float depth;
    int valid; /* 0 for a primary miss */
} ShadingPoint;

/* `eye` is the camera position of the frame the surface was rendered in: the
 * temporal input's target uses the previous frame's eye (docs/algorithm.md §2.3). */
inline ShadingPoint shading_point(__global const Surface* s, float3 eye)
{
    ShadingPoint sp;
    Surface g = *s;
    sp.valid = g.triangle >= 0;
    sp.p = g.position.xyz;
    sp.ng = g.geo_normal.xyz;
    sp.offset = g.geo_normal.w;
    sp.ns = g.shading_normal.xyz;
    sp.wo = sp.valid ? normalize(eye - sp.p) : (float3)(0.0f, 0.0f, 1.0f);
    /* the material's BSDF kind, metallic and roughness ride in the G-buffer's w lanes */
    sp.m = bsdf_params((uint)g.shading_normal.w, g.base_color.xyz, g.base_color.w, g.emission.w);
    sp.depth = g.depth;
    float3 t, b;
    clr_basis(sp.valid ? sp.ns : (float3)(0.0f, 0.0f, 1.0f), &t, &b);
    sp.t = t;
    sp.b = b;
    sp.lo = (float3)(dot(sp.wo, t), dot(sp.wo, b), dot(sp.wo, sp.ns));
    return sp;
}

/* wi in the shading point's tangent frame. */
inline float3 shading_local(ShadingPoint sp, float3 wi)
{
    return (float3)(dot(wi, sp.t), dot(wi, sp.b), dot(wi, sp.ns));
}

/* f_r(wo, wi) |cos(ns, wi)| at sp: bsdf_eval_cos with the frame and wo precomputed
 * (same value; the per-call basis and normalisations were most of the cost). */
inline float3 shading_bsdf_cos(ShadingPoint sp, float3 wi)
{
    float3 li = shading_local(sp, wi);
    if (!(sp.lo.z > 0.0f) || !(li.z > 0.0f))
        return (float3)(0.0f);
    return bsdf_eval_cos_local(sp.m, sp.lo, li);
}

/* bsdf_pdf at sp (solid angle), frame and wo precomputed. */
inline float shading_bsdf_pdf(ShadingPoint sp, float3 wi)
{
    float3 li = shading_local(sp, wi);
    if (!(sp.lo.z > 0.0f) || !(li.z > 0.0f))
        return 0.0f;
    return bsdf_pdf_local(sp.m, sp.lo, li);
}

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
