/* The reflection BSDFs. Each material has one kind, fixed by its own definition
 * (Material.bsdf, carried in Surface.shading_normal.w); the build compiles the kinds the
 * scene's materials use (CLR_BSDF_KINDS, a bit mask of 1 << CLR_BSDF_*), so leaving
 * code out never changes what a material is. With one kind compiled the per-material
 * dispatch (bsdf_is_lambert) is a constant and disappears.
 * Takes material parameters, a unit shading normal n and unit directions wo, wi
 * pointing away from the surface; produces f_r*cos, the solid-angle pdf of
 * bsdf_sample, and samples. Reflection only: wi or wo below the shading normal's
 * hemisphere gives 0.
 *
 * CLR_BSDF_LAMBERT:  f_r = base_color / pi  (metallic and roughness unused).
 * CLR_BSDF_METALLIC_ROUGHNESS, the glTF 2.0 core model
 * (h = normalize(wo + wi), F(c) = F0 + (1 - F0)(1 - c)^5 Schlick):
 *   F0     = mix(0.04, base_color, metallic)                              (glTF)
 *   f_spec = F(wo.h) D(h) G2(wo, wi) / (4 cos_o cos_i)
 *            D: GGX (Trowbridge-Reitz), G2: height-correlated Smith 1/(1+L(wo)+L(wi))
 *            (Mitsuba's principled uses the separable G1(wo) G1(wi), <= ours: ours
 *            is brighter, by ~2.5 % at roughness 0.7 near grazing)
 *   f_diff = (1 - metallic) base_color/pi (1 - F_d(cos_o)) (1 - F_d(cos_i)),
 *            F_d = Schlick with F0 = 0.04 (the dielectric layer's Fresnel)
 * At metallic 0, roughness 1 this is not Lambert: the transmittance factors darken
 * the diffuse part, most at grazing angles (the shipped Cornell box's walls render
 * 0.85x as bright as Lambert), and the F0 = 0.04 lobe adds a rough specular part.
 * Design choice (deviation from glTF's reference layering (1 - F(wo.h)) f_diff): that
 * layering is not energy bounded; it reflects up to ~1.9 of the incident energy at
 * grazing incidence (specular ~F(grazing) plus an almost untouched diffuse part).
 * Weighting the diffuse by the transmittance at both ends keeps the reflectance <= 1
 * and reciprocal (tests/scene/test_bsdf.py, white furnace).
 *
 * Lambert sampling: cosine-weighted, pdf cos_i / pi.
 * Metallic-roughness sampling: the specular lobe by the GGX distribution of visible
 * normals, spherical-cap form (Dupuy & Benyoub 2023), the diffuse lobe by cosine
 * sampling; the specular lobe is chosen with probability
 *   P_spec = lum(F(cos_o)) / (lum(F(cos_o)) + (1 - metallic) lum(base_color)(1 - F_d(cos_o))),
 * an estimate of the two lobes' albedos (1 if both are 0). bsdf_pdf is the mixture
 *   P_spec p_spec(wi) + (1 - P_spec) cos_i / pi, p_spec = G1(wo) D(h) / (4 cos_o),
 * per unit solid angle; reflected directions below the horizon are failures (pdf 0)
 * and carry the missing probability mass. */
#ifndef CLR_BSDF_H
#define CLR_BSDF_H

#include "common/math.h"

/* CLR_BSDF_KINDS: the host passes the mask of the kinds the scene uses; the default
 * (a kernel built outside the pipeline) is Lambert only. */
#ifndef CLR_BSDF_KINDS
#define CLR_BSDF_KINDS (1 << CLR_BSDF_LAMBERT)
#endif
#if CLR_BSDF_KINDS <= 0 || (CLR_BSDF_KINDS & ~((1 << CLR_BSDF_LAMBERT) | (1 << CLR_BSDF_METALLIC_ROUGHNESS)))
#error "CLR_BSDF_KINDS must be a non-empty mask of 1 << CLR_BSDF_* bits"
#endif
#define CLR_BSDF_HAS(kind) ((CLR_BSDF_KINDS >> (kind)) & 1)

/* GGX alpha is clamped to >= 1e-3: below it alpha^2 < 1e-6 and the microfacet
 * normals of a sample lie within ~alpha of n, where 1 - cos(theta_h) ~ alpha^2/2
 * approaches float's resolution near 1 (6e-8): D and the sampled half vector lose all
 * precision and D ~ 1/(pi alpha^2) grows beyond the dynamic range the reservoir
 * weights are designed for. Glossier materials render as alpha = 1e-3. */
