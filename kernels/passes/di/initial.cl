/* Initial candidates (docs/algorithm.md §2.1): N_L light samples and N_B BSDF samples,
 * combined by one-sample MIS with the mixture pdf
 *   p_mix(y) = (N_L p_light(y) + N_B p_bsdf(y)) / (N_L + N_B)   (area measure),
 * streamed into one reservoir with w = p-hat(y) / (M p_mix(y)), M = N_L + N_B.
 * Then W = sum(w) / p-hat(Y), confidence 1. Optional visibility reuse traces a
 * shadow ray to the pick and sets W = 0 when it is occluded.
 *
 * Candidate visibility (InitialParams.candidate_visibility): every candidate with
 * p-hat(y) > 0 gets a shadow ray, and the stream targets p-hat_V(y) = p-hat(y) V(y):
 *   w_j = p-hat(y_j) V(y_j) / (M p_mix(y_j)),   W = sum_j w_j / p-hat_V(Y).
 * RIS with this target estimates, with f(Y) W, the pixel's direct light
 * int f(y) dA(y) over emitter area (counting measure for punctual lights), because
 * the sources (p_mix, from the light sampler and the BSDF) are positive wherever
 * p-hat_V > 0, and f (the unshadowed contribution, whose luminance is p-hat, times
 * V) vanishes outside supp p-hat_V:
 * E[f(Y) W] = int_{supp p-hat_V} f dA = int f dA. The target's support shrinks to
 * the visible set, so the output is a UCW for supp p-hat_V only; a combine that
 * reuses it must evaluate the same p-hat_V in its MIS weights (temporal_visibility,
 * spatial_visibility: restir/di/gris.h), and a mutation must target p-hat V
 * (mutation_visibility); clrestir.knobs.bias_status says which combinations those
 * are. Every visible candidate can be picked, so the reservoir is empty only when no
 * candidate is visible, and its pick carries CLR_RES_VISIBLE (the ray shade.cl and
 * the combines would trace from this pixel to this point was traced here: V = 1).
 * BSDF candidates are found in the emitter BVH alone (below), so their hit does not
 * imply V = 1 in the full scene: they get the same shadow ray as light candidates.
 * Negative control CLR_TEST_CANDVIS_SUM_WITHOUT_V: occluded candidates still add
 * p-hat / (M p_mix) to sum(w) but cannot be picked, i.e. W's numerator uses p-hat,
 * not p-hat V: W is too large by the occluded weight (biased bright in penumbrae).
 *
 * Disocclusion boost (InitialParams.disocclusion_light_candidates, RTXDI's boost of
 * pixels without history, here on the initial candidates): where temporal reuse will
 * find no history this frame (temporal_history, restir/di/gris.h: the temporal pass's
 * own G-buffer test), N_L is the boost instead. RIS is unbiased for any candidate
 * count fixed before the candidates are drawn; this one is a function of this and the
 * previous frame's G-buffers, never of a sample, and every candidate's weight uses the
 * pixel's own M = N_L + N_B in p_mix, so E[f(Y) W] is the direct light whatever N_L a
 * pixel drew. The confidence stays 1: the MIS weights need confidences fixed before
 * sampling, not equal to the candidate count. Why: such a pixel has only this frame's
 * candidates and what spatial reuse brings; on city-block (640x360, 16 frames) the
 * 1.3 % of lit pixels left with confidence <= 4 held 59 % of the black pixels.
 * Negative control CLR_TEST_BOOST_ON_EMPTY: the boost decided by the candidates, a
 * second, boosted draw only where the first N_L found nothing. Its expectation is
 * I + P(empty) I (the second draw is independent of the first, which contributes 0
 * when empty): biased bright where all candidates can miss
 * (tests/di/test_disocclusion_boost.py rejects it).
 *
 * BSDF candidates are traced against the emitters alone (a BVH over emissive
 * triangles), ignoring other occluders. That makes the BSDF strategy a sampler of
 * emitter points with density p_bsdf(y) = p_omega * |cos theta_y| / d^2 wherever y
 * is the first emitter along its direction, the same density the light candidates'
 * mixture weights assume. Tracing the full scene instead would give the BSDF
 * strategy density p_bsdf(y) V(y), the weights would not sum to 1 at occluded
 * points, and W would be biased for neighbours that see those points (they reuse
 * it). Residual: an emitter hidden behind another front-facing emitter.
 * One work item per (pixel, sample): item = sample * pixels + pixel. */
