"""The covariance instrument end to end on a tiny McGuire Cornell box (16x16), and the
effect it exists to measure: spatial reuse correlates neighbouring pixels.

Statistics: fixed seeds; α = 0.01 per test (one z-test each). Correlations are
pixel-averaged Pearson r over seeds with delete-one-seed jackknife standard errors
(clrestir.metrics), which account for the spatial dependence between pixel pairs.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image
from scipy import stats

from clrestir import metrics
from clrestir.covariance import COLUMNS, render_stack, run_covariance
from clrestir.imageio import read_exr
from clrestir.settings import RenderSettings
from conftest import MCGUIRE_CORNELL, load_mcguire_cornell

ALPHA = 0.01
NEAR = [(1, 0), (0, 1), (1, 1), (-1, 1)]  # one of each ±d with |d| <= sqrt(2)


@pytest.fixture(scope="module")
def cornell(shared_scenes):
    sc = load_mcguire_cornell(shared_scenes)
    sc.camera_path = None
    return sc


@pytest.fixture(scope="module")
def renderer(cornell):
    from clrestir.pipeline import Renderer

    return Renderer(cornell, RenderSettings(resolution=(16, 16), frames=2, mutations=0))


def test_covariance_instrument_writes_all_outputs(cornell, tmp_path, oidn):
    settings = RenderSettings(resolution=(16, 16), spatial_radius=3.0)
    rows = run_covariance(cornell, settings, seeds=4, frames=2, mutations=[0], reference_spp=16, out_dir=tmp_path,
                          progress=False, name="mcguire", flip_seeds=1)
    assert len(rows) == 1 and set(rows[0]) == set(COLUMNS)
    for name in ("covariance.csv", "summary.md", "correlation_k0.csv", "maps_k0.exr", "reference.exr",
                 "correlation_vs_distance.png", "image_grid.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert not list(tmp_path.glob(".*")), "temporary files left behind"
    with open(tmp_path / "covariance.csv") as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == list(COLUMNS) and len(table) == 1
    r = rows[0]
    assert r["mutations"] == 0 and r["seeds"] == 4 and (r["width"], r["height"]) == (16, 16)
    for k in ("mean_variance", "mse", "relmse", "flip", "blur_mse", "denoise_mse", "denoise_flip", "corr_near"):
        assert np.isfinite(r[k]), k
    assert r["mean_variance"] > 0 and r["mse"] > r["blur_mse"] > 0
    assert r["corr_near_delta"] == 0.0 and r["corr_near_delta_se"] == 0.0  # the first setting is the baseline
    assert 0.0 <= r["shared_fraction"] <= 1.0 and r["duplicate_fraction"] == 0.0  # R = 1: no in-pixel twins
    with open(tmp_path / "correlation_k0.csv") as f:
        corr = {(int(x["dx"]), int(x["dy"])): float(x["corr"]) for x in csv.DictReader(f)}
    assert corr[(0, 0)] == pytest.approx(1.0, abs=1e-9)
    assert corr[(1, 0)] == corr[(-1, 0)] and (3, 0) in corr and (3, 1) not in corr  # disk of radius 3
    maps = read_exr(tmp_path / "maps_k0.exr")
    assert {"variance.Y", "corr_dx1.Y", "mean.R", "mean.G", "mean.B"} <= set(maps)
    assert maps["variance.Y"].shape == (16, 16) and np.nanmean(maps["variance.Y"]) == pytest.approx(
        r["mean_variance"], rel=1e-5)
    assert {"R", "G", "B", "stderr.R"} <= set(read_exr(tmp_path / "reference.exr"))
    assert "| 0 |" in (tmp_path / "summary.md").read_text()
    with Image.open(tmp_path / "correlation_vs_distance.png") as im:
        assert im.size[0] > 100


def test_covariance_cli_runs(shared_scenes, tmp_path):
    from clrestir.cli.main import cli

    obj = shared_scenes / MCGUIRE_CORNELL
    res = CliRunner().invoke(cli, [
        "covariance", str(obj), "--camera-origin", "0,1,6.8", "--camera-target", "0,1,0", "--fov", "19.5",
        "--resolution", "8x8", "--seeds", "2", "--frames", "1", "--mutations", "0", "--reference-spp", "4",
        "--no-denoise", "--spatial-radius", "2", "-o", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    with open(tmp_path / "out" / "covariance.csv") as f:
        row = next(csv.DictReader(f))
    assert row["width"] == "8" and row["spatial_radius"] == "2.0" and row["denoise_mse"] == ""
    bad = CliRunner().invoke(cli, ["covariance", str(obj), "--mutations", "0,x", "-o", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "--mutations" in bad.output


def test_covariance_spatial_reuse_correlates_neighbours(renderer):
    """With spatial reuse (4 neighbours within 3 px) neighbouring pixels share
    samples, so their errors correlate; with spatial_neighbors = 0 every pixel's
    estimate depends on its own random numbers only (temporal reuse is per pixel),
    so the mean neighbour correlation must be consistent with 0. One-sided z-test
    of the difference at α, then the control two-sided at α. Centre filter: the box
    filter's jitter adds independent noise to the pixels (most of these 16x16 pixels
    straddle an edge), which dilutes the correlation (measured with box: 0.025 ±
    0.010, z = 1.9 for the difference at 16 seeds); test_box_jitter_keeps_pixels_independent
    checks the box filter's side."""
    base = RenderSettings(resolution=(16, 16), frames=2, mutations=0, spatial_radius=3.0, pixel_filter="centre")
    on, _, _, _ = render_stack(renderer, base, seeds=16, frames=2, seed_base=100)
    off, _, _, _ = render_stack(renderer, base.replace(spatial_neighbors=0), seeds=16, frames=2, seed_base=100)
    c_on, se_on = metrics.mean_correlation_jackknife(on, NEAR)
    c_off, se_off = metrics.mean_correlation_jackknife(off, NEAR)
    z = (c_on - c_off) / np.hypot(se_on, se_off)
    assert c_on > 0 and z > stats.norm.ppf(1 - ALPHA), (c_on, se_on, c_off, se_off)
    assert abs(c_off) / se_off < stats.norm.ppf(1 - ALPHA / 2), (c_off, se_off)
    # (0, 0) is exactly 1 for both
    assert metrics.correlation_by_offset(on, 1)[(0, 0)] == pytest.approx(1.0)


