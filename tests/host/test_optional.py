"""clrestir.optional: a crashing or missing native library becomes a one-line reason
that names the fix (never an abort of the calling process), and Mitsuba falls back
from llvm_ad_rgb to scalar_rgb."""

import pytest

from clrestir import optional


def test_optional_child_crash_is_a_reason_not_an_abort():
    rc, out, err = optional._run_child("import os; print('before', flush=True); os.abort()")
    assert rc is not None and rc < 0 and out.strip() == "before"
    reason = optional._reason("Thing", rc, out, err, "thing", "do X")
    assert reason == "Thing crashed (SIGABRT): do X"


def test_optional_missing_module_names_pip_install():
    rc, out, err = optional._run_child("import no_such_thing_4711")
    assert rc == 1
    assert (optional._reason("Thing", rc, out, err, "no_such_thing_4711")
            == "Thing: no_such_thing_4711 is not installed (pip install no_such_thing_4711)")
    # a missing module *inside* an installed package is a failure, not "not installed"
    rc, out, err = optional._run_child("import no_such_dependency_4711")
    assert optional._reason("Thing", rc, out, err, "thing") == (
        "Thing failed (ModuleNotFoundError: No module named 'no_such_dependency_4711')")
    rc, out, err = optional._run_child("raise ValueError('bad  input')")
    assert optional._reason("Thing", rc, out, err, "thing") == "Thing failed (ValueError: bad  input)"


@pytest.fixture
def fresh_probe_cache():
    optional.probe_mitsuba_variant.cache_clear()
    yield
    optional.probe_mitsuba_variant.cache_clear()  # the real probes run again for later tests


def test_optional_llvm_jit_crash_names_the_library_and_the_fix(monkeypatch, fresh_probe_cache):
    lib = "/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1"
    monkeypatch.setattr(optional, "_run_child", lambda code, *a: (-6, f"libllvm={lib}\n", "LLVM ERROR: Cannot select"))
    p = optional.probe_mitsuba_variant("llvm_ad_rgb")
    assert not p.ok and "SIGABRT" in p.reason and lib in p.reason and optional.LLVM_FIX in p.reason
    monkeypatch.setattr(optional, "_run_child", lambda code, *a: (
        1, "", 'ImportError: jit_init_thread_state(): the LLVM backend is inactive because the LLVM shared '
               'library ("libLLVM.so") could not be found!'))
    optional.probe_mitsuba_variant.cache_clear()
    p = optional.probe_mitsuba_variant("llvm_ad_rgb")
    assert not p.ok and "no usable libLLVM" in p.reason and optional.LLVM_FIX in p.reason
    assert "\n" not in p.reason


def test_optional_mitsuba_falls_back_then_fails_with_every_reason(monkeypatch):
    outcomes = {"llvm_ad_rgb": optional.Probe("llvm_ad_rgb", False, "llvm broke: fix A"),
                "scalar_rgb": optional.Probe("scalar_rgb", True)}
    monkeypatch.setattr(optional, "probe_mitsuba_variant", lambda v: outcomes[v])
    assert optional.mitsuba_variant() == ("scalar_rgb", "llvm broke: fix A")
    outcomes["scalar_rgb"] = optional.Probe("scalar_rgb", False, "scalar broke: fix B")
    with pytest.raises(optional.Unavailable, match="llvm broke: fix A; scalar broke: fix B"):
        optional.mitsuba_variant()
    outcomes["llvm_ad_rgb"] = optional.Probe("llvm_ad_rgb", True)
    assert optional.mitsuba_variant() == ("llvm_ad_rgb", "")


def test_optional_mitsuba_fixture_renders(mitsuba):
    """The fixture's module has a probed variant set and renders in this process."""
    import numpy as np

    assert mitsuba.variant() in optional.MITSUBA_VARIANTS
    sc = mitsuba.load_dict({"type": "scene", "integrator": {"type": "direct"},
                            "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 2, "height": 2}},
                            "light": {"type": "constant", "radiance": {"type": "rgb", "value": 0.5}}})
    img = np.array(mitsuba.render(sc, spp=4))
    assert np.allclose(img[..., :3], 0.5, rtol=1e-5)  # only the constant environment is seen


def test_missing_shared_scenes_skip_saying_where_to_put_them(tmp_path):
    """Without the third-party scenes the tests that need them skip (they used to
    fail the run), and the reason names both places the scenes can go."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    env = dict(os.environ, CLRESTIR_SHARED_SCENES=str(tmp_path / "no-scenes-here"))
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                        "tests/host/test_render_cli.py"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "4 skipped" in p.stdout and "passed" not in p.stdout and "failed" not in p.stdout, p.stdout
    assert "../shared/scenes" in p.stdout and "CLRESTIR_SHARED_SCENES" in p.stdout, p.stdout
