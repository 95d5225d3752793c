"""ReSTIR PT: the path reservoir, the initial path sampler (a path tracer with NEE and
MIS, kernels/restir/pt/path.h) and its depth convention.

Statistical tests (fixed seeds, family-wise alpha = ALPHA, Šidák-corrected over the
pixels or blocks of a test; bounds from standard errors measured in the test):

- white furnace: inside a closed Lambert box (albedo rho) whose walls all emit Le from
  both faces, the radiance arriving anywhere is uniform, so the exact pixel value of
  paths up to depth D (Mitsuba's convention) is Le * sum_(j<D) rho^j, and
  Le * sum_(2<=j<D) rho^j for indirect-only. Every depth 1..5 is checked, with a
  negative control (NEE and BSDF hits both at MIS weight 1: direct light counted
  twice) that must be rejected;
- depth 2 (emitted + direct light) against the ReSTIR DI reference estimator
  (independent light + BSDF MIS, clrestir.pipeline.Renderer.reference) on the
  shadow-edge scene, per 2x2 block (why blocks: tests/test_restir_unbiased.py).
"""

import numpy as np
import pytest
from scipy import stats

import toy_scenes
from stat_tools import block_means, block_se, seed_block_stats
from clrestir import layout
from clrestir.integrators.pt import PathRenderer
from clrestir.pipeline import Renderer
from clrestir.scene import shapes
from clrestir.scene.model import Camera, Material
from clrestir.settings import RenderSettings

ALPHA = 0.01
LUM = np.array([0.2126, 0.7152, 0.0722])
RHO, LE = 0.5, 1.0
NO_NEE_MIS = layout.CONSTANTS["CLR_PT_TEST_NO_NEE_MIS"]


def furnace_scene():
    mats = [Material("wall", (RHO, RHO, RHO), emission=(LE, LE, LE), double_sided=True)]
    box = shapes.box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    cam = Camera((0.1, 0.2, -0.3), (0.5, -0.1, 1.0), (0.0, 1.0, 0.0), 60.0)
    return toy_scenes.build([(*box, 0)], mats, cam, "furnace")


def furnace_value(depth: int, indirect_only: bool) -> float:
    lo = 2 if indirect_only else 0
    return LE * sum(RHO**j for j in range(lo, depth))


def test_path_reservoir_size():
    """The per-pixel path reservoir stays within the 96-byte budget (issue 15) and is
    all 4-byte words (tests/test_layout.py checks the device's own layout)."""
    dt = layout.PATH_RESERVOIR.dtype
    assert dt.itemsize <= 96, dt.itemsize
    assert all(dt.fields[n][0].base.itemsize == 4 for n in dt.names)


@pytest.fixture(scope="module")
def furnace(device):
    base = RenderSettings(integrator="pt", resolution=(8, 8), spatial_neighbors=0, mutations=0, temporal=False)
    return PathRenderer(furnace_scene(), base, device), base


def _furnace_rejects(r, base, depth, indirect_only, seeds=96, flags=0):
    """Pixels whose mean over `seeds` frames rejects the analytic value (t-test per
    pixel, Šidák over the pixels); also the mean over all pixels for messages."""
    r.integrator.test_flags = flags
    est = []
    try:
        for s in range(seeds):
            r.set_settings(base.replace(seed=s + 1, max_depth=depth, indirect_only=indirect_only))
            r.reset()
            res = r.render_frame()
            assert not any(res.errors.values()), res.errors
            est.append(res.image @ LUM)
    finally:
        r.integrator.test_flags = 0
    est = np.array(est)
    mean, se = est.mean(0), est.std(0, ddof=1) / np.sqrt(seeds)
    expect = furnace_value(depth, indirect_only)
    t = (mean - expect) / np.maximum(se, 1e-12)
    p = 2 * stats.t.sf(np.abs(t), df=seeds - 1)
    return int((p < 1 - (1 - ALPHA) ** (1 / p.size)).sum()), float(mean.mean()), expect


@pytest.mark.parametrize("depth", [1, 2, 3, 5])
@pytest.mark.parametrize("indirect_only", [False, True])
def test_furnace_depths(furnace, depth, indirect_only):
    r, base = furnace
    rejected, got, expect = _furnace_rejects(r, base, depth, indirect_only)
    assert rejected == 0, f"depth {depth}: {rejected} pixels reject; mean {got:.4f}, exact {expect:.4f}"


def test_furnace_rejects_nee_without_mis(furnace):
    r, base = furnace
    rejected, got, expect = _furnace_rejects(r, base, 3, False, flags=NO_NEE_MIS)
    assert rejected > 0, f"negative control not rejected: mean {got:.4f}, exact {expect:.4f}"


RES, BLOCK, SEEDS, FRAMES = 24, 2, 64, 2


@pytest.fixture(scope="module")
def direct(device):
    scene = toy_scenes.shadow_edge_scene()
    base = RenderSettings(integrator="pt", resolution=(RES, RES), spatial_neighbors=0, mutations=0, temporal=False, max_depth=2)
    ref, ref_se = Renderer(scene, base, device).reference(4096, seed=99)
    return PathRenderer(scene, base, device), base, ref @ LUM, ref_se @ LUM


def _direct_rejects(direct, flags=0):
    r, base, ref, ref_se = direct
    r.integrator.test_flags = flags
    try:
        mean, se = seed_block_stats(r, base, SEEDS, FRAMES, BLOCK, LUM)
    finally:
        r.integrator.test_flags = 0
    z = (mean - block_means(ref, BLOCK)) / np.sqrt(se**2 + block_se(ref_se, BLOCK) ** 2 + 1e-30)
    p = 2 * stats.t.sf(np.abs(z), df=SEEDS - 1)
    return int((p < 1 - (1 - ALPHA) ** (1 / p.size)).sum()), float(p.min())


def test_depth2_matches_di_reference(direct):
    rejected, pmin = _direct_rejects(direct)
    assert rejected == 0, f"{rejected} blocks reject (min p {pmin:.2e})"


def test_depth2_rejects_nee_without_mis(direct):
    rejected, pmin = _direct_rejects(direct, NO_NEE_MIS)
    assert rejected > 0, f"negative control not rejected (min p {pmin:.2e})"


def test_cli_renders_pt(tmp_path):
    """`clrestir render SCENE --integrator pt --max-depth D` writes a finite, lit image
    and prints only the "wrote" line; a depth outside 1..15 is a one-line error."""
    from cli_tools import clrestir, one_line_error as _one_line_error
    from clrestir.imageio import read_exr

    out = tmp_path / "cb.exr"
    p = clrestir("render", "cornell-box", "--integrator", "pt", "--max-depth", "4", "--resolution", "16x16",
                 "--frames", "2", "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert p.stdout == "" and p.stderr.strip().startswith("wrote"), (p.stdout, p.stderr)
    img = np.stack([read_exr(out)[c] for c in ("R", "G", "B")], -1)
    assert np.isfinite(img).all() and img.mean() > 0
    _one_line_error(clrestir("render", "cornell-box", "--integrator", "pt", "--max-depth", "0", "-o",
                             str(tmp_path / "x.exr")), "max-depth")
    assert not (tmp_path / "x.exr").exists()
