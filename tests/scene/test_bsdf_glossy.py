"""χ² of GGX sampling at low roughness (the Veach plates use alpha down to 0.005).

A fixed (cos θ, φ) grid cannot resolve such a peaked lobe, so the cells here live in
a frame around the mirror direction r of wo: ψ = angle(wi, r), φ = azimuth about r.
The ψ edges are quantiles of a *pilot* batch of samples (independent of the tested
batch, so the cells are fixed before the test sees its data); expected counts
integrate bsdf_pdf · sin ψ per cell (Gauss-Legendre). α = 0.01, Šidák over the
cases; the negative control (the pdf of a 15 % rougher lobe) must be rejected.
"""

import numpy as np
import pytest

from probes import BSDF_SAMPLES as N, Z, Bsdf, upload, wo_at
from stat_tools import chi2_sampler, integrate_cells, sidak

CASES = [(r, t) for r in (0.02, 0.05, 0.1, 0.2) for t in (0.0, 30.0, 60.0)]
ALPHA = sidak(0.01, len(CASES))
PARAMS = (1.0, 1.0, 1.0, 1.0)  # white metal: the specular lobe alone
PSI_BINS, PHI_BINS = 16, 12


class SeededBsdf(Bsdf):
    def __init__(self, device, seed):
        super().__init__(device, ggx=True)
        rng = np.random.default_rng(seed)
        self.u = np.zeros((N, 4), np.float32)
        self.u[:, :3] = rng.random((N, 3), dtype=np.float32)
        self.u_buf = upload(device, self.u)


@pytest.fixture(scope="module")
def batches(device):
    return SeededBsdf(device, 101), SeededBsdf(device, 202)


def _frame(r):
    t = np.cross(r, [1.0, 0.0, 0.0] if abs(r[0]) < 0.9 else [0.0, 1.0, 0.0])
    t /= np.linalg.norm(t)
    return t, np.cross(r, t), r


def _coords(wi, frame):
    t, b, r = frame
    # atan2 of (|wi x r|, wi . r): arccos of a float32 dot product near 1 would lose
    # ~3e-4 rad, a third of the narrowest lobe here
    psi = np.arctan2(np.linalg.norm(np.cross(wi, r), axis=-1), wi @ r)
    phi = np.mod(np.arctan2(wi @ b, wi @ t), 2 * np.pi)
    return psi, phi


def _dirs(psi, phi, frame):
    t, b, r = frame
    s = np.sin(psi)
    return (s * np.cos(phi))[..., None] * t + (s * np.sin(phi))[..., None] * b + np.cos(psi)[..., None] * r


def _chi2(pilot, test, rough, theta, pdf_rough=None):
    wo = np.array(wo_at(theta))
    r = 2 * wo[2] * np.array(Z) - wo  # mirror direction about the normal z
    frame = _frame(r)
    dp, _ = pilot.sample(PARAMS, rough, Z, tuple(wo))
    psi_p, _ = _coords(dp[dp[:, 3] > 0, :3].astype(np.float64), frame)
    inner = np.quantile(psi_p, np.linspace(0, 1, PSI_BINS + 1)[1:-1])
    psi_edges = np.concatenate([[0.0], inner, [np.pi]])
    phi_edges = np.linspace(0, 2 * np.pi, PHI_BINS + 1)
    d, p_eval = test.sample(PARAMS, rough, Z, tuple(wo))
    ok = d[:, 3] > 0
    psi, phi = _coords(d[ok, :3].astype(np.float64), frame)
    rr = rough if pdf_rough is None else pdf_rough

    def density(ps, ph):
        w = _dirs(ps, ph, frame).reshape(-1, 3)
        return test.eval(PARAMS, rr, Z, tuple(wo), w)[1].reshape(ps.shape) * np.sin(ps)

    # each ψ cell integrated over 32 sub-cells (geometric in ψ, so the peaked lobe at
    # the inner edge of the wide tail cell is resolved)
    fine, owner = [], []
    for i, (lo, hi) in enumerate(zip(psi_edges[:-1], psi_edges[1:])):
        sub = np.linspace(lo, hi, 33) if lo == 0 else np.geomspace(lo, hi, 33)
        fine.append(sub[:-1] if i < PSI_BINS - 1 else sub)
        owner += [i] * 32
    fine = np.concatenate(fine)
    sub_int = integrate_cells(density, fine, phi_edges, order=8)
    expected = np.zeros((PSI_BINS, PHI_BINS))
    np.add.at(expected, np.array(owner), sub_int)
    zero = int(np.sum(ok & (p_eval <= 0)))
    return chi2_sampler(psi, phi, psi_edges, phi_edges, expected, N, zero_pdf_samples=zero)


@pytest.mark.parametrize("rough,theta", CASES)
def test_bsdf_ggx_low_roughness_chi2(batches, rough, theta):
    pilot, test = batches
    res = _chi2(pilot, test, rough, theta)
    assert res.p_value > ALPHA, res
    # 15 % rougher than the lobe actually sampled (roughness 0.02 is below the
    # alpha >= 1e-3 clamp of bsdf.h, so it samples roughness sqrt(1e-3))
    bad = _chi2(pilot, test, rough, theta, pdf_rough=max(rough, np.sqrt(1e-3)) / 0.85)
    assert bad.p_value < ALPHA, bad