#include "clr_layout.h"
#include "common/math.h"
#include "common/rng.h"
#include "scene/bvh8.h"
#include "scene/light_bvh.h"
#include "restir/di/gris.h"
#include "restir/di/reservoir.h"
#include "restir/di/target.h"

/* Candidate visibility for one candidate y of RIS weight w > 0: true if y is occluded,
 * so its weight under p-hat_V is 0 and it is not streamed. V comes from target_visible
 * (restir/di/target.h): the same ray, with the same offsets, that shade.cl and
 * restir/di/gris.h trace to this light point, so CLR_RES_VISIBLE set from it means what
 * they would find. The negative control (sum_without_v) still adds an occluded
 * candidate's w = p-hat / (M p_mix) to sum(w). */
inline bool candidate_occluded(Reservoir* r, float w, int sum_without_v, ShadingPoint sp, LightPoint lp,
                               __global const Bvh8Node* nodes, __global const Triangle4* blocks,
                               __global uint* errors)
{
    if (target_visible(w, sp, lp, nodes, blocks, errors) > 0.0f)
        return false;
    if (sum_without_v && clr_finite(w))
        r->weight_sum += w; /* negative control: p-hat instead of p-hat V in sum(w) */
    return true;
}

/* CLR_INITIAL_SCALAR (tests/di/test_initial_lanes.py only): the scalar loop everywhere,
 * the reference the lanes are compared with bit for bit. */
#if CLR_LIGHT_KINDS == CLR_LIGHT_KIND_TRIANGLES && !CLR_BSDF_HAS(CLR_BSDF_METALLIC_ROUGHNESS) &&                   \
    !defined(CLR_INITIAL_SCALAR)
#define CLR_INITIAL_LANES 1
/* dot(a, b) of float3s as PoCL computes it, (a.x b.x + a.y b.y) + a.z b.z with no fused
 * multiply-add (separate statements: nothing to contract), on scalars. */
inline float lane_dot(float ax, float ay, float az, float bx, float by, float bz)
{
    float x = ax * bx;
    float y = ay * by;
    float z = az * bz;
    return (x + y) + z;
}

/* The weights of eight light candidates at once (power sampler, triangle lights,
 * Lambert BSDF: the only code these scenes compile), in structure-of-arrays form so
 * that the compiler can run the eight as vector lanes: the loads (alias column, Light
 * record) in a first loop, then straight-line arithmetic over the arrays. Every lane
 * computes what light_sample, target_of, bsdf_pdf_area and the mixture weight compute
 * for its candidate, operation for operation (the dots as PoCL's dot: lane_dot); an
 * invalid light point (pick outside the table, zero area) gets w = 0 there as it gets
 * p-hat = 0 in light_at. Draws: eight consecutive rng_next4, of which the caller keeps
 * n (it advances the stream by n). */