def test_blotch_crop_finds_the_worst_window():
    """The image grid's crop is the window with the largest error sum; ties and
    borders: a single bright 3x3 patch must be inside the chosen 8x8 window."""
    from clrestir.covariance import blotch_crop

    err = np.zeros((32, 40))
    err[20:23, 30:33] = 1.0
    err[2, 2] = 2.0  # a larger single pixel loses to the patch's sum of 9
    x0, y0, size = blotch_crop(err, 8)
    assert size == 8 and x0 <= 30 and x0 + 8 >= 33 and y0 <= 20 and y0 + 8 >= 23
    assert blotch_crop(err, 100)[2] == 32  # clamped to the image


def test_box_jitter_keeps_pixels_independent(renderer):
    """Box filter without spatial reuse: each pixel's ray offset is its own random number
    (kernels/scene/camera.h pixel_offset), so neighbour errors stay uncorrelated
    (two-sided z-test at α). Negative control, rejected one-sided at α by the same
    statistic: one offset per frame for all pixels (CLR_TEST_SHARED_JITTER), a random
    number common to every pixel."""
    from clrestir import layout

    base = RenderSettings(resolution=(16, 16), frames=2, mutations=0, spatial_neighbors=0, pixel_filter="box")
    own, _, _, _ = render_stack(renderer, base, seeds=16, frames=2, seed_base=100)
    renderer.test_flags = layout.CONSTANTS["CLR_TEST_SHARED_JITTER"]
    try:
        shared, _, _, _ = render_stack(renderer, base, seeds=16, frames=2, seed_base=100)
    finally:
        renderer.test_flags = 0
    c_own, se_own = metrics.mean_correlation_jackknife(own, NEAR)
    c_shared, se_shared = metrics.mean_correlation_jackknife(shared, NEAR)
    assert abs(c_own) / se_own < stats.norm.ppf(1 - ALPHA / 2), (c_own, se_own)
    assert c_shared / se_shared > stats.norm.ppf(1 - ALPHA), (c_shared, se_shared)
