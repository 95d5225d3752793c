/* common/builtins.h's inline builtins against the OpenCL builtins they replace, on
 * the same inputs: CLR_PROBE_OPS is expanded once before the header's macros exist
 * (builtins_ref: the builtins) and once after (builtins_clr: the replacements).
 * Row i of out holds CLR_PROBE_N results for inputs a[i], b[i], s[i], t[i]; a and b
 * are read with vload3, so O[24..26] are the builtin's or the replacement's load of
 * a[i], and O[27..46] integer min / max results as bit patterns. */
#define CLR_PROBE_N 47
#define CLR_PROBE_OPS(A, B, S, T, O)                                                                                   \
    {                                                                                                                  \
        float3 a_ = (A), b_ = (B);                                                                                     \
        float s_ = (S), t_ = (T);                                                                                      \
        float3 n_ = normalize(a_);                                                                                     \
        float2 c2_ = clamp((float2)(s_, t_), 0.0f, 1.0f);                                                              \
        float3 c3_ = clamp(a_, -1.0f, 1.0f);                                                                           \
        float4 f4_ = fabs((float4)(s_, t_, a_.x, b_.y));                                                               \
        O[0] = dot(a_, b_);                                                                                            \
        O[1] = length(a_);                                                                                             \
        O[2] = n_.x;                                                                                                   \
        O[3] = n_.y;                                                                                                   \
        O[4] = n_.z;                                                                                                   \
        O[5] = sqrt(s_);                                                                                               \
        O[6] = rsqrt(s_);                                                                                              \
        O[7] = fmax(s_, t_);                                                                                           \
        O[8] = fmin(s_, t_);                                                                                           \
        O[9] = clamp(s_, -1.0f, 1.0f);                                                                                 \
        O[10] = fabs(s_);                                                                                              \
        O[11] = floor(s_);                                                                                             \
        O[12] = rint(s_);                                                                                              \
        O[13] = (float)isnan(s_);                                                                                      \
        O[14] = (float)isinf(s_);                                                                                      \
        O[15] = c2_.x;                                                                                                 \
        O[16] = c2_.y;                                                                                                 \
        O[17] = c3_.x;                                                                                                 \
        O[18] = c3_.z;                                                                                                 \
        O[19] = f4_.y;                                                                                                 \
        O[20] = f4_.w;                                                                                                 \
        O[21] = fabs(b_).z;                                                                                            \
        O[22] = dot((float2)(s_, t_), a_.xy);                                                                          \
        O[23] = dot((float4)(a_, s_), (float4)(b_, t_));                                                               \
        O[24] = a_.x;                                                                                                  \
        O[25] = a_.y;                                                                                                  \
        O[26] = a_.z;                                                                                                  \
        /* integer min / max on the inputs' bit patterns, results stored as bits */                                    \
        int8 x_ = (int8)(as_int(s_), as_int(t_), as_int(a_.x), as_int(a_.y), as_int(a_.z), as_int(b_.x),               \
                         as_int(b_.y), as_int(b_.z));                                                                  \
        int8 y_ = x_.s76543210;                                                                                        \
        O[27] = as_float(min(as_int(s_), as_int(t_)));                                                                 \
        O[28] = as_float(max(as_int(s_), as_int(t_)));                                                                 \
        O[29] = as_float(min(as_uint(s_), as_uint(t_)));                                                               \
        O[30] = as_float(max(as_uint(s_), as_uint(t_)));                                                               \
        vstore8(as_float8(min(x_, y_)), 0, O + 31);                                                                    \
        vstore8(as_float8(max(x_, y_)), 0, O + 39);                                                                    \
    }

__kernel void builtins_ref(__global const float* a, __global const float* b, __global const float* s,
                           __global const float* t, __global float* out)
{
    uint i = get_global_id(0);
    __global float* o = out + i * CLR_PROBE_N;
    CLR_PROBE_OPS(vload3(i, a), vload3(i, b), s[i], t[i], o)
}

#include "common/builtins.h"

__kernel void builtins_clr(__global const float* a, __global const float* b, __global const float* s,
                           __global const float* t, __global float* out)
{
    uint i = get_global_id(0);
    __global float* o = out + i * CLR_PROBE_N;
    CLR_PROBE_OPS(vload3(i, a), vload3(i, b), s[i], t[i], o)
}

/* out[0] = 1 where the header's replacements are in effect (clang-based compilers) */
__kernel void builtins_active(__global int* out)
{
#ifdef CLR_BUILTINS_INLINE
    out[0] = 1;
#else
    out[0] = 0;
#endif
}
