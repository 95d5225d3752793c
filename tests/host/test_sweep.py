"""Sweep: grid parsing and validation, Pareto marking, error ordering, reference
cache reuse, output folder and the CLI command. Tiny resolutions (CI-sized)."""

import csv

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image
from scipy import stats

from clrestir import sweep
from clrestir.errors import ClrestirError
from clrestir.settings import RenderSettings
from stat_tools import sidak, z_test

# No reuse, no mutations: the error depends on the initial candidates alone.
NO_REUSE = RenderSettings(temporal=False, spatial_neighbors=0, mutations=0)


def _row(x, y):
    return {"ms_per_frame": x, "relmse": y}


def test_sweep_pareto_marking_synthetic():
    rows = [
        _row(1.0, 10.0),  # fastest: optimal
        _row(2.0, 5.0),  # optimal
        _row(2.0, 6.0),  # dominated by (2, 5): same time, higher error
        _row(3.0, 5.0),  # dominated by (2, 5): slower, same error
        _row(4.0, 1.0),  # optimal
        _row(5.0, 2.0),  # dominated by (4, 1)
        _row(0.5, float("nan")),  # never optimal, dominates nothing
        _row(4.0, 1.0),  # exact duplicate of an optimal point: both stay optimal
    ]
    assert sweep.pareto_mask(rows) == [True, True, False, False, True, False, False, True]


def test_sweep_pareto_brute_force_random():
    rng = np.random.default_rng(3)
    rows = [_row(float(x), float(y)) for x, y in rng.integers(0, 6, size=(40, 2))]
    mask = sweep.pareto_mask(rows)
    pts = [(r["ms_per_frame"], r["relmse"]) for r in rows]
    for i, (x, y) in enumerate(pts):
        strictly_better = [(a, b) for a, b in pts if a <= x and b <= y and (a, b) != (x, y)]
        assert mask[i] == (not strictly_better)
    assert 0 < sum(mask) < len(rows)


def test_sweep_parse_grid_types_and_errors():
    g = sweep.parse_grid(["initial_light_candidates=4,16", "mis=constant,pairwise", "temporal=on,off",
                          "spatial-radius=10,20.5"])
    assert g == {"initial_light_candidates": [4, 16], "mis": ["constant", "pairwise"], "temporal": [True, False],
                 "spatial_radius": [10.0, 20.5]}
    assert isinstance(g["spatial_radius"][0], float)
    for bad, word in [("no_such_knob=1,2", "unknown knob"), ("mutations=one", "integer"),
                      ("resolution=8,16", "cannot be swept"), ("seed=1,2", "--seeds"), ("mis", "KNOB=V1"),
                      ("temporal=maybe", "true/false"), ("mis=", "no values")]:
        with pytest.raises(ClrestirError, match=word) as info:
            sweep.parse_grid([bad])
        assert "\n" not in str(info.value)


def test_sweep_bad_values_fail_before_any_work(monkeypatch, tmp_path):
    def no_work(*a, **k):
        raise AssertionError("rendering started before the grid was validated")

    monkeypatch.setattr(sweep, "get_renderer", no_work)
    monkeypatch.setattr(sweep, "_compute_reference", no_work)
    for grid, word in [({"mis": ["constant", "nonsense"]}, "mis"), ({"mutations": [0, -1]}, "mutations"),
                       ({"spatial_neighbors": [3, 99]}, "spatial-neighbors"), ({"bogus": [1]}, "unknown knob"),
                       ({"initial_light_candidates": [0], "initial_bsdf_candidates": [0]}, "must be >= 1")]:
        with pytest.raises(ClrestirError, match=word):
            sweep.run_sweep("cornell-box", grid, frames=2, resolution=(8, 8), out_dir=tmp_path, cache_dir=tmp_path,
                            progress=False, base=NO_REUSE)
    assert not (tmp_path / "images").exists()


# One-sided z-tests of "more candidates, lower relMSE": alpha = 0.01 in total that a
# sweep whose error does not fall passes them, Sidak-corrected over the two claims.
ALPHA = 0.01
Z_IMPROVES = stats.norm.ppf(1.0 - sidak(ALPHA, 2))  # 2.58


def _pixel_relmse(images, ref) -> np.ndarray:
    """Per-pixel relMSE (H, W): metrics.relmse's summand averaged over channels and seeds."""
    err = (np.stack(images).astype(np.float64) - ref) ** 2 / (ref**2 + 1e-2)
    return err.mean(axis=(0, -1))


