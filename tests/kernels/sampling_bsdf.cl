/* Test kernels for kernels/scene/bsdf.h: the host supplies uniforms and directions,
 * each work item maps one through the device function (Falcor-style device tests).
 * params: (base_color.xyz, metallic); roughness separately; kind: CLR_BSDF_* (read
 * only when the build compiles both kinds); n, wo: float4 (xyz). */
#include "scene/bsdf.h"

/* out_dir[i] = (wi.xyz, pdf returned by bsdf_sample); out_pdf[i] = bsdf_pdf(wi). */
__kernel void test_bsdf_sample(__global const float4* u, float4 params, float roughness, uint kind, float4 n, float4 wo,
                               __global float4* out_dir, __global float* out_pdf)
{
    size_t i = get_global_id(0);
    BsdfParams m = bsdf_params(kind, params.xyz, params.w, roughness);
    float pdf;
    float3 wi = bsdf_sample(m, n.xyz, wo.xyz, u[i].xyz, &pdf);
    out_dir[i] = (float4)(wi, pdf);
    out_pdf[i] = pdf > 0.0f ? bsdf_pdf(m, n.xyz, wo.xyz, wi) : 0.0f;
}

/* out_f[i] = (bsdf_eval_cos(wi).xyz, bsdf_pdf(wi)) for host-given directions. */
__kernel void test_bsdf_eval(__global const float4* wi, float4 params, float roughness, uint kind, float4 n, float4 wo,
                             __global float4* out_f)
{
    size_t i = get_global_id(0);
    BsdfParams m = bsdf_params(kind, params.xyz, params.w, roughness);
    float3 f = bsdf_eval_cos(m, n.xyz, wo.xyz, wi[i].xyz);
    out_f[i] = (float4)(f, bsdf_pdf(m, n.xyz, wo.xyz, wi[i].xyz));
}
