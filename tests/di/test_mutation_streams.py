"""The mutation pass draws from its own random-number stream (kernels/common/rng.h,
stream CLR_PASS_MUTATION): its proposals must be independent of the numbers that
produced the sample it mutates. If the pass reused the initial pass's stream, its
move choice and acceptance test would be the initial candidate's own coordinates,
and its proposal the next candidate's: the chain's kernel would depend on how X was
drawn, so neither the stationarity of p-hat nor the W update S(1) would hold — a
bias that image statistics over a few seeds barely resolve (the mutation harness,
tests/mutants.py `mutation-rng-shared`, survived every image-level test).

This is an exact probe, not a statistical one: with one light candidate, no BSDF
candidate, no reuse and independence probability 1, every accepted proposal is
light_sample(q) with q the stream's second draw, and light_sample passes q.z through
as the sample's v coordinate unchanged. So in every pixel whose sample the pass
changed, v must equal, bit for bit, q.z of stream (seed, pixel, frame 0,
CLR_PASS_MUTATION, sample) computed on the host by tests/oracles.py's pcg4d. The
negative control: the same check against the initial pass's stream must fail in
(almost) every changed pixel, so the check tells the streams apart."""

import numpy as np

from clrestir.layout import CONSTANTS as C
from clrestir.pipeline import Renderer
from clrestir.settings import RenderSettings

import toy_scenes
from oracles import rng_uniforms

RES, SEED = 24, 7


def _changed_pixels(device, spp):
    base = RenderSettings(resolution=(RES, RES), frames=1, seed=SEED, initial_light_candidates=1,
                          initial_bsdf_candidates=0, temporal=False, spatial_neighbors=0,
                          mutation_independent_prob=1.0, samples_per_pixel=spp)
    r = Renderer(toy_scenes.shadow_edge_scene(), base.replace(mutations=0), device)
    r.render(1)
    before = r.reservoirs()
    r.set_settings(base.replace(mutations=1))
    r.render(1)
    after = r.reservoirs()
    changed = (after["light"] >= 0) & ((after["light"] != before["light"]) | (after["u"] != before["u"]) |
                                       (after["v"] != before["v"]))
    return after, changed


def _stream_v(pass_id, spp):
    """q.z of draw 2 (draw 1 is the move choice and the acceptance) for every (sample, pixel)."""
    pixel = np.arange(RES * RES, dtype=np.uint32)
    return np.stack([rng_uniforms(SEED, pixel, 0, pass_id, s, 2)[:, 2] for s in range(spp)]).reshape(spp, RES, RES)


def test_mutation_proposals_come_from_their_own_stream(device):
    for spp in (1, 2):
        after, changed = _changed_pixels(device, spp)
        # not vacuous: most independence proposals in this scene are accepted
        assert changed.sum() >= 0.2 * changed.size, changed.mean()
        own = after["v"][changed] == _stream_v(C["CLR_PASS_MUTATION"], spp)[changed]
        assert own.all(), f"{(~own).sum()} of {changed.sum()} mutated samples are not the mutation stream's proposal"
        # negative control: the initial pass's stream does not explain them
        other = after["v"][changed] == _stream_v(C["CLR_PASS_INITIAL"], spp)[changed]
        assert other.mean() < 0.01
