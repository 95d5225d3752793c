/* A shading point: what the G-buffer (a Surface record) says about a primary hit,
 * seen from one eye, with its BSDF parameters and tangent frame made once, and the
 * BSDF evaluated there (f_r cos and its solid-angle pdf). Shared by every integrator;
 * the direct-light target of ReSTIR DI is in restir/di/target.h. */
#ifndef CLR_SHADING_H
#define CLR_SHADING_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/bsdf.h"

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

/* `wo`: the unit direction to the viewer (any eye, or the previous vertex of a path:
 * passes/path/reference.cl); shading_point below is this with wo towards `eye`. */
inline ShadingPoint shading_point_towards(Surface g, float3 wo)
{
    ShadingPoint sp;
    sp.valid = g.triangle >= 0;
    sp.p = g.position.xyz;
    sp.ng = g.geo_normal.xyz;
    sp.offset = g.geo_normal.w;
    sp.ns = g.shading_normal.xyz;
    sp.wo = sp.valid ? wo : (float3)(0.0f, 0.0f, 1.0f);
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

/* `eye` is the camera position of the frame the surface was rendered in: the
 * temporal input's target uses the previous frame's eye (docs/algorithm.md §2.3). */
inline ShadingPoint shading_point_seen_from(Surface g, float3 eye)
{
    return shading_point_towards(g, g.triangle >= 0 ? normalize(eye - g.position.xyz) : (float3)(0.0f, 0.0f, 1.0f));
}

/* The same for a G-buffer entry in global memory. */
inline ShadingPoint shading_point(__global const Surface* s, float3 eye)
{
    return shading_point_seen_from(*s, eye);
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

#endif
