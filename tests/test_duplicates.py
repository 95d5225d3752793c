"""Multi-sample reservoirs: duplicate fraction (clrestir/instruments.py) with and
without mutations (docs/algorithm.md §3, sample impoverishment)."""

import numpy as np
import pytest

from clrestir import layout
from clrestir.instruments import duplicate_fraction, duplicate_mask, shared_fraction

CORNELL = "cornell-box-mcguire/CornellBox-Original.obj"


def _res(samples):
    """(R, 1, P) reservoirs from per-pixel lists of (light, u, v)."""
    r = layout.RESERVOIR.zeros(len(samples[0]) * len(samples)).reshape(len(samples[0]), 1, len(samples))
    for p, pix in enumerate(samples):
        for s, (light, u, v) in enumerate(pix):
            r[s, 0, p]["light"], r[s, 0, p]["u"], r[s, 0, p]["v"] = light, u, v
    return r


def test_duplicate_fraction_counts():
    a, b, c = (0, 0.25, 0.5), (1, 0.25, 0.5), (0, 0.25, 0.5000001)
    r = _res([[a, a, b, c], [a, a, a, a], [a, b, c, (-1, 0, 0)], [(-1, 0, 0)] * 4])
    assert duplicate_mask(r)[:, 0, 0].tolist() == [True, True, False, False]
    assert duplicate_fraction(r) == pytest.approx((0.5 + 1.0 + 0.0 + 0.0) / 4)
    assert duplicate_fraction(r[:1]) == 0.0
    with pytest.raises(ValueError):
        duplicate_fraction(r[0])


@pytest.fixture(scope="module")
def cornell(device, shared_scenes):
    from clrestir.pipeline import Renderer
    from clrestir.scene import load_scene
    from clrestir.scene.model import Camera
    from clrestir.settings import RenderSettings

    sc = load_scene(shared_scenes / CORNELL)
    sc.camera = Camera(origin=(0.0, 1.0, 6.8), target=(0.0, 1.0, 0.0), fov=19.5)
    s = RenderSettings(resolution=(32, 32), samples_per_pixel=4, spatial_neighbors=4, mis="pairwise", seed=3)
    return Renderer(sc, s, device=device)


def test_shared_fraction_counts():
    a, b = (0, 0.25, 0.5), (1, 0.25, 0.5)
    r = _res([[a, b], [a, (-1, 0, 0)], [(2, 0.1, 0.1), b]])
    # a twice, b twice, one unique, one empty: 4 of 5 non-empty samples are shared
    assert shared_fraction(r) == pytest.approx(4 / 5)
    assert shared_fraction(_res([[(-1, 0, 0)]])) == 0.0


def test_duplicates_drop_with_mutations(cornell):
    """R = 4 samples, spatial reuse. Each sample index is reused only with the same
    index at other pixels, so within-pixel duplicates (duplicate_fraction) need two
    independent layers to pick one light point: never, with or without mutations.
    The copies are across pixels: after temporal reuse of last frame's spatially
    reused samples, many pixels hold the same light point (shared_fraction of the
    buffer the mutation pass works on); one mutation per sample with per-pixel
    random numbers removes nearly all of them."""
    r = cornell
    shared, within = {}, {}
    for k in (0, 1):
        r.set_settings(r.settings.replace(mutations=k))
        r.render(frames=4)
        shared[k] = shared_fraction(r.reservoirs(final=False))
        within[k] = duplicate_fraction(r.reservoirs())
    assert within[0] == 0.0 and within[1] == 0.0
    assert shared[0] > 0.2, f"expected impoverishment without mutations, got {shared[0]:.3f}"
    assert shared[1] < 0.1 * shared[0], f"shared samples {shared[0]:.3f} -> {shared[1]:.3f} with one mutation"
