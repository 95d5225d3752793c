/* BVH8 traversal over Bvh8Node/Triangle4 buffers built by clrestir/accel/bvh8.py: closest
 * hit and any hit with the semantics of bvh_intersect / bvh_occluded
 * (the interface: kernels/scene/bvh.h). The leaf test bvh8_triangle8 does the arithmetic of
 * bvh_triangle4 on the same values, so a ray hits the same triangles at the same t.
 * Only the visiting order differs: of two triangles hit at exactly the same t, either
 * may be reported. Stack overflows are counted in errors[CLR_ERR_STACK_OVERFLOW],
 * once per ray.
 *
 * PoCL runs one ray per work-item as scalar code (the data-dependent loop is not
 * vectorised across work-items), so the width comes from the node: the eight
 * children's slabs are tested with one float8 operation per plane (one AVX
 * instruction), the hit children of a closest-hit ray are ordered by a branch-free
 * sorting network on int8 keys (an any-hit ray takes them in lane order), and each
 * child's index is read back from the node (already in L1). */
#ifndef CLR_BVH8_H
#define CLR_BVH8_H

#include "clr_layout.h"
#include "scene/bvh.h"
#include "scene/triangle.h"

/* Bvh8Node: clrestir/layout.py BVH8_NODE, read as float8 b[0..5] = min x, y, z,
 * max x, y, z lanes, b[6] = child (int8), b[7] = count (uint8). */

/* A node pushes up to 7 children, so 7 * (depth - 1) slots always suffice
 * (clrestir.bvh8.Bvh8.depth: 7 at 100 k triangles, 9 at 1 M, i.e. 56 < 2 *
 * CLR_BVH_STACK_SIZE = 128; rays rarely need a third of that). Tests override it to
 * force overflows. On overflow a child is dropped (a hit returned is still a real
 * hit, maybe not the closest) and the ray is counted. */
#ifndef CLR_BVH8_TRAVERSAL_STACK
#define CLR_BVH8_TRAVERSAL_STACK (2 * CLR_BVH_STACK_SIZE)
#endif

/* Prefetch of a child node's four cache lines when it is pushed or picked next, so
 * that the loads of the nodes of the next levels overlap (PoCL's prefetch() builtin
 * is a no-op; clang's __builtin_prefetch emits prefetcht0). 1 M triangles, random
 * rays: 1.26x; elsewhere 1.0-1.1x. A Triangle4 block is 160 bytes: three lines. */
#if defined(__has_builtin) && !defined(CLR_OCLGRIND) /* Oclgrind has no llvm.prefetch */
#if __has_builtin(__builtin_prefetch)
#define CLR8_PREFETCH_BLOCK(P)                                                                                         \
    {                                                                                                                  \
        __global const char* p_ = (__global const char*)(P);                                                           \
        __builtin_prefetch(p_);                                                                                        \
        __builtin_prefetch(p_ + 64);                                                                                   \
        __builtin_prefetch(p_ + 128);                                                                                  \
    }
/* a node: the block's three lines and the fourth (child and count) */
#define CLR8_PREFETCH_NODE(P)                                                                                          \
    {                                                                                                                  \
        CLR8_PREFETCH_BLOCK(P)                                                                                         \
        __builtin_prefetch((__global const char*)(P) + 192);                                                           \
    }
#endif
#endif
#ifndef CLR8_PREFETCH_NODE
/* empty blocks, not nothing: the macros stand as whole statements (a loop body in
 * CLR8_PICK), and "for (...)" with no statement after it does not compile */
#define CLR8_PREFETCH_NODE(P) {}
#define CLR8_PREFETCH_BLOCK(P) {}
#endif

/* popcount and clz of the lane masks (8 bits), except under Oclgrind, which lacks
 * the llvm.ctpop / llvm.ctlz they become (common/builtins.h): bit tricks there. */