def _improvement_z(err_few, err_many) -> float:
    """z of mean(err_few - err_many) over pixels, paired by pixel, with the measured
    standard error. Without reuse every pixel is an independent estimate, so pixels
    are i.i.d. units; pairing removes the (shared) reference noise and the pixel-to-
    pixel spread of the expected error, which only enlarges the standard error."""
    d = (err_few - err_many).ravel()
    return z_test(d.mean(), d.std(ddof=1) / np.sqrt(d.size), 0.0)[0]


def test_sweep_more_candidates_lower_relmse(tmp_path, oidn):
    """RIS over 256 lights of very different power: relMSE falls from N_L = 1 to 4 to 32.
    Bound from the test's own pixels (was ``err[4] < 0.7 err[1]``, ``err[32] < 0.5
    err[4]``: one machine's realisation). Measured at 78b64c9, PoCL 3.0, AVX2: relMSE
    0.441, 0.246, 0.097; z = 5.1 (1 vs 4) and 5.3 (4 vs 32) against Z_IMPROVES = 2.58,
    so the claims hold with room for another machine's bits; control z = 0.9."""
    # centre filter: this measures light sampling; with the box filter the per-frame jitter
    # over the directly seen sub-pixel emitters dominates relMSE (2.1 at N_L = 1 and 4)
    res, frames, seeds = (48, 48), 2, 12
    rows = sweep.run_sweep("cornell-many-lights", {"initial_light_candidates": [1, 4, 32]}, frames=frames,
                           seeds=seeds, resolution=res, base=NO_REUSE.replace(pixel_filter="centre"),
                           reference_spp=512, cache_dir=tmp_path,
                           progress=False)
    scene = sweep.load_sweep_scene("cornell-many-lights")
    ref, _, cached = sweep.load_or_compute_reference(scene.source, scene, res, frames - 1, 512, tmp_path,
                                                     pixel_filter="centre")
    assert cached, "the test must score against the sweep's own reference"
    ref = np.asarray(ref["mean"], np.float64)
    err = {r["initial_light_candidates"]: _pixel_relmse(r["images"], ref) for r in rows}
    for r in rows:  # the per-pixel errors are the sweep's relMSE, split up
        assert np.isclose(err[r["initial_light_candidates"]].mean(), r["relmse"], rtol=1e-9)
    for few, many in ((1, 4), (4, 32)):
        z = _improvement_z(err[few], err[many])
        assert z > Z_IMPROVES, (few, many, z, err[few].mean(), err[many].mean())
    # negative controls: the test finds no improvement where there is none (two halves
    # of the same N_L = 4 seeds) and rejects the reversed claim
    half = seeds // 2
    r4 = next(r for r in rows if r["initial_light_candidates"] == 4)
    z_same = _improvement_z(_pixel_relmse(r4["images"][:half], ref), _pixel_relmse(r4["images"][half:], ref))
    assert z_same < Z_IMPROVES, z_same
    assert _improvement_z(err[32], err[1]) < -Z_IMPROVES
    for r in rows:
        assert r["anomalies"] == 0
        assert r["ms_per_frame"] > 0 and r["ms_initial"] > 0 and r["ms_temporal"] == 0.0  # temporal off
        assert np.isclose(r["efficiency"], 1.0 / (r["relmse"] * r["ms_per_frame"] * 1e-3))
        assert np.isclose(r["error_ratio"], r["relmse_independent"] / r["relmse"])
        assert np.isclose(r["spp_equal"], r["ms_per_frame"] / r["ms_per_spp"], rtol=1e-12)
        assert np.isfinite(r["corr"]) and 0 <= r["corr"] < 1
    assert sweep.pareto_mask(rows) == [r["pareto"] for r in rows]