inline void initial_light_lanes(ShadingPoint sp, Rng rng, uint count, __global const Light* lights,
                                __global const AliasEntry* alias, float nlf, float nbf, float m, float* cw,
                                float* ct, int* cl, float* cu, float* cvv, float* crnd)
{
    float ax[8], ay[8], az[8], e1x[8], e1y[8], e1z[8], e2x[8], e2y[8], e2z[8], nx[8], ny[8], nz[8];
    float er[8], eg[8], eb[8], pdf[8], uu[8];
    int ok[8], two_sided[8];
    /* the eight rng_next4 draws: clr_pcg4d of the keys (x, y, z, w + 1 + j), as eight
     * lanes of one structure-of-arrays hash (integer operations: the same bits) */
    uint8 hx = (uint8)(rng.key.x), hy = (uint8)(rng.key.y), hz = (uint8)(rng.key.z);
    uint8 hw = (uint8)(rng.key.w) + (uint8)(1u, 2u, 3u, 4u, 5u, 6u, 7u, 8u);
    clr_pcg4d8(&hx, &hy, &hz, &hw);
    float ux8[8], uy8[8], uz8[8], uw8[8];
    vstore8(convert_float8(hx >> 8u) * (1.0f / 16777216.0f), 0, ux8);
    vstore8(convert_float8(hy >> 8u) * (1.0f / 16777216.0f), 0, uy8);
    vstore8(convert_float8(hz >> 8u) * (1.0f / 16777216.0f), 0, uz8);
    vstore8(convert_float8(hw >> 8u) * (1.0f / 16777216.0f), 0, uw8);
    for (int j = 0; j < 8; ++j) {
        float4 u = (float4)(ux8[j], uy8[j], uz8[j], uw8[j]);
        uint col = min((uint)(u.x * (float)count), count - 1u);
        float thr = alias[col].threshold;
        uint other = alias[col].alias;
        bool stay = u.y < thr;
        /* the column or its alias without a branch (the coin is unpredictable) */
        uint pick = col ^ ((col ^ other) & (stay ? 0u : ~0u));
        float uy = (stay ? u.y : u.y - thr) / (stay ? thr : 1.0f - thr);
        uy = clamp(uy, 0.0f, CLR_ONE_MINUS_EPS);
        uint li = pick < count ? pick : 0u;
        Light L = lights[li];
        ok[j] = pick < count && L.kind == CLR_LIGHT_TRIANGLE && L.area > 0.0f;
        pdf[j] = alias[li].pmf / L.area;
        ax[j] = L.p0.x; ay[j] = L.p0.y; az[j] = L.p0.z;
        e1x[j] = L.p1.x - L.p0.x; e1y[j] = L.p1.y - L.p0.y; e1z[j] = L.p1.z - L.p0.z;
        e2x[j] = L.p2.x - L.p0.x; e2y[j] = L.p2.y - L.p0.y; e2z[j] = L.p2.z - L.p0.z;
        nx[j] = L.p0.w; ny[j] = L.p1.w; nz[j] = L.p2.w;
        er[j] = L.emission.x; eg[j] = L.emission.y; eb[j] = L.emission.z;
        two_sided[j] = (L.flags & CLR_LIGHT_DOUBLE_SIDED) != 0u;
        uu[j] = uy;
        cl[j] = (int)pick;
        cu[j] = uy;
        cvv[j] = u.z;
        crnd[j] = u.w;
    }
    float bcr = sp.m.base_color.x, bcg = sp.m.base_color.y, bcb = sp.m.base_color.z;
    bool sp_ok = sp.valid && sp.lo.z > 0.0f;
    for (int j = 0; j < 8; ++j) {
        /* triangle_warp: p0 + b1 (p1 - p0) + b2 (p2 - p0) */
        float sq = sqrt(uu[j]);
        float b1 = cvv[j] * sq;
        float b2 = sq - b1;
        float px = ax[j] + b1 * e1x[j] + b2 * e2x[j];
        float py = ay[j] + b1 * e1y[j] + b2 * e2y[j];
        float pz = az[j] + b1 * e1z[j] + b2 * e2z[j];
        /* target_rgb */
        float dx = px - sp.p.x, dy = py - sp.p.y, dz = pz - sp.p.z;
        float d2 = fmax(lane_dot(dx, dy, dz, dx, dy, dz), CLR_MIN_DIST2);
        float rs = rsqrt(d2);
        float wx = dx * rs, wy = dy * rs, wz = dz * rs;
        float c = lane_dot(nx[j], ny[j], nz[j], sp.p.x - px, sp.p.y - py, sp.p.z - pz);
        bool faces = two_sided[j] ? c != 0.0f : c > 0.0f; /* light_emission_towards */
        bool valid = ok[j] && pdf[j] > 0.0f;
        float ler = valid && faces ? er[j] : 0.0f;
        float leg = valid && faces ? eg[j] : 0.0f;
        float leb = valid && faces ? eb[j] : 0.0f;
        float cosl = fabs(lane_dot(nx[j], ny[j], nz[j], wx, wy, wz));
        float g = cosl / d2;
        float liz = lane_dot(wx, wy, wz, sp.ns.x, sp.ns.y, sp.ns.z);
        float fr = bcr * (CLR_INV_PI * liz) * ler * g;
        float fg = bcg * (CLR_INV_PI * liz) * leg * g;
        float fb = bcb * (CLR_INV_PI * liz) * leb * g;
        bool lit = sp_ok && valid && lane_dot(wx, wy, wz, sp.ng.x, sp.ng.y, sp.ng.z) > 0.0f && liz > 0.0f &&
                   clr_finite(fr) && clr_finite(fg) && clr_finite(fb);
        fr = lit ? fr : 0.0f;
        fg = lit ? fg : 0.0f;
        fb = lit ? fb : 0.0f;
        float t = 0.2126f * fr + 0.7152f * fg + 0.0722f * fb; /* clr_luminance */
        /* bsdf_pdf_area: the cosine-sampling pdf li.z / pi, 0 below either hemisphere */
        float pb = (sp.lo.z > 0.0f && liz > 0.0f) ? liz * CLR_INV_PI : 0.0f;
        float pa = pb * cosl / d2;
        float lpdf = valid ? pdf[j] : 0.0f;
        float p_mix = (nlf * lpdf + nbf * pa) / m;
        float w = p_mix > 0.0f ? t / (m * p_mix) : 0.0f;
        cw[j] = t > 0.0f ? w : 0.0f;
        ct[j] = t;
    }
}
#endif