#ifdef CLR_OCLGRIND
inline int bvh8_popcount(uint x) /* x < 256; a plain bit sum: LLVM recognises the SWAR form as ctpop */
{
    return (int)((x & 1u) + ((x >> 1) & 1u) + ((x >> 2) & 1u) + ((x >> 3) & 1u) + ((x >> 4) & 1u) +
                 ((x >> 5) & 1u) + ((x >> 6) & 1u) + ((x >> 7) & 1u));
}
inline int bvh8_clz(uint x) /* x < 256 */
{
    int n = 24;
    if (!(x & 0xf0u)) { n += 4; x <<= 4; }
    if (!(x & 0xc0u)) { n += 2; x <<= 2; }
    if (!(x & 0x80u)) { n += 1; x <<= 1; }
    return (x & 0x80u) ? n : 32;
}
#else
#define bvh8_popcount(x) popcount(x)
#define bvh8_clz(x) clz(x)
#endif

/* One layer of compare-exchanges: each lane meets lane P of k; lanes in M keep the
 * larger key, the others the smaller (bitwise blend: no select on 8-vectors). */
#define CLR8_CX(K, P, M)                                                                                               \
    {                                                                                                                  \
        int8 p_ = (K).P, m_ = (int8)M;                                                                                 \
        (K) = (min((K), p_) & ~m_) | (max((K), p_) & m_);                                                              \
    }

/* Sort eight int keys ascending: Batcher's odd-even merge network, 19 comparators in
 * six layers, branch-free. */
inline int8 bvh8_sort8(int8 k)
{
    CLR8_CX(k, s10325476, (0, -1, 0, -1, 0, -1, 0, -1));
    CLR8_CX(k, s23016745, (0, 0, -1, -1, 0, 0, -1, -1));
    CLR8_CX(k, s02134657, (0, 0, -1, 0, 0, 0, -1, 0));
    CLR8_CX(k, s45670123, (0, 0, 0, 0, -1, -1, -1, -1));
    CLR8_CX(k, s01452367, (0, 0, 0, 0, -1, -1, 0, 0));
    CLR8_CX(k, s02143657, (0, 0, -1, 0, -1, 0, -1, 0));
    return k;
}
#undef CLR8_CX

/* Per-ray constants of the leaf test: BvhRay, the permuted axes (kx, ky, kz) =
 * (kz + 1, kz + 2, kz) mod 3 as in bvh_permute, and the origin's coordinates on them. */
typedef struct {
    BvhRay r;
    int kx, ky;
    float ox, oy, oz;
} Bvh8Ray;

/* bvh_triangle4 on two Triangle4 blocks at once, b0 in lanes 0-3 and b1 in lanes
 * 4-7: one 8-wide operation where two 4-wide ones were, so a leaf of two blocks
 * costs one test (99 k / 1 M triangles: one-bounce 1.04-1.14x, occlusion
 * 1.06-1.10x, random and primary 1.0x). The triangles are already lanes, and the
 * permuted coordinates are read at offsets picked per ray instead of selected, so
 * every lane computes exactly bvh_triangle4's values (p - org per coordinate, then
 * the same expressions in the same order, FP_CONTRACT off, the same fp64 retry).
 * Lanes with id < 0 are unused, and so are lanes 4-7 when two is false (b1 may
 * then repeat b0); the edge test itself is triangle.h's bvh_edges8. Returns the mask of
 * lanes hit in (0, tmax). */
inline int8 bvh8_triangle8(Bvh8Ray q, __global const Triangle4* restrict b0, __global const Triangle4* restrict b1,
                           bool two, float tmax, float8* tt_out, float8* det_out, float8* v_out, float8* w_out)
{
#pragma OPENCL FP_CONTRACT OFF
    __global const float4* p = b0->p;
    __global const float4* u = b1->p;
    BvhRay r = q.r;
#define CLR8_P(K) ((float8)(p[K], u[K]))
    float8 PZ0 = CLR8_P(r.kz) - q.oz, PZ1 = CLR8_P(3 + r.kz) - q.oz, PZ2 = CLR8_P(6 + r.kz) - q.oz;
    float8 ax = (CLR8_P(q.kx) - q.ox) - r.sx * PZ0;
    float8 bx = (CLR8_P(3 + q.kx) - q.ox) - r.sx * PZ1;
    float8 cx = (CLR8_P(6 + q.kx) - q.ox) - r.sx * PZ2;
    float8 ay = (CLR8_P(q.ky) - q.oy) - r.sy * PZ0;
    float8 by = (CLR8_P(3 + q.ky) - q.oy) - r.sy * PZ1;
    float8 cy = (CLR8_P(6 + q.ky) - q.oy) - r.sy * PZ2;
#undef CLR8_P
    int8 valid = (int8)(b0->id >= 0, (b1->id >= 0) & (int4)(two ? -1 : 0));
    return bvh_edges8(r, ax, bx, cx, ay, by, cy, PZ0, PZ1, PZ2, valid, tmax, tt_out, det_out, v_out, w_out);
}