def test_sweep_times_the_baseline_with_the_task_settings(monkeypatch, tmp_path):
    """The equal-time baseline is timed under the settings it is then rendered with.
    DI's independent estimator samples with the task's light_sampler, and bvh costs
    about 1.5x power per spp: a baseline timed once per renderer, under its power
    warm-up settings, gave bvh tasks too many independent spp (the equal-time ratios of
    docs/speed-accuracy.md before 2026-12-18). A stand-in timer reports each sampler's
    own cost, so the spp the sweep grants are exact and machine-independent."""
    cost = {"power": 1.0, "bvh": 3.0}  # ms per spp
    seen = []

    def timer(r, spp=16, repeats=3):
        seen.append(r.settings.light_sampler)
        return cost[r.settings.light_sampler]

    monkeypatch.setattr(sweep, "measure_ms_per_spp", timer)
    rows = sweep.run_sweep("cornell-many-lights", {"light_sampler": ["power", "bvh"]}, frames=2, seeds=1,
                           resolution=(16, 16), base=NO_REUSE, reference_spp=16, cache_dir=tmp_path,
                           progress=False)
    assert sorted(set(seen)) == ["bvh", "power"], seen
    for r in rows:
        assert r["ms_per_spp"] == cost[r["light_sampler"]], r
        assert np.isclose(r["spp_equal"], r["ms_per_frame"] / cost[r["light_sampler"]])


