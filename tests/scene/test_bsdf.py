"""BSDF library (kernels/scene/bsdf.h): Lambert build, metallic-roughness (GGX) build,
the build with both kinds (dispatch per material), sampling vs pdf.

Randomised decisions in this module share alpha = 0.01 (Sidak over N_DECISIONS);
every chi-square test has a negative control that must be rejected. Directions are
histogrammed in (cos theta, phi) cells, whose solid angle is d(cos theta) d(phi);
expected counts integrate the device's bsdf_pdf per cell (Gauss-Legendre).
"""

import numpy as np
import pytest
from scipy import stats

from probes import BSDF_SAMPLES, LAMBERT, METALLIC_ROUGHNESS, Z, Bsdf, wo_at
from stat_tools import chi2_gof, chi2_sampler, integrate_cells, sidak, z_test

N = BSDF_SAMPLES
GGX_CASES = [(r, t) for r in (0.3, 0.6, 1.0) for t in (0.0, 45.0, 80.0)]
FURNACE_ROUGH = (0.03, 0.3, 1.0)
FURNACE_THETA = (0.0, 30.0, 60.0, 80.0, 89.0)
N_DECISIONS = 1 + len(GGX_CASES) + 1 + 2 * len(FURNACE_ROUGH) * len(FURNACE_THETA)
ALPHA = sidak(0.01, N_DECISIONS)
Z_CRIT = stats.norm.isf(ALPHA)  # one-sided bound for the furnace z-tests


def _dir(cos_t, phi):
    s = np.sqrt(np.clip(1 - cos_t**2, 0, 1))
    return np.stack([s * np.cos(phi), s * np.sin(phi), cos_t], axis=-1)


CT_EDGES = np.linspace(0, 1, 33)
PHI_EDGES = np.linspace(0, 2 * np.pi, 33)


def _chi2_directions(bsdf, params, rough, wo, pdf_rough=None, order=8):
    """chi-square of bsdf_sample's directions against bsdf_pdf integrated per cell
    (pdf_rough: evaluate the pdf at another roughness, for negative controls). Cells
    in (cos theta, phi) plus one cell for failed samples (pdf 0 returned)."""
    d, p_eval = bsdf.sample(params, rough, Z, wo)
    ok = d[:, 3] > 0
    zero = int(np.sum(ok & (p_eval <= 0)))
    wi = d[ok, :3].astype(np.float64)
    ct = np.clip(wi[:, 2], 0, 1)
    phi = np.mod(np.arctan2(wi[:, 1], wi[:, 0]), 2 * np.pi)
    r = rough if pdf_rough is None else pdf_rough
    integ = integrate_cells(lambda c, f: bsdf.eval(params, r, Z, wo, _dir(c, f))[1], CT_EDGES, PHI_EDGES, order)
    return chi2_sampler(ct, phi, CT_EDGES, PHI_EDGES, integ, N, zero_pdf_samples=zero)


