/* Pinhole camera rays and projection, matching FrameParams' camera fields:
 * dir(px, py) = forward + sx * right + sy * up, sx = 2 px/W - 1, sy = 1 - 2 py/H,
 * with right and up pre-scaled by aspect * tan(fov/2) and tan(fov/2), and (px, py)
 * continuous pixel coordinates: pixel (x, y) covers [x, x+1) x [y, y+1), its centre
 * is (x+0.5, y+0.5). The pixel filter chooses (px, py) inside the pixel: the centre
 * (`centre`), or a point uniform over the pixel (`box`: the ReSTIR G-buffer at
 * pixel_offset below, the reference at a point drawn per sample). A uniform point makes
 * every estimator's expectation the box-filtered pixel integral
 *   I_pixel = \int_pixel L(px, py) dpx dpy   (pixel area 1 in these coordinates),
 * i.e. the mean radiance over the pixel's footprint on the image plane. */
#ifndef CLR_CAMERA_H
#define CLR_CAMERA_H

#include "clr_layout.h"
#include "common/builtins.h"
#include "common/rng.h"

/* The box filter's sub-pixel offset of `pixel`'s ReSTIR camera ray in a frame, in
 * [-1/2, 1/2)^2 px from the pixel centre: the frame's Halton point `halton`
 * (FrameParams.jitter, the same for all pixels) rotated by a uniform per pixel and
 * seed that never changes over frames (Cranley-Patterson): o_f(k) = frac(H(f+1) +
 * r_k) - 1/2. For every frame and pixel o_f(k) is uniform on the pixel, pixels are
 * independent of each other, and a pixel's frames are stratified by the Halton
 * points. */
/* pixel_offset from the x and y lanes (kx, ky) of its pcg4d hash (below): for callers
 * that hash several pixels at once (gbuffer.cl's history search). */
inline float2 pixel_offset_hashed(uint kx, uint ky, float2 halton)
{
    float2 u = halton + (float2)((float)(kx >> 8), (float)(ky >> 8)) * (1.0f / 16777216.0f);
    return (float2)(u.x - floor(u.x), u.y - floor(u.y)) - 0.5f;
}

inline float2 pixel_offset(uint seed, uint pixel, float2 halton)
{
    /* r_k: 2 x 24 bits of pcg4d of (pixel, 0, CLR_PASS_PIXEL sub-stream 1, seed), i.e.
     * the key rng_init_sub would start from, used directly: gbuffer.cl evaluates 10 of
     * these per pixel, and rng_init + rng_next2 (two pcg4d) made the box G-buffer pass
     * take about 31 ms at 256^2 on cornell-box against 18 ms with one (4.9 ms centre;
     * min of 15, loaded 2-core machine). */
    uint4 k = clr_pcg4d((uint4)(pixel, 0u, CLR_PASS_PIXEL | (1u << 4), seed));
    return pixel_offset_hashed(k.x, k.y, halton);
}

inline float3 camera_ray(float3 fwd, float3 right, float3 up, float px, float py, uint w, uint h)
{
    float sx = 2.0f * px / (float)w - 1.0f;
    float sy = 1.0f - 2.0f * py / (float)h;
    return normalize(fwd + sx * right + sy * up);
}

/* Continuous pixel coordinates (pixel centres at +0.5) of world point p; returns
 * false when p is behind the camera. */
inline bool camera_project(float3 origin, float3 fwd, float3 right, float3 up, uint w, uint h, float3 p, float2* px)
{
    float3 d = p - origin;
    float z = dot(d, fwd);
    if (z <= 0.0f)
        return false;
    float sx = dot(d, right) / (dot(right, right) * z);
    float sy = dot(d, up) / (dot(up, up) * z);
    *px = (float2)((sx + 1.0f) * 0.5f * (float)w, (1.0f - sy) * 0.5f * (float)h);
    return true;
}

#endif