/* Visit child node C next: prefetch it and the first (up to 4) of its own leaf
 * blocks, from the lane's hint HINT, so that their misses overlap the node's
 * (1 M triangles: 1.06-1.23x; 99 k random 1.12x). */
#define CLR8_PICK(C, HINT)                                                                                             \
    {                                                                                                                  \
        next = (C);                                                                                                    \
        CLR8_PREFETCH_NODE(nodes + next)                                                                               \
        uint hint_ = (HINT);                                                                                           \
        __global const Triangle4* pb_ = blocks + (hint_ >> 4);                                                         \
        uint np_ = min(hint_ & 15u, 4u);                                                                               \
        for (uint i_ = 0; i_ < np_; ++i_)                                                                              \
            CLR8_PREFETCH_BLOCK(pb_ + i_)                                                                              \
    }

/* Closest hit among the NB Triangle4 blocks at BLK, tested two at a time: lanes
 * accepted one by one against best in lane order (block by block, as if tested one
 * at a time: the second block's lanes were masked against the older best, and the
 * accept compares them with the newer one), with bvh_traverse's CLR_ACCEPT test, so
 * ties within a block go as in the reference; updates best, fb1, fb2, found of
 * bvh8_traverse. Only the lanes hit are visited, by a loop over the set bits of the
 * mask (mostly one), their values taken out by shuffle: a branch per lane, eight per
 * test, each taken at a random lane, cost 1.03x on random and 1.06x on primary rays.
 * A macro: the same code as an inline function with pointer outputs ran 10-15 %
 * slower. */
#define CLR8_LEAF_CLOSEST(BLK, NB)                                                                                     \
    {                                                                                                                  \
        __global const Triangle4* blk_ = (BLK);                                                                        \
        uint nb_ = (NB);                                                                                               \
        for (uint i_ = 0; i_ < nb_; i_ += 2) {                                                                         \
            float8 tt, det, vv, ww;                                                                                    \
            bool two_ = i_ + 1 < nb_;                                                                                  \
            __global const Triangle4* b1_ = blk_ + (two_ ? i_ + 1 : i_);                                               \
            uint mb_ = bvh_lane_bits8(bvh8_triangle8(q, blk_ + i_, b1_, two_, best, &tt, &det, &vv, &ww));             \
            if (!mb_)                                                                                                  \
                continue;                                                                                              \
            int8 id_ = (int8)(blk_[i_].id, b1_->id);                                                                   \
            do {                                                                                                       \
                uint l_ = 31 - bvh8_clz(mb_ & (0u - mb_));                                                             \
                mb_ &= mb_ - 1u;                                                                                       \
                uint8 s_ = (uint8)(l_);                                                                                \
                float tl_ = shuffle(tt, s_).s0, dl_ = shuffle(det, s_).s0;                                             \
                if (tl_ * (dl_ < 0.0f ? -1.0f : 1.0f) < best * fabs(dl_)) {                                            \
                    float invd = 1.0f / dl_;                                                                           \
                    best = tl_ * invd;                                                                                 \
                    fb1 = shuffle(vv, s_).s0 * invd;                                                                   \
                    fb2 = shuffle(ww, s_).s0 * invd;                                                                   \
                    found = shuffle(id_, s_).s0;                                                                       \
                }                                                                                                      \
            } while (mb_);                                                                                             \
        }                                                                                                              \
    }

