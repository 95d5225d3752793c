/* Inline definitions of the small OpenCL builtins the passes call most (dot,
 * normalize, length, sqrt, rsqrt, fmax, fmin, clamp, fabs, isnan, isinf, floor,
 * rint, vload3, integer min and max), put in place of the builtins by the macros at the end;
 * and CLR_PREFETCH_LINES, a cache-line prefetch hint (at the very end).
 *
 * Why: the pip wheel's PoCL 3.0 (LLVM 14), which users without root get, calls
 * every builtin as an out-of-line kernel-library function, even dot(); its
 * normalize() calls isinf(), isnan(), rsqrt() and dot() in turn. perf on a 512^2
 * cornell-many-lights frame: ~25 % of the time in _cl_dot, _cl_rsqrt, _cl_isinf,
 * _cl_normalize, _cl_isnan, _cl_rint, ... PoCL 3.1 inlines them. Defined here,
 * they inline on every PoCL, with the builtins' semantics:
 *   - dot: the sum of the rounded products in component order; length, normalize: sqrt(dot(v, v)), v * (1 / that) where
 *     dot(v, v) is a normal float, else the builtins (their rescaling for tiny
 *     and huge vectors, and their special cases: zero, inf and NaN components);
 *   - sqrt, fmax, fmin, floor, rint: clang's __builtin_*f, the IEEE operations
 *     the OpenCL builtins name (fmax / fmin ignore a NaN operand; of +0 and -0
 *     either may come back, as from the builtins);
 *   - clamp(x, lo, hi) = fmin(fmax(x, lo), hi), per component; fabs: the sign bit
 *     cleared; isnan, isinf (scalar): tests of the exponent and mantissa bits;
 *     rsqrt(x) = 1 / sqrt(x), correctly rounded twice (the builtin may be less
 *     exact, never more);
 *   - vload3(i, p) on a __global float pointer: (p[3i], p[3i+1], p[3i+2]). The
 *     trace8 kernels load each ray's origin and direction with it; with PoCL 3.0's
 *     out-of-line _cl_vload3 (7 % of the samples of a random-ray trace8_closest),
 *     random closest-hit rays at 100 k triangles ran 1.10-1.12x slower (the other
 *     ray sets 1.00-1.02x; PoCL 3.1 the same either way). The call's cost alone is
 *     not that (primary rays make the same two calls per ray); the mechanism was
 *     not isolated, the effect was measured (benchmarks/HISTORY.md);
 *   - min, max on int, uint and int8 (the traversal's sorting network on int8
 *     keys: PoCL 3.0's twelve calls per sort cost 1.04-1.06x of every closest-hit
 *     ray set): clang's __builtin_elementwise_min / _max on vectors, a compare
 *     and select on scalars.
 * The macros cover the argument types the kernels use; a use with another type
 * fails to compile rather than silently calling the slow builtin. PoCL 3.0's own
 * headers define these names as macros (dot -> _cl_dot), hence the #undefs. */
#ifndef CLR_BUILTINS_H
#define CLR_BUILTINS_H
/* Oclgrind (an OpenCL simulator that checks every memory access; .ci/oclgrind.sh)
 * interprets LLVM IR and lacks intrinsics that clang emits for the code below
 * (llvm.sqrt.f32, ...) and for always_inline / flatten inlining
 * (llvm.experimental.noalias.scope.decl): under it the kernels keep the plain
 * builtins and attributes (CLR_OCLGRIND, also read by scene/triangle.h, bvh8.h).
 * PyOpenCL defines PYOPENCL_USING_OCLGRIND on that platform. */
#if defined(PYOPENCL_USING_OCLGRIND) && !defined(CLR_OCLGRIND)
#define CLR_OCLGRIND 1
#endif
#ifdef CLR_OCLGRIND
/* and LLVM's optimiser would turn bit tests into llvm.ctpop, unknown to Oclgrind
 * too: every function that follows is compiled unoptimised (optnone) there */
#pragma clang optimize off
#endif
/* clang extensions (overloadable, __builtin_*f): other OpenCL compilers keep the
 * builtins, which their drivers inline anyway */
#if defined(__clang__) && !defined(CLR_OCLGRIND)
#define CLR_BUILTINS_INLINE 1

#define CLR_OVL __attribute__((overloadable, always_inline)) inline

/* no contraction: fma would keep an overflowing product (fma(-FLT_MAX, 2, inf) =
 * inf where the builtin's inf + -inf is NaN) */
CLR_OVL float clr_dot(float2 a, float2 b)
{
#pragma OPENCL FP_CONTRACT OFF
    return a.x * b.x + a.y * b.y;
}
CLR_OVL float clr_dot(float3 a, float3 b)
{
#pragma OPENCL FP_CONTRACT OFF
    return a.x * b.x + a.y * b.y + a.z * b.z;
}
CLR_OVL float clr_dot(float4 a, float4 b)
{
#pragma OPENCL FP_CONTRACT OFF
    return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w;
}

CLR_OVL float clr_sqrt(float x) { return __builtin_sqrtf(x); }
CLR_OVL float clr_rsqrt(float x) { return 1.0f / __builtin_sqrtf(x); }
/* dot(v, v) a normal float: the plain formulas; else (tiny or huge components, inf,
 * NaN, zero) the builtins, which rescale v first */
