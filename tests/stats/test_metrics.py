"""clrestir.metrics: known values of the error metrics and filters, and the seed-
ensemble statistics on synthetic stacks with known correlation.

Statistical tests: fixed seeds, α = 0.01 in total, Šidák-corrected over the
PASS_TESTS z-tests that a correct implementation must pass; each has a negative
control that must be rejected at the same per-test level.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from clrestir import metrics
from clrestir.errors import ClrestirError
from stat_tools import sidak, z_test

ALPHA = 0.01
PASS_TESTS = 5
ALPHA_EACH = sidak(ALPHA, PASS_TESTS)


def test_metrics_mse_relmse_known_values():
    rng = np.random.default_rng(0)
    ref = rng.random((8, 9, 3))
    assert metrics.mse(ref, ref) == 0.0 and metrics.relmse(ref, ref) == 0.0
    assert metrics.mse(ref + 0.5, ref) == pytest.approx(0.25, rel=1e-12)
    one = np.ones((4, 4, 3))
    assert metrics.relmse(2 * one, one) == pytest.approx(1.0 / 1.01, rel=1e-12)
    assert metrics.relmse(2 * one, one, eps=0.0) == pytest.approx(1.0, rel=1e-12)
    zero = np.zeros((4, 4, 3))
    assert metrics.relmse(zero + 0.1, zero) == pytest.approx(0.01 / 0.01, rel=1e-12)
    with pytest.raises(ClrestirError):
        metrics.mse(ref, ref[:4])


def test_metrics_flip_zero_for_identical_and_grows_with_error():
    rng = np.random.default_rng(1)
    ref = rng.random((32, 32, 3)).astype(np.float32) * 2.0
    assert metrics.flip(ref, ref) == pytest.approx(0.0, abs=1e-6)
    small = metrics.flip(ref * 1.05, ref)
    large = metrics.flip(ref * 2.0, ref)
    assert 0.0 < small < large <= 1.0
    with pytest.raises(ClrestirError):
        metrics.flip(ref * np.nan, ref)


def test_metrics_gaussian_blur_preserves_constant_and_has_sigma_squared_spread():
    const = np.full((21, 21, 3), 0.7)
    np.testing.assert_allclose(metrics.gaussian_blur(const, 2.0), const, rtol=1e-12)
    delta = np.zeros((41, 41, 3))
    delta[20, 20, 1] = 1.0
    b = metrics.gaussian_blur(delta, 3.0)
    assert np.abs(b[..., 0]).max() == 0.0 and np.abs(b[..., 2]).max() == 0.0  # channels not mixed
    g = b[..., 1]
    assert g.sum() == pytest.approx(1.0, rel=1e-6)
    y, x = np.mgrid[0:41, 0:41] - 20
    assert (g * x**2).sum() == pytest.approx(9.0, rel=1e-2)  # second moment = sigma^2 (truncation ~4 sigma)
    assert (g * x * y).sum() == pytest.approx(0.0, abs=1e-9)


def test_metrics_denoise_reduces_error_of_noisy_image(oidn):
    rng = np.random.default_rng(2)
    clean = np.full((32, 32, 3), 0.5, np.float32)
    noisy = clean * rng.exponential(1.0, (32, 32, 3)).astype(np.float32)
    albedo = np.full_like(clean, 0.8)
    normal = np.zeros_like(clean)
    normal[..., 2] = 1.0
    for out in (metrics.denoise(noisy), metrics.denoise(noisy, albedo, normal)):
        assert out.shape == noisy.shape and np.all(np.isfinite(out))
        assert metrics.mse(out, clean) < 0.2 * metrics.mse(noisy, clean)


def test_metrics_denoise_without_pyoidn_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyoidn", None)  # import pyoidn -> ImportError
    with pytest.raises(ClrestirError, match="pyoidn is not installed"):
        metrics.denoise(np.zeros((4, 4, 3), np.float32))


def test_metrics_pixel_variance_exact_and_luminance():
    rng = np.random.default_rng(3)
    lum = rng.normal(1.0, 2.0, (6, 5, 4))
    stack = np.repeat(lum[..., None], 3, axis=-1)  # grey: luminance = value (weights sum to 1)
    v = metrics.pixel_variance(stack)
    assert v.shape == (5, 4)
    np.testing.assert_allclose(v, lum.var(axis=0, ddof=1), rtol=1e-12)
    red = np.zeros((6, 5, 4, 3))
    red[..., 0] = lum
    np.testing.assert_allclose(metrics.pixel_variance(red), 0.2126**2 * lum.var(axis=0, ddof=1), rtol=1e-12)


def brute_force_correlation(lum, dx, dy):
    s, h, w = lum.shape
    rs = []
    for y in range(h):
        for x in range(w):
            if 0 <= x + dx < w and 0 <= y + dy < h:
                rs.append(np.corrcoef(lum[:, y, x], lum[:, y + dy, x + dx])[0, 1])
    return np.mean(rs)


def test_metrics_correlation_by_offset_matches_brute_force():
    rng = np.random.default_rng(4)
    field = rng.normal(size=(7, 9, 10))
    lum = field[:, 1:, 1:] + 0.6 * field[:, :-1, :-1]  # correlated along the diagonal
    corr = metrics.correlation_by_offset(lum, 2.5)
    assert corr[(0, 0)] == pytest.approx(1.0, rel=1e-12)
    assert set(corr) == {(dx, dy) for dx in range(-2, 3) for dy in range(-2, 3) if dx * dx + dy * dy <= 6.25}
    for d in ((1, 0), (0, 1), (1, 1), (-1, 1), (2, -1), (-1, -1)):
        assert corr[d] == pytest.approx(brute_force_correlation(lum, *d), rel=1e-10), d
        assert corr[d] == corr[(-d[0], -d[1])]
    jk = metrics.correlation_jackknife(lum, [(1, 1)])
    assert jk[(1, 1)][0] == pytest.approx(corr[(1, 1)], rel=1e-12) and jk[(1, 1)][1] > 0


def test_metrics_correlation_constant_pixels_are_skipped():
    rng = np.random.default_rng(5)
    lum = rng.normal(size=(8, 6, 6))
    lum[:, :, 0] = 3.0  # an emitter column: no variance
    corr = metrics.correlation_by_offset(lum, 1)
    assert np.isfinite(corr[(1, 0)]) and corr[(0, 0)] == pytest.approx(1.0)


S, H, W = 64, 32, 32
D0 = (3, 1)
RHO = 0.5


@pytest.fixture(scope="module")
def stacks():
    """Independent noise, and noise with correlation RHO at ±D0 only:
    L(p) = e(p) + e(p + D0) with e i.i.d. N(0, 1) -> Cov(L(p), L(p+D0)) = 1, Var L = 2."""
    rng = np.random.default_rng(6)
    independent = rng.normal(size=(S, H, W, 3)) * np.array([1.0, 0.5, 2.0]) + 1.0
    e = rng.normal(size=(S, H + D0[1], W + D0[0]))
    lum = e[:, :H, :W] + e[:, D0[1]:, D0[0]:]
    return independent, np.repeat(lum[..., None], 3, axis=-1)


def expected_r(rho, s):
    """E[sample Pearson r] ≈ rho (1 - (1 - rho^2) / (2 s)) for Gaussian data (Olkin-Pratt, O(1/s^2))."""
    return rho * (1 - (1 - rho**2) / (2 * s))


def test_metrics_correlation_recovers_injected_offset(stacks):
    _, corr_stack = stacks
    corr = metrics.correlation_by_offset(corr_stack, 4)
    (m, se), = metrics.correlation_jackknife(corr_stack, [D0]).values()
    assert m == pytest.approx(corr[D0]) and corr[(-3, -1)] == corr[D0]
    assert z_test(m, se, expected_r(RHO, S))[1] > ALPHA_EACH, (m, se)
    # negative control: the same estimate is not consistent with no correlation
    assert z_test(m, se, 0.0)[1] < ALPHA_EACH
    # the offset is found: it is the largest |corr| away from (0, 0)
    others = {d: abs(v) for d, v in corr.items() if d not in ((0, 0), D0, (-3, -1))}
    assert max(others.values()) < 0.1 < corr[D0]


def test_metrics_correlation_of_independent_noise_is_zero(stacks):
    independent, corr_stack = stacks
    offsets = [(1, 0), (0, 1), D0, (4, -2)]
    res = metrics.correlation_jackknife(independent, offsets)
    for d in offsets:
        m, se = res[d]
        assert z_test(m, se, 0.0)[1] > ALPHA_EACH, (d, m, se)  # 4 of the PASS_TESTS tests
    # negative control: the independent stack does not show the injected correlation
    m, se = res[D0]
    assert z_test(m, se, expected_r(RHO, S))[1] < ALPHA_EACH
    # and away from D0 the correlated stack looks independent too
    m, se = metrics.correlation_jackknife(corr_stack, [(1, 0)])[(1, 0)]
    assert abs(m) < 5 * se


def test_metrics_jackknife_se_known_value_and_paired_difference(stacks):
    assert metrics.jackknife_se([1.0, 2.0, 3.0]) == pytest.approx(np.sqrt(2 / 3 * 2))
    independent, _ = stacks
    m, se, loo = metrics.mean_correlation_jackknife(independent, [(1, 0), (0, 1)], replicates=True)
    assert loo.shape == (S,) and se == pytest.approx(metrics.jackknife_se(loo))
    # the same seeds with a tiny perturbation: the paired difference is far more precise
    jitter = 0.05 * np.random.default_rng(7).normal(size=independent.shape)
    m2, se2, loo2 = metrics.mean_correlation_jackknife(independent + jitter, [(1, 0), (0, 1)], replicates=True)
    assert metrics.jackknife_se(loo2 - loo) < 0.1 * se


def test_metrics_correlation_vs_distance_bins():
    corr = {(0, 0): 1.0, (1, 0): 0.4, (-1, 0): 0.4, (0, 1): -0.2, (0, -1): -0.2, (1, 1): 0.1, (2, 0): np.nan}
    d, c = metrics.correlation_vs_distance(corr)
    np.testing.assert_array_equal(d, [0.0, 1.0])  # |(1,1)| = 1.41 -> bin 1; NaN skipped
    np.testing.assert_allclose(c, [1.0, (0.4 + 0.4 + 0.2 + 0.2 + 0.1) / 5])


def test_relmse_map_is_relmse_per_pixel():
    """relmse_map's mean is relmse, and an error in one pixel stays in that pixel."""
    rng = np.random.default_rng(3)
    ref = rng.random((5, 7, 3)) + 0.1
    img = ref.copy()
    img[2, 4] += (1.0, 2.0, 0.5)
    m = metrics.relmse_map(img, ref)
    assert m.shape == (5, 7)
    assert np.count_nonzero(m) == 1 and m[2, 4] > 0
    assert np.isclose(m.mean(), metrics.relmse(img, ref), rtol=1e-12)
    img2 = img + rng.normal(0, 0.1, img.shape)
    assert np.isclose(metrics.relmse_map(img2, ref).mean(), metrics.relmse(img2, ref), rtol=1e-12)
