/* Test kernels for kernels/scene/ray.h and bvh2.h: rays that leave a surface point through
 * ray_offset, and bvh_visible between two surface points. The host supplies the
 * surface points as (BVH triangle, b1, b2) so the point is computed in float on the
 * device, exactly as a renderer would from a Hit. */
#include "clr_layout.h"
#include "scene/bvh2.h"

inline float3 bvh_probe_point(__global const Triangle* tris, int tri, float b1, float b2, float3* n, float* off)
{
    Triangle t = tris[tri];
    return bvh_hit_point(t.v0.xyz, t.v1.xyz, t.v2.xyz, b1, b2, n, off);
}

/* samples[i] = (as_float(triangle), b1, b2, 0); dirs[i]: direction leaving the
 * surface. The origin is offset along the normal flipped to dir's side. */
__kernel void bvh_probe_leave(__global const BvhNode* nodes, __global const Triangle* tris,
                              __global const float4* samples, __global const float4* dirs,
                              __global uint* errors, __global float4* hits, __global int* triangles, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float4 s = samples[i];
    float3 n;
    float off;
    float3 p = bvh_probe_point(tris, as_int(s.x), s.y, s.z, &n, &off);
    float3 d = dirs[i].xyz;
#ifdef CLR_TEST_NO_OFFSET
    float3 o = p; /* negative control: the test must see self-intersections */
#else
    float3 o = ray_offset(p, dot(n, d) < 0.0f ? -n : n, off);
#endif
    Hit h;
    bool found = bvh_intersect(nodes, tris, o, d, INFINITY, &h, errors);
    hits[i] = (float4)(found ? h.t : INFINITY, h.b1, h.b2, 0.0f);
    triangles[i] = found ? h.triangle : -1;
}

/* visible[i] = bvh_visible between surface points a[i] and b[i] (same encoding as
 * samples above). b.w != 0 makes b a punctual end: position scaled by b.w (off the
 * surface, as a point light would be) and normal 0. */
__kernel void bvh_probe_visible(__global const BvhNode* nodes, __global const Triangle* tris,
                                __global const float4* a, __global const float4* b,
                                __global uint* errors, __global uint* visible, uint count)
{
    uint i = get_global_id(0);
    if (i >= count)
        return;
    float3 na, nb;
    float oa, ob;
    float3 pa = bvh_probe_point(tris, as_int(a[i].x), a[i].y, a[i].z, &na, &oa);
    float3 pb = bvh_probe_point(tris, as_int(b[i].x), b[i].y, b[i].z, &nb, &ob);
    /* b's end aims at its triangle: the margin slope of that triangle (light_at's slope) */
    Triangle tb = tris[as_int(b[i].x)];
    float3 e1 = tb.v1.xyz - tb.v0.xyz, e2 = tb.v2.xyz - tb.v0.xyz;
    float kb = bvh_margin_slope(bvh_longest_edge2(e1, e2), length(cross(e1, e2)));
    if (b[i].w != 0.0f) {
        pb *= b[i].w;
        nb = (float3)(0.0f);
    }
    visible[i] = bvh_visible(nodes, tris, pa, na, oa, pb, nb, ob, kb, errors) ? 1u : 0u;
}
