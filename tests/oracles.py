"""Independent float64 host formulas for the device code every estimator shares.

Written from the model the headers document (kernels/scene/bsdf.h, kernels/scene/
lights.h, kernels/restir/di/target.h) and from the papers, not from the device code:
world-space dot products instead of the device's tangent frame, float64 throughout.
The ReSTIR-vs-reference tests compare two estimators built on the same target_rgb,
light_at and bsdf_eval_cos, so a bug there moves both; these formulas are the
independent side (tests/scene/test_oracles.py). Each formula has keyword knobs that
reproduce a plausible bug (Schlick exponent, the light cosine, a GGX pdf factor):
the tests use them as negative controls the comparison must reject.
"""

from __future__ import annotations

import numpy as np

from clrestir.metrics import LUMINANCE_WEIGHTS

LUM = LUMINANCE_WEIGHTS  # Rec. 709 luminance
F0_DIELECTRIC = 0.04
MIN_ALPHA = 1e-3
MIN_DIST2 = 1e-12
MIN_COS = 1e-6


def _dot(a, b):
    return np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1)


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def schlick(f0, c, exponent=5):
    """Schlick's Fresnel F0 + (1 - F0)(1 - c)^5 (broadcast over RGB in the last axis)."""
    w = np.clip(1.0 - np.asarray(c, np.float64), 0.0, 1.0) ** exponent
    return f0 + (1.0 - f0) * w[..., None] if np.ndim(f0) and np.shape(f0)[-1] == 3 else f0 + (1.0 - f0) * w


def ggx_d(cos_h, a2):
    """Trowbridge-Reitz / GGX NDF per unit solid angle: a^2 / (pi (cos^2 (a^2 - 1) + 1)^2)."""
    c2 = cos_h * cos_h
    t = c2 * (a2 - 1.0) + 1.0
    return a2 / (np.pi * t * t)


def smith_lambda(cos_t, a2):
    """Smith Lambda of GGX: (-1 + sqrt(1 + a^2 tan^2 theta)) / 2 (Heitz 2014, eq. 72)."""
    tan2 = (1.0 - cos_t**2) / cos_t**2
    return 0.5 * (np.sqrt(1.0 + a2 * tan2) - 1.0)


def alpha_of(roughness):
    r = np.clip(np.asarray(roughness, np.float64), 0.0, 1.0)
    return np.maximum(r * r, MIN_ALPHA)


def bsdf_f_cos(base, metallic, roughness, n, wo, wi, ggx=True, schlick_exp=5):
    """f_r(wo, wi) cos(n, wi), RGB, (M, 3); 0 where wo or wi is below n.

    Lambert: base / pi. glTF metallic-roughness (ggx=True):
      f_spec = F(wo.h) D(h) G2(wo, wi) / (4 cos_o cos_i),  G2 = 1 / (1 + L(wo) + L(wi))
      f_diff = (1 - metallic) base / pi (1 - F_d(cos_o)) (1 - F_d(cos_i)),  F_d: F0 = 0.04
    """
    base = np.clip(np.asarray(base, np.float64), 0, 1)
    met = np.clip(np.asarray(metallic, np.float64), 0, 1)
    co, ci = _dot(n, wo), _dot(n, wi)
    ok = (co > 0) & (ci > 0)
    co_, ci_ = np.where(ok, co, 1.0), np.where(ok, ci, 1.0)
    if not ggx:
        f = base / np.pi * ci_[:, None]
        return np.where(ok[:, None], f, 0.0)
    a2 = alpha_of(roughness) ** 2
    h = _unit(np.asarray(wo, np.float64) + np.asarray(wi, np.float64))
    f0 = F0_DIELECTRIC * (1 - met[:, None]) + base * met[:, None]
    F = f0 + (1 - f0) * (np.clip(1 - _dot(wo, h), 0, 1) ** schlick_exp)[:, None]
    g2 = 1.0 / (1.0 + smith_lambda(co_, a2) + smith_lambda(ci_, a2))
    spec = F * (ggx_d(_dot(n, h), a2) * g2 / (4 * co_ * ci_))[:, None]
    fd = lambda c: F0_DIELECTRIC + (1 - F0_DIELECTRIC) * np.clip(1 - c, 0, 1) ** schlick_exp
    diff = (1 - met)[:, None] * base / np.pi * ((1 - fd(co_)) * (1 - fd(ci_)))[:, None]
    return np.where(ok[:, None], (spec + diff) * ci_[:, None], 0.0)