#define CLR_GGX_MIN_ALPHA 1e-3f
#define CLR_DIELECTRIC_F0 0.04f

typedef struct {
    float3 base_color; /* linear RGB albedo in [0,1] */
    float metallic;    /* 0 dielectric .. 1 metal (metallic-roughness only) */
    float alpha;       /* GGX alpha = max(roughness^2, CLR_GGX_MIN_ALPHA) (metallic-roughness only) */
    uint kind;         /* CLR_BSDF_*: the material's own BSDF */
} BsdfParams;

inline BsdfParams bsdf_params(uint kind, float3 base_color, float metallic, float roughness)
{
    BsdfParams m;
    m.base_color = clamp(base_color, 0.0f, 1.0f);
    m.metallic = clamp(metallic, 0.0f, 1.0f);
    float r = clamp(roughness, 0.0f, 1.0f);
    m.alpha = fmax(r * r, CLR_GGX_MIN_ALPHA);
    m.kind = kind;
    return m;
}

/* Whether m is Lambert: a per-material branch only when both kinds are compiled. */
inline bool bsdf_is_lambert(BsdfParams m)
{
#if !CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS)
    return true;
#elif !CLR_BSDF_HAS(CLR_BSDF_LAMBERT)
    return false;
#else
    return m.kind == CLR_BSDF_LAMBERT;
#endif
}

#if CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS)
inline float bsdf_schlick_weight(float c)
{
    float m = clamp(1.0f - c, 0.0f, 1.0f);
    float m2 = m * m;
    return m2 * m2 * m;
}

/* GGX normal distribution per unit solid angle of h (h.z > 0, local frame); written
 * with sin^2 = x^2 + y^2 to avoid the cancellation in 1 - cos^2 at small alpha. */
inline float bsdf_ggx_d(float3 h, float a2)
{
    float t = h.x * h.x + h.y * h.y + a2 * h.z * h.z;
    return a2 / (CLR_PI * t * t);
}

/* Smith Lambda for GGX (w.z > 0): (-1 + sqrt(1 + alpha^2 tan^2 theta)) / 2. */
inline float bsdf_ggx_lambda(float3 w, float a2)
{
    float t2 = (w.x * w.x + w.y * w.y) / (w.z * w.z);
    return 0.5f * (sqrt(1.0f + a2 * t2) - 1.0f);
}

/* Probability of choosing the specular lobe in bsdf_sample (see the file comment). */
inline float bsdf_spec_prob(BsdfParams m, float cos_o)
{
    float w = bsdf_schlick_weight(cos_o);
    float3 f0 = mix((float3)(CLR_DIELECTRIC_F0), m.base_color, m.metallic);
    float spec = clr_luminance(f0 + (1.0f - f0) * w);
    float fd = CLR_DIELECTRIC_F0 + (1.0f - CLR_DIELECTRIC_F0) * w;
    float diff = (1.0f - m.metallic) * clr_luminance(m.base_color) * (1.0f - fd);
    float sum = spec + diff;
    return sum > 0.0f ? spec / sum : 1.0f;
}
#endif

/* f_r * cos_i, local frame (z = shading normal); lo.z, li.z > 0. */
inline float3 bsdf_eval_cos_local(BsdfParams m, float3 lo, float3 li)
{
#if CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS)
    if (!bsdf_is_lambert(m)) {
        float a2 = m.alpha * m.alpha;
        float3 h = normalize(lo + li);
        float3 f0 = mix((float3)(CLR_DIELECTRIC_F0), m.base_color, m.metallic);
        float3 F = f0 + (1.0f - f0) * bsdf_schlick_weight(dot(lo, h));
        float g2 = 1.0f / (1.0f + bsdf_ggx_lambda(lo, a2) + bsdf_ggx_lambda(li, a2));
        /* f_spec cos_i = F D G2 / (4 cos_o): one cos_i cancels */
        float3 spec = F * (bsdf_ggx_d(h, a2) * g2 / (4.0f * lo.z));
        float td_o = 1.0f - (CLR_DIELECTRIC_F0 + (1.0f - CLR_DIELECTRIC_F0) * bsdf_schlick_weight(lo.z));
        float td_i = 1.0f - (CLR_DIELECTRIC_F0 + (1.0f - CLR_DIELECTRIC_F0) * bsdf_schlick_weight(li.z));
        float3 diff = m.base_color * ((1.0f - m.metallic) * CLR_INV_PI * td_o * td_i * li.z);
        return spec + diff;
    }
#endif
    return m.base_color * (CLR_INV_PI * li.z); /* Lambert */
}