/* The N_L light and N_B BSDF candidates of one (pixel, sample) streamed into *r.
 * `cv` (candidate visibility) is a constant at both calls in initial_candidates:
 * inlined twice, the cv = 0 copy drops what only a shadow ray reads (light_at's
 * ray-end offset and slope: an error bound with a square root and a division, per
 * candidate), which the compiler cannot do while cv is a run-time value. Same
 * operations on the same values in both copies: the same bits as one loop. */
CLR_ALWAYS_INLINE inline void initial_stream(Reservoir* r, const uint cv, ShadingPoint sp, Rng* rng,
                                             __global const Bvh8Node* nodes, __global const Triangle4* blocks,
                                             __global const Bvh8Node* light_nodes,
                                             __global const Triangle4* light_blocks,
                                             __global const int* light_tri_light, __global const Light* lights,
                                             __global const AliasEntry* alias,
                                             __global const LightBvhNode* light_tree,
                                             __global const InitialParams* initial, uint nl, __global uint* errors,
                                             __global const FrameParams* params)
{
    uint nb = initial->bsdf_candidates;
    float m = (float)(nl + nb);
    uint ls = light_sampler_mode(params);
    int sum_without_v = cv && (params->test_flags & CLR_TEST_CANDVIS_SUM_WITHOUT_V);

    /* Without candidate visibility the light candidates go in two phases, eight at a
     * time: their weights first, then the streaming. The weights of different
     * candidates do not depend on each other, so the core overlaps their long chains
     * of loads, divisions and square roots, which the streaming's data-dependent
     * branches (the pick is a coin flip) otherwise cut short. A candidate with
     * t = 0 streams w = 0, which reservoir_stream ignores, as the loop below skips it:
     * the same picks and sums, bit for bit. */
    uint nl_split = cv ? 0u : nl;
    for (uint i0 = 0; i0 < nl_split; i0 += 8u) {
        uint n = min(nl_split - i0, 8u);
        float cw[8], ct[8], cu[8], cvv[8], crnd[8];
        int cl[8];
#ifdef CLR_INITIAL_LANES
        if (ls == CLR_LIGHT_SAMPLER_POWER) {
            initial_light_lanes(sp, *rng, params->light_count, lights, alias, (float)nl, (float)nb, m, cw, ct, cl,
                                cu, cvv, crnd);
            rng->key.w += n; /* the n draws of rng_next4 the lanes used */
        } else
#endif
        for (uint j = 0; j < n; ++j) {
            float4 u = rng_next4(rng); /* xyz: the light point, w: the resampling decision */
            LightPoint lp = light_sampler_sample(ls, light_tree, lights, alias, params->light_count,
                                                 sp.p, sp.ng, u.xyz);
            float t = target_of(sp, lights, lp);
            float p_mix = ((float)nl * lp.pdf + (float)nb * bsdf_pdf_area(sp, lp)) / m;
            float w = p_mix > 0.0f ? t / (m * p_mix) : 0.0f;
            cw[j] = t > 0.0f ? w : 0.0f;
            ct[j] = t;
            cl[j] = lp.light;
            cu[j] = lp.u;
            cvv[j] = lp.v;
            crnd[j] = u.w;
        }
        for (uint j = 0; j < n; ++j)
            reservoir_stream(r, cw[j], cl[j], cu[j], cvv[j], ct[j], crnd[j]);
    }
    for (uint i = 0; i < (cv ? nl : 0u); ++i) {
        float4 u = rng_next4(rng); /* xyz: the light point, w: the resampling decision */
        /* light_sampler: power (alias table) or bvh (pmf at this shading point); lp.pdf is its pdf */
        LightPoint lp = light_sampler_sample(ls, light_tree, lights, alias, params->light_count,
                                             sp.p, sp.ng, u.xyz);
        float t = target_of(sp, lights, lp);
        float rnd = u.w;
        if (!(t > 0.0f))
            continue; /* w = 0: nothing to stream, and no pdf to evaluate */
        float p_mix = ((float)nl * lp.pdf + (float)nb * bsdf_pdf_area(sp, lp)) / m;
        float w = p_mix > 0.0f ? t / (m * p_mix) : 0.0f;
        if (cv && w > 0.0f && candidate_occluded(r, w, sum_without_v, sp, lp, nodes, blocks, errors))
            continue; /* p-hat_V(y) = 0: w = 0 */
        reservoir_stream(r, w, lp.light, lp.u, lp.v, t, rnd);
    }
#if CLR_LIGHT_KINDS & 1
    for (uint i = 0; i < nb; ++i) {
        float pdf_w;
        float4 u = rng_next4(rng); /* xyz: the direction and lobe, w: the resampling decision */
        float3 wi = bsdf_sample(sp.m, sp.ns, sp.wo, u.xyz, &pdf_w);
        float rnd = u.w;
        if (!(pdf_w > 0.0f) || dot(wi, sp.ng) <= 0.0f)
            continue;
        Hit hit;
        CLR_COUNT_RAY(errors, CLR_RAYS_EMITTER); /* the emitter tree's ray, also in CLOSEST */
        if (!bvh8_intersect(light_nodes, light_blocks, ray_offset(sp.p, sp.ng, sp.offset), wi, INFINITY, &hit, errors))
            continue;
        int light = light_tri_light[hit.triangle];
        if (light < 0)
            continue;
        float2 uv = triangle_unwarp(hit.b1, hit.b2);
        LightPoint lp = light_at(lights, alias, light, uv.x, uv.y);
        float t = target_of(sp, lights, lp);
        /* the light strategy's pdf of this point at sp: 0 where it cannot produce it
         * (bvh: a culled subtree), and then the BSDF strategy's weight is 1 */
        float pl = light_sampler_pdf(ls, light_tree, lights, alias, params->light_count, lp, sp.p, sp.ng);
        float p_mix = ((float)nl * pl + (float)nb * bsdf_pdf_area(sp, lp)) / m;
        float w = (t > 0.0f && p_mix > 0.0f) ? t / (m * p_mix) : 0.0f;
        if (cv && w > 0.0f && candidate_occluded(r, w, sum_without_v, sp, lp, nodes, blocks, errors))
            continue; /* p-hat_V(y) = 0: w = 0 */
        reservoir_stream(r, w, lp.light, lp.u, lp.v, t, rnd);
    }
#endif
}

