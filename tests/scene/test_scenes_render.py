"""Every shipped scene renders: a small ReSTIR render has no NaN, Inf or negative
pixel, a clean device error buffer, and a mean of reflected light that agrees with
the reference estimator's with the same pixel filter (a plausible mean checked against
an independent estimator, not a number copied from a previous run).

The image-mean check is a Welch t-test of n independent ReSTIR seeds (a pilot of SEEDS,
then as many as its spread says MAX_MDE needs, at most MAX_SEEDS) against the
reference's image mean (Welch-Satterthwaite degrees of freedom: about SEEDS - 1,
as the reference's standard error is far smaller), two-sided at ALPHA = 0.01, Sidak
over the scenes and both pixel filters. Power: the test rejects a relative bias of
MAX_MDE or more with probability >= 1/2, checked in the test from the measured
standard errors. (Until 2026-12-17 the bound was 5 standard errors of 8 seeds under a
normal approximation, "alpha = 6e-7", really 1.6e-3 under t(7), and 5-9 % of the
mean.)"""

import numpy as np
import pytest
from scipy import stats

from clrestir.metrics import LUMINANCE_WEIGHTS
from clrestir.pipeline import Renderer
from clrestir.scene import load_scene
from clrestir.scene.catalog import shipped_scenes
from clrestir.settings import RenderSettings
from stat_tools import sidak

SCENES = {s.name: s.path for s in shipped_scenes()}
LUM = LUMINANCE_WEIGHTS
SEEDS = 32  # the pilot stage
MAX_SEEDS = 512
ALPHA = 0.01
MAX_MDE = 0.05  # the test must resolve a 5 % bias of the image mean
REF_SPP = 512
MAX_REF_SPP = 8192
#: door-ajar is lit through a door left ajar: its direct light (all that ReSTIR DI
#: renders) is ~4 % of the image, in a thin streak, and 512 seeds resolve it to 5.9 %, not
#: MAX_MDE (measured 2026-12-17). Its light is tested by the path reference
#: (tests/pt/test_path_reference.py::test_door_ajar_is_lit_indirectly).
INDIRECT_ONLY_REASON = ("door-ajar: DI renders only its direct light (~4 %, one streak), which 512 seeds resolve to "
                        "5.9 % > MAX_MDE; its light is tested by tests/pt/test_path_reference.py")


@pytest.mark.parametrize("pixel_filter", ["box", "centre"])
@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.slow) if n in ("large", "city-block") else
     pytest.param(n, marks=pytest.mark.skip(reason=INDIRECT_ONLY_REASON)) if n == "door-ajar" else n
     for n in sorted(SCENES)],
)
def test_shipped_scene_renders_plausibly(device, name, pixel_filter):
    scene = load_scene(SCENES[name])
    w, h = scene.resolution or (512, 512)
    res = (64, max(1, round(64 * h / w)))
    settings = RenderSettings(resolution=res, frames=3, mutations=1, pixel_filter=pixel_filter)
    r = Renderer(scene, settings, device)
    def seed_means(seeds):
        out = []
        for s in seeds:
            r.set_settings(settings.replace(seed=s + 1))
            img = r.render().image
            assert np.isfinite(img).all() and (img >= 0).all()
            # Reflected light only, on both sides (the reference with hide_emitters): the
            # emission seen at the primary hit is exact in every frame (this frame's
            # G-buffer), but with the box filter it is the radiance at one jittered point,
            # heavy-tailed where an emitter is much smaller than a pixel (veach-mis: 8 seeds
            # had a standard deviation of 0.018 against 0.22 over 256). That tests the
            # jitter, not ReSTIR; tests/di/test_pixel_filter.py does.
            emitted = r.aovs(settings.frames - 1)["emission"]
            out.append(float(((img - emitted) @ LUM).mean()))
        return out

    ref_spp = REF_SPP
    ref, ref_se = r.reference(ref_spp, seed=99, frame=settings.frames - 1, hide_emitters=True)
    ref_mean = float((ref @ LUM).mean())
    assert ref_mean > 0, "the camera sees no lit surface at all"
    level = sidak(ALPHA, 2 * len(SCENES))  # over the scenes and both filters
    # Two stages (Stein): the pilot's spread fixes how many seeds reach MAX_MDE, so the
    # power holds on scenes whose reflected light is noisy (glossy highlights of small
    # lights, city-lights' occluders) without a per-scene constant. The seeds only depend
    # on the pilot's variance, never on its mean.
    means = seed_means(range(SEEDS))
    pilot_mde = stats.t.isf(level / 2, SEEDS - 1) * np.std(means, ddof=1) / np.sqrt(SEEDS) / ref_mean
    n = int(min(MAX_SEEDS, max(SEEDS, np.ceil(SEEDS * (1.2 * pilot_mde / MAX_MDE) ** 2))))
    means = np.array(means + seed_means(range(SEEDS, n)))
    assert not any(r.error_totals.values()), r.error_totals
    a = means.var(ddof=1) / n
    b = float(np.sum((ref_se @ LUM) ** 2)) / (ref.shape[0] * ref.shape[1]) ** 2  # pixels independent
    if b > a / 4:
        # Where independent sampling is much noisier than ReSTIR (lamp-hall: thousands of
        # mostly occluded small lamps) the reference's own error would dominate se; b
        # scales as 1/spp, so take enough spp for b <= a/4. Chosen from the two variances
        # only, never from the means.
        ref_spp = int(min(MAX_REF_SPP, REF_SPP * np.ceil(4 * b / a)))
        ref, ref_se = r.reference(ref_spp, seed=99, frame=settings.frames - 1, hide_emitters=True)
        ref_mean = float((ref @ LUM).mean())
        b = float(np.sum((ref_se @ LUM) ** 2)) / (ref.shape[0] * ref.shape[1]) ** 2
    dof = (a + b) ** 2 / (a**2 / (n - 1) + b**2 / (ref_spp - 1))
    t_crit = stats.t.isf(level / 2, dof)
    se = np.sqrt(a + b)
    t = (means.mean() - ref_mean) / se
    assert abs(t) < t_crit, (means.mean(), ref_mean, se, t_crit)
    mde = t_crit * se / ref_mean
    assert mde < MAX_MDE, f"detectable bias {mde:.1%} > {MAX_MDE:.0%}: more seeds needed"
    # negative control: the same decision rejects these seeds scaled by 1 + 2 MAX_MDE
    assert abs(means.mean() * (1 + 2 * MAX_MDE) - ref_mean) / (se * (1 + 2 * MAX_MDE)) > t_crit