CLR_FLATTEN inline bool bvh8_traverse(__global const Bvh8Node* restrict nodes,
                                      __global const Triangle4* restrict blocks, float3 org, float3 dir,
                                      float tmax, bool any_hit, Hit* hit, __global uint* errors)
{
    Bvh8Ray q;
    q.r = bvh_ray_setup(dir);
    q.kx = q.r.kz == 2 ? 0 : q.r.kz + 1;
    q.ky = q.r.kz == 0 ? 2 : q.r.kz - 1;
    float3 op = bvh_permute(org, q.r.kz);
    q.ox = op.x;
    q.oy = op.y;
    q.oz = op.z;
    float3 inv = 1.0f / dir;
    float8 ox = (float8)(org.x), oy = (float8)(org.y), oz = (float8)(org.z);
    float8 ix = (float8)(inv.x), iy = (float8)(inv.y), iz = (float8)(inv.z);
    /* near / far plane of each axis by the sign of dir (-0 counts as negative, as in
     * bvh_box2): float8 offsets into the node (bounds 0 .. 5) */
    int nx = signbit(dir.x) ? 3 : 0, ny = signbit(dir.y) ? 4 : 1, nz = signbit(dir.z) ? 5 : 2;
    int fx = nx ^ 3, fy = ((ny - 1) ^ 3) + 1, fz = ((nz - 2) ^ 3) + 2;
    CLR_BVH_TRAVERSAL_STATE(CLR_BVH8_TRAVERSAL_STACK, tmax);
    for (;;) {
        __global const float8* b = (__global const float8*)(nodes + node);
        /* slab test of the eight children, same arithmetic and NaN rule as bvh_box2:
         * ordered comparisons skip a NaN lane (origin on the slab plane of a
         * parallel axis), and far is scaled by 1 + 2*gamma(3). An empty lane's box
         * (+inf min, -inf max) gives near = +inf > far = -inf: never hit. */
        float8 tnx = (b[nx] - ox) * ix, tfx = (b[fx] - ox) * ix;
        float8 tny = (b[ny] - oy) * iy, tfy = (b[fy] - oy) * iy;
        float8 tnz = (b[nz] - oz) * iz, tfz = (b[fz] - oz) * iz;
        float8 tn = (float8)(0.0f), tf = (float8)(best);
        tn = tnx > tn ? tnx : tn;
        tf = tfx < tf ? tfx : tf;
        tn = tny > tn ? tny : tn;
        tf = tfy < tf ? tfy : tf;
        tn = tnz > tn ? tnz : tn;
        tf = tfz < tf ? tfz : tf;
        int8 h = tn <= tf * 1.00000036f;
        int next = -1;
        float next_t = 0.0f;
        /* a lane mask, not any(): PoCL turns any() on an int8 into four branches
         * (a lane count instead: 1.05-1.11x; this mask and popcount: 1.04-1.07x more) */
        uint hm = bvh_lane_bits8(h);
        if (any_hit && hm != 0) {
            /* any hit ends the ray, so no order is needed (no keys, no sort:
             * 1.16-1.19x): the leaves hit are tested first, then the first inner
             * child hit is next (prefetched with its leaf blocks) and the others
             * are pushed, all in lane order (bits of the masks) */
            __global const int* child = (__global const int*)(b + 6);
            __global const uint* count = (__global const uint*)(b + 7);
            uint lm = hm & bvh_lane_bits8(as_int8(b[6]));
            uint im = hm & ~lm;
            while (lm) {
                int lane = 31 - bvh8_clz(lm & (0u - lm));
                lm &= lm - 1u;
                __global const Triangle4* blk = blocks + ~child[lane];
                uint nb = count[lane];
                for (uint i = 0; i < nb; i += 2) {
                    float8 tt, det, vv, ww;
                    bool two = i + 1 < nb;
                    __global const Triangle4* b1 = blk + (two ? i + 1 : i);
                    uint mb = bvh_lane_bits8(bvh8_triangle8(q, blk + i, b1, two, best, &tt, &det, &vv, &ww));
                    if (mb) {
                        int l = 31 - bvh8_clz(mb & (0u - mb));
                        __global const Triangle4* bl = l < 4 ? blk + i : b1;
                        float8 inv8 = 1.0f / det;
                        float8 t8 = tt * inv8, v8 = vv * inv8, w8 = ww * inv8;
                        float tmp[8];
                        vstore8(t8, 0, tmp);
                        best = tmp[l];
                        vstore8(v8, 0, tmp);
                        fb1 = tmp[l];
                        vstore8(w8, 0, tmp);
                        fb2 = tmp[l];
                        found = ((__global const int*)&bl->id)[l & 3];
                        goto done;
                    }
                }
            }
            if (im) {
                int lane = 31 - bvh8_clz(im & (0u - im));
                im &= im - 1u;
                CLR8_PICK(child[lane], count[lane])
                while (im) {
                    lane = 31 - bvh8_clz(im & (0u - im));
                    im &= im - 1u;
                    int c = child[lane];
                    CLR8_PREFETCH_NODE(nodes + c)
                    if (sp < CLR_BVH8_TRAVERSAL_STACK) {
                        stack[sp] = c;
                        stack_t[sp] = 0.0f;
                        ++sp;
                    } else {
                        overflow = true;
                    }
                }
            }
        } else if (hm != 0 && (hm & (hm - 1u)) == 0) {
            /* the most common case, one child hit: no keys (1.02-1.06x) */
            int lane = 31 - bvh8_clz(hm);
            __global const int* child = (__global const int*)(b + 6);
            __global const uint* count = (__global const uint*)(b + 7);
            int c = child[lane];
            if (c >= 0) {
                CLR8_PICK(c, count[lane])
            } else {
                CLR8_LEAF_CLOSEST(blocks + ~c, count[lane])
            }
        } else if (hm != 0) {
            int nh = bvh8_popcount(hm);
            __global const int* child = (__global const int*)(b + 6);
            __global const uint* count = (__global const uint*)(b + 7);
            /* keys: entry distance (>= 0, so its bits order as ints) with the lane in
             * the three low bits (t rounded down by <= 7 ulps: culling stays
             * conservative); missed lanes are INT_MAX and sort last */
            int8 key = select((int8)(INT_MAX), (as_int8(tn) & (int8)(~7)) | (int8)(0, 1, 2, 3, 4, 5, 6, 7), h);
            int ni = bvh8_popcount(hm & ~bvh_lane_bits8(as_int8(b[6]))); /* inner children hit */
            if (nh == 2) { /* two keys: their min and max, no network (1.02x) */
                int ka = shuffle(key, (uint8)(31 - bvh8_clz(hm & (0u - hm)))).s0;
                int kb = shuffle(key, (uint8)(31 - bvh8_clz(hm))).s0;
                key.s0 = min(ka, kb);
                key.s1 = max(ka, kb);
                key.s2 = INT_MAX;
            } else {
                key = bvh8_sort8(key);
            }
            /* inner children after the nearest go to stack slots sp + ni - 2 down to
             * sp, so that the nearer is popped first */
            int k = 0;
            for (;;) {
                int kj = key.s0;
                if (kj == INT_MAX)
                    break;
                key = key.s12345670;
                key.s7 = INT_MAX;
                int lane = kj & 7;
                float tc = as_float(kj & ~7);
                int c = child[lane];
                if (c >= 0) {
                    if (k == 0) {
                        CLR8_PICK(c, count[lane])
                        next_t = tc;
                    } else {
                        CLR8_PREFETCH_NODE(nodes + c)
                        int pos = sp + ni - 1 - k;
                        if (pos < CLR_BVH8_TRAVERSAL_STACK) {
                            stack[pos] = c;
                            stack_t[pos] = tc;
                        } else {
                            overflow = true;
                        }
                    }
                    ++k;
                    continue;
                }
                if (tc > best)
                    continue;
                CLR8_LEAF_CLOSEST(blocks + ~c, count[lane])
            }
            if (ni > 1)
                sp = min(sp + ni - 1, CLR_BVH8_TRAVERSAL_STACK);
            if (next_t > best)
                next = -1;
        }
        if (next >= 0) {
            node = next;
            continue;
        }
        node = bvh_pop(stack, stack_t, &sp, best);
        if (node < 0)
            break;
    }
done:
#undef CLR8_LEAF_CLOSEST
#undef CLR8_PICK
    return bvh_hit_out(hit, best, fb1, fb2, found, overflow, errors);
}

/* bvh8_intersect, bvh8_occluded, bvh8_visible: the interface in scene/bvh.h */
CLR_BVH_QUERIES(bvh8, Bvh8Node, Triangle4)

#endif
