"""`sweep` and `covariance` with ReSTIR PT (``integrator = "pt"``): they run at tiny
sizes, score against the path reference at the same depth (not DI's reference), cache
that reference under a key that tells depths and indirect-only apart, produce their
columns, and refuse knobs PT does not read with a one-line error.

Statistics (one test): fixed seeds, alpha = 0.001 one-sided for "the indirect-only
reference is darker than the full one", with the standard error of the image mean from
the references' own per-pixel standard errors (pixels are independent samples).
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats

from clrestir import knobs, sweep
from clrestir.covariance import COLUMNS, PT_COLUMNS, run_covariance
from clrestir.errors import ClrestirError
from clrestir.imageio import read_exr
from clrestir.instruments import path_shared_fraction
from clrestir.integrators.path import PathReference
from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.settings import RenderSettings

RES = (16, 16)
PT = RenderSettings(integrator="pt", max_depth=3)
ALPHA = 0.001


def _one_line_error(result, *words):
    assert result.exit_code == 2, result.output
    out = result.output.strip()
    assert len(out.splitlines()) == 1, out
    for w in words:
        assert w in out, (w, out)


def _path_reference(scene_name, settings, spp, seed, frame):
    """The path reference computed directly (not through the sweep's cache)."""
    scene = sweep.load_sweep_scene(scene_name)
    return PathReference(scene, settings.replace(resolution=RES)).reference(spp, seed=seed, frame=frame)


def test_pt_sweep_columns_and_path_reference(tmp_path, oidn):
    """A two-configuration pt sweep: its rows carry the integrator and depth, every timing
    and error column, the equal-time columns consistent with each other, no anomalies;
    the reference it scored against is the path reference of the same depth, bit for
    bit (DI's direct-light reference would not be)."""
    frames, spp = 2, 32
    rows = sweep.run_sweep("cornell-box", {"spatial_neighbors": [0, 2]}, frames=frames, seeds=2, resolution=RES,
                           out_dir=tmp_path / "out", base=PT, reference_spp=spp, cache_dir=tmp_path / "cache",
                           progress=False)
    assert [r["spatial_neighbors"] for r in rows] == [0, 2]
    for r in rows:
        assert (r["integrator"], r["max_depth"], r["indirect_only"]) == ("pt", 3, False)
        for k in ("ms_per_frame", "ms_gbuffer", "ms_initial", "ms_temporal", "ms_mutation", "ms_shade", "relmse",
                  "mse", "relmse_independent", "ms_per_spp", "spp_equal"):
            assert np.isfinite(r[k]) and r[k] > 0, (k, r[k])
        assert np.isclose(r["error_ratio"], r["relmse_independent"] / r["relmse"])
        # medians over seeds of per-seed quantities (each seed times its own baseline)
        assert np.isclose(r["spp_equal"], r["ms_per_frame"] / r["ms_per_spp"], rtol=1e-12)
        assert np.isfinite(r["corr"]) and r["anomalies"] == 0
        assert 0.0 <= r["acceptance_rate"] <= 1.0  # the path mutation pass's (default: 1 step)
    assert rows[0]["ms_spatial"] == 0.0 and rows[1]["ms_spatial"] > 0.0
    with open(tmp_path / "out" / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert {"integrator", "max_depth", "indirect_only", "error_ratio"} <= set(table[0])
    assert "ReSTIR PT max depth 3" in (tmp_path / "out" / "results.md").read_text()

    scene = sweep.load_sweep_scene("cornell-box")
    cached, _, was_cached = sweep.load_or_compute_reference(scene.source, scene, RES, frames - 1, spp,
                                                            tmp_path / "cache", integrator="pt", max_depth=3)
    assert was_cached, "the sweep did not cache the pt reference under its key"
    mean, stderr = _path_reference("cornell-box", PT, spp, sweep.REFERENCE_SEED, frames - 1)
    assert np.array_equal(cached["mean"], mean.astype(np.float32))
    assert np.array_equal(cached["stderr"], stderr.astype(np.float32))


def test_pt_reference_cache_key_tells_depth_and_indirect_only_apart(tmp_path):
    """Depth 2, depth 3 and depth 3 indirect-only are three cache entries with different
    images; a key without depth or indirect_only would hand back the first one. The
    indirect-only reference leaves out direct light, so its image mean is lower by more
    than its standard error allows (one-sided z-test, ALPHA); the same test between two
    seeds of one reference (negative control) must not find a difference."""
    scene = sweep.load_sweep_scene("cornell-box")
    keys = {sweep.reference_key(scene, RES, 0, 64),
            sweep.reference_key(scene, RES, 0, 64, integrator="pt", max_depth=2),
            sweep.reference_key(scene, RES, 0, 64, integrator="pt", max_depth=3),
            sweep.reference_key(scene, RES, 0, 64, integrator="pt", max_depth=3, indirect_only=True)}
    assert len(keys) == 4
    # DI's key does not depend on the path knobs (they are not what DI estimates)
    assert sweep.reference_key(scene, RES, 0, 64) == sweep.reference_key(scene, RES, 0, 64, max_depth=7)
    refs = {}
    for depth, io in ((2, False), (3, False), (3, True)):
        ref, path, cached = sweep.load_or_compute_reference(scene.source, scene, RES, 0, 64, tmp_path,
                                                            integrator="pt", max_depth=depth, indirect_only=io)
        assert not cached, f"depth {depth} indirect_only={io} was served another entry from the cache"
        refs[depth, io] = ref
    assert len(list(tmp_path.glob("*.exr"))) == 3
    assert not np.array_equal(refs[2, False]["mean"], refs[3, False]["mean"])
    assert not np.array_equal(refs[3, False]["mean"], refs[3, True]["mean"])
    # indirect-only frames contain no directly seen emission: none is added back when denoising
    assert not np.any(refs[3, True]["emission"])

    def image_mean(ref):
        lum = np.asarray(ref["mean"], np.float64) @ LUMINANCE_WEIGHTS
        se = np.asarray(ref["stderr"], np.float64) @ LUMINANCE_WEIGHTS  # upper bound of the luminance's se
        return lum.mean(), np.sqrt((se**2).sum()) / lum.size

    z_crit = stats.norm.isf(ALPHA)
    (m_full, s_full), (m_io, s_io) = image_mean(refs[3, False]), image_mean(refs[3, True])
    z = (m_full - m_io) / np.hypot(s_full, s_io)
    assert z > z_crit, (z, m_full, m_io)
    a = _path_reference("cornell-box", PT, 64, 11, 0)
    b = _path_reference("cornell-box", PT, 64, 12, 0)
    (ma, sa), (mb, sb) = (image_mean({"mean": m, "stderr": s}) for m, s in (a, b))
    assert abs(ma - mb) / np.hypot(sa, sb) < z_crit


def test_pt_sweep_refuses_knobs_pt_does_not_read(monkeypatch, tmp_path):
    """Grid knobs PT does not read, MIS modes it does not have and the reference's own
    knobs fail before any rendering, one line each."""
    def no_work(*a, **k):
        raise AssertionError("rendering started before the grid was validated")

    monkeypatch.setattr(sweep, "get_renderer", no_work)
    monkeypatch.setattr(sweep, "_compute_reference", no_work)
    for grid, words in [({"mutation_placement": ["on-read", "before-temporal"]}, ("mutation-placement=before-temporal",
                                                                                  "not supported for pt")),
                        ({"mutation_placement": ["on-read-receiver"]}, ("mutation-placement=on-read-receiver", "pt")),
                        ({"mutation_visibility": [False]}, ("mutation-visibility", "ReSTIR DI")),
                        ({"initial_light_candidates": [4, 8]}, ("initial-light-candidates", "ReSTIR DI")),
                        ({"spatial_rounds": [1, 2]}, ("spatial-rounds", "--integrator pt")),
                        ({"mis": ["pairwise", "balance"]}, ("mis=balance", "pt")),
                        ({"max_depth": [3, 5]}, ("cannot be swept", "--max-depth")),
                        ({"indirect_only": [True]}, ("cannot be swept", "--indirect-only"))]:
        with pytest.raises(ClrestirError) as info:
            sweep.run_sweep("cornell-box", grid, frames=2, resolution=(8, 8), base=PT, out_dir=tmp_path / "o",
                            cache_dir=tmp_path, progress=False)
        msg = str(info.value)
        assert "\n" not in msg and all(w in msg for w in words), (grid, msg)
    assert not (tmp_path / "o").exists()


def test_pt_sweep_and_covariance_cli_errors(tmp_path):
    """The CLI refuses DI-only options with --integrator pt (and the mutation placements
    PT does not run), path-only options with DI, one line each, before writing anything."""
    from cli.main import cli

    out = str(tmp_path / "x")
    run = CliRunner().invoke
    _one_line_error(run(cli, ["sweep", "cornell-box", "--integrator", "pt", "--mutation-placement", "after-spatial",
                              "-o", out]), "--mutation-placement after-spatial", "--integrator pt")
    _one_line_error(run(cli, ["sweep", "cornell-box", "--integrator", "pt", "--grid", "mutation-hop-prob=0,0.1",
                              "-o", out]), "mutation-hop-prob", "--integrator pt")
    _one_line_error(run(cli, ["sweep", "cornell-box", "--max-depth", "4", "-o", out]), "--max-depth",
                    "only with --integrator pt")
    _one_line_error(run(cli, ["covariance", "cornell-box", "--integrator", "pt", "--mutation-placement",
                              "on-read-receiver", "-o", out]), "--mutation-placement on-read-receiver",
                    "--integrator pt")
    _one_line_error(run(cli, ["covariance", "cornell-box", "--integrator", "pt", "--initial-light-candidates", "4",
                              "-o", out]), "--initial-light-candidates")
    _one_line_error(run(cli, ["covariance", "cornell-box", "--indirect-only", "-o", out]), "--indirect-only")
    # indirect light needs >= 3 segments: a black image by definition is refused, not scored
    for cmd in ("sweep", "covariance"):
        _one_line_error(run(cli, [cmd, "cornell-box", "--integrator", "pt", "--max-depth", "2", "--indirect-only",
                                  "-o", out]), "--max-depth 2", "3 or more")
    assert not (tmp_path / "x").exists()


def test_pt_sweep_and_covariance_cli_run(tmp_path, oidn):
    """The commands run with --integrator pt and write what they say, with the pt columns."""
    from cli.main import cli

    run = CliRunner().invoke
    r = run(cli, ["sweep", "cornell-box", "--integrator", "pt", "--max-depth", "2", "--grid", "spatial-neighbors=0,2",
                  "--frames", "2", "--resolution", "16x16", "--reference-spp", "16", "--cache-dir", str(tmp_path / "c"),
                  "-o", str(tmp_path / "s"), "--no-progress"])
    assert r.exit_code == 0, r.output
    with open(tmp_path / "s" / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert [(t["integrator"], t["max_depth"], t["spatial_neighbors"]) for t in table] == [("pt", "2", "0"),
                                                                                           ("pt", "2", "2")]
    r = run(cli, ["covariance", "cornell-box", "--integrator", "pt", "--max-depth", "3", "--indirect-only",
                  "--resolution", "16x16", "--seeds", "2", "--frames", "2", "--reference-spp", "8", "--no-denoise",
                  "--mutations", "0,1", "-o", str(tmp_path / "v")])
    assert r.exit_code == 0, r.output
    with open(tmp_path / "v" / "covariance.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(row["integrator"], row["max_depth"], row["indirect_only"], row["mutations"]) for row in rows] == [
        ("pt", "3", "True", "0"), ("pt", "3", "True", "1")]


def _alternatives(k: knobs.Knob) -> list:
    """Valid values of knob ``k`` other than its default under pt: a far one and a near one."""
    d = k.default_for("pt")
    if isinstance(d, bool):
        return [not d]
    if k.choices is not None:
        return [c for c in k.choices if c != d]
    if isinstance(d, int):
        return [d + 1 if k.high is None or d + 1 <= k.high else d - 1]
    return [d * 0.02, d * 0.5] if d > 0 else [0.1]


#: Knobs a PT renderer refuses at other values than their defaults (one-line errors).
PT_REFUSES = {"samples_per_pixel", "mutation_hop_prob", "mutation_step_mode",
              "light_sampler",  # light_sampler: bvh is DI-only (clrestir.knobs.validate)
              "disocclusion_light_candidates"}  # DI's initial pass only (clrestir.knobs.validate)


def test_knobs_outside_pt_knobs_leave_a_pt_frame_unchanged(device):
    """Every knob the sweep refuses for pt (outside sweep.PT_KNOBS) is one PT does not
    read: changing it leaves a PT frame bit-identical (or PT itself refuses it). The
    control: changing any knob PT reads the same way changes the frame, so the
    comparison can see a difference (a knob wrongly left out of PT_KNOBS fails here)."""
    from clrestir.pipeline import Renderer

    base = RenderSettings(integrator="pt", resolution=RES, frames=3, max_depth=3, spatial_neighbors=2,
                          spatial_radius=4.0)
    r = Renderer(sweep.load_sweep_scene("cornell-box"), base, device)

    def frame(**change):
        r.set_settings(base.replace(**change).validate())
        return r.render(3).image.copy()

    ref = frame()
    checked, refused = set(), set()
    for k in knobs.KNOBS:
        if k.name in sweep.PT_KNOBS:
            continue
        for v in _alternatives(k):
            try:
                img = frame(**{k.name: v})
            except ClrestirError:  # refused by PT itself (e.g. samples_per_pixel): not silently ignored either
                refused.add(k.name)
                continue
            assert np.array_equal(img, ref), f"{k.name}={v} changes a PT frame: it belongs in sweep.PT_KNOBS"
            checked.add(k.name)
    # what PT refuses is what it says it refuses (integrators/pt.py, pt_mutation.check); all else was compared
    assert refused == PT_REFUSES, refused
    assert checked == {k.name for k in knobs.KNOBS} - sweep.PT_KNOBS - PT_REFUSES
    for name in ("temporal", "temporal_cap", "spatial_neighbors", "spatial_radius", "mis", "normal_threshold",
                 "depth_threshold", "max_depth", "indirect_only", "pixel_filter", "seed", "mutations", "mutation_step",
                 "mutation_placement"):
        k = knobs.BY_NAME[name]
        alts = _alternatives(k) if name != "seed" else [1]
        if name == "mis":
            alts = ["constant"]
        if name == "mutation_placement":  # the others are refused (tests/pt/test_pt_on_read.py)
            alts = ["on-read", "on-read-all"]
        assert any(not np.array_equal(frame(**{name: v}), ref) for v in alts), f"control: {name} changed nothing"


def test_pt_covariance_writes_its_columns(tmp_path):
    """covariance with pt: one row (k = 0) with the PT columns, scored against the path
    reference of the same depth (bit for bit), the path-sharing instrument in [0, 1]."""
    scene = sweep.load_sweep_scene("cornell-box")
    settings = PT.replace(resolution=RES, spatial_neighbors=2)
    rows = run_covariance(scene, settings, seeds=2, frames=2, mutations=[0], reference_spp=16, out_dir=tmp_path,
                          progress=False, name="cornell-box", denoiser=False, flip_seeds=1, reference_seed=7)
    assert len(rows) == 1 and set(rows[0]) == set(COLUMNS) | set(PT_COLUMNS)
    r = rows[0]
    assert (r["integrator"], r["max_depth"], r["indirect_only"], r["mutations"]) == ("pt", 3, False, 0)
    assert r["mean_variance"] > 0 and np.isfinite(r["relmse"]) and 0.0 <= r["shared_fraction"] <= 1.0
    assert r["duplicate_fraction"] == 0.0 and r["acceptance_rate"] is None
    with open(tmp_path / "covariance.csv") as f:
        assert list(next(csv.reader(f))) == list(COLUMNS) + list(PT_COLUMNS)
    ch = read_exr(tmp_path / "reference.exr")
    mean, _ = PathReference(scene, settings).reference(16, seed=7, frame=1)
    assert np.array_equal(np.stack([ch[c] for c in "RGB"], -1), mean.astype(np.float32))
    with pytest.raises(ClrestirError, match="not supported for pt"):
        run_covariance(scene, settings.replace(mutation_placement="before-temporal"), seeds=2, frames=2,
                       mutations=[0, 1], reference_spp=4, out_dir=tmp_path / "x", progress=False)


def test_path_shared_fraction_sees_spatial_reuse(device):
    """Paths copied between pixels by spatial reuse share seed and reconnection vertex:
    path_shared_fraction > 0 with spatial reuse; without any reuse every pixel's path
    has its own seed, so it must be exactly 0 (the negative control)."""
    from clrestir.pipeline import Renderer

    base = RenderSettings(integrator="pt", resolution=RES, max_depth=3, temporal=False, spatial_neighbors=0)
    r = Renderer(sweep.load_sweep_scene("cornell-box"), base, device)
    r.render(1)
    assert path_shared_fraction(r.reservoirs()) == 0.0
    r.set_settings(base.replace(spatial_neighbors=4, spatial_radius=3.0))
    r.render(1)
    assert path_shared_fraction(r.reservoirs()) > 0.0


def test_flip_of_a_black_reference_is_nan_not_an_exit():
    """flip-evaluator ends the process on an all-black reference (no exposure range); the
    score is NaN instead, so an instrument over such a frame reports rather than dies."""
    from clrestir import metrics

    assert np.isnan(metrics.flip(np.ones((8, 8, 3)), np.zeros((8, 8, 3))))
    assert np.isfinite(metrics.flip(np.zeros((8, 8, 3)), np.ones((8, 8, 3))))
