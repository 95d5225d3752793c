"""The statistical helpers accept correct samplers and reject wrong ones.

alpha = 0.01 over the module's randomised accept/reject decisions (Sidak-corrected).
"""

import numpy as np
import pytest
from scipy import stats

from stat_tools import chi2_gof, integrate_cells, sidak, z_test, z_test_mean

ALPHA = sidak(0.01, 4)  # accept/reject decisions on random data below
N = 100_000
EDGES_X = np.linspace(0, 1, 21)
EDGES_Y = np.linspace(0, 1, 11)


def _beta_pdf(a, b):
    return lambda x, y: stats.beta.pdf(x, a, b) * (1.0 + 0.0 * y)  # uniform in y


def _hist(x, y):
    h, _, _ = np.histogram2d(x, y, bins=[EDGES_X, EDGES_Y])
    return h


def test_sidak_definition():
    for m in (1, 3, 40):
        s = sidak(0.05, m)
        assert 1 - (1 - s) ** m == pytest.approx(0.05, rel=1e-12)
    assert sidak(0.05, 1) == pytest.approx(0.05)
    with pytest.raises(ValueError):
        sidak(0.0, 3)


def test_integrate_cells_exact_for_polynomials():
    got = integrate_cells(lambda x, y: x**2 * y**3, EDGES_X, EDGES_Y, order=3)
    F = lambda a, b: (b**3 - a**3) / 3
    G = lambda a, b: (b**4 - a**4) / 4
    want = F(EDGES_X[:-1], EDGES_X[1:])[:, None] * G(EDGES_Y[:-1], EDGES_Y[1:])[None, :]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_chi2_accepts_correct_sampler():
    rng = np.random.default_rng(11)
    x, y = rng.beta(2, 5, N), rng.random(N)
    expected = integrate_cells(_beta_pdf(2, 5), EDGES_X, EDGES_Y) * N
    res = chi2_gof(_hist(x, y), expected)
    assert res.p_value > ALPHA, res


def test_chi2_rejects_wrong_sampler():
    # negative control: Beta(2, 4.7) samples against the Beta(2, 5) pdf
    rng = np.random.default_rng(12)
    x, y = rng.beta(2, 4.7, N), rng.random(N)
    expected = integrate_cells(_beta_pdf(2, 5), EDGES_X, EDGES_Y) * N
    res = chi2_gof(_hist(x, y), expected)
    assert res.p_value < ALPHA, res


def test_chi2_pools_sparse_cells_and_stays_calibrated():
    # Under the null, the rejection rate at level 0.05 over 300 small tests (many
    # cells with expected < 5, so pooling matters) must be consistent with 0.05.
    rng = np.random.default_rng(13)
    p = np.exp(-np.linspace(0, 8, 40))
    p /= p.sum()
    n = 300
    rejections = 0
    for _ in range(300):
        obs = rng.multinomial(n, p)
        res = chi2_gof(obs, p * n)
        assert res.cells < 40  # tail cells were pooled
        rejections += res.p_value < 0.05
    # two-sided binomial test of the rejection rate
    assert stats.binomtest(rejections, 300, 0.05).pvalue > ALPHA, rejections


def test_chi2_fails_outright_on_zero_pdf_samples():
    expected = np.array([50.0, 50.0, 0.0])
    assert chi2_gof(np.array([50, 49, 1]), expected).p_value == 0.0
    assert chi2_gof(np.array([50, 50, 0]), expected, zero_pdf_samples=1).p_value == 0.0
    assert chi2_gof(np.array([50, 50, 0]), expected).p_value > 0.5


def test_chi2_rejects_mismatched_totals():
    with pytest.raises(ValueError):
        chi2_gof(np.array([10, 10]), np.array([10.0, 20.0]))


def test_z_test_accepts_true_mean_and_rejects_shifted_mean():
    rng = np.random.default_rng(14)
    v = rng.normal(0.3, 1.0, 10_000)
    assert z_test_mean(v, 0.3)[1] > ALPHA
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert z_test_mean(v, 0.3 + 6 * se)[1] < ALPHA  # negative control: wrong mean
    assert z_test(1.0, 0.0, 1.0)[1] == 1.0 and z_test(1.0, 0.0, 1.1)[1] == 0.0
    assert z_test(np.nan, 1.0, 0.0)[1] == 0.0
