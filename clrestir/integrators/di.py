"""ReSTIR DI with MCMC mutations: the per-frame pass order and the reservoir ring,
launched over the scene, program and G-buffers of a ``clrestir.pipeline.Renderer``.

Pass order per frame (docs/algorithm.md §2; the passes are declared in
clrestir/passes.py), each a separate enqueue because every arrow that reads a
neighbour's result is a global barrier:

    gbuffer -> initial_candidates -> temporal_reuse -> mutate -> spatial_reuse -> shade

(``mutation_placement`` moves the mutate pass; ``on-read`` replaces it by chains run
inside spatial reuse on every borrowed copy, kernel ``spatial_reuse_mutate``;
``spatial_rounds`` > 1 repeats spatial reuse, each round reading the last one's output.)

Reservoir ring (RTXDI-style, three buffers): ``work`` holds the initial
candidates and is updated in place by temporal reuse and the mutation pass (both
read only their own pixel there); spatial reuse reads ``work`` at neighbours and
writes this frame's ``final`` buffer, which the next frame's temporal reuse reads
while spatial reuse writes the other ``final`` buffer. The renderer's G-buffers
alternate the same way (the temporal input's target needs the previous frame's surface).
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from .. import layout, passes
from ..integrator import FrameResult

MF = cl.mem_flags


class ReSTIRDI:
    """The ReSTIR DI frame sequence on ``host`` (a ``clrestir.pipeline.Renderer``):
    owns the reservoir ring, the image and the mutation counters; the host owns the
    scene, the program, the parameters and the G-buffer ring."""

    #: the passes this integrator launches, besides the host's G-buffer pass
    PASSES = (passes.INITIAL, passes.TEMPORAL, passes.TEMPORAL_VISIBLE, passes.MUTATE, passes.SPATIAL,
              passes.SPATIAL_MUTATE, passes.SPATIAL_VISIBLE, passes.SHADE)

    def __init__(self, host):
        self.host = host
        self.frame = 0
        self._mut_stats = cl.Buffer(host.device.context, MF.READ_WRITE, layout.MUTATION_STATS.dtype.itemsize)
        self.alloc()

    def alloc(self) -> None:
        """(Re)allocate the per-pixel buffers for the host's resolution and R."""
        h = self.host
        ctx = h.device.context
        res_bytes = h.pixels * h.settings.samples_per_pixel * layout.RESERVOIR.dtype.itemsize
        self.work = cl.Buffer(ctx, MF.READ_WRITE, res_bytes)
        self.final = [cl.Buffer(ctx, MF.READ_WRITE, res_bytes) for _ in range(2)]
        self.image = cl.Buffer(ctx, MF.READ_WRITE, h.pixels * 16)
        self._spatial_scratch = None  # spatial_rounds > 1 only (allocated on first use)

    def _spatial_rounds(self, f, surf, final, n_items, on_read, events):
        """``spatial_rounds`` spatial passes, RTXDI-style ping-pong: round 1 reads
        ``work``, round r reads round r-1's output, and the last round writes ``final``
        (the rounds alternate between ``final`` and a scratch buffer, counted back from
        the last). Each round is the one-round pass with its own random streams
        (``SpatialParams.round``): a reservoir out of a round is an unbiased
        contribution-weight pair for its pixel's target domain, which is all the next
        round's GRIS (and on-read chains) need of an input; confidences add per round
        as in one round (the next frame's temporal cap bounds them). With on-read
        mutation every round mutates the copies it borrows."""
        h = self.host
        rounds = h.settings.spatial_rounds
        if rounds > 1 and self._spatial_scratch is None:
            self._spatial_scratch = cl.Buffer(h.device.context, MF.READ_WRITE,
                                              h.pixels * h.settings.samples_per_pixel * layout.RESERVOIR.dtype.itemsize)
        src = self.work
        for r in range(rounds):
            dst = final if (rounds - 1 - r) % 2 == 0 else self._spatial_scratch
            if rounds > 1:  # one round: the parameters as written, the same bits as before rounds existed
                h._write_params(f, {"spatial.round": r})
            name = "spatial" if r == 0 else f"spatial_{r + 1}"
            if on_read:  # every borrowed copy mutated by the receiver's chain (restir/di/mutation.h)
                events[name] = h._run(passes.SPATIAL_MUTATE, n_items, surfaces=surf, reservoirs=src, out=dst,
                                      stats=self._mut_stats)
            else:
                spatial = passes.SPATIAL_VISIBLE if h.settings.spatial_visibility else passes.SPATIAL
                events[name] = h._run(spatial, n_items, surfaces=surf, reservoirs=src, out=dst)
            src = dst
        if rounds > 1:
            h._write_params(f)

    def _read_mutation_stats(self) -> np.ndarray:
        st = layout.MUTATION_STATS.zeros(1)
        cl.enqueue_copy(self.host.device.queue, st, self._mut_stats)
        return st

    def _mutate(self, surf, res, events):
        h = self.host
        if h.settings.mutations == 0:
            return
        events["mutation"] = h._run(passes.MUTATE, h.pixels * h.settings.samples_per_pixel, surfaces=surf,
                                    reservoirs=res, stats=self._mut_stats)

    def render_frame(self) -> FrameResult:
        """Render the next frame of the sequence; returns its image and timings."""
        h = self.host
        s, q = h.settings, h.device.queue
        f = self.frame
        n_items = h.pixels * s.samples_per_pixel
        t0, cur, prev, ev = h._start_frame(f)
        cl.enqueue_fill_buffer(q, self._mut_stats, np.uint32(0), 0, layout.MUTATION_STATS.dtype.itemsize)
        ev["initial"] = h._run(passes.INITIAL, n_items, surfaces=h.surfaces[cur], prev_surfaces=h.surfaces[prev],
                               reservoirs=self.work)
        if s.mutation_placement == "before-temporal":
            self._mutate(h.surfaces[cur], self.work, ev)
        if s.temporal and f > 0:
            temporal = passes.TEMPORAL_VISIBLE if s.temporal_visibility else passes.TEMPORAL
            ev["temporal"] = h._run(temporal, n_items, surfaces=h.surfaces[cur],
                                    prev_surfaces=h.surfaces[prev], prev_reservoirs=self.final[prev],
                                    reservoirs=self.work)
        if s.mutation_placement == "after-temporal":
            self._mutate(h.surfaces[cur], self.work, ev)
        on_read = s.mutation_placement.startswith("on-read") and s.mutations > 0
        self._spatial_rounds(f, h.surfaces[cur], self.final[cur], n_items, on_read, ev)
        if s.mutation_placement == "after-spatial":
            self._mutate(h.surfaces[cur], self.final[cur], ev)
        ev["shade"] = h._run(passes.SHADE, h.pixels, surfaces=h.surfaces[cur], reservoirs=self.final[cur],
                             image=self.image)
        acc = None
        if "mutation" in ev or on_read:
            props, accs = layout.mutation_counts(self._read_mutation_stats())
            acc = accs / props if props else 0.0
        self.frame += 1
        return h._finish_frame(self.image, ev, f, t0, acc)

    def reservoirs(self, final: bool = True) -> np.ndarray:
        """The last frame's reservoirs (R, H, W) of layout.RESERVOIR."""
        h = self.host
        out = layout.RESERVOIR.zeros(h.pixels * h.settings.samples_per_pixel)
        buf = self.final[(self.frame - 1) % 2] if final else self.work
        cl.enqueue_copy(h.device.queue, out, buf)
        return out.reshape(h.settings.samples_per_pixel, h.height, h.width)
