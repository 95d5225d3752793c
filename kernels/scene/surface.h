/* Surface attributes at a ray hit: interpolated shading normal, material and
 * texture lookups. Produces the G-buffer's Surface. */
#ifndef CLR_SURFACE_H
#define CLR_SURFACE_H

#include "clr_layout.h"
#include "common/math.h"
#include "scene/ray.h"

#ifdef CLR_TEXTURES
/* Textures packed in one float4 buffer; tex_info[i] = (offset, width, height, 0).
 * Bilinear lookup with wrap-around addressing (glTF's default REPEAT). */
inline float3 texture_lookup(__global const float4* texels, __global const int4* tex_info, int tex, float2 uv)
{
    int4 info = tex_info[tex];
    float x = (uv.x - floor(uv.x)) * (float)info.y - 0.5f;
    float y = (uv.y - floor(uv.y)) * (float)info.z - 0.5f;
    float fx = floor(x), fy = floor(y);
    float ax = x - fx, ay = y - fy;
    int x0 = ((int)fx % info.y + info.y) % info.y, y0 = ((int)fy % info.z + info.z) % info.z;
    int x1 = (x0 + 1) % info.y, y1 = (y0 + 1) % info.z;
    float4 c00 = texels[info.x + y0 * info.y + x0], c10 = texels[info.x + y0 * info.y + x1];
    float4 c01 = texels[info.x + y1 * info.y + x0], c11 = texels[info.x + y1 * info.y + x1];
    return mix(mix(c00, c10, ax), mix(c01, c11, ax), ay).xyz;
}
#define CLR_TEXTURE_ARGS , __global const float4* texels, __global const int4* tex_info
#define CLR_TEXTURE_PASS , texels, tex_info
#else
#define CLR_TEXTURE_ARGS
#define CLR_TEXTURE_PASS
#endif

/* Fill a Surface for a hit on triangle `tri` at barycentrics (b1, b2), seen along
 * unit direction `dir` from `origin`. Normals are flipped to face the viewer; the
 * emission is the radiance leaving towards the viewer (0 from the back of a
 * one-sided emitter). */
inline Surface surface_at(__global const Triangle* tris, __global const TriangleShading* shading,
                          __global const Material* materials CLR_TEXTURE_ARGS, int tri, float b1, float b2,
                          float t, float3 origin, float3 dir)
{
    Surface s;
    Triangle T = tris[tri];
    TriangleShading S = shading[tri];
    Material M = materials[S.material];
    float b0 = 1.0f - b1 - b2;
    float3 ng;
    float offset; /* secondary rays leave p at this distance off the plane (ray_offset) */
    float3 p = bvh_hit_point(T.v0.xyz, T.v1.xyz, T.v2.xyz, b1, b2, &ng, &offset);
    bool front = dot(ng, dir) < 0.0f;
    if (!front)
        ng = -ng;
    float3 ns = b0 * S.n0.xyz + b1 * S.n1.xyz + b2 * S.n2.xyz;
    float len = length(ns);
    ns = (len > 0.0f && clr_finite(len)) ? ns / len : ng;
    if (dot(ns, ng) < 0.0f)
        ns = -ns;
    float3 base = M.base_color.xyz;
#ifdef CLR_TEXTURES
    if (M.base_color_texture >= 0) {
        float2 uv = b0 * S.uv01.xy + b1 * S.uv01.zw + b2 * S.uv2;
        base *= texture_lookup(texels, tex_info, M.base_color_texture, uv);
    }
#endif
    bool emits = front || (M.flags & CLR_MATERIAL_DOUBLE_SIDED);
    s.position = (float4)(p, t);
    s.geo_normal = (float4)(ng, offset);
    s.shading_normal = (float4)(ns, 0.0f);
    s.base_color = (float4)(base, M.metallic);
    s.emission = (float4)(emits ? M.emission.xyz : (float3)(0.0f), M.roughness);
    s.motion = (float2)(0.0f);
    s.depth = 0.0f;
    s.triangle = tri;
    s.shading_normal.w = (float)M.bsdf; /* the material's own BSDF kind (CLR_BSDF_*) */
    return s;
}

inline Surface surface_miss(void)
{
    Surface s;
    s.position = (float4)(0.0f);
    s.geo_normal = (float4)(0.0f);
    s.shading_normal = (float4)(0.0f);
    s.base_color = (float4)(0.0f);
    s.emission = (float4)(0.0f);
    s.motion = (float2)(0.0f);
    s.depth = 0.0f;
    s.triangle = -1;
    return s;
}

#endif
