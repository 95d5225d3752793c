"""Every shipped rendering path against the reference estimator, at least once.

Point and spot lights end to end (alone and mixed with emissive triangles), each
--mutation-placement, the exponential step kernel, --mutation-visibility, R > 1
reservoir samples per pixel, and a textured material (a generated checkerboard).
Each case is the extremes matrix's mean test (tests/extremes_table.py::mean_test):
the image mean and every 4x4 block mean of ReSTIR's last frame over 16 independent
seeds against the reference estimator (1024 spp), Welch t-tests, family-wise
alpha = 0.01 over all decisions of this module (Sidak). The detail string reports the
detectable relative bias of the image test (power 1/2); the test asserts it is
below MAX_MDE, so each case can see a bias of that size. Negative control: the same
test rejects a reference scaled by 1 + 2 MAX_MDE.
"""

import numpy as np
import pytest

import extremes_table as E
from clrestir.pipeline import Renderer
from clrestir.scene.model import PunctualLight

MAX_MDE = 0.05
POINT = PunctualLight("point", (0.1, 0.9, 0.05), (1.5, 1.5, 1.5))
SPOT = PunctualLight("spot", (-0.2, 0.95, 0.1), (3.0, 3.0, 3.0), (0.2, -1.0, 0.0), 0.3, 0.7)


def _scene(kind):
    if kind == "point":
        sc = E.build_scene(emitters=False)
        sc.lights = [POINT]
    elif kind == "spot":
        sc = E.build_scene(emitters=False)
        sc.lights = [SPOT]
    elif kind == "mixed":
        sc = E.build_scene()
        sc.lights = [POINT, SPOT]
    elif kind == "textured":
        sc = E.build_scene(roughness=1.0)
        # planar uvs over the 2 x 2 floor and an 8 x 8 checkerboard of two greys
        sc.uvs = (sc.positions[:, [0, 2]] * 0.5 + 0.5).astype(np.float32)
        i, j = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
        sc.textures = [np.repeat(np.where((i + j) % 2 == 0, 0.9, 0.2)[..., None], 3, axis=2).astype(np.float32)]
        sc.materials[0].base_color_texture = 0
    else:
        sc = E.build_scene()
    return sc


CASES = {
    "point light": ("point", dict(mutations=0)),
    "point light, mutations": ("point", dict(mutations=2)),
    "spot light": ("spot", dict(mutations=0)),
    "spot light, mutations": ("spot", dict(mutations=2)),
    "triangle + point + spot, mutations": ("mixed", dict(mutations=2, mutation_hop_prob=0.2,
                                                          mutation_independent_prob=0.3)),
    "placement before-temporal": ("triangle", dict(mutations=2, mutation_placement="before-temporal")),
    "placement after-temporal": ("triangle", dict(mutations=2, mutation_placement="after-temporal")),
    "placement after-spatial": ("triangle", dict(mutations=2, mutation_placement="after-spatial")),
    "exponential step kernel": ("triangle", dict(mutations=3, mutation_kernel="exponential")),
    "mutation visibility": ("triangle", dict(mutations=3, mutation_visibility=True)),
    # the defaults before 2026-12-17: reuse and mutations without visibility
    "visibility-free reuse": ("triangle", dict(mutations=3, mutation_visibility=False, temporal_visibility=False,
                                               spatial_visibility=False)),
    "samples_per_pixel 2": ("triangle", dict(mutations=1, samples_per_pixel=2)),
    "samples_per_pixel 3, no mutations": ("triangle", dict(mutations=0, samples_per_pixel=3)),
    "textured material": ("textured", dict(mutations=1)),
}
N_DECISIONS = 2 * (len(CASES) + 1)  # image and blocks per case, and the negative control


def _settings(**kw):
    return E.settings_for(E.Case("paths"), **kw)


@pytest.mark.parametrize("name", list(CASES))
def test_path_matches_reference(device, name):
    kind, knobs = CASES[name]
    scene, st = _scene(kind), _settings(**knobs)
    ok, detail, mde = E.mean_test(scene, st, device, alpha=0.01, n_decisions=N_DECISIONS)
    assert ok, f"{name}: {detail}"
    assert mde < MAX_MDE, f"{name}: too little power: {detail}"
    if kind == "textured":
        # the texture is in effect: the checkerboard changes the image
        plain = E.build_scene(roughness=1.0)
        a = Renderer(scene, st, device).render(st.frames).image
        b = Renderer(plain, st, device).render(st.frames).image
        # reflected light only (the emitter seen directly is the same): mean albedo
        # 0.8 x 0.55 against 0.8 on the floor, ~30 % less light over the reflectors
        refl = b.max(axis=2) < 1.0
        assert a[refl].mean() < 0.85 * b[refl].mean(), (a[refl].mean(), b[refl].mean())


def test_path_negative_control(device):
    scene, st = _scene("spot"), _settings(mutations=2)
    ok, detail, _ = E.mean_test(scene, st, device, alpha=0.01, n_decisions=N_DECISIONS,
                                scale_reference=1 + 2 * MAX_MDE)
    assert not ok, detail
