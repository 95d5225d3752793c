/* Small math helpers shared by every kernel: constants, luminance, orthonormal
 * bases, finiteness checks. No state, no buffers. */
#ifndef CLR_MATH_H
#define CLR_MATH_H

#include "clr_layout.h"
#include "common/builtins.h"

/* Pass kernels declare their fixed work-group size (the host launches with it). */
#define CLR_PASS_KERNEL __kernel __attribute__((reqd_work_group_size(CLR_LOCAL_SIZE, 1, 1)))

#define CLR_PI 3.14159265358979323846f
#define CLR_INV_PI 0.31830988618379067154f
#define CLR_TWO_PI 6.28318530717958647692f

/* Smallest squared distance and cosine*area used in pdf conversions: keeps
 * p_A * d^2 / cos away from 0 and from Inf for coincident points (docs/algorithm.md §5). */
#define CLR_MIN_DIST2 1e-12f
#define CLR_MIN_COS 1e-6f

/* sin(2 pi u), and cos(2 pi u) in *c: an angle given in turns (u uniform in [0, 1) for
 * every sampled azimuth). sinpi / cospi reduce the argument exactly, in turns; sin and
 * cos of CLR_TWO_PI * u round the product first (up to 4e-7 absolute error near u = 1)
 * and then run the general argument reduction, which in PoCL's library is a call
 * (__pocl_argReductionS: 3.5 % of a ReSTIR PT frame's samples under perf, at 512^2). */
inline float clr_sincos_turn(float u, float* c)
{
    *c = cospi(2.0f * u);
    return sinpi(2.0f * u);
}

inline float clr_luminance(float3 c) { return 0.2126f * c.x + 0.7152f * c.y + 0.0722f * c.z; }

inline bool clr_finite(float x) { return !(isnan(x) || isinf(x)); }
inline bool clr_finite3(float3 v) { return clr_finite(v.x) && clr_finite(v.y) && clr_finite(v.z); }

/* A pixel's radiance estimate as written: a non-finite one is counted in
 * CLR_ERR_NAN_RADIANCE and replaced by 0 (one bad sample must not poison an image or
 * an accumulator; the count makes it visible). */
inline float3 clr_radiance_checked(float3 L, __global uint* errors)
{
    if (clr_finite3(L))
        return L;
    atomic_inc(&errors[CLR_ERR_NAN_RADIANCE]);
    return (float3)(0.0f);
}

inline float clr_max3(float3 v) { return fmax(v.x, fmax(v.y, v.z)); }

/* Branchless orthonormal basis (Duff et al. 2017): t, b, n right-handed. */
inline void clr_basis(float3 n, float3* t, float3* b)
{
    float s = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (s + n.z);
    float c = n.x * n.y * a;
    *t = (float3)(1.0f + s * n.x * n.x * a, s * c, -s * n.x);
    *b = (float3)(c, s + n.y * n.y * a, -n.y);
}

inline float3 clr_to_world(float3 v, float3 n)
{
    float3 t, b;
    clr_basis(n, &t, &b);
    return v.x * t + v.y * b + v.z * n;
}

inline float3 clr_to_local(float3 v, float3 n)
{
    float3 t, b;
    clr_basis(n, &t, &b);
    return (float3)(dot(v, t), dot(v, b), dot(v, n));
}

#endif
