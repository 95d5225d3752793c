"""The shared device code against independent float64 host formulas (tests/oracles.py).

Every ReSTIR-vs-reference test compares two estimators built on the same target_rgb,
light_at, bsdf_eval_cos and bsdf_pdf, so a bug in them moves both sides and no
unbiasedness test can see it. Here each device function is evaluated at thousands of
random configurations through tests/kernels/oracle_probe.cl and compared with the
host formula written from the documented model.

Probed functions: bsdf_params, bsdf_eval_cos, bsdf_pdf, bsdf_sample (kernels/scene/
bsdf.h); light_at, light_emission_towards, light_pdf_solid_angle (kernels/scene/
lights.h); shading_point, target_rgb, target_of, bsdf_pdf_area (kernels/restir/
target.h); the alias table's pmf (clrestir/lights.py).

Deterministic comparisons use a tolerance from float32 rounding: the device computes
in float32 (unit roundoff 6e-8) through ~30 operations whose condition number is at
most ~1/(alpha^2) ~ 1e2 at the smallest roughness used here (0.3: alpha^2 = 8e-3), so
errors stay below ~1e-4 relative; RTOL = 1e-3 keeps a 10x margin. Each comparison has
negative controls: the oracle with a plausible bug (Schlick exponent 4, the light
cosine dropped, the GGX pdf doubled) must differ from the device by more than the
tolerance at a stated fraction of the configurations, so the same comparison would
reject the device carrying that bug. The furnace tests are statistical: alpha = 0.01,
Sidak over N_FURNACE, two-sided z-tests of the importance-sampled albedo against the
oracle's quadrature.
"""

import numpy as np
import pyopencl as cl
import pytest
from scipy import stats

import oracles
from clrestir import layout
from clrestir.lights import build_lights
from clrestir.scene.model import Material, PunctualLight
from probes import f4, oracle_program, probe_target, upload
from stat_tools import sidak

MF = cl.mem_flags
RTOL = 1e-3
M = 4096  # random configurations per comparison
MIN_ROUGH = 0.3


