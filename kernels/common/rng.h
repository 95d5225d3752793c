/* Counter-based random numbers: every value is a hash of (seed, pixel, frame, pass,
 * dimension), so per-pixel streams are independent and any pass can be replayed
 * (docs/algorithm.md §2.4). Hash: pcg4d (Jarzynski & Olano, JCGT 2020). */
#ifndef CLR_RNG_H
#define CLR_RNG_H

/* Pass identifiers (CLR_PASS_INITIAL, ...) keep the streams of different stages apart;
 * they are defined, distinct, in clr_layout.h (clrestir/layout.py RNG_STREAMS). */
#include "clr_layout.h"

typedef struct {
    uint4 key; /* (pixel, frame ^ seed-hash, pass, dimension counter) */
} Rng;

inline uint4 clr_pcg4d(uint4 v)
{
    v = v * 1664525u + 1013904223u;
    v.x += v.y * v.w; v.y += v.z * v.x; v.z += v.x * v.y; v.w += v.y * v.z;
    v ^= v >> 16u;
    v.x += v.y * v.w; v.y += v.z * v.x; v.z += v.x * v.y; v.w += v.y * v.z;
    return v;
}

/* clr_pcg4d of eight keys (x_j, y_j, z_j, w_j), j = 0..7, in structure-of-arrays form:
 * the same integer operations, so the same bits, eight hashes per vector instruction
 * (clr_pcg4d on one uint4 mixes across its lanes and runs one hash at a time). In
 * place; a caller that reads only some components lets the compiler drop the rest. */
inline void clr_pcg4d8(uint8* x, uint8* y, uint8* z, uint8* w)
{
    uint8 a = *x * 1664525u + 1013904223u, b = *y * 1664525u + 1013904223u;
    uint8 c = *z * 1664525u + 1013904223u, d = *w * 1664525u + 1013904223u;
    a += b * d; b += c * a; c += a * b; d += b * c;
    a ^= a >> 16u; b ^= b >> 16u; c ^= c >> 16u; d ^= d >> 16u;
    a += b * d; b += c * a; c += a * b; d += b * c;
    *x = a;
    *y = b;
    *z = c;
    *w = d;
}

/* pixel: linear pixel index (or any per-item index); pass: CLR_PASS_* (may be
 * combined with a sub-index, e.g. the sample index, via rng_init_sub). */
inline Rng rng_init(uint seed, uint pixel, uint frame, uint pass)
{
    /* Hash all four coordinates together first, so that no input is confined to a
     * few bits of the key, then count draws in the last lane. */
    Rng r;
    r.key = clr_pcg4d((uint4)(pixel, frame, pass, seed));
    return r;
}

inline Rng rng_init_sub(uint seed, uint pixel, uint frame, uint pass, uint sub)
{
    return rng_init(seed, pixel, frame, pass | (sub << 4));
}

/* Next uniform in [0, 1): 24 random bits, never 1.0f. */
inline float rng_next(Rng* r)
{
    r->key.w += 1u;
    uint4 h = clr_pcg4d(r->key);
    return (float)(h.x >> 8) * (1.0f / 16777216.0f);
}

inline float2 rng_next2(Rng* r)
{
    r->key.w += 1u;
    uint4 h = clr_pcg4d(r->key);
    return (float2)((float)(h.x >> 8), (float)(h.y >> 8)) * (1.0f / 16777216.0f);
}

inline float3 rng_next3(Rng* r)
{
    r->key.w += 1u;
    uint4 h = clr_pcg4d(r->key);
    return (float3)((float)(h.x >> 8), (float)(h.y >> 8), (float)(h.z >> 8)) * (1.0f / 16777216.0f);
}

/* Four uniforms from one hash (e.g. a candidate's three coordinates and its
 * resampling decision). */
inline float4 rng_next4(Rng* r)
{
    r->key.w += 1u;
    uint4 h = clr_pcg4d(r->key);
    return convert_float4(h >> 8u) * (1.0f / 16777216.0f);
}

#endif
