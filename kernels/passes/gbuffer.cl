/* Primary visibility: one ray per pixel, through the pixel centre (centre filter) or
 * the centre plus the pixel's sub-pixel offset of this frame (box filter,
 * scene/camera.h pixel_offset); writes the Surface G-buffer with motion vectors to the
 * history pixel of the previous frame. With the box filter the offset is uniform over
 * the pixel in every frame, so each frame's ReSTIR estimate, unbiased for the radiance
 * through its jittered point, is unbiased for the box-filtered pixel integral
 * (the argument: clrestir/pipeline.py halton_point). */
#include "clr_layout.h"
#include "common/math.h"
#include "scene/bvh8.h"
#include "scene/camera.h"
#include "scene/surface.h"

/* Box filter: the offset from this pixel's centre to the centre of the previous
 * frame's pixel whose sample (k + 0.5 + that frame's pixel_offset) lies nearest the
 * point's projection `prev` there; temporal.cl reuses floor(centre + motion). The
 * sample of the pixel containing `prev` is within sqrt(2) px, so the nearest is among
 * its 3x3 neighbours (branch-free over the nine). (Centre filter: the nearest sample is
 * the pixel containing `prev`, reached by the continuous prev - centre.) No neighbour
 * inside the image: prev - centre, which temporal.cl rejects. */
inline float2 history_motion(__global const FrameParams* params, float2 prev, uint w, uint h, float cx, float cy)
{
    int bx = (int)floor(prev.x), by = (int)floor(prev.y);
    uint seed = params->seed, shared = params->test_flags & CLR_TEST_SHARED_JITTER;
    float2 halton = params->prev_jitter;
    /* the nine pixels' pixel_offset hashes first, eight of them in one clr_pcg4d8 (the
     * nine one at a time were half of this pass's time); a key outside the image is
     * hashed too and not used */
    uint key[9], hx[9], hy[9];
    for (int j = 0; j < 9; ++j)
        key[j] = shared ? 0u : (uint)(by + j / 3 - 1) * w + (uint)(bx + j % 3 - 1);
    uint8 vx = vload8(0, key), vy = (uint8)(0u), vz = (uint8)(CLR_PASS_PIXEL | (1u << 4)), vw = (uint8)(seed);
    clr_pcg4d8(&vx, &vy, &vz, &vw); /* pixel_offset's keys; only x and y are read */
    vstore8(vx, 0, hx);
    vstore8(vy, 0, hy);
    uint4 k8 = clr_pcg4d((uint4)(key[8], 0u, CLR_PASS_PIXEL | (1u << 4), seed));
    hx[8] = k8.x;
    hy[8] = k8.y;
    float best = INFINITY;
    int best_x = bx, best_y = by;
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
            int kx = bx + dx, ky = by + dy, j = (dy + 1) * 3 + dx + 1;
            bool inside = kx >= 0 && ky >= 0 && kx < (int)w && ky < (int)h;
            float2 d = (float2)((float)kx + 0.5f, (float)ky + 0.5f) + pixel_offset_hashed(hx[j], hy[j], halton) - prev;
            float d2 = inside ? d.x * d.x + d.y * d.y : INFINITY;
            if (d2 < best) {
                best = d2;
                best_x = kx;
                best_y = ky;
            }
        }
    return best < INFINITY ? (float2)((float)best_x + 0.5f - cx, (float)best_y + 0.5f - cy) : prev - (float2)(cx, cy);
}

CLR_PASS_KERNEL void gbuffer(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                      __global const Triangle* tris,
                      __global const TriangleShading* shading, __global const Material* materials CLR_TEXTURE_ARGS,
                      __global Surface* surfaces, __global uint* errors, __global const FrameParams* params)
{
    uint pixel = get_global_id(0);
    uint w = params->width, h = params->height;
    if (pixel >= w * h)
        return;
    float cx = (float)(pixel % w) + 0.5f, cy = (float)(pixel / w) + 0.5f; /* pixel centre */
    bool box = params->pixel_filter == CLR_PIXEL_FILTER_BOX;
    /* CLR_TEST_SHARED_JITTER (negative controls only): every pixel takes pixel 0's offset */
    uint jitter_pixel = (params->test_flags & CLR_TEST_SHARED_JITTER) ? 0u : pixel;
    float2 o = box ? pixel_offset(params->seed, jitter_pixel, params->jitter) : (float2)(0.0f);
    float px = cx + o.x, py = cy + o.y;
    float3 org = params->cam_origin.xyz, fwd = params->cam_forward.xyz;
    float3 dir = camera_ray(fwd, params->cam_right.xyz, params->cam_up.xyz, px, py, w, h);
    Hit hit;
    if (!bvh8_intersect(nodes, blocks, org, dir, INFINITY, &hit, errors)) {
        surfaces[pixel] = surface_miss();
        return;
    }
    Surface s = surface_at(tris, shading, materials CLR_TEXTURE_PASS, hit.triangle, hit.b1, hit.b2, hit.t, org, dir);
    s.depth = hit.t * dot(dir, fwd);
    float2 prev;
    if (camera_project(params->prev_cam_origin.xyz, params->prev_cam_forward.xyz, params->prev_cam_right.xyz,
                       params->prev_cam_up.xyz, w, h, s.position.xyz, &prev))
        s.motion = box ? history_motion(params, prev, w, h, cx, cy) : prev - (float2)(cx, cy);
    else
        s.motion = (float2)(INFINITY, INFINITY); /* not visible last frame: no history */
    surfaces[pixel] = s;
}
