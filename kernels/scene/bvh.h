/* What every BVH width offers its callers, and the pieces their traversals share.
 *
 * The queries. Each tree width P (bvh2.h: P = bvh over BvhNode / Triangle buffers from
 * clrestir.accel.build_bvh; bvh8.h: P = bvh8 over Bvh8Node / Triangle4 buffers from
 * clrestir.accel.collapse8 and leaf_blocks) defines, through CLR_BVH_QUERIES below:
 *
 *   bool P_intersect(nodes, tris, float3 origin, float3 dir, float tmax, Hit* hit, errors)
 *       closest hit: true and *hit (t, barycentrics b1, b2 of v1, v2, the BVH-order
 *       triangle) for the hit with the smallest t in (0, tmax); false and
 *       hit->triangle = -1 if there is none.
 *   bool P_occluded(nodes, tris, float3 origin, float3 dir, float tmax, errors)
 *       any hit (shadow rays): true if some triangle is hit with t in (0, tmax); stops
 *       at the first one found.
 *   bool P_visible(nodes, tris, float3 p, float3 np, float op, float3 q, float3 nq,
 *                  float oq, float kq, errors)
 *       two-point visibility: true if the segment between surface points p (normal np,
 *       offset op from bvh_hit_point) and q (normal nq, 0 for a punctual light; offset
 *       oq and margin slope kq from light_at) is unoccluded, both ends moved off their
 *       own surface (ray.h bvh_visible_segment), then P_occluded with tmax = 1.
 *
 * All read only the tree's two buffers (nodes, then the triangles or Triangle4 leaf
 * blocks, both __global const) and write only errors[CLR_ERR_STACK_OVERFLOW] (atomic,
 * once per ray whose stack overflowed). t is parametric along dir (distance if dir is
 * unit). Both widths use the same watertight test (triangle.h), so they hit the same
 * triangles at the same t; only the visiting order differs, so of two triangles hit at
 * exactly the same t either may be reported. The renderer's passes use bvh8; the
 * BVH2 serves clrestir.accel.device.trace, benchmarks and the tests' cross-checks.
 *
 * Built with -D CLR_COUNT_RAYS (an instrument, never the timed build), P_intersect and
 * P_occluded also count their queries in errors[CLR_RAYS_CLOSEST / CLR_RAYS_OCCLUDED]
 * (clrestir.layout.RAY_COUNTERS), so a benchmark can give its anchor exactly the rays a
 * frame traced. */
#ifndef CLR_BVH_H
#define CLR_BVH_H

#include "clr_layout.h"
#include "scene/ray.h"

/* Traversal stack depth. The host build caps the tree depth below
 * CLR_BVH_STACK_SIZE (clrestir/accel/build.py MAX_SAH_DEPTH); tests override this define to
 * force overflows. On overflow the farther child is dropped: the ray may then miss
 * geometry in that subtree (a hit it returns is still a real hit, maybe not the closest). */
#ifdef CLR_COUNT_RAYS
#define CLR_COUNT_RAY(errors, slot) atomic_inc(&(errors)[slot])
#else
#define CLR_COUNT_RAY(errors, slot) ((void)0)
#endif

#ifndef CLR_BVH_TRAVERSAL_STACK
#define CLR_BVH_TRAVERSAL_STACK CLR_BVH_STACK_SIZE
#endif

typedef struct {
    float t;      /* parametric distance along dir */
    float b1;     /* barycentric weight of v1 */
    float b2;     /* barycentric weight of v2 */
    int triangle; /* BVH-order index, -1 for no hit */
} Hit;

/* The start of every traversal (all tree widths), as local variables of the traversal
 * function: the stack of STACK_SIZE node indices with their entry distances
 * (stack, stack_t; sp entries in use), whether it overflowed (overflow), the closest
 * hit so far (best: its t, initially tmax; found: its triangle, -1 for none; fb1, fb2:
 * its barycentrics) and the node being visited (node: the root). A macro because it
 * declares the caller's own variables; bvh_pop and bvh_hit_out take them. */
#define CLR_BVH_TRAVERSAL_STATE(STACK_SIZE, TMAX)                                                                      \
    int stack[STACK_SIZE];                                                                                             \
    float stack_t[STACK_SIZE];                                                                                         \
    int sp = 0;                                                                                                        \
    bool overflow = false;                                                                                             \
    float best = (TMAX);                                                                                               \
    int found = -1;                                                                                                    \
    float fb1 = 0.0f, fb2 = 0.0f;                                                                                      \
    int node = 0

/* The end of every traversal (all tree widths): count a stack overflow once per ray
 * and write the closest hit; returns whether there is one. */
inline bool bvh_hit_out(Hit* hit, float t, float b1, float b2, int triangle, bool overflow, __global uint* errors)
{
    if (overflow)
        atomic_inc(&errors[CLR_ERR_STACK_OVERFLOW]);
    hit->t = t;
    hit->b1 = b1;
    hit->b2 = b2;
    hit->triangle = triangle;
    return triangle >= 0;
}

/* Pop the next subtree that can still hold a closer hit than best (entries whose
 * entry distance is beyond it are skipped): its node index, or -1 when the stack
 * is empty. Shared by the traversals of every tree width. */
inline int bvh_pop(const int* stack, const float* stack_t, int* sp, float best)
{
    while (*sp > 0) {
        --*sp;
        if (stack_t[*sp] <= best)
            return stack[*sp];
    }
    return -1;
}

/* The three queries of a tree of width P on its P##_traverse(nodes, tris, origin, dir,
 * tmax, any_hit, hit, errors) over NODE / TRI buffers (the interface at the top of this
 * file); one body for every width (a macro: OpenCL C has no templates). */
#define CLR_BVH_QUERIES(P, NODE, TRI)                                                                                  \
    inline bool P##_intersect(__global const NODE* nodes, __global const TRI* tris, float3 origin, float3 dir,         \
                              float tmax, Hit* hit, __global uint* errors)                                             \
    {                                                                                                                  \
        CLR_COUNT_RAY(errors, CLR_RAYS_CLOSEST);                                                                       \
        return P##_traverse(nodes, tris, origin, dir, tmax, false, hit, errors);                                       \
    }                                                                                                                  \
    inline bool P##_occluded(__global const NODE* nodes, __global const TRI* tris, float3 origin, float3 dir,          \
                             float tmax, __global uint* errors)                                                        \
    {                                                                                                                  \
        Hit h;                                                                                                         \
        CLR_COUNT_RAY(errors, CLR_RAYS_OCCLUDED);                                                                      \
        return P##_traverse(nodes, tris, origin, dir, tmax, true, &h, errors);                                         \
    }                                                                                                                  \
    inline bool P##_visible(__global const NODE* nodes, __global const TRI* tris, float3 p, float3 np, float op,       \
                            float3 q, float3 nq, float oq, float kq, __global uint* errors)                            \
    {                                                                                                                  \
        float3 o, d;                                                                                                   \
        bvh_visible_segment(p, np, op, q, nq, oq, kq, &o, &d);                                                         \
        return !P##_occluded(nodes, tris, o, d, 1.0f, errors);                                                         \
    }

#endif
