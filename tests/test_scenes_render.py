"""Every shipped scene renders: a small ReSTIR render has no NaN, Inf or negative
pixel, a clean device error buffer, and a mean of reflected light that agrees with
the reference estimator's with the same pixel filter (a plausible mean checked against
an independent estimator, not a number copied from a previous run)."""

import numpy as np
import pytest

from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings

SCENES = {s.name: s.path for s in shipped_scenes()}
LUM = np.array([0.2126, 0.7152, 0.0722])
SEEDS = 8


@pytest.mark.parametrize("pixel_filter", ["box", "centre"])
@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.slow) if n == "large" else n for n in sorted(SCENES)],
)
def test_shipped_scene_renders_plausibly(device, name, pixel_filter):
    scene = load_scene(SCENES[name])
    w, h = scene.resolution or (512, 512)
    res = (24, max(1, round(24 * h / w)))
    settings = RenderSettings(resolution=res, frames=3, mutations=1, pixel_filter=pixel_filter)
    r = Renderer(scene, settings, device)
    means = []
    for s in range(SEEDS):
        r.set_settings(settings.replace(seed=s + 1))
        img = r.render().image
        assert np.isfinite(img).all() and (img >= 0).all()
        # Reflected light only, on both sides (the reference with hide_emitters): the
        # emission seen at the primary hit is exact in every frame (this frame's G-buffer),
        # but with the box filter it is the radiance at one jittered point, heavy-tailed
        # where an emitter is much smaller than a pixel (veach-mis: 8 seeds had a standard
        # deviation of 0.018 against 0.22 over 256). That tests the jitter, not ReSTIR;
        # tests/test_pixel_filter.py does.
        emitted = r.aovs(settings.frames - 1)["emission"]
        means.append(float(((img - emitted) @ LUM).mean()))
    assert not any(r.error_totals.values()), r.error_totals
    ref, ref_se = r.reference(512, seed=99, frame=settings.frames - 1, hide_emitters=True)
    ref_mean = float((ref @ LUM).mean())
    assert ref_mean > 0, "the camera sees no lit surface at all"
    means = np.array(means)
    se = np.hypot(means.std(ddof=1) / np.sqrt(SEEDS), float(np.sqrt(((ref_se @ LUM) ** 2).sum())) / ref.size * 3)
    # image mean within 5 standard errors of the reference mean (|z| < 5, α ≈ 6e-7 per
    # scene under normality; the heavy tails of ReSTIR estimates make it less strict)
    assert abs(means.mean() - ref_mean) < 5 * se + 1e-6 * ref_mean, (means.mean(), ref_mean, se)
