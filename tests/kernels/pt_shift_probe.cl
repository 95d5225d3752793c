/* Probes of the ReSTIR PT hybrid shift (kernels/restir/pt/shift.h) for
 * tests/test_restir_pt_shift.py. */
#include "clr_layout.h"
#include "common/math.h"
#include "restir/pt/shift.h"

/* Shift pixel c's reservoir to pixel q = c + (dx, dy) and the result back to c.
 * out[c]: (ok there, ok back, J there, J back), f0 / f1 / f2: the integrand at c, at q,
 * back at c; kn: (k, n) of the sample. */
__kernel void pt_shift_roundtrip(PT_SCENE_PARAMS, __global const Surface* surfaces,
                                 __global const PathReservoir* reservoirs, __global float4* out,
                                 __global float4* f0, __global float4* f1, __global float4* f2, __global int2* kn,
                                 int dx, int dy, __global const PtParams* pt_params, __global uint* errors,
                                 __global const FrameParams* params)
{
    uint c = get_global_id(0);
    uint w = params->width, h = params->height;
    if (c >= w * h)
        return;
    int x = (int)(c % w) + dx, y = (int)(c / w) + dy;
    out[c] = (float4)(0.0f);
    PathReservoir r = reservoirs[c];
    f0[c] = (float4)(pt_load3(r.integrand), 0.0f);
    f1[c] = f2[c] = (float4)(0.0f);
    kn[c] = (int2)((int)pt_rc_index(r.flags), (int)pt_length(r.flags));
    if (x < 0 || y < 0 || x >= (int)w || y >= (int)h || !pt_has_sample(r))
        return;
    uint q = (uint)y * w + (uint)x;
    float3 eye = params->cam_origin.xyz;
    PtVertex yq = pt_vertex(surfaces[q], eye, pt_params->rc_roughness);
    PtVertex xc = pt_vertex(surfaces[c], eye, pt_params->rc_roughness);
    PtShift s = pt_shift(PT_SCENE, &r, &yq, params, pt_params, errors);
    if (!s.ok)
        return;
    f1[c] = (float4)(s.F, 0.0f);
    PathReservoir moved = s.rec;
    moved.ucw = r.ucw; /* any W > 0: the shift only needs to know the sample is there */
    PtShift b = pt_shift(PT_SCENE, &moved, &xc, params, pt_params, errors);
    out[c] = (float4)(1.0f, (float)b.ok, s.jacobian, b.jacobian);
    f2[c] = (float4)(b.F, 0.0f);
}

/* The reconnection edge in isolation, Lambert at both ends: x_(k-1) = xa (normal na)
 * cosine-samples a direction with u, which meets the plane (pp, np) at x_k; the shifted
 * path's y_(k-1) = ya (normal nb) sees x_k in direction w, whose cosine-sampling
 * numbers are u' (the inverse warp of bsdf_sample's Lambert branch). Writes u' and the
 * analytic |du'/du| = pt_edge_jacobian (restir/pt/shift.h) per u. */
__kernel void pt_edge_probe(__global const float2* u, __global float4* out, float4 xa, float4 na, float4 pp,
                            float4 np, float4 ya, float4 nb, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    BsdfParams m = bsdf_params(CLR_BSDF_LAMBERT, (float3)(0.5f), 0.0f, 1.0f);
    float3 wo = na.xyz; /* any direction above the surface: Lambert does not depend on it */
    float pdf_a;
    float3 wa = bsdf_sample(m, na.xyz, wo, (float3)(u[i], 0.0f), &pdf_a);
    float t = dot(pp.xyz - xa.xyz, np.xyz) / dot(wa, np.xyz);
    PtVertex xk;
    xk.sp.p = xa.xyz + t * wa;
    xk.sp.ng = np.xyz;
    float3 wb = normalize(xk.sp.p - ya.xyz);
    float pdf_b = bsdf_pdf(m, nb.xyz, nb.xyz, wb);
    float3 l = clr_to_local(wb, nb.xyz);
    float phi = atan2(l.y, l.x) * (1.0f / CLR_TWO_PI);
    float2 ub = (float2)(l.x * l.x + l.y * l.y, phi < 0.0f ? phi + 1.0f : phi);
    float J = pt_edge_jacobian(pdf_a, pt_geometry(xa.xyz, xk), pdf_b, pt_geometry(ya.xyz, xk));
    out[i] = (float4)(ub, J, t);
}
