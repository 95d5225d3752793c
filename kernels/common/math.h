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
 * every sampled azimuth), reduced exactly in turns. sin and cos of CLR_TWO_PI * u
 * round the product first (up to 4e-7 absolute error near u = 1) and then run the
 * general argument reduction, which in PoCL's library is a call (__pocl_argReductionS:
 * 3.5 % of a ReSTIR PT frame's samples under perf, at 512^2); the sinpi / cospi builtins
 * reduce exactly but are calls in the pip wheel's PoCL 3.0 (_cl_sinpi, _cl_cospi: 4 % of
 * a PT frame there). So, inline, with the same bits on every platform: x = 2u in
 * half-turns, j = rint(2x) quarter-turns, r = x - j/2 in [-1/4, 1/4] (exact: x and j/2
 * are multiples of ulp(x) when that is <= 1/2, and r = 0 otherwise), sin(pi r) and
 * cos(pi r) by their Taylor polynomials through r^9 and r^10 (the next terms are below
 * 2e-9 at |r| = 1/4), then the quadrant j mod 4. tests/common/test_turns.py holds it
 * to sinpi's 4-ulp bound against the exact value, quarter turns exact. */
inline float clr_sincos_turn(float u, float* c)
{
    float x = 2.0f * u;
    float j = rint(2.0f * x);
    float r = x - 0.5f * j, r2 = r * r;
    /* sin(pi r) = sum_n (-1)^n pi^(2n+1) r^(2n+1) / (2n+1)!, cos(pi r) likewise, n <= 4 and 5 */
    float s = r * (3.141592654e+00f +
                   r2 * (-5.167712780e+00f + r2 * (2.550164040e+00f + r2 * (-5.992645293e-01f + r2 * 8.214588661e-02f))));
    float k = 1.0f + r2 * (-4.934802201e+00f +
                           r2 * (4.058712126e+00f +
                                 r2 * (-1.335262769e+00f + r2 * (2.353306304e-01f + r2 * -2.580689139e-02f))));
    int q = (int)j & 3;
    float sin_x = (q == 0) ? s : (q == 1) ? k : (q == 2) ? -s : -k;
    *c = (q == 0) ? k : (q == 1) ? -s : (q == 2) ? -k : s;
    return sin_x;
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
