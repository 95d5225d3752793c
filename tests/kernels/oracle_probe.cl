/* Probe kernels for the shared device code that every estimator uses: the BSDF
 * (kernels/scene/bsdf.h: bsdf_params, bsdf_eval_cos, bsdf_pdf), the light records
 * (kernels/scene/lights.h: light_at, light_emission_towards, light_pdf_solid_angle)
 * and the integrand (kernels/restir/di/target.h: shading_point, target_rgb,
 * bsdf_pdf_area), plus gris_combine (kernels/restir/di/gris.h) on host-made inputs.
 * Each work item maps one host-given configuration; tests/oracles.py holds the
 * independent float64 formulas the host compares with. Kept small on purpose: only
 * the function-level API is called, so a change of the material model touches the
 * few lines that make a BsdfParams. */
#include "clr_layout.h"
#include "common/rng.h"
#include "restir/di/gris.h"

/* Per item: mat = (base_color.xyz, metallic), rough[i]; n, wo, wi unit (xyz).
 * out_f = (bsdf_eval_cos(wo, wi).xyz, bsdf_pdf(wo, wi));
 * out_r = (bsdf_eval_cos(wi, wo).xyz, bsdf_pdf(wi, wo)) (reciprocity). */
__kernel void probe_bsdf(__global const float4* mat, __global const float* rough, __global const float4* n,
                         __global const float4* wo, __global const float4* wi, __global float4* out_f,
                         __global float4* out_r)
{
    size_t i = get_global_id(0);
    /* the build's one BSDF kind (CLR_BSDF_KINDS has a single bit in these probes) */
    uint kind = (CLR_BSDF_KINDS & (1u << CLR_BSDF_METALLIC_ROUGHNESS)) ? CLR_BSDF_METALLIC_ROUGHNESS : CLR_BSDF_LAMBERT;
    BsdfParams m = bsdf_params(kind, mat[i].xyz, mat[i].w, rough[i]);
    float3 nn = n[i].xyz, o = wo[i].xyz, d = wi[i].xyz;
    out_f[i] = (float4)(bsdf_eval_cos(m, nn, o, d), bsdf_pdf(m, nn, o, d));
    out_r[i] = (float4)(bsdf_eval_cos(m, nn, d, o), bsdf_pdf(m, nn, d, o));
}

/* Per item: surface surf[i] seen from eye[i].xyz, light point light_at(sel[i]) with
 * sel = (light index, u, v, -). out_t = (target_rgb.xyz, lp.pdf);
 * out_p = (bsdf_pdf_area, light_pdf_solid_angle at the surface point, target_of, lp.delta);
 * out_y = (lp.position, -). */
__kernel void probe_target(__global const Light* lights, __global const AliasEntry* alias,
                           __global const Surface* surf, __global const float4* eye, __global const float4* sel,
                           __global float4* out_t, __global float4* out_p, __global float4* out_y)
{
    size_t i = get_global_id(0);
    ShadingPoint sp = shading_point(&surf[i], eye[i].xyz);
    LightPoint lp = light_at(lights, alias, (int)sel[i].x, sel[i].y, sel[i].z);
    out_t[i] = (float4)(target_rgb(sp, lights, lp), lp.pdf);
    out_p[i] = (float4)(bsdf_pdf_area(sp, lp), light_pdf_solid_angle(lights, lp, sp.p), target_of(sp, lights, lp),
                        (float)lp.delta);
    out_y[i] = (float4)(lp.position, 0.0f);
}

/* Item g combines the canonical reservoir res[g (k+1)] at surf[g (k+1)] with the
 * k inputs g (k+1) + 1 .. g (k+1) + k (surfaces seen from `eye`, confidence capped at
 * `cap`) by gris_combine with MIS mode `mode`. */
__kernel void probe_gris(__global const Light* lights, __global const AliasEntry* alias,
                         __global const Surface* surf, __global const Reservoir* res, uint k, float cap, uint mode,
                         float4 eye, uint light_count, uint seed, __global Reservoir* out, __global uint* errors)
{
    uint g = get_global_id(0);
    uint base = g * (k + 1u);
    uint idx[CLR_MAX_NEIGHBORS];
    for (uint j = 0; j < k; ++j)
        idx[j] = base + 1u + j;
    ShadingPoint sp0 = shading_point(&surf[base], eye.xyz);
    Reservoir r0 = reservoir_load(res, base, light_count, errors);
    Rng rng = rng_init(seed, g, 0u, CLR_PASS_TEST);
    out[g] = gris_combine(r0, sp0, surf, res, idx, idx, (int)k, eye.xyz, cap, mode, lights, alias, light_count, &rng,
                          errors);
}
