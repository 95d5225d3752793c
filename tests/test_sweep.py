"""Sweep: grid parsing and validation, Pareto marking, error ordering, reference
cache reuse, output folder and the CLI command. Tiny resolutions (CI-sized)."""

import csv

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from clrestir import sweep
from clrestir.errors import ClrestirError
from clrestir.settings import RenderSettings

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


def test_sweep_more_candidates_lower_relmse(tmp_path):
    # 8 seeds: relMSE over few seeds is dominated by a handful of heavy-tailed pixels
    # centre filter: this measures light sampling; with the box filter the per-frame jitter
    # over the directly seen sub-pixel emitters dominates relMSE (2.1 at N_L = 1 and 4)
    rows = sweep.run_sweep("cornell-many-lights", {"initial_light_candidates": [1, 4, 32]}, frames=2, seeds=8,
                           resolution=(32, 32), base=NO_REUSE.replace(pixel_filter="centre"), reference_spp=512,
                           cache_dir=tmp_path,
                           progress=False)
    err = {r["initial_light_candidates"]: r["relmse"] for r in rows}
    # Measured here: about 0.34, 0.18, 0.08 (RIS over 256 lights of very different power).
    assert err[4] < 0.7 * err[1]
    assert err[32] < 0.5 * err[4]
    for r in rows:
        assert r["anomalies"] == 0
        assert r["ms_per_frame"] > 0 and r["ms_initial"] > 0 and r["ms_temporal"] == 0.0  # temporal off
        assert np.isclose(r["efficiency"], 1.0 / (r["relmse"] * r["ms_per_frame"] * 1e-3))
        assert np.isclose(r["error_ratio"], r["relmse_independent"] / r["relmse"])
        assert np.isclose(r["spp_equal"], r["ms_per_frame"] / r["ms_per_spp"], rtol=0.3)
        assert np.isfinite(r["corr"]) and 0 <= r["corr"] < 1
    assert sweep.pareto_mask(rows) == [r["pareto"] for r in rows]


def test_sweep_reference_cached_and_outputs(monkeypatch, tmp_path):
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


def test_sweep_cli(tmp_path):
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


def test_bench_vs_mitsuba_agrees_with_reference_on_diffuse_cornell(tmp_path):
    """The peer benchmark's scene mapping: Mitsuba's converged ``direct`` image and our
    reference estimator agree on the diffuse Cornell box (reflected light, interior
    pixels), and a 10 % emission error in the mapping would be detected."""
    pytest.importorskip("mitsuba")
    import importlib.util

    from tests.conftest import ROOT
    from clrestir.pipeline import Renderer

    spec = importlib.util.spec_from_file_location("bench_vs_mitsuba", ROOT / "benchmarks" / "bench_vs_mitsuba.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    scene = bench.prune_unused_materials(sweep.load_sweep_scene("cornell-box"))
    assert not any(m.is_glossy for m in scene.materials)
    res = (32, 32)
    r = Renderer(scene, RenderSettings(resolution=res, mutations=0, pixel_filter="box"))  # Mitsuba's box rfilter
    ref, _ = r.reference(512, seed=7, hide_emitters=True)  # reflected light, as Mitsuba's hide_emitters
    aovs = r.aovs(0)
    mask = bench.interior_mask(aovs)
    assert mask.sum() > 0.4 * mask.size
    bench.set_variant()
    d = bench.mitsuba_scene_dict(scene, res, 512, tmp_path, hide_emitters=True)
    theirs, _ = bench.mitsuba_render(d, 512, seed=3)
    agree = bench.agreement(ref, theirs, mask)
    assert abs(agree["signed_rel"]) < 0.02, agree
    assert agree["mean_abs_rel"] < 0.06, agree
    assert bench.agreement(ref, 1.1 * theirs, mask)["signed_rel"] > 0.07


def test_bench_vs_mitsuba_equal_time_rows():
    pytest.importorskip("mitsuba")
    import importlib.util

    from tests.conftest import ROOT

    spec = importlib.util.spec_from_file_location("bench_vs_mitsuba", ROOT / "benchmarks" / "bench_vs_mitsuba.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    lines = []
    out = bench.bench_scene("cornell-many-lights", (16, 16), spps=(1, 8), converged_spp=64, ref_spp=64, repeats=1,
                            out=lines.append)
    rows = out["rows"]
    assert [r["spp"] for r in rows] == [1, 8]
    for r in rows:
        assert r["restir_frames"] >= 1 and np.isclose(r["ratio"], r["mitsuba_relmse"] / r["restir_relmse"])
    assert rows[1]["mitsuba_relmse"] < rows[0]["mitsuba_relmse"]  # 8x the samples: lower error
    assert sum(line.startswith("| ") for line in lines) == 1 + len(rows)  # header + rows