/* initial_stream with candidate visibility cv (a run-time value here), nl light candidates. */
inline void initial_run(Reservoir* r, uint cv, ShadingPoint sp, Rng* rng, __global const Bvh8Node* nodes,
                        __global const Triangle4* blocks, __global const Bvh8Node* light_nodes,
                        __global const Triangle4* light_blocks, __global const int* light_tri_light,
                        __global const Light* lights, __global const AliasEntry* alias,
                        __global const LightBvhNode* light_tree, __global const InitialParams* initial, uint nl,
                        __global uint* errors, __global const FrameParams* params)
{
    if (cv)
        initial_stream(r, 1u, sp, rng, nodes, blocks, light_nodes, light_blocks, light_tri_light, lights, alias,
                       light_tree, initial, nl, errors, params);
    else
        initial_stream(r, 0u, sp, rng, nodes, blocks, light_nodes, light_blocks, light_tri_light, lights, alias,
                       light_tree, initial, nl, errors, params);
}

CLR_PASS_KERNEL void initial_candidates(__global const Bvh8Node* nodes, __global const Triangle4* blocks,
                                 __global const Bvh8Node* light_nodes, __global const Triangle4* light_blocks,
                                 __global const int* light_tri_light, __global const Light* lights,
                                 __global const AliasEntry* alias, __global const LightBvhNode* light_tree,
                                 __global const Surface* surfaces, __global const Surface* prev_surfaces,
                                 __global Reservoir* reservoirs, __global const InitialParams* initial,
                                 __global const TemporalParams* temporal, __global uint* errors,
                                 __global const FrameParams* params)
{
    SampleItem it;
    if (!sample_item(params, &it))
        return;
    uint item = it.item, pixel = it.pixel, sample = it.sample, pixels = it.pixels;
    ShadingPoint sp = shading_point(&surfaces[pixel], params->cam_origin.xyz);
    Reservoir r = reservoir_empty();
    r.confidence = 1.0f;
    if (!sp.valid || params->light_count == 0) {
        reservoirs[item] = r;
        return;
    }
    Rng rng = rng_init_sub(params->seed, pixel, params->frame, CLR_PASS_INITIAL, sample);
    uint nl = initial->light_candidates, boost = initial->disocclusion_light_candidates;
    uint unused_prev;
    bool disoccluded = boost > nl && initial->temporal && params->frame > 0u &&
                       !temporal_history(params, pixel, sp, surfaces[pixel].motion, prev_surfaces, temporal,
                                         &unused_prev);
    bool on_empty = (params->test_flags & CLR_TEST_BOOST_ON_EMPTY) != 0u; /* negative control only */
    uint cv = initial->candidate_visibility;
    /* the disocclusion boost (module comment): N_L = boost where temporal reuse will find no history */
    initial_run(&r, cv, sp, &rng, nodes, blocks, light_nodes, light_blocks, light_tri_light, lights, alias,
                light_tree, initial, disoccluded && !on_empty ? boost : nl, errors, params);
    if (disoccluded && on_empty && r.light < 0) {
        /* negative control: a second, boosted draw only where the first found nothing */
        r = reservoir_empty();
        r.confidence = 1.0f;
        initial_run(&r, cv, sp, &rng, nodes, blocks, light_nodes, light_blocks, light_tri_light, lights, alias,
                    light_tree, initial, boost, errors, params);
    }
    reservoir_finalize(&r);
    if (cv) {
        /* every streamed candidate had V = 1: `target` is p-hat_V(Y), and the
         * visibility_reuse ray below would find the same V = 1 */
        r.flags = r.light >= 0 ? CLR_RES_VISIBLE : 0u;
    } else if (initial->visibility_reuse && r.light >= 0) {
        LightPoint lp = light_at(lights, alias, r.light, r.u, r.v);
        if (!bvh8_visible(nodes, blocks, sp.p, sp.ng, sp.offset, lp.position, lp.normal, lp.offset, lp.slope,
                          errors)) {
            r.ucw = 0.0f; /* f(Y) = 0 for this pixel, so E[f(Y) W] is unchanged */
            r.light = -1;
            r.target = 0.0f;
        } else {
            /* the support is now supp p-hat V: visibility-aware reuse reads `target`
             * as p-hat_V(Y) (restir/di/gris.h) */
            r.flags = CLR_RES_VISIBLE;
        }
    }
    reservoirs[item] = r;
}
