/* Light sampling: pick an emitter from the power-proportional alias table built by
 * clrestir/lights.py, then a uniform point on it (square-root warp). Takes the Light
 * and AliasEntry buffers; produces LightPoint (position, normal, emission, pdf and
 * the reservoir coordinates (light, u, v)).
 *
 * Required define: CLR_LIGHT_KINDS, a bit mask of the light kinds the scene holds
 * (1 triangles, 2 points, 4 spots; clrestir.lights.light_kinds_mask). Code for
 * absent kinds is compiled out; a light of an absent kind reads as pdf 0.
 *
 * Warp convention (reservoir (u, v) <-> Hit barycentrics (b1, b2) of v1, v2):
 *     s = sqrt(u);  b0 = 1 - s;  b1 = v * s;  b2 = (1 - v) * s
 *     p = b0 p0 + b1 p1 + b2 p2
 * It maps the unit square onto the triangle with constant Jacobian |dp/d(u,v)| = A
 * (the area), so a density per unit (u, v) is the area density times A. Inverse:
 *     u = (b1 + b2)^2,  v = b1 / (b1 + b2)   (v = 0 at the vertex p0, where u = 0). */
#ifndef CLR_LIGHTS_H
#define CLR_LIGHTS_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/ray.h"
#include "scene/triangle.h"

#ifndef CLR_LIGHT_KINDS
#error "CLR_LIGHT_KINDS must be defined (bit mask: 1 triangles, 2 points, 4 spots; see clrestir.lights.light_kinds_mask)"
#endif

/* CLR_LIGHT_KIND_TRIANGLES / _POINTS / _SPOTS, the bits of CLR_LIGHT_KINDS, come from
 * clr_layout.h (clrestir/layout.py), the same table clrestir.lights reads. */

/* Largest float below 1: keeps (u, v) in [0, 1). */
#define CLR_ONE_MINUS_EPS 0x1.fffffep-1f

typedef struct {
    float3 position; /* point on the emitter (triangle) or the light's position (punctual), world space */
    float3 normal;   /* unit geometric emitter normal normalize(cross(p1-p0, p2-p0)); 0 for punctual */
    float3 emission; /* radiance W/(m^2 sr) (triangle) or intensity W/sr (punctual), before facing/cone */
    float pdf;       /* triangles: pmf/area (area measure, 1/m^2); punctual: pmf (counting measure); 0 = invalid.
                      * light_at and light_sample: the power pmf; light_bvh_sample: the BVH's at its
                      * shading point (light_sampler_pdf gives the chosen sampler's for any point) */
    int light;       /* index into the Light buffer; -1 when invalid */
    float u;         /* reservoir coordinate in [0,1): square-root warp (triangles; carried unused for punctual) */
    float v;         /* second reservoir coordinate in [0,1) */
    int delta;       /* 1 for punctual lights (no area: a delta distribution in position) */
    uint kind;       /* Light.kind, carried so that facing tests need not re-read the Light */
    uint flags;      /* Light.flags (CLR_LIGHT_DOUBLE_SIDED) */
    float offset;    /* triangles: distance off the emitter's plane a shadow ray's end keeps (bvh_visible_segment) */
    float slope;     /* triangles: that distance's growth per unit of segment length (bvh_margin_slope) */
} LightPoint;

inline LightPoint light_point_invalid(void)
{
    LightPoint lp;
    lp.position = (float3)(0.0f);
    lp.normal = (float3)(0.0f);
    lp.emission = (float3)(0.0f);
    lp.pdf = 0.0f;
    lp.light = -1;
    lp.u = 0.0f;
    lp.v = 0.0f;
    lp.delta = 0;
    lp.kind = CLR_LIGHT_TRIANGLE;
    lp.flags = 0u;
    lp.offset = 0.0f;
    lp.slope = 0.0f;
    return lp;
}

/* Point at reservoir coordinates (u, v) on triangle (p0, p1, p2): square-root warp,
 * uniform in area when (u, v) is uniform on the unit square (convention above). */
inline float3 triangle_warp(float3 p0, float3 p1, float3 p2, float u, float v)
{
    float s = sqrt(u);
    float b1 = v * s;
    float b2 = s - b1; /* (1 - v) * s */
    return p0 + b1 * (p1 - p0) + b2 * (p2 - p0);
}