CLR_OVL float clr_length(float3 v)
{
    float d = clr_dot(v, v);
    return (d >= FLT_MIN && d <= FLT_MAX) ? __builtin_sqrtf(d) : length(v);
}

CLR_OVL float3 clr_normalize(float3 v)
{
    float d = clr_dot(v, v);
    return (d >= FLT_MIN && d <= FLT_MAX) ? v * (1.0f / __builtin_sqrtf(d)) : normalize(v);
}

CLR_OVL float clr_fmax(float a, float b) { return __builtin_fmaxf(a, b); }
CLR_OVL float clr_fmin(float a, float b) { return __builtin_fminf(a, b); }
CLR_OVL float clr_floor(float x) { return __builtin_floorf(x); }
CLR_OVL float clr_rint(float x) { return __builtin_rintf(x); }

CLR_OVL float clr_clamp(float x, float lo, float hi) { return __builtin_fminf(__builtin_fmaxf(x, lo), hi); }
CLR_OVL float2 clr_clamp(float2 x, float lo, float hi)
{
    return (float2)(clr_clamp(x.x, lo, hi), clr_clamp(x.y, lo, hi));
}
CLR_OVL float3 clr_clamp(float3 x, float lo, float hi)
{
    return (float3)(clr_clamp(x.x, lo, hi), clr_clamp(x.y, lo, hi), clr_clamp(x.z, lo, hi));
}

CLR_OVL int clr_isnan(float x) { return (as_uint(x) & 0x7fffffffu) > 0x7f800000u; }
CLR_OVL int clr_isinf(float x) { return (as_uint(x) & 0x7fffffffu) == 0x7f800000u; }

CLR_OVL float clr_fabs(float x) { return as_float(as_uint(x) & 0x7fffffffu); }
CLR_OVL float3 clr_fabs(float3 x) { return as_float3(as_uint3(x) & (uint3)(0x7fffffffu)); }
CLR_OVL float4 clr_fabs(float4 x) { return as_float4(as_uint4(x) & (uint4)(0x7fffffffu)); }
CLR_OVL float8 clr_fabs(float8 x) { return as_float8(as_uint8(x) & (uint8)(0x7fffffffu)); }

CLR_OVL int clr_min(int a, int b) { return b < a ? b : a; }
CLR_OVL int clr_max(int a, int b) { return a < b ? b : a; }
CLR_OVL uint clr_min(uint a, uint b) { return b < a ? b : a; }
CLR_OVL uint clr_max(uint a, uint b) { return a < b ? b : a; }
#if defined(__has_builtin) && __has_builtin(__builtin_elementwise_min) && __has_builtin(__builtin_elementwise_max)
CLR_OVL int8 clr_min(int8 a, int8 b) { return __builtin_elementwise_min(a, b); }
CLR_OVL int8 clr_max(int8 a, int8 b) { return __builtin_elementwise_max(a, b); }
#else
CLR_OVL int8 clr_min(int8 a, int8 b) { return select(a, b, b < a); }
CLR_OVL int8 clr_max(int8 a, int8 b) { return select(a, b, a < b); }
#endif

CLR_OVL float3 clr_vload3(size_t i, __global const float* p) { return (float3)(p[3 * i], p[3 * i + 1], p[3 * i + 2]); }

#undef CLR_OVL

#undef dot
#define dot(a, b) clr_dot(a, b)
#undef normalize
#define normalize(v) clr_normalize(v)
#undef length
#define length(v) clr_length(v)
#undef sqrt
#define sqrt(x) clr_sqrt(x)
#undef rsqrt
#define rsqrt(x) clr_rsqrt(x)
#undef fmax
#define fmax(a, b) clr_fmax(a, b)
#undef fmin
#define fmin(a, b) clr_fmin(a, b)
#undef clamp
#define clamp(x, lo, hi) clr_clamp(x, lo, hi)
#undef fabs
#define fabs(x) clr_fabs(x)
#undef isnan
#define isnan(x) clr_isnan(x)
#undef isinf
#define isinf(x) clr_isinf(x)
#undef floor
#define floor(x) clr_floor(x)
#undef rint
#define rint(x) clr_rint(x)
#undef vload3
#define vload3(i, p) clr_vload3(i, p)
#undef min
#define min(a, b) clr_min(a, b)
#undef max
#define max(a, b) clr_max(a, b)

#endif /* __clang__ */

/* CLR_PREFETCH_LINES(P, BYTES): prefetch the cache lines of the BYTES bytes at global
 * pointer P (a hint: no effect on any value). PoCL's prefetch() builtin is a no-op;
 * clang's __builtin_prefetch emits prefetcht0. Oclgrind has no llvm.prefetch. */
#if defined(__has_builtin) && !defined(CLR_OCLGRIND)
#if __has_builtin(__builtin_prefetch)
#define CLR_PREFETCH_LINES(P, BYTES)                                                                                   \
    {                                                                                                                  \
        __global const char* pf_ = (__global const char*)(P);                                                          \
        __builtin_prefetch(pf_);                                                                                       \
        if (((ulong)pf_ & 63u) + (BYTES) > 64u)                                                                        \
            __builtin_prefetch(pf_ + (BYTES) - 1);                                                                     \
    }
#endif
#endif
#ifndef CLR_PREFETCH_LINES
#define CLR_PREFETCH_LINES(P, BYTES) {}
#endif

#endif
