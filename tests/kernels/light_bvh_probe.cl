/* Test kernels for kernels/scene/light_bvh.h: the BVH light sampler at host-supplied
 * shading points (x, n). */
#include "scene/light_bvh.h"

/* One sample per item at (x[i], n[i]) from uniforms u[i].xyz: out = (light, pdf,
 * light_bvh_pdf of the returned point, pmf light_bvh_pmf of its light). */
__kernel void test_bvh_sample(__global const LightBvhNode* tree, __global const Light* lights,
                              __global const AliasEntry* alias, uint count, __global const float4* x,
                              __global const float4* n, __global const float4* u, __global float4* out)
{
    size_t i = get_global_id(0);
    float3 xi = x[i].xyz, ni = n[i].xyz;
    LightPoint lp = light_bvh_sample(tree, lights, alias, count, xi, ni, u[i].xyz);
    out[i] = (float4)((float)lp.light, lp.pdf, light_bvh_pdf(tree, lights, alias, count, lp, xi, ni),
                      light_bvh_pmf(tree, alias, count, lp.light, xi, ni));
}

/* pmf of every light (item = light) at one shading point x = xn[0], n = xn[1]. */
__kernel void test_bvh_pmf(__global const LightBvhNode* tree, __global const AliasEntry* alias, uint count,
                           __global const float4* xn, __global float* out)
{
    size_t i = get_global_id(0);
    out[i] = light_bvh_pmf(tree, alias, count, (int)i, xn[0].xyz, xn[1].xyz);
}

/* Importance of every node's four lanes at one shading point (the oracle's
 * light_bvh_importance). */
__kernel void test_bvh_importance(__global const LightBvhNode* tree, __global const float4* xn, __global float4* out)
{
    size_t i = get_global_id(0);
    out[i] = light_bvh_importance4(tree + i, xn[0].xyz, xn[1].xyz);
}