/* Exact inverse of triangle_warp for barycentrics (b1, b2) of v1, v2 (as in Hit):
 * returns (u, v) in [0, 1)^2. Clamped so that rounding never yields 1 or below 0. */
inline float2 triangle_unwarp(float b1, float b2)
{
    b1 = fmax(b1, 0.0f);
    b2 = fmax(b2, 0.0f);
    float s = b1 + b2;
    float u = fmin(s * s, CLR_ONE_MINUS_EPS);
    float v = s > 0.0f ? fmin(b1 / s, CLR_ONE_MINUS_EPS) : 0.0f;
    return (float2)(u, v);
}

/* Light point of emitter `light` at reservoir coordinates (u, v), with the pdf that
 * light_sample would report for it (triangles: area measure; punctual: counting).
 * Always inlined, as light_sample: left out of line (PoCL's LLVM did so in
 * initial_candidates, 7 % of the frame in the two calls), every LightPoint goes
 * through memory and its shadow-ray offset and slope are computed even for the
 * candidates that never trace a ray (inlined: initial candidates 1.08x faster). */
CLR_ALWAYS_INLINE inline LightPoint light_at(__global const Light* lights, __global const AliasEntry* alias, int light,
                                             float u, float v)
{
    LightPoint lp = light_point_invalid();
    if (light < 0)
        return lp;
    Light L = lights[light];
    float pmf = alias[light].pmf;
    lp.light = light;
    lp.u = u;
    lp.v = v;
    lp.emission = L.emission.xyz;
    lp.kind = L.kind;
    lp.flags = L.flags;
#if (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_TRIANGLES)
    if (L.kind == CLR_LIGHT_TRIANGLE) {
        float3 p0 = L.p0.xyz, p1 = L.p1.xyz, p2 = L.p2.xyz;
        /* Zero-area emitters get no power on the host and are never picked; if one is
         * addressed anyway, report pdf 0. The unit normal is stored in the w lanes. */
        if (!(L.area > 0.0f))
            return light_point_invalid();
        lp.position = triangle_warp(p0, p1, p2, u, v);
        lp.normal = (float3)(L.p0.w, L.p1.w, L.p2.w);
        /* Error bound of triangle_warp's p0 + b1 (p1 - p0) + b2 (p2 - p0), per
         * coordinate: any (b1, b2) give a point of the plane, so only the rounding
         * counts: of p1 - p0, of the product and of the two sums, <= gamma(4)
         * (|p0| + |b1 e1| + |b2 e2|); gamma(5) for the bound's own rounding (pbrt-v4
         * style). Plus the traversal margin of the emitter (bvh_margin_slope; the
         * segment's length is added in bvh_visible_segment). */
        {
            float s = sqrt(u), b1 = v * s, b2 = s - b1;
            float3 e1 = p1 - p0, e2 = p2 - p0;
            float3 err = CLR_GAMMA(5) * (fabs(p0) + fabs(b1 * e1) + fabs(b2 * e2));
            float d2 = bvh_longest_edge2(e1, e2);
            lp.slope = bvh_margin_slope(d2, 2.0f * L.area);
            lp.offset = dot(fabs(lp.normal), err) + lp.slope * sqrt(d2);
        }
        lp.pdf = pmf / L.area; /* pmf of the triangle times the uniform area density 1/A */
        lp.delta = 0;
        return lp;
    }
#endif
#if (CLR_LIGHT_KINDS & (CLR_LIGHT_KIND_POINTS | CLR_LIGHT_KIND_SPOTS))
    if (0
#if (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_POINTS)
        || L.kind == CLR_LIGHT_POINT
#endif
#if (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_SPOTS)
        || L.kind == CLR_LIGHT_SPOT
#endif
    ) {
        lp.position = L.p0.xyz;
        lp.normal = (float3)(0.0f);
        lp.pdf = pmf; /* counting measure: one position per punctual light */
        lp.delta = 1;
        return lp;
    }
#endif
    return light_point_invalid(); /* a kind this program was not built for */
}

