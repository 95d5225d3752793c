/* Primary visibility: one ray per pixel, through the pixel centre plus this frame's
 * sub-pixel jitter (the same offset for every pixel; zero for the centre filter, see
 * pipeline.py pixel_jitter); writes the Surface G-buffer with motion vectors into the
 * previous frame's pixel grid. With the box filter the jitter is uniform over the
 * pixel in every frame, so each frame's ReSTIR estimate, unbiased for the radiance
 * through its jittered point, is unbiased for the box-filtered pixel integral
 * (scene/camera.h). */
#include "clr_layout.h"
#include "common/math.h"
#include "scene/bvh8.h"
#include "scene/camera.h"
#include "scene/surface.h"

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
    float px = cx + params->jitter.x, py = cy + params->jitter.y;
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
        /* The previous frame traced pixel k through k + 0.5 + prev_jitter: the previous
         * sample nearest to this point's projection `prev` is pixel floor(prev -
         * prev_jitter), which temporal.cl reaches as floor(centre + motion). */
        s.motion = (prev - params->prev_jitter) - (float2)(cx, cy);
    else
        s.motion = (float2)(INFINITY, INFINITY); /* not visible last frame: no history */
    surfaces[pixel] = s;
}