def _rand_unit(rng, m):
    v = rng.normal(size=(m, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _hemi(rng, n, cmin):
    """Unit directions around unit normals n with cos in [cmin, 1)."""
    c = rng.uniform(cmin, 1.0, len(n))
    t = np.cross(n, _rand_unit(rng, len(n)))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return c[:, None] * n + np.sqrt(1 - c**2)[:, None] * t


def _rel_err(dev, ref):
    """max over the last axis of |dev - ref| / (|ref| + tiny), tiny = 1e-6 max|ref| (an absolute floor)."""
    tiny = 1e-6 * np.max(np.abs(ref)) + 1e-30
    return np.max(np.abs(dev - ref) / (np.abs(ref) + tiny), axis=-1)


# --------------------------------------------------------------------------------------
# BSDF
def _materials(rng, m):
    base = rng.random((m, 3))
    base[: m // 8] = 1.0  # white: the furnace configuration
    met = rng.choice([0.0, 1.0, 0.5], m) * np.where(rng.random(m) < 0.7, 1.0, rng.random(m))
    rough = rng.uniform(MIN_ROUGH, 1.0, m)
    return base, met, rough


def _probe_bsdf(device, ggx, base, met, rough, n, wo, wi):
    prog = oracle_program(device, ggx)
    m = len(n)
    out_f, out_r = np.empty((m, 4), np.float32), np.empty((m, 4), np.float32)
    bf, br = cl.Buffer(device.context, MF.WRITE_ONLY, out_f.nbytes), cl.Buffer(device.context, MF.WRITE_ONLY, out_r.nbytes)
    prog.kernel("probe_bsdf")(device.queue, (m,), None, upload(device, f4(base, met)),
                              upload(device, np.asarray(rough, np.float32)), upload(device, f4(n)),
                              upload(device, f4(wo)), upload(device, f4(wi)), bf, br)
    cl.enqueue_copy(device.queue, out_f, bf)
    cl.enqueue_copy(device.queue, out_r, br)
    return out_f.astype(np.float64), out_r.astype(np.float64)


@pytest.fixture(scope="module")
def bsdf_configs():
    rng = np.random.default_rng(2101)
    n = _rand_unit(rng, M)
    wo, wi = _hemi(rng, n, 0.05), _hemi(rng, n, 0.05)
    # directions after a float32 round trip: the oracle sees exactly what the device sees
    f32 = lambda a: a.astype(np.float32).astype(np.float64)
    base, met, rough = _materials(rng, M)
    return f32(base), f32(met), f32(rough), f32(n), f32(wo), f32(wi)


@pytest.mark.parametrize("ggx", [False, True], ids=["lambert", "ggx"])
def test_bsdf_eval_and_pdf_match_oracle(device, bsdf_configs, ggx):
    base, met, rough, n, wo, wi = bsdf_configs
    f, _ = _probe_bsdf(device, ggx, base, met, rough, n, wo, wi)
    ref_f = oracles.bsdf_f_cos(base, met, rough, n, wo, wi, ggx=ggx)
    ref_p = oracles.bsdf_pdf(base, met, rough, n, wo, wi, ggx=ggx)
    err_f, err_p = _rel_err(f[:, :3], ref_f), _rel_err(f[:, 3:], ref_p[:, None])
    assert err_f.max() < RTOL, (err_f.max(), np.argmax(err_f))
    assert err_p.max() < RTOL, (err_p.max(), np.argmax(err_p))
    if ggx:
        # negative controls: each plausible bug, as the device would compute it, is
        # rejected by this comparison at a large share of the configurations
        bad_f = oracles.bsdf_f_cos(base, met, rough, n, wo, wi, schlick_exp=4)
        assert np.mean(_rel_err(bad_f, ref_f) > RTOL) > 0.5
        bad_p = oracles.bsdf_pdf(base, met, rough, n, wo, wi, spec_pdf_scale=2.0)
        assert np.mean(_rel_err(bad_p[:, None], ref_p[:, None]) > RTOL) > 0.3
        lam = oracles.bsdf_f_cos(base, met, rough, n, wo, wi, ggx=False)
        assert np.mean(_rel_err(lam, ref_f) > RTOL) > 0.9


@pytest.mark.parametrize("ggx", [False, True], ids=["lambert", "ggx"])
def test_bsdf_reciprocity(device, bsdf_configs, ggx):
    """f_r(wo, wi) = f_r(wi, wo): bsdf_eval_cos returns f_r cos_i, so compare
    f(wo, wi) / cos_i with f(wi, wo) / cos_o (bsdf.h claims it; dividing the diffuse
    term by only one Fresnel transmittance would break it)."""
    base, met, rough, n, wo, wi = bsdf_configs
    f, r = _probe_bsdf(device, ggx, base, met, rough, n, wo, wi)
    ci, co = np.sum(n * wi, 1), np.sum(n * wo, 1)
    a, b = f[:, :3] / ci[:, None], r[:, :3] / co[:, None]
    assert _rel_err(a, b).max() < RTOL
    # negative control: a diffuse term with the transmittance at wo only is not reciprocal
    td = lambda c: 1 - (0.04 + 0.96 * np.clip(1 - c, 0, 1) ** 5)
    one_sided = lambda c_o, c_i: td(c_o) / (td(c_o) * td(c_i))
    lam = oracles.bsdf_f_cos(base, met, rough, n, wo, wi, ggx=False) / ci[:, None]
    bad_a = a + lam * (1 - met)[:, None] * (td(co) * (one_sided(co, ci) - 1) * td(ci))[:, None]
    bad_b = b + lam * (1 - met)[:, None] * (td(ci) * (one_sided(ci, co) - 1) * td(co))[:, None]
    if ggx:
        assert np.mean(_rel_err(bad_a, bad_b) > RTOL) > 0.3


# --------------------------------------------------------------------------------------
# Lights and the integrand
LIGHTS_SPEC = [
    dict(kind="triangle", p0=np.array([-0.5, 2.0, -0.4]), p1=np.array([0.6, 2.1, -0.3]), p2=np.array([0.0, 1.9, 0.7]),
         emission=np.array([4.0, 3.0, 2.0]), double_sided=False),
    dict(kind="triangle", p0=np.array([1.5, 0.2, -1.0]), p1=np.array([1.6, 1.4, -0.9]), p2=np.array([1.4, 0.5, 0.4]),
         emission=np.array([1.0, 2.0, 5.0]), double_sided=True),
    dict(kind="triangle", p0=np.array([-2.0, 0.0, 0.0]), p1=np.array([-2.0, 0.1, 0.0]), p2=np.array([-1.9, 0.0, 0.05]),
         emission=np.array([40.0, 40.0, 40.0]), double_sided=False),
    dict(kind="point", position=np.array([0.3, 1.5, 1.2]), emission=np.array([2.0, 1.0, 1.0])),
    dict(kind="spot", position=np.array([-0.8, 1.8, 0.5]), emission=np.array([5.0, 5.0, 3.0]),
         direction=np.array([0.3, -1.0, -0.2]), inner=0.3, outer=0.7),
]


def _scene_lights():
    tris = [L for L in LIGHTS_SPEC if L["kind"] == "triangle"]
    mats = [Material(emission=tuple(L["emission"]), double_sided=L["double_sided"]) for L in tris]
    punct = [PunctualLight(L["kind"], tuple(L["position"]), tuple(L["emission"]),
                           tuple(L.get("direction", (0.0, 0.0, -1.0))), L.get("inner", 0.0), L.get("outer", np.pi / 4))
             for L in LIGHTS_SPEC if L["kind"] != "triangle"]
    v = [np.array([L[k] for L in tris]) for k in ("p0", "p1", "p2")]
    lights, alias, _ = build_lights(*v, np.arange(len(tris)), mats, punct)
    return lights, alias


def test_alias_pmf_matches_power_oracle():
    lights, alias = _scene_lights()
    p = oracles.light_power(LIGHTS_SPEC)
    np.testing.assert_allclose(alias["pmf"], p / p.sum(), rtol=1e-6)
    # negative control: a pmf uniform over lights, or by emission without area, differs
    assert not np.allclose(alias["pmf"], 1 / len(p), rtol=0.05)


def _surfaces(rng, m):
    """Random shading points in the lights' neighbourhood, as Surface records, and the
    eye each is seen from (in the geometric normal's hemisphere)."""
    s = layout.SURFACE.zeros(m)
    p = rng.uniform([-1.5, -0.5, -1.5], [1.2, 1.2, 1.2], (m, 3))
    ng = _rand_unit(rng, m)
    ns = ng + 0.35 * _rand_unit(rng, m)
    ns /= np.linalg.norm(ns, axis=1, keepdims=True)
    ns = np.where(np.sum(ns * ng, 1, keepdims=True) < 0, -ns, ns)
    eye = p + rng.uniform(0.5, 4.0, (m, 1)) * _hemi(rng, ng, 0.1)
    base, met, rough = _materials(rng, m)
    s["position"] = f4(p)
    s["geo_normal"] = f4(ng)
    s["shading_normal"] = f4(ns)
    s["base_color"] = f4(base, 0.0)
    s["base_color"][:, 3] = met
    s["emission"][:, 3] = rough
    s["depth"] = 1.0
    s["triangle"] = 0
    return s, eye


def _surf_dict(s, i):
    f = lambda k: s[k][i, :3].astype(np.float64)
    return dict(p=f("position"), ng=f("geo_normal"), ns=f("shading_normal"), base=f("base_color"),
                metallic=float(s["base_color"][i, 3]), roughness=float(s["emission"][i, 3]))


def _margin(s, eye, L, u, v):
    """Smallest |cosine| among the tests that switch the integrand on or off (a
    configuration that close to a boundary may flip under float32 rounding)."""
    d = _surf_dict(s, 0)
    y, ny, _ = oracles.light_point(L, u, v)
    wi = oracles._unit(y - d["p"])
    wo = oracles._unit(eye - d["p"])
    c = [np.dot(wi, d["ng"]), np.dot(wi, d["ns"]), np.dot(wo, d["ns"])]
    if L["kind"] == "triangle":
        c.append(np.dot(ny, wi))
    if L["kind"] == "spot":
        cd = np.dot(oracles._unit(L["direction"]), -wi)
        c += [cd - np.cos(L["outer"]), cd - np.cos(L["inner"])]
    return min(abs(x) for x in c)


@pytest.mark.parametrize("ggx", [False, True], ids=["lambert", "ggx"])
def test_target_and_light_pdfs_match_oracle(device, ggx):
    """target_rgb, the light point and its three pdfs (area, solid angle, BSDF->area)
    against the oracle, for triangles (one- and double-sided), a point and a spot."""
    rng = np.random.default_rng(2102 + ggx)
    lights, alias = _scene_lights()
    surf, eye = _surfaces(rng, M)
    # the material's BSDF kind rides in the G-buffer's shading_normal.w (scene/surface.h)
    surf["shading_normal"][:, 3] = layout.CONSTANTS["CLR_BSDF_METALLIC_ROUGHNESS" if ggx else "CLR_BSDF_LAMBERT"]
    sel = np.zeros((M, 4))
    sel[:, 0] = rng.integers(0, len(LIGHTS_SPEC), M)
    sel[:, 1:3] = rng.random((M, 2))
    sel[:, 1:3] = sel[:, 1:3].astype(np.float32)
    t, pd, y = probe_target(device, ggx, lights, alias, surf, eye.astype(np.float32), sel)
    eye = eye.astype(np.float32).astype(np.float64)
    pmf = oracles.light_power(LIGHTS_SPEC)
    pmf = pmf / pmf.sum()
    ref_t, ref_p, ref_y, keep, bad_cos, bad_f = [], [], [], [], [], []
    for i in range(M):
        L = LIGHTS_SPEC[int(sel[i, 0])]
        u, v = sel[i, 1], sel[i, 2]
        si = _surf_dict(surf, i)
        keep.append(_margin(surf[i : i + 1], eye[i], L, u, v) > 1e-3)
        ref_t.append(oracles.target_rgb(si, eye[i], L, u, v, ggx=ggx))
        ref_p.append(oracles.light_pdfs(si, eye[i], L, u, v, pmf[int(sel[i, 0])], ggx=ggx))
        ref_y.append(oracles.light_point(L, u, v)[0])
        bad_cos.append(oracles.target_rgb(si, eye[i], L, u, v, ggx=ggx, light_cos=False))
        bad_f.append(oracles.target_rgb(si, eye[i], L, u, v, ggx=ggx, schlick_exp=4))
    keep = np.array(keep)
    ref_t, ref_p, ref_y = np.array(ref_t), np.array(ref_p), np.array(ref_y)
    assert keep.mean() > 0.9 and np.mean(ref_t[keep].max(1) > 0) > 0.2  # enough lit configurations
    np.testing.assert_allclose(y[:, :3], ref_y, rtol=0, atol=1e-5)
    assert _rel_err(t[keep, :3], ref_t[keep]).max() < RTOL
    lum = ref_t @ oracles.LUM
    assert _rel_err(pd[keep, 2:3], lum[keep, None]).max() < RTOL  # target_of = luminance
    np.testing.assert_allclose(t[:, 3], ref_p[:, 0], rtol=1e-6)  # light_at pdf: pmf / A or pmf
    assert _rel_err(pd[keep, 1:2], ref_p[keep, 1:2]).max() < RTOL
    assert _rel_err(pd[keep, 0:1], ref_p[keep, 2:3]).max() < RTOL
    np.testing.assert_array_equal(pd[:, 3], [LIGHTS_SPEC[int(j)]["kind"] != "triangle" for j in sel[:, 0]])
    # negative controls: the light cosine dropped, and Schlick exponent 4 (GGX only)
    lit = keep & (ref_t.max(1) > 0)
    tri = np.array([LIGHTS_SPEC[int(j)]["kind"] == "triangle" for j in sel[:, 0]])
    assert np.mean(_rel_err(np.array(bad_cos)[lit & tri], ref_t[lit & tri]) > RTOL) > 0.9
    if ggx:
        assert np.mean(_rel_err(np.array(bad_f)[lit], ref_t[lit]) > RTOL) > 0.5


# --------------------------------------------------------------------------------------
# Furnace (statistical; last, as the slowest)
FURNACE = [(bc, met, r, t) for (bc, met) in (((1.0, 1.0, 1.0), 0.0), ((1.0, 1.0, 1.0), 1.0), ((0.9, 0.5, 0.2), 0.5))
           for r in (0.3, 1.0) for t in (0.0, 75.0)]
N_FURNACE = len(FURNACE) + 2
ALPHA = sidak(0.01, N_FURNACE)


@pytest.mark.parametrize("bc,met,rough,theta", FURNACE)
def test_ggx_furnace_matches_oracle_albedo(ggx_bsdf, bc, met, rough, theta):
    """The importance-sampled albedo E[f cos / pdf] (bsdf_sample, bsdf_eval_cos, the
    sampled pdf) equals the oracle's quadrature of int f_r cos dw: a z-test per RGB
    channel (the worst one), two-sided at ALPHA. Single-scattering GGX loses energy,
    so the expected albedo is the quadrature, not 1. Detects a sampling pdf off by a
    factor (x2 halves the specular weights) and an f_r that differs from the model
    (Schlick exponent 4: the negative control below)."""
    mean, se = ggx_bsdf.albedo((*bc, met), rough, theta)
    ref = oracles.albedo(bc, met, rough, theta)
    # the quadrature converged: halving its order moves it by much less than one se
    assert np.all(np.abs(oracles.albedo(bc, met, rough, theta, order=400) - ref) < 0.25 * se)
    z = np.abs(mean - ref) / se
    zc = stats.norm.isf(ALPHA / 2)
    assert z.max() < zc, (mean, ref, se)
    if met < 1.0:  # a white metal has F = 1 whatever the exponent
        bad = oracles.albedo(bc, met, rough, theta, schlick_exp=4)
        assert (np.abs(mean - bad) / se).max() > zc, (mean, bad, se)


def test_lambert_furnace_is_base_color(lambert_bsdf):
    mean, se = lambert_bsdf.albedo((0.9, 0.5, 0.2, 0.0), 1.0, 40.0)
    ref = oracles.albedo((0.9, 0.5, 0.2), 0.0, 1.0, 40.0, ggx=False)
    np.testing.assert_allclose(ref, [0.9, 0.5, 0.2], rtol=1e-9)
    # cosine sampling is exact importance sampling: every weight equals the base colour
    np.testing.assert_allclose(mean, ref, rtol=1e-5)