def spec_prob(base, metallic, cos_o, schlick_exp=5):
    """P(specular lobe) of bsdf_sample: lum(F(cos_o)) / (lum(F) + (1-m) lum(base)(1 - F_d(cos_o)))."""
    base = np.clip(np.asarray(base, np.float64), 0, 1)
    met = np.clip(np.asarray(metallic, np.float64), 0, 1)
    w = np.clip(1 - cos_o, 0, 1) ** schlick_exp
    f0 = F0_DIELECTRIC * (1 - met[:, None]) + base * met[:, None]
    spec = (f0 + (1 - f0) * w[:, None]) @ LUM
    diff = (1 - met) * (base @ LUM) * (1 - (F0_DIELECTRIC + (1 - F0_DIELECTRIC) * w))
    s = spec + diff
    return np.where(s > 0, spec / np.where(s > 0, s, 1), 1.0)


def bsdf_pdf(base, metallic, roughness, n, wo, wi, ggx=True, spec_pdf_scale=1.0):
    """Solid-angle pdf of bsdf_sample: P_spec G1(wo) D(h) / (4 cos_o) + (1 - P_spec) cos_i / pi
    (visible-normal sampling, Heitz 2018, times the reflection Jacobian 1 / (4 wo.h))."""
    co, ci = _dot(n, wo), _dot(n, wi)
    ok = (co > 0) & (ci > 0)
    co_, ci_ = np.where(ok, co, 1.0), np.where(ok, ci, 1.0)
    if not ggx:
        return np.where(ok, ci_ / np.pi, 0.0)
    a2 = alpha_of(roughness) ** 2
    h = _unit(np.asarray(wo, np.float64) + np.asarray(wi, np.float64))
    g1 = 1.0 / (1.0 + smith_lambda(co_, a2))
    p_spec = spec_pdf_scale * g1 * ggx_d(_dot(n, h), a2) / (4 * co_)
    ps = spec_prob(base, metallic, co_)
    return np.where(ok, ps * p_spec + (1 - ps) * ci_ / np.pi, 0.0)


def albedo(base, metallic, roughness, theta_deg, ggx=True, order=800, **kw):
    """Directional albedo int f_r cos dw over the hemisphere of n = z for wo at theta,
    by Gauss-Legendre in (cos theta_i, phi_i) (RGB)."""
    x, w = np.polynomial.legendre.leggauss(order)
    ct, wc = 0.5 * (x + 1), 0.5 * w
    ph, wp = np.pi * (x + 1), np.pi * w
    C, P = np.meshgrid(ct, ph, indexing="ij")
    s = np.sqrt(1 - C**2)
    wi = np.stack([s * np.cos(P), s * np.sin(P), C], -1).reshape(-1, 3)
    t = np.radians(theta_deg)
    wo = np.broadcast_to([np.sin(t), 0.0, np.cos(t)], wi.shape)
    n = np.broadcast_to([0.0, 0.0, 1.0], wi.shape)
    m = len(wi)
    f = bsdf_f_cos(np.broadcast_to(base, (m, 3)), np.full(m, metallic), np.full(m, roughness), n, wo, wi, ggx=ggx, **kw)
    return (f * np.outer(wc, wp).reshape(-1, 1)).sum(axis=0)


# --------------------------------------------------------------------------------------
# Lights: power, pmf, points, emission and pdfs (kernels/scene/lights.h)
def light_power(lights_spec):
    """Emitted power (luminance-weighted) of each light in `lights_spec`, a list of dicts:
    triangle: pi A lum(Le) (x2 double-sided); point: 4 pi lum(I);
    spot: 2 pi (1 - (cos_inner + cos_outer) / 2) lum(I) (the smooth falloff's mean solid angle)."""
    out = []
    for L in lights_spec:
        lum = float(np.dot(L["emission"], LUM))
        if L["kind"] == "triangle":
            area = 0.5 * np.linalg.norm(np.cross(L["p1"] - L["p0"], L["p2"] - L["p0"]))
            out.append(np.pi * area * lum * (2 if L["double_sided"] else 1))
        elif L["kind"] == "point":
            out.append(4 * np.pi * lum)
        else:
            out.append(2 * np.pi * (1 - (np.cos(L["inner"]) + np.cos(L["outer"])) / 2) * lum)
    return np.array(out)


def light_point(L, u, v):
    """(position, unit normal, area pdf factor 1/A or None for punctual) at warp (u, v):
    s = sqrt(u), p = p0 + v s (p1 - p0) + (1 - v) s (p2 - p0) (uniform in area)."""
    if L["kind"] != "triangle":
        return np.asarray(L["position"], np.float64), np.zeros(3), None
    s = np.sqrt(u)
    p = L["p0"] + v * s * (L["p1"] - L["p0"]) + (1 - v) * s * (L["p2"] - L["p0"])
    nrm = _unit(np.cross(L["p1"] - L["p0"], L["p2"] - L["p0"]))
    area = 0.5 * np.linalg.norm(np.cross(L["p1"] - L["p0"], L["p2"] - L["p0"]))
    return p, nrm, 1.0 / area