# --------------------------------------------------------------------------------------
def test_bsdf_lambert_build_is_base_color_over_pi(lambert_bsdf):
    rng = np.random.default_rng(32)
    wi = rng.normal(size=(5000, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = (0.3, -0.2, 0.9)
    wo = tuple(np.array(wo) / np.linalg.norm(wo))
    bc = (0.9, 0.5, 0.1)
    # metallic and roughness must be ignored: the Lambert build carries no GGX code
    f, pdf = lambert_bsdf.eval((*bc, 1.0), 0.05, Z, wo, wi)
    cos = np.maximum(wi[:, 2], 0)
    np.testing.assert_allclose(f, np.array(bc)[None, :] / np.pi * cos[:, None], rtol=2e-6, atol=1e-9)
    np.testing.assert_allclose(pdf, cos / np.pi, rtol=2e-6, atol=1e-9)
    # below the surface (wo below): nothing
    f2, pdf2 = lambert_bsdf.eval((*bc, 0.0), 1.0, Z, (0.0, 0.6, -0.8), wi)
    assert np.all(f2 == 0) and np.all(pdf2 == 0)


def test_bsdf_ggx_build_differs_from_lambert(ggx_bsdf, lambert_bsdf):
    wi = _dir(np.array([0.9, 0.5]), np.array([np.pi, 0.3]))
    f_g, _ = ggx_bsdf.eval((0.5, 0.5, 0.5, 1.0), 0.3, Z, wo_at(25.0), wi)
    f_l, _ = lambert_bsdf.eval((0.5, 0.5, 0.5, 1.0), 0.3, Z, wo_at(25.0), wi)
    assert not np.allclose(f_g, f_l)


@pytest.mark.parametrize("kind", [LAMBERT, METALLIC_ROUGHNESS])
def test_bsdf_both_kinds_build_dispatches_per_material(device, lambert_bsdf, ggx_bsdf, kind):
    """With both kinds compiled (a scene with Lambert and glossy materials), each
    material is evaluated, sampled and its pdf computed exactly as in the build of its
    kind alone: compiling in another kind never changes a material. The parameters are
    those of a Lambert wall (metallic 0, roughness 1), where the old behaviour (every
    material through the metallic-roughness model once any was glossy) darkened it."""
    both = Bsdf(device, ggx=kind == METALLIC_ROUGHNESS, kinds=(1 << LAMBERT) | (1 << METALLIC_ROUGHNESS), kind=kind)
    alone = ggx_bsdf if kind == METALLIC_ROUGHNESS else lambert_bsdf
    rng = np.random.default_rng(35)
    wi = rng.normal(size=(4000, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    for params, rough in (((0.7, 0.6, 0.5, 0.0), 1.0), ((0.9, 0.7, 0.2, 1.0), 0.3)):
        for theta in (10.0, 60.0, 85.0):
            f_b, p_b = both.eval(params, rough, Z, wo_at(theta), wi)
            f_a, p_a = alone.eval(params, rough, Z, wo_at(theta), wi)
            np.testing.assert_array_equal(f_b, f_a)
            np.testing.assert_array_equal(p_b, p_a)
            d_b, q_b = both.sample(params, rough, Z, wo_at(theta))
            d_a, q_a = alone.sample(params, rough, Z, wo_at(theta))
            np.testing.assert_array_equal(d_b, d_a)
            np.testing.assert_array_equal(q_b, q_a)
    # negative control: the Lambert wall through the other kind differs (by ~7 %)
    other = ggx_bsdf if kind == LAMBERT else lambert_bsdf
    f_o, _ = other.eval((0.7, 0.6, 0.5, 0.0), 1.0, Z, wo_at(30.0), wi)
    f_b, _ = both.eval((0.7, 0.6, 0.5, 0.0), 1.0, Z, wo_at(30.0), wi)
    assert np.abs(f_o - f_b).max() > 1e-3 * np.abs(f_b).max()


def test_bsdf_cosine_sampling_chi2(lambert_bsdf):
    res = _chi2_directions(lambert_bsdf, (0.7, 0.7, 0.7, 0.0), 1.0, wo_at(30.0))
    assert res.p_value > ALPHA, res


def test_bsdf_cosine_sampling_negative_control(lambert_bsdf):
    # the same samples against the uniform-hemisphere pdf 1/(2 pi) must be rejected
    d, _ = lambert_bsdf.sample((0.7, 0.7, 0.7, 0.0), 1.0, Z, wo_at(30.0))
    obs, _, _ = np.histogram2d(d[:, 2], np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi), bins=[CT_EDGES, PHI_EDGES])
    area = np.diff(CT_EDGES)[:, None] * np.diff(PHI_EDGES)[None, :]
    assert chi2_gof(obs, area / (2 * np.pi) * N).p_value < ALPHA


@pytest.mark.parametrize("rough,theta", GGX_CASES)
def test_bsdf_ggx_sampling_chi2(ggx_bsdf, rough, theta):
    params = (0.8, 0.6, 0.4, 0.5)  # both lobes active
    res = _chi2_directions(ggx_bsdf, params, rough, wo_at(theta))
    assert res.p_value > ALPHA, res
    # negative control: the pdf of a 15 % smoother lobe (alpha x 0.72) must be rejected
    bad = _chi2_directions(ggx_bsdf, params, rough, wo_at(theta), pdf_rough=rough * 0.85)
    assert bad.p_value < ALPHA, bad


@pytest.mark.parametrize("rough", [0.0, 0.03, 0.1, 0.3, 0.7, 1.0])
def test_bsdf_sample_pdf_matches_bsdf_pdf(ggx_bsdf, rough):
    rng = np.random.default_rng(33)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    for metallic, cos_o in ((0.0, 0.9), (0.5, 0.4), (1.0, 0.05)):
        t = np.cross(n, [1.0, 0, 0])
        t /= np.linalg.norm(t)
        wo = cos_o * n + np.sqrt(1 - cos_o**2) * t
        d, p_eval = ggx_bsdf.sample((0.9, 0.7, 0.2, metallic), rough, tuple(n), tuple(wo))
        ok = d[:, 3] > 0
        assert ok.mean() > 0.5
        np.testing.assert_allclose(d[ok, 3], p_eval[ok], rtol=1e-4)
        np.testing.assert_allclose(np.linalg.norm(d[ok, :3], axis=1), 1.0, atol=1e-5)
        assert np.all(d[ok, :3] @ n > 0)  # reflection only, above the shading normal


def test_bsdf_lambert_white_furnace(lambert_bsdf):
    # cosine sampling is exact importance sampling: every weight is 1 up to rounding
    for theta in FURNACE_THETA:
        m, se = lambert_bsdf.albedo((1.0, 1.0, 1.0, 0.0), 1.0, theta)
        np.testing.assert_allclose(m, 1.0, atol=1e-5)
    # independent check with uniform hemisphere directions: z-test of the mean
    rng = np.random.default_rng(34)
    ct, phi = rng.random(N), rng.random(N) * 2 * np.pi
    f, _ = lambert_bsdf.eval((1.0, 1.0, 1.0, 0.0), 1.0, Z, wo_at(45.0), _dir(ct, phi))
    w = f[:, 1] * 2 * np.pi
    assert z_test(w.mean(), w.std(ddof=1) / np.sqrt(N), 1.0)[1] > ALPHA
    # negative control: a BRDF without the 1/pi would be rejected by the same test
    assert z_test(w.mean() * np.pi, np.pi * w.std(ddof=1) / np.sqrt(N), 1.0)[1] < ALPHA


@pytest.mark.parametrize("rough", FURNACE_ROUGH)
def test_bsdf_ggx_white_furnace(ggx_bsdf, rough):
    """int f_r cos dw <= 1 (one-sided z-test) for the dielectric and the metal at white
    base colour, up to 89 degrees. GGX single scattering loses the light that scatters
    more than once between microfacets (Kulla & Conty 2017): negligible at roughness
    0.03 (alpha = 1e-3, G ~ 1), large for rough metals: at alpha = 1 and normal
    incidence half of the visible-normal reflections leave below the horizon and the
    white metal keeps only ~0.3 (measured 0.31; at 89 deg, ~0.93). We assert the metal
    keeps >= 0.98 at roughness 0.03 for theta <= 80 deg, and that at 80 deg it loses
    more with higher roughness. The dielectric's diffuse part is scaled by the
    Fresnel transmittance at both ends (bsdf.h), so it darkens at grazing incidence."""
    metal = []
    for theta in FURNACE_THETA:
        for params in ((1.0, 1.0, 1.0, 0.0), (1.0, 1.0, 1.0, 1.0)):
            m, se = ggx_bsdf.albedo(params, rough, theta)
            z = (m.max() - 1.0) / max(se[np.argmax(m)], 1e-12)
            assert z < Z_CRIT, (params, rough, theta, m, se)
        metal.append(m[1])
    metal = np.array(metal)
    if rough == 0.03:
        assert np.all(metal[np.array(FURNACE_THETA) <= 80.0] >= 0.98), metal
    else:
        lo, se_lo = ggx_bsdf.albedo((1.0, 1.0, 1.0, 1.0), 0.03, 80.0)
        hi, se_hi = ggx_bsdf.albedo((1.0, 1.0, 1.0, 1.0), rough, 80.0)
        # one-sided z-test of the difference (independent batches? no: the same
        # uniforms; the se of a difference of positively correlated estimates is at
        # most the sum of the two)
        assert (lo[1] - hi[1]) / (se_lo[1] + se_hi[1]) > Z_CRIT, (lo, hi, se_lo, se_hi)