/* pdf of bsdf_sample per unit solid angle, local frame; lo.z, li.z > 0. */
inline float bsdf_pdf_local(BsdfParams m, float3 lo, float3 li)
{
    float pdf_diff = li.z * CLR_INV_PI;
#if CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS)
    if (!bsdf_is_lambert(m)) {
        float a2 = m.alpha * m.alpha;
        float3 h = normalize(lo + li);
        float g1 = 1.0f / (1.0f + bsdf_ggx_lambda(lo, a2));
        /* visible-normal density G1(wo) max(0, wo.h) D(h) / cos_o, times the reflection
         * Jacobian dw_h/dw_i = 1 / (4 wo.h): the wo.h cancels */
        float pdf_spec = g1 * bsdf_ggx_d(h, a2) / (4.0f * lo.z);
        float ps = bsdf_spec_prob(m, lo.z);
        return ps * pdf_spec + (1.0f - ps) * pdf_diff; /* the lobe mixture */
    }
#endif
    return pdf_diff; /* Lambert: cosine sampling */
}

/* f_r(wo, wi) * max(0, cos(n, wi)); 0 when wo or wi is below the surface. */
inline float3 bsdf_eval_cos(BsdfParams m, float3 n, float3 wo, float3 wi)
{
    float3 lo = clr_to_local(wo, n), li = clr_to_local(wi, n);
    if (!(lo.z > 0.0f) || !(li.z > 0.0f))
        return (float3)(0.0f);
    return bsdf_eval_cos_local(m, normalize(lo), normalize(li));
}

/* Solid-angle pdf of bsdf_sample producing wi (0 below the surface). */
inline float bsdf_pdf(BsdfParams m, float3 n, float3 wo, float3 wi)
{
    float3 lo = clr_to_local(wo, n), li = clr_to_local(wi, n);
    if (!(lo.z > 0.0f) || !(li.z > 0.0f))
        return 0.0f;
    return bsdf_pdf_local(m, normalize(lo), normalize(li));
}

/* Sample wi (world space) with u in [0,1)^3: u.xy the direction, u.z the lobe.
 * *pdf = bsdf_pdf(m, n, wo, wi) (solid angle), or 0 for a failed sample (wo below the
 * surface, or a specular reflection below the horizon): then the result is 0. */
inline float3 bsdf_sample(BsdfParams m, float3 n, float3 wo, float3 u, float* pdf)
{
    *pdf = 0.0f;
    float3 lo = clr_to_local(wo, n);
    if (!(lo.z > 0.0f))
        return (float3)(0.0f);
    lo = normalize(lo);
    float3 li;
#if CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS)
    if (!bsdf_is_lambert(m) && u.z < bsdf_spec_prob(m, lo.z)) {
        /* visible normal by spherical caps: in the stretched (alpha = 1) configuration
         * the visible normals of wo are wo + a uniform point on the cap z > -wo.z of
         * the unit sphere; unstretch the result. */
        float3 ws = normalize((float3)(lo.x * m.alpha, lo.y * m.alpha, lo.z));
        float cp, sp = clr_sincos_turn(u.x, &cp); /* azimuth 2 pi u.x */
        float z = (1.0f - u.y) * (1.0f + ws.z) - ws.z;
        float st = sqrt(clamp(1.0f - z * z, 0.0f, 1.0f));
        float3 hs = (float3)(st * cp, st * sp, z) + ws;
        float3 h = (float3)(hs.x * m.alpha, hs.y * m.alpha, hs.z);
        float hl = length(h);
        if (!(hl > 0.0f))
            return (float3)(0.0f);
        h /= hl;
        li = 2.0f * dot(lo, h) * h - lo;
    } else
#endif
    {
        float r = sqrt(u.x), cp, sp = clr_sincos_turn(u.y, &cp); /* azimuth 2 pi u.y */
        li = (float3)(r * cp, r * sp, sqrt(fmax(0.0f, 1.0f - u.x)));
    }
    if (!(li.z > 0.0f))
        return (float3)(0.0f);
    /* The pdf is that of the returned world-space direction, computed exactly as
     * bsdf_pdf computes it: a candidate's source_pdf then equals bsdf_pdf for the same
     * direction in any later pass, bit for bit (MIS weights must see one value; the
     * local/world round trip alone differs by ~1e-4 relative at alpha ~ 1e-3). */
    float3 wi = clr_to_world(normalize(li), n);
    *pdf = bsdf_pdf(m, n, wo, wi);
    return wi;
}

#endif