def test_sweep_reference_cached_and_outputs(monkeypatch, tmp_path, oidn):
    calls = []
    real = sweep._compute_reference

    def counting(*a, **k):
        calls.append(a)
        return real(*a, **k)

    monkeypatch.setattr(sweep, "_compute_reference", counting)
    grid = {"spatial_neighbors": [0, 2], "mis": ["constant", "pairwise"]}
    kw = dict(frames=3, seeds=1, resolution=(24, 16), base=RenderSettings(mutations=0), reference_spp=64,
              cache_dir=tmp_path / "cache", progress=False)
    first = sweep.run_sweep("cornell-box", grid, out_dir=tmp_path / "a", **kw)
    assert len(calls) == 1
    assert len(list((tmp_path / "cache").glob("*.exr"))) == 1
    second = sweep.run_sweep("cornell-box", grid, out_dir=tmp_path / "b", **kw)
    assert len(calls) == 1, "the cached reference was recomputed"
    # Same seeds, same device: bit-identical frames, hence identical errors.
    for a, b in zip(first, second):
        assert np.array_equal(a["images"][0], b["images"][0])
        assert a["relmse"] == b["relmse"] and a["flip"] == b["flip"]
    # A different resolution is a different reference.
    sweep.run_sweep("cornell-box", {"mis": ["pairwise"]}, **{**kw, "resolution": (16, 16)})
    assert len(calls) == 2

    out = tmp_path / "a"
    with open(out / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert [t["config"] for t in table] == ["c00", "c01", "c02", "c03"]
    assert [(int(t["spatial_neighbors"]), t["mis"]) for t in table] == [(0, "constant"), (0, "pairwise"),
                                                                        (2, "constant"), (2, "pairwise")]
    assert [t["pareto"] == "True" for t in table] == [r["pareto"] for r in first]
    assert np.allclose([float(t["relmse"]) for t in table], [r["relmse"] for r in first], rtol=1e-5)
    md = (out / "results.md").read_text()
    assert md.count("\n| c0") == 4 and "x lower error" in md
    for name in ("pareto.png", "stages.png", "reference.png", "images/c00.png", "images/c03.png"):
        with Image.open(out / name) as im:
            assert im.size[0] > 0
    assert (out / "images" / "c02.exr").is_file()
    assert not list(out.glob(".*")), "temporary files left behind"


def test_sweep_cli(tmp_path, oidn):
    from cli.main import cli

    r = CliRunner().invoke(cli, ["sweep", "cornell-box", "--grid", "mis=constant,bogus", "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "mis" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
    r = CliRunner().invoke(cli, ["sweep", "cornell-box", "--grid", "spatial-neighbors=0,3", "--frames", "2",
                                 "--resolution", "16x16", "--mutations", "0", "--reference-spp", "32",
                                 "--cache-dir", str(tmp_path / "c"), "-o", str(tmp_path / "x"), "--no-progress"])
    assert r.exit_code == 0, r.output
    with open(tmp_path / "x" / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert [int(t["spatial_neighbors"]) for t in table] == [0, 3]
    assert all(float(t["acceptance_rate"]) != float(t["acceptance_rate"]) for t in table)  # NaN: no mutation pass ran


def _bench_vs_mitsuba():
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location("bench_vs_mitsuba", ROOT / "benchmarks" / "bench_vs_mitsuba.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def _agreement_z(ours, ours_se, theirs_reps, mask) -> float:
    """z-score of sum over ``mask`` of luminance(Mitsuba) - luminance(ours). Standard
    errors are measured: ours from the reference estimator's per-pixel stderr
    (luminance SE bounded by sum_c w_c se_c, i.e. channels taken as fully correlated:
    conservative), Mitsuba's from the spread of its independent replicas. Pixels are
    independent on both sides (no reuse; one sample lands in one pixel under a box
    filter), so the variances add."""
    from clrestir import metrics

    a = metrics.luminance(ours)
    var_a = (np.asarray(ours_se, np.float64) @ metrics.LUMINANCE_WEIGHTS) ** 2
    lum = metrics.luminance(theirs_reps)
    b, var_b = lum.mean(0), lum.var(0, ddof=1) / len(lum)
    return float((b - a)[mask].sum() / np.sqrt((var_a + var_b)[mask].sum()))


def test_bench_vs_mitsuba_agrees_with_reference_on_diffuse_cornell(tmp_path, mitsuba):
    """The peer benchmark's scene mapping: Mitsuba's converged ``direct`` image and our
    reference estimator agree on the diffuse Cornell box (reflected light, interior
    pixels), and a 10 % emission error in the mapping, everywhere or on half the
    image, is detected. Runs on whichever variant the ``mitsuba`` fixture found
    (llvm_ad_rgb or scalar_rgb).

    Two-sided z-test at alpha = 0.01 with measured standard errors. Old bounds:
    |signed rel. diff| < 2 % and mean |rel. diff| < 6 % (fixed numbers). Measured at
    78b64c9 (scalar_rgb, PoCL 3.0): difference +0.03 % of the mask's light with a
    standard error of 0.12 % (z = 0.27); the 10 % control has z = 82. Both sides now
    box-filter the pixels (our ``pixel_filter="box"``, Mitsuba's ``box`` rfilter), and
    our side is the reference with ``hide_emitters``, as Mitsuba's image is."""
    from clrestir.pipeline import Renderer

    bench = _bench_vs_mitsuba()
    scene = bench.prune_unused_materials(sweep.load_sweep_scene("cornell-box"))
    assert not any(m.is_glossy for m in scene.materials)
    res = (32, 32)
    r = Renderer(scene, RenderSettings(resolution=res, mutations=0, pixel_filter="box"))  # Mitsuba's box rfilter
    ours, ref_se = r.reference(512, seed=7, hide_emitters=True)  # reflected light, as Mitsuba's hide_emitters
    aovs = bench.centre_aovs(r)
    mask = bench.interior_mask(aovs)
    assert mask.sum() > 0.4 * mask.size
    d = bench.mitsuba_scene_dict(scene, res, 64, tmp_path, hide_emitters=True)
    reps = np.stack([bench.mitsuba_render(d, 64, seed=3 + i)[0] for i in range(8)])  # 8 x 64 = 512 spp
    z_crit = stats.norm.ppf(1.0 - ALPHA / 2)
    z = _agreement_z(ours, ref_se, reps, mask)
    assert abs(z) < z_crit, (z, bench.agreement(ours, reps.mean(0), mask))
    # negative controls: 10 % too much light everywhere, and on the left half only
    assert abs(_agreement_z(ours, ref_se, 1.1 * reps, mask)) > z_crit
    left = np.ones(res[::-1] + (1,))
    left[:, : res[0] // 2] = 1.1
    assert abs(_agreement_z(ours, ref_se, left * reps, mask)) > z_crit


def test_bench_vs_mitsuba_equal_time_rows(mitsuba):
    bench = _bench_vs_mitsuba()
    lines = []
    out = bench.bench_scene("cornell-many-lights", (16, 16), spps=(1, 8), converged_spp=64, ref_spp=64, repeats=1,
                            out=lines.append)
    rows = out["rows"]
    assert [r["spp"] for r in rows] == [1, 8]
    for r in rows:
        assert r["restir_frames"] >= 1 and np.isclose(r["ratio"], r["mitsuba_relmse"] / r["restir_relmse"])
    assert rows[1]["mitsuba_relmse"] < rows[0]["mitsuba_relmse"]  # 8x the samples: lower error
    # per frame: Mitsuba at the spp one ReSTIR frame's time buys, against frames 8, 16, 32, 64
    pf = out["per_frame"]
    assert [r["frame"] for r in pf] == list(bench.PER_FRAME_AT) and out["per_frame_spp"] >= 1
    for r in pf:
        assert np.isclose(r["ratio"], out["per_frame_mitsuba_relmse"] / r["restir_relmse"])
    assert sum(line.startswith("| ") for line in lines) == 1 + len(rows) + 1 + len(pf)  # headers + rows