/* Sample a light point. u.x picks the alias column; u.y decides between the column
 * and its alias and is then rescaled to a fresh uniform (conditionally on the branch
 * it is uniform on [0, thr) or [thr, 1)), so that the coin keeps full precision even
 * with millions of lights (fract(u.x * count) would keep only 24 - log2(count) bits
 * and bias the pick). (u.y', u.z) are the warp coordinates of the point.
 * count: number of lights (entries of both tables); count = 0 gives pdf 0. */
CLR_ALWAYS_INLINE inline LightPoint light_sample(__global const Light* lights, __global const AliasEntry* alias,
                                                 uint count, float3 u)
{
    if (count == 0u)
        return light_point_invalid();
    uint col = min((uint)(u.x * (float)count), count - 1u);
    AliasEntry e = alias[col];
    uint pick;
    float uy;
    if (u.y < e.threshold) {
        pick = col;
        uy = u.y / e.threshold;
    } else {
        pick = e.alias;
        uy = (u.y - e.threshold) / (1.0f - e.threshold); /* threshold < 1 here since u.y < 1 */
    }
    uy = clamp(uy, 0.0f, CLR_ONE_MINUS_EPS);
    if (pick >= count)
        return light_point_invalid();
    return light_at(lights, alias, (int)pick, uy, u.z);
}

/* Radiance (triangle) or intensity (punctual) leaving light point lp towards x.
 * One-sided triangles emit along their geometric normal only (0 behind or edge-on)
 * unless CLR_LIGHT_DOUBLE_SIDED; spots fall off smoothly between cos(outer) and
 * cos(inner) as in KHR_lights_punctual: t = saturate((cos - cos_o)/(cos_i - cos_o)), t^2. */
inline float3 light_emission_towards(__global const Light* lights, LightPoint lp, float3 x)
{
    if (lp.light < 0 || !(lp.pdf > 0.0f))
        return (float3)(0.0f);
    float3 d = x - lp.position;
#if (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_TRIANGLES)
    if (lp.kind == CLR_LIGHT_TRIANGLE) {
        float c = dot(lp.normal, d);
        if ((lp.flags & CLR_LIGHT_DOUBLE_SIDED) ? c != 0.0f : c > 0.0f)
            return lp.emission;
        return (float3)(0.0f);
    }
#endif
#if (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_POINTS)
    if (lp.kind == CLR_LIGHT_POINT)
        return lp.emission;
#endif
#if (CLR_LIGHT_KINDS & CLR_LIGHT_KIND_SPOTS)
    if (lp.kind == CLR_LIGHT_SPOT) {
        Light L = lights[lp.light]; /* the cone lives in the record */
        float len = length(d);
        if (!(len > 0.0f))
            return (float3)(0.0f);
        float cd = dot(L.p1.xyz, d) / len;
        float cos_outer = L.p1.w, cos_inner = L.p2.w;
        /* KHR_lights_punctual: scale = 1 / max(0.001, cos_inner - cos_outer). */
        float scale = 1.0f / fmax(0.001f, cos_inner - cos_outer);
        float t = clamp((cd - cos_outer) * scale, 0.0f, 1.0f);
        return lp.emission * (t * t);
    }
#endif
    return (float3)(0.0f);
}

/* Solid-angle pdf at x of having sampled lp (triangles: p_A d^2 / |cos theta_light|,
 * with d^2 and |cos| clamped away from 0 as in docs/algorithm.md §5; 0 behind a one-sided
 * emitter, where it emits nothing). Punctual lights have no solid-angle density:
 * returns lp.pdf in the counting measure (the caller must treat lp.delta). */
inline float light_pdf_solid_angle(__global const Light* lights, LightPoint lp, float3 x)
{
    if (lp.light < 0 || !(lp.pdf > 0.0f))
        return 0.0f;
    if (lp.delta)
        return lp.pdf;
    float3 d = x - lp.position;
    float d2 = fmax(dot(d, d), CLR_MIN_DIST2);
    float c = dot(lp.normal, d) * rsqrt(d2);
    if (!(lights[lp.light].flags & CLR_LIGHT_DOUBLE_SIDED) && !(c > 0.0f))
        return 0.0f;
    return lp.pdf * d2 / fmax(fabs(c), CLR_MIN_COS);
}

#endif
