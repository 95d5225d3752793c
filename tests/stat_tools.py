"""Statistical helpers shared by the tests: chi-square goodness of fit (Mitsuba
style) and a 2-D sampler adapter for it, Sidak correction, z-tests of means, per-cell
pdf integration, and pixel-block means with their standard errors.

Use: histogram samples into cells, integrate the pdf over each cell (``integrate_cells``)
to get expected counts, then ``chi2_gof(observed, expected)``; compare the p-value
with ``sidak(alpha, number_of_tests_in_the_module)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass
class Chi2Result:
    p_value: float  # 0.0 when a sample fell where the pdf is 0
    statistic: float
    dof: int
    cells: int  # cells after pooling
    reason: str = ""  # why the test failed outright, if it did

    def __str__(self):
        extra = f", {self.reason}" if self.reason else ""
        return f"chi2={self.statistic:.2f} dof={self.dof} cells={self.cells} p={self.p_value:.3g}{extra}"


def sidak(alpha: float, tests: int) -> float:
    """Per-test significance so that ``tests`` independent tests reject a correct
    implementation with total probability ``alpha``: 1 - (1 - alpha)^(1/tests)."""
    if not (0 < alpha < 1) or tests < 1:
        raise ValueError("need 0 < alpha < 1 and tests >= 1")
    return 1.0 - (1.0 - alpha) ** (1.0 / tests)


def chi2_gof(observed, expected, min_expected: float = 5.0, zero_pdf_samples: int = 0) -> Chi2Result:
    """Pearson chi-square goodness of fit of histogram ``observed`` against ``expected``.

    ``expected`` are counts (pdf integrated per cell times the sample count); both
    must sum to the same total (an explicit "failure" cell may carry the mass a
    sampler does not place in the domain). Cells with expected < ``min_expected`` are
    pooled, smallest first, until the pool reaches ``min_expected`` (Mitsuba's
    ``ChiSquareTest``). The test fails outright (p = 0) if any sample lands in a cell
    whose expected count is 0, or if ``zero_pdf_samples`` > 0 (samples at which the
    pdf evaluates to 0).
    """
    obs = np.asarray(observed, np.float64).ravel()
    exp = np.asarray(expected, np.float64).ravel()
    if obs.shape != exp.shape:
        raise ValueError("observed and expected must have the same number of cells")
    if np.any(exp < 0) or not np.all(np.isfinite(exp)):
        raise ValueError("expected counts must be finite and >= 0")
    if zero_pdf_samples > 0:
        return Chi2Result(0.0, np.inf, 0, 0, f"{zero_pdf_samples} samples where the pdf is 0")
    bad = (exp == 0) & (obs > 0)
    if np.any(bad):
        return Chi2Result(0.0, np.inf, 0, 0, f"{int(obs[bad].sum())} samples in cells with expected count 0")
    if abs(obs.sum() - exp.sum()) > 1e-6 * max(exp.sum(), 1.0) + 1e-9 * obs.size:
        raise ValueError(f"totals differ: observed {obs.sum()} vs expected {exp.sum():.6g}")

    order = np.argsort(exp, kind="stable")
    e_sorted, o_sorted = exp[order], obs[order]
    keep_e, keep_o = [], []
    pool_e = pool_o = 0.0
    for e, o in zip(e_sorted, o_sorted):
        if e == 0:
            continue
        if e < min_expected or (0 < pool_e < min_expected):
            pool_e += e
            pool_o += o
            if pool_e >= min_expected:
                keep_e.append(pool_e)
                keep_o.append(pool_o)
                pool_e = pool_o = 0.0
        else:
            keep_e.append(e)
            keep_o.append(o)
    if pool_e > 0:  # a pool still below the threshold joins the smallest kept cell
        if keep_e:
            i = int(np.argmin(keep_e))
            keep_e[i] += pool_e
            keep_o[i] += pool_o
        else:
            keep_e.append(pool_e)
            keep_o.append(pool_o)
    e = np.array(keep_e)
    o = np.array(keep_o)
    dof = e.size - 1
    if dof < 1:
        raise ValueError("fewer than 2 cells after pooling: too few samples for a chi-square test")
    stat = float(np.sum((o - e) ** 2 / e))
    return Chi2Result(float(stats.chi2.sf(stat, dof)), stat, dof, int(e.size))


def chi2_sampler(x, y, x_edges, y_edges, cell_mass, n: int, zero_pdf_samples: int = 0) -> Chi2Result:
    """chi-square test of a 2-D sampler in the manner of Mitsuba's ``chi2.py``
    (``ChiSquareTest``: histogram the samples, integrate the pdf over the same cells,
    compare). Of ``n`` draws, the ones that returned a sample lie at (``x``, ``y``) in
    the grid ``x_edges`` x ``y_edges``; the other ``n - len(x)`` fall in one extra
    failure cell. ``cell_mass`` is the pdf integrated over each cell (shape (nx, ny),
    e.g. ``integrate_cells``; the pdf in the (x, y) measure); the failure cell expects
    the mass the cells miss, n (1 - sum), at least 0. ``zero_pdf_samples``: draws at
    which the evaluated pdf is 0 (the test then fails outright)."""
    obs, _, _ = np.histogram2d(x, y, bins=[x_edges, y_edges])
    expected = np.asarray(cell_mass, np.float64).ravel() * n
    fail_exp = max(n - expected.sum(), 0.0)
    return chi2_gof(np.append(obs.ravel(), n - len(x)), np.append(expected, fail_exp), zero_pdf_samples=zero_pdf_samples)


def z_test_mean(values, expected_mean: float) -> tuple[float, float]:
    """Two-sided z-test that the mean of i.i.d. ``values`` equals ``expected_mean``,
    with the sample standard error. Returns (z, p_value). Needs >= 2 values; a zero
    standard error gives p = 1 if the mean matches exactly, else 0."""
    v = np.asarray(values, np.float64).ravel()
    if v.size < 2:
        raise ValueError("need at least two values")
    return z_test(v.mean(), v.std(ddof=1) / np.sqrt(v.size), expected_mean)


def z_test(mean: float, stderr: float, expected_mean: float) -> tuple[float, float]:
    """Two-sided z-test of an estimate ``mean`` with standard error ``stderr``."""
    diff = mean - expected_mean
    if not np.isfinite(mean):
        return np.inf, 0.0
    if stderr == 0:
        return (0.0, 1.0) if diff == 0 else (np.inf, 0.0)
    z = diff / stderr
    return float(z), float(2.0 * stats.norm.sf(abs(z)))


def sidak_z(alpha: float, tests: int) -> float:
    """Critical |z| of ``tests`` two-sided normal tests with family-wise level ``alpha``
    (Sidak): a correct implementation exceeds it anywhere with probability ``alpha``."""
    return float(stats.norm.isf(sidak(alpha, tests) / 2))


def block_t_test(mean, se, ref, ref_se, df: int, alpha: float) -> tuple[int, float]:
    """Two-sided tests that each block's estimate ``mean`` (standard error ``se``)
    equals the reference ``ref`` (standard error ``ref_se``), Sidak-corrected to
    family-wise ``alpha`` over the blocks: z = (mean - ref) / sqrt(se^2 + ref_se^2),
    referred to Student's t with ``df`` degrees of freedom (``mean`` over df + 1
    seeds; df = 0: the normal). Returns (blocks rejected, smallest p)."""
    z = (mean - ref) / np.sqrt(se**2 + ref_se**2 + 1e-30)
    p = 2 * (stats.t.sf(np.abs(z), df=df) if df else stats.norm.sf(np.abs(z)))
    return int((p < sidak(alpha, p.size)).sum()), float(p.min())


def gauss_legendre(a, b, order: int):
    """Nodes and weights of ``order``-point Gauss-Legendre quadrature on each interval
    [a_i, b_i]: arrays of shape (len(a), order)."""
    x, w = np.polynomial.legendre.leggauss(order)
    a = np.asarray(a, np.float64)[:, None]
    b = np.asarray(b, np.float64)[:, None]
    half = 0.5 * (b - a)
    return a + half * (x[None, :] + 1.0), half * w[None, :]


def integrate_cells(f, x_edges, y_edges, order: int = 6) -> np.ndarray:
    """Integral of f(x, y) over every cell of the grid ``x_edges`` x ``y_edges``
    (tensor Gauss-Legendre, ``order``^2 nodes per cell). ``f`` takes flat arrays x, y
    and returns flat values. Returns an array of shape (len(x_edges)-1, len(y_edges)-1)."""
    xe, ye = np.asarray(x_edges, np.float64), np.asarray(y_edges, np.float64)
    xn, xw = gauss_legendre(xe[:-1], xe[1:], order)  # (nx, o)
    yn, yw = gauss_legendre(ye[:-1], ye[1:], order)  # (ny, o)
    nx, ny = xn.shape[0], yn.shape[0]
    X = np.broadcast_to(xn[:, None, :, None], (nx, ny, order, order))
    Y = np.broadcast_to(yn[None, :, None, :], (nx, ny, order, order))
    W = xw[:, None, :, None] * yw[None, :, None, :]
    vals = np.asarray(f(X.ravel(), Y.ravel()), np.float64).reshape(nx, ny, order, order)
    return (vals * W).sum(axis=(2, 3))


def block_means(a, block: int) -> np.ndarray:
    """Mean over block x block pixel tiles of the last two axes of ``a`` (..., H, W)."""
    a = np.asarray(a)
    h, w = a.shape[-2:]
    return a.reshape(*a.shape[:-2], h // block, block, w // block, block).mean(axis=(-1, -3))


def block_se(pixel_se, block: int) -> np.ndarray:
    """Standard error of each tile's mean (``block_means``) from independent per-pixel
    standard errors (..., H, W)."""
    return np.sqrt(block_means(np.asarray(pixel_se) ** 2, block) / block**2)


def frame_average_blocks(renderer, settings, frames: int, block: int, weights) -> np.ndarray:
    """Tile means of ``frames`` frames of ``settings`` from a reset sequence, averaged
    and reduced to one channel by ``weights`` (e.g. luminance), or to m channels by a
    (3, m) matrix (then (m, tiles_y, tiles_x)). Every frame's device error counts must
    be zero."""
    renderer.set_settings(settings)
    renderer.reset()
    acc = 0.0
    for _ in range(frames):
        res = renderer.render_frame()
        assert not any(res.errors.values()), res.errors
        acc = acc + res.image
    proj = (acc / frames) @ weights
    return block_means(np.moveaxis(proj, -1, 0) if proj.ndim == 3 else proj, block)


def seed_block_stats(renderer, base, seeds: int, frames: int, block: int, weights, **knobs):
    """Tile means of a frame-averaged estimate over independent seeds: for seeds 1 ..
    ``seeds``, ``frame_average_blocks`` of ``base.replace(seed=s, **knobs)``; returns
    (mean over seeds, standard error of that mean) per tile."""
    est = np.array([frame_average_blocks(renderer, base.replace(seed=s + 1, **knobs), frames, block, weights)
                    for s in range(seeds)])
    return est.mean(0), est.std(0, ddof=1) / np.sqrt(seeds)