def emission_towards(L, y, ny, x):
    """Radiance (triangle) or intensity (punctual) leaving y towards x (RGB)."""
    e = np.asarray(L["emission"], np.float64)
    d = np.asarray(x, np.float64) - y
    if L["kind"] == "triangle":
        c = float(np.dot(ny, d))
        return e if (c != 0 if L["double_sided"] else c > 0) else 0 * e
    if L["kind"] == "point":
        return e
    cd = float(np.dot(_unit(L["direction"]), _unit(d)))
    co, ci = np.cos(L["outer"]), np.cos(L["inner"])
    t = np.clip((cd - co) / max(1e-3, ci - co), 0, 1)  # KHR_lights_punctual smooth falloff
    return e * t * t


def target_rgb(surf, eye, L, u, v, ggx=True, light_cos=True, schlick_exp=5):
    """Unshadowed integrand f(y)/V = f_r cos(n_s, wi) Le G, G = |cos(n_y, wi)| / d^2
    (triangles; area measure) or 1 / d^2 (punctual; counting measure); 0 unless wi is
    above the geometric and the shading normal and wo above the shading normal.
    `surf` is a dict: p, ng, ns, base, metallic, roughness."""
    x = surf["p"]
    y, ny, _ = light_point(L, u, v)
    d = y - x
    d2 = max(float(np.dot(d, d)), MIN_DIST2)
    wi = d / np.sqrt(d2)
    wo = _unit(np.asarray(eye, np.float64) - x)
    le = emission_towards(L, y, ny, x)
    g = (abs(float(np.dot(ny, wi))) if (L["kind"] == "triangle" and light_cos) else 1.0) / d2
    ok = np.dot(wi, surf["ng"]) > 0 and np.dot(wi, surf["ns"]) > 0 and np.dot(wo, surf["ns"]) > 0
    if not ok:
        return np.zeros(3)
    f = bsdf_f_cos(surf["base"][None], np.array([surf["metallic"]]), np.array([surf["roughness"]]),
                   surf["ns"][None], wo[None], wi[None], ggx=ggx, schlick_exp=schlick_exp)[0]
    return f * le * g


def light_pdfs(surf, eye, L, u, v, pmf, ggx=True):
    """(area pdf of light_at: pmf / A, or pmf for punctual;
    solid-angle pdf at x: pmf/A d^2 / max(|cos_y|, 1e-6), 0 behind a one-sided emitter;
    BSDF pdf converted to area: p_w |cos_y| / d^2, 0 for punctual)."""
    x = surf["p"]
    y, ny, inv_a = light_point(L, u, v)
    if inv_a is None:
        return pmf, pmf, 0.0
    pa = pmf * inv_a
    d = x - y
    d2 = max(float(np.dot(d, d)), MIN_DIST2)
    c = float(np.dot(ny, d)) / np.sqrt(d2)
    pw = 0.0 if (not L["double_sided"] and not c > 0) else pa * d2 / max(abs(c), MIN_COS)
    wi = -d / np.sqrt(d2)
    wo = _unit(np.asarray(eye, np.float64) - x)
    pb = bsdf_pdf(surf["base"][None], np.array([surf["metallic"]]), np.array([surf["roughness"]]),
                  surf["ns"][None], wo[None], wi[None], ggx=ggx)[0]
    return pa, pw, pb * abs(c) / d2


# ---------------------------------------------------------------- RNG (kernels/common/rng.h)
def pcg4d(v):
    """Host pcg4d (Jarzynski & Olano 2020) on uint32 arrays of shape (..., 4): the hash
    rng.h draws every number from, written out from the paper, so a test can say which
    stream a kernel's number came from."""
    v = np.array(v, dtype=np.uint32).copy()
    with np.errstate(over="ignore"):
        v = v * np.uint32(1664525) + np.uint32(1013904223)
        for _ in range(2):
            x, y, z, w = (v[..., i].copy() for i in range(4))
            x += y * w
            y += z * x
            z += x * y
            w += y * z
            v = np.stack([x, y, z, w], axis=-1)
            if _ == 0:
                v ^= v >> np.uint32(16)
    return v


def rng_uniforms(seed, pixel, frame, pass_id, sub, draw):
    """The four uniforms of draw number ``draw`` (1 = the first rng_next*) of the stream
    rng_init_sub(seed, pixel, frame, pass_id, sub): (h >> 8) / 2^24, exactly as float32."""
    pixel = np.asarray(pixel, np.uint32)
    key = np.stack(np.broadcast_arrays(pixel, np.uint32(frame), np.uint32(pass_id | (sub << 4)),
                                       np.uint32(seed)), axis=-1)
    key = pcg4d(key)
    with np.errstate(over="ignore"):
        key[..., 3] += np.uint32(draw)
    h = pcg4d(key)
    return ((h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0))
