"""Numeric check of the supplement's covariance formulas S(11) and S(17) on a 1-D toy
(host numpy oracle; no OpenCL).

Model (the supplement's §1 setup, specialised to one shared input):
- Domain Ω = [0, 1], Lebesgue measure. Source target p̂_s(x) = 1 + x; receivers'
  targets p̂¹(x) = 0.05 + (1 - x)^4 and p̂²(x) = 0.05 + (1 - x)^3, both very unlike
  p̂_s. The integrand of receiver i is its target (f^i = p̂^i, as in the supplement).
- Each receiver i has M = 2 inputs (X_j^i, W_j^i), j = 1, 2, all produced by RIS for
  the source target p̂_s (so every input's target is p̂_j^i = p̂_s) from Mc
  candidates of the uniform source pdf: W = (1/p̂_s(X)) (1/Mc) Σ_c p̂_s(x_c).
- Input 1 is *the same* (X, W) for both receivers (one source reservoir that both
  reuse, or a duplicate spread by earlier reuse); input 2 is an independent RIS
  output per receiver. The inputs of one receiver are distinct, as the supplement
  assumes.
- Spatial reuse: identity shift, constant MIS weights 1/M. Its pixel estimate is
  S(6) with mutations, S(14) without:
      F^i = (1/M) Σ_j p̂^i(Y_j^i) / p̂_s(Y_j^i) · p̂_s(X_j^i) W_j^i   (Y = X without).
- Mutations: each input copy is mutated on its own, which is what the supplement's
  limit assumes (Y_j^i independent of each other and of X, W). "Many" mutations are
  simulated two ways: (a) the limit itself, Y ~ p̄_s drawn exactly and independently;
  (b) 200 real Metropolis-Hastings steps under p̂_s from X (wrapped Gaussian random
  walk on the circle [0, 1), symmetric, so a = min(1, p̂_s(Y)/p̂_s(X))), an
  independent chain per copy.

Predictions: only the shared pair (j = k = 1) has a non-zero term, so
    S(17): Cov(F¹, F²) = ‖p̂¹‖‖p̂²‖/M² · E[(p̄¹(X)W − 1)(p̄²(X)W − 1)]   (no mutations)
    S(11): Cov(F¹, F²) = ‖p̂¹‖‖p̂²‖/M² · E[(p̄_s(X)W − 1)²]           (many mutations)
Norms by quadrature; the expectations over the RIS output (X, W) by an independent,
Rao-Blackwellised Monte Carlo (sum over the candidates weighted by their selection
probability, fresh random numbers) so the oracle shares nothing with the simulation.

The supplement's limit needs every *copy* mutated independently. If instead the
shared source reservoir is mutated once and both receivers read the same Y (what a
pipeline does when two pixels reuse the same neighbour in the same frame), A^i =
p̂^i(Y)/p̂_s(Y) are dependent through Y and, with B = p̂_s(X)W,
    Cov(F¹, F²) = (1/M²) (E[A¹A²] E[B²] − ‖p̂¹‖‖p̂²‖)            ('shared-mutation')
which does not vanish even for perfect importance sampling (B = ‖p̂_s‖): it is the
covariance of two one-sample estimators that use the same point. Mutations then do
not decorrelate that pair at all (here it even exceeds S(17)). Checked too.

Each empirical covariance (mean of centred products over N independent trials, with
its sample standard error) is z-tested against its formula at α = 0.01 in total,
Šidák-corrected over the PASS_TESTS tests that must accept. Negative control: the
swapped formulas must be rejected at the same per-test level.

clrestir's own instrument (clrestir/covariance.py reports metrics.pixel_variance and
metrics.mean_correlation_jackknife over seeds) is run on the same trials laid out as
a stack of 1 x 2 images (one trial = one seed): its correlation at offset (1, 0)
must match the formulas' ρ = Cov / sqrt(Var¹ Var²), z-tested with its own jackknife
standard error at α = 0.01 (Šidák over INSTRUMENT_TESTS), the swapped formula's ρ
rejected.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from clrestir import metrics
from stat_tools import sidak, sidak_z, z_test

ALPHA = 0.01
PASS_TESTS = 6  # z-tests below that a correct formula must pass
ALPHA_EACH = sidak(ALPHA, PASS_TESTS)
M = 2  # inputs per receiving pixel
INSTRUMENT_TRIALS = 4000  # the jackknife is O(S^2)
INSTRUMENT_TESTS = 2


def target_s(x):
    return 1.0 + x


def target_1(x):
    return 0.05 + (1.0 - x) ** 4


def target_2(x):
    return 0.05 + (1.0 - x) ** 3


NORM_S, NORM_1, NORM_2 = (integrate.quad(f, 0.0, 1.0)[0] for f in (target_s, target_1, target_2))


def ris(rng, n, mc):
    """n independent RIS outputs (X, W) for p̂_s from mc uniform candidates."""
    c = rng.random((n, mc))
    w = target_s(c) / mc  # resampling weights p̂_s / p_src / Mc, p_src = 1
    weight_sum = w.sum(axis=1)
    u = rng.random(n) * weight_sum
    pick = np.minimum((np.cumsum(w, axis=1) < u[:, None]).sum(axis=1), mc - 1)
    x = c[np.arange(n), pick]
    return x, weight_sum / target_s(x)


def sample_source_target(rng, n):
    """Exact samples of p̄_s = (1 + x) / 1.5 by inverting its cdf (x + x^2/2) / 1.5."""
    return -1.0 + np.sqrt(1.0 + 3.0 * rng.random(n))


def metropolis(rng, x, steps, sigma=0.3):
    """``steps`` MH steps under p̂_s with a wrapped (symmetric) Gaussian random walk."""
    x = x.copy()
    for _ in range(steps):
        y = (x + sigma * rng.standard_normal(x.shape)) % 1.0
        accept = rng.random(x.shape) * target_s(x) < target_s(y)
        x = np.where(accept, y, x)
    return x


def simulate(seed, n, mc, mutation):
    """Pixel estimates (F¹, F²) of n independent trials; mutation in {none, limit,
    mh, shared-limit} (the last: one limit mutation of the shared input, read by both)."""
    rng = np.random.default_rng(seed)
    shared = ris(rng, n, mc)
    shared_y = sample_source_target(rng, n)
    out = []
    for target in (target_1, target_2):
        total = np.zeros(n)
        for j, (x, w) in enumerate((shared, ris(rng, n, mc))):
            if mutation == "none":
                total += target(x) * w
            else:
                if mutation == "shared-limit" and j == 0:
                    y = shared_y
                elif mutation == "mh":
                    y = metropolis(rng, x, 200)
                else:
                    y = sample_source_target(rng, n)
                total += target(y) / target_s(y) * target_s(x) * w  # S(1) then S(2)
        out.append(total / M)
    return out


def empirical_cov(f1, f2):
    """Sample covariance over trials and its standard error (centred-product mean)."""
    prod = (f1 - f1.mean()) * (f2 - f2.mean())
    return prod.mean(), prod.std(ddof=1) / np.sqrt(prod.size)


def formula(which, mc, seed=12345, n=400_000):
    """S(17) ('no-mutation') or S(11) ('many-mutations') for the shared pair, with the
    Monte Carlo standard error of its expectation."""
    rng = np.random.default_rng(seed)
    c = rng.random((n, mc))
    w = target_s(c) / mc
    weight_sum = w.sum(axis=1)
    prob = w / weight_sum[:, None]  # probability that candidate c is the RIS output
    ucw = weight_sum[:, None] / target_s(c)  # its W if picked
    k = NORM_1 * NORM_2 / M**2
    if which == "shared-mutation":
        e_a12 = integrate.quad(lambda x: target_1(x) * target_2(x) / target_s(x) / NORM_S, 0.0, 1.0)[0]
        b2 = weight_sum**2  # B = p̂_s(X) W = weight_sum for a RIS output
        return (e_a12 * b2.mean() - NORM_1 * NORM_2) / M**2, e_a12 * b2.std(ddof=1) / np.sqrt(n) / M**2
    if which == "no-mutation":
        term = (target_1(c) / NORM_1 * ucw - 1.0) * (target_2(c) / NORM_2 * ucw - 1.0)
    else:
        term = (target_s(c) / NORM_S * ucw - 1.0) ** 2
    e = (prob * term).sum(axis=1)
    return k * e.mean(), k * e.std(ddof=1) / np.sqrt(n)


def check(emp, form):
    """Two-sided z-test of the empirical covariance against a formula; returns p."""
    (c, se), (f, sef) = emp, form
    return z_test(c, float(np.hypot(se, sef)), f)[1]


CASES = [  # (mutation, Mc, formula that must hold, trials)
    ("none", 4, "no-mutation", 400_000),
    ("none", 1, "no-mutation", 400_000),
    ("limit", 4, "many-mutations", 400_000),
    ("limit", 1, "many-mutations", 400_000),
    ("mh", 4, "many-mutations", 100_000),
    ("shared-limit", 4, "shared-mutation", 400_000),
]
assert len(CASES) == PASS_TESTS
SWAP = {"no-mutation": "many-mutations", "many-mutations": "no-mutation", "shared-mutation": "many-mutations"}


@pytest.fixture(scope="module")
def runs():
    out = {}
    for i, (mutation, mc, _, n) in enumerate(CASES):
        f1, f2 = simulate(1000 + i, n, mc, mutation)
        out[(mutation, mc)] = (empirical_cov(f1, f2), f1.var(ddof=1), f2.var(ddof=1),
                               np.stack([f1[:INSTRUMENT_TRIALS], f2[:INSTRUMENT_TRIALS]], axis=1)[:, None, :])
    return out


@pytest.mark.parametrize("mutation,mc,which,n", CASES)
def test_supplement_covariance_matches_formula(runs, mutation, mc, which, n):
    emp = runs[(mutation, mc)][0]
    p = check(emp, formula(which, mc))
    assert p > ALPHA_EACH, f"{mutation}, Mc={mc}: cov {emp[0]:.3e} ± {emp[1]:.1e} vs {which} {formula(which, mc)[0]:.3e}"


@pytest.mark.parametrize("mutation,mc,which,n", CASES)
def test_supplement_covariance_swapped_formula_rejected(runs, mutation, mc, which, n):
    """Negative control: the other formula must not fit."""
    p = check(runs[(mutation, mc)][0], formula(SWAP[which], mc))
    assert p < ALPHA_EACH, f"{mutation}, Mc={mc}: {SWAP[which]} formula not rejected (p={p:.3g})"


def test_supplement_covariance_many_mutations_not_zero_with_poor_sampling(runs):
    """S(11) is not 'zero': with Mc = 1 (W = 1/p_src, poor importance sampling of p̂_s)
    its term is measurably positive, and the simulation sees it (rejects cov = 0)."""
    emp = runs[("limit", 1)][0]
    assert formula("many-mutations", 1)[0] > 3 * formula("many-mutations", 4)[0]  # 6.9e-4 vs 1.7e-4
    assert z_test(emp[0], emp[1], 0.0)[1] < ALPHA_EACH


def test_supplement_variance_barely_changes_while_covariance_drops(runs):
    """Supplement §2: a pixel's variance (its covariance with itself) changes little
    with mutations while the covariance between the two pixels collapses. Stated
    thresholds: variance within ±25 %, covariance below 5 % of its no-mutation value
    (predicted here: about +13 % and 0.6 %)."""
    (cov0, _), v1_0, v2_0, _ = runs[("none", 4)]
    for key in (("limit", 4), ("mh", 4)):
        (cov_m, se_m), v1_m, v2_m, _ = runs[key]
        assert abs(v1_m / v1_0 - 1) < 0.25 and abs(v2_m / v2_0 - 1) < 0.25, (key, v1_0, v1_m, v2_0, v2_m)
        assert cov_m + 3 * se_m < 0.05 * cov0, (key, cov0, cov_m)


@pytest.mark.parametrize("mutation,which", [("none", "no-mutation"), ("limit", "many-mutations")])
def test_covariance_instrument_on_supplement_model(runs, mutation, which):
    """clrestir's instrument measures the supplement's covariance: on a stack of 1 x 2
    'images' (F¹, F²) over INSTRUMENT_TRIALS seeds, metrics.pixel_variance equals the
    per-pixel sample variance and metrics.mean_correlation_jackknife at offset (1, 0)
    matches rho = formula / sqrt(Var¹ Var²) (variances from all trials) within its
    jackknife standard error; the swapped formula's rho is rejected. (The sample r is
    biased towards 0 by ~rho (1 - rho^2) / (2 S) < 1e-4 here, far below the se.)"""
    (_, _), v1, v2, stack = runs[(mutation, 4)]
    var = metrics.pixel_variance(stack)
    np.testing.assert_allclose(var[0], stack[:, 0, :].var(axis=0, ddof=1), rtol=1e-12)
    r, se = metrics.mean_correlation_jackknife(stack, [(1, 0)])
    assert r == pytest.approx(metrics.correlation_by_offset(stack, 1.0)[(1, 0)], rel=1e-12)
    zc = sidak_z(ALPHA, INSTRUMENT_TESTS)
    rho = formula(which, 4)[0] / np.sqrt(v1 * v2)
    assert abs(r - rho) / se < zc, (r, se, rho)
    bad = formula(SWAP[which], 4)[0] / np.sqrt(v1 * v2)
    assert abs(r - bad) / se > zc, (r, se, bad)
